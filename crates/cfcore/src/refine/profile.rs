//! The edge-profile stage: where to probe each edge, the intensity profile across it,
//! the levels either side and the offset where the profile crosses their midpoint.

use super::fit::MAD_TO_SIGMA;
use super::image::GrayImage;
use super::vec2::{mat_vec, norm, sub, M2, P2};
use crate::geometry::CameraModel;

/// Spacing of the intensity samples along an edge normal, in pixels.
pub const PROFILE_STEP_PX: f64 = 0.25;
/// The derivative across the edge is I(s + h) - I(s - h) with h = DIFF_STEPS * PROFILE_STEP_PX
/// (half a pixel: narrow enough not to merge the outer and inner edges of a 2.5 px border cell).
pub const DIFF_STEPS: usize = 2;
/// Corner zone left out at each end of an edge: the search range plus this, in pixels.
pub const CORNER_MARGIN_PX: f64 = 2.0;
/// ...but never more than this fraction of the edge at each end.
pub const MAX_MARGIN_FRACTION: f64 = 0.3;
/// Target spacing of the points along an edge, in pixels.
pub const SAMPLE_SPACING_PX: f64 = 1.0;
/// Fewest and most points per edge.
pub const MIN_SAMPLES: usize = 8;
pub const MAX_SAMPLES: usize = 48;
/// Smallest peak of the derivative across the edge (grey levels per pixel) that counts as an edge.
pub const MIN_EDGE_GRADIENT: f64 = 2.0;
/// In the final cycle the levels either side of an edge are read from the profile samples
/// LEVEL_NEAR_STEPS..=LEVEL_FAR_STEPS (1.5 to 3 px) from the window centre.
pub const LEVEL_NEAR_STEPS: usize = 6;
pub const LEVEL_FAR_STEPS: usize = 12;
/// The noise is read from the bright samples NOISE_NEAR_STEPS..=LEVEL_FAR_STEPS (2.25 to
/// 3 px) outside, clear of the edge's own blur.
pub const NOISE_NEAR_STEPS: usize = 9;
/// The dark level starts from this quantile of the pooled inner samples: low enough to come
/// from the few black cells untouched by the blur of a white neighbour on a small marker...
pub const DARK_QUANTILE: f64 = 0.02;
/// ...and is moved up by this many noise sigmas, the standard normal quantile of
/// 1 - DARK_QUANTILE (where that quantile of clean black samples lies below their centre).
pub const DARK_NOISE_Z: f64 = 2.054;
/// A profile whose bright level is less than this (grey levels) above the dark level has no
/// midpoint to cross.
pub const MIN_LEVEL_CONTRAST: f64 = 8.0;
/// Longest profile sampled across an edge, in samples.
pub(super) const MAX_PROFILE: usize = 160;
/// Smallest determinant of the distortion Jacobian an edge point may sit at: a margin before
/// the fold of a polynomial model (where it stops being one-to-one), in which the normals
/// and pixel scales of the fit would be ill-conditioned.
pub const MIN_DISTORTION_DET: f64 = 1e-3;
/// One edge point found in the image, in the fitting space.
#[derive(Debug, Clone, Copy)]
pub(super) struct EdgePoint {
    pub(super) q: P2,
    /// Inverse-variance weight (squared gradient, scaled to the fitting space).
    pub(super) weight: f64,
    /// Pixels per fitting-space unit across the edge at this point.
    pub(super) scale: f64,
}

/// The space edges are fitted in: image pixels, or undistorted normalised coordinates.
#[derive(Debug, Clone, Copy)]
pub(super) enum Space<'l> {
    Pixel,
    Undistorted(&'l CameraModel),
}

impl Space<'_> {
    pub(super) fn pixel_of(&self, q: P2) -> P2 {
        match self {
            Space::Pixel => q,
            Space::Undistorted(lens) => lens.distort(q[0], q[1]),
        }
    }

    /// The pixel of q and the Jacobian d(pixel)/dq there.
    pub(super) fn pixel_and_jacobian(&self, q: P2) -> (P2, M2) {
        match self {
            Space::Pixel => (q, [[1.0, 0.0], [0.0, 1.0]]),
            Space::Undistorted(lens) => {
                let (p, [j00, j01, j10, j11]) = lens.distort_with_jacobian(q[0], q[1]);
                (p, [[j00, j01], [j10, j11]])
            }
        }
    }

    pub(super) fn point_of_pixel(&self, p: P2, guess: P2) -> Option<P2> {
        match self {
            Space::Pixel => Some(p),
            Space::Undistorted(lens) => lens
                .undistort_near(p[0], p[1], guess, MIN_DISTORTION_DET)
                .ok(),
        }
    }
}

/// One place sampled across an edge: where, which way, and how the intensity runs there.
#[derive(Debug, Clone, Copy)]
pub(super) struct Probe {
    /// Fitting-space point on the current edge line, its pixel, and d(pixel)/dq there.
    pub(super) q: P2,
    pub(super) p: P2,
    pub(super) j: M2,
    /// Unit pixel normal, dark -> bright.
    pub(super) n_p: P2,
    /// Pixels per fitting-space unit across the edge.
    pub(super) scale: f64,
    /// Sum of squared positive derivatives across the edge (the fit weight before scaling).
    pub(super) strength: f64,
    /// Derivative-weighted mean offset (the first cycle's estimate), pixels.
    pub(super) centroid: f64,
    /// Inside the image with a strong enough edge.
    pub(super) ok: bool,
    /// The profile is `profiles[start..start + 2 reach + 1]`, sample k at
    /// s = (k - reach) PROFILE_STEP_PX.
    pub(super) start: usize,
    pub(super) reach: usize,
}

/// Derivative offsets -half..=half and profile samples -reach..=reach for a search range.
pub(super) fn reach_for(range_px: f64, final_cycle: bool) -> (usize, usize) {
    let half = (range_px / PROFILE_STEP_PX).ceil() as usize;
    let reach = half + DIFF_STEPS;
    if final_cycle {
        (half, reach.max(LEVEL_FAR_STEPS))
    } else {
        (half, reach)
    }
}

/// Samples the profile across the edge at pixel `p` along unit normal `n` into `profile`
/// (false if a sample falls outside the image), and returns (strength, centroid, strong).
pub(super) fn profile_at(
    image: &GrayImage<'_>,
    p: P2,
    n: P2,
    half: usize,
    reach: usize,
    profile: &mut [f64],
) -> Option<(f64, f64, bool)> {
    // The samples lie on a segment: inside the image if both ends are (it is convex).
    let s0 = -(reach as f64) * PROFILE_STEP_PX;
    let s1 = reach as f64 * PROFILE_STEP_PX;
    if !(image.contains(p[0] + s0 * n[0], p[1] + s0 * n[1])
        && image.contains(p[0] + s1 * n[0], p[1] + s1 * n[1]))
    {
        return None;
    }
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() && image.width < i32::MAX as usize {
        // SAFETY: AVX2 is there, and every sample is in the image's hull (both ends are).
        done = unsafe { super::image::sample_line_avx2(image, p, n, reach, profile) };
    }
    for (k, slot) in profile.iter_mut().enumerate().skip(done) {
        let s = (k as f64 - reach as f64) * PROFILE_STEP_PX;
        *slot = image.bilinear_inside(p[0] + s * n[0], p[1] + s * n[1]);
    }
    let lo = reach - half;
    let mut sum_w = 0.0;
    let mut sum_ws = 0.0;
    let mut peak = 0.0f64;
    for j in 0..(2 * half + 1) {
        let g = profile[lo + j + DIFF_STEPS] - profile[lo + j - DIFF_STEPS];
        if g > 0.0 {
            let s = (j as f64 - half as f64) * PROFILE_STEP_PX;
            let w = g * g;
            sum_w += w;
            sum_ws += w * s;
            peak = peak.max(g);
        }
    }
    // g spans 2 h = 1 px, so it is already in grey levels per pixel.
    let h2 = 2.0 * DIFF_STEPS as f64 * PROFILE_STEP_PX;
    let strong = sum_w > 0.0 && peak / h2 >= MIN_EDGE_GRADIENT;
    let centroid = if strong { sum_ws / sum_w } else { 0.0 };
    Some((sum_w, centroid, strong))
}

/// Probes along the segment a -> b (fitting space) with outward unit normal `out`: appends
/// them to `probes` and their profiles to `profiles`; returns how many points were placed.
#[allow(clippy::too_many_arguments)]
pub(super) fn probe_edge(
    image: &GrayImage<'_>,
    space: Space<'_>,
    a: P2,
    b: P2,
    out: P2,
    range_px: f64,
    final_cycle: bool,
    probes: &mut Vec<Probe>,
    profiles: &mut Vec<f64>,
) -> usize {
    let pa = space.pixel_of(a);
    let pb = space.pixel_of(b);
    let len_px = norm(sub(pb, pa));
    let margin_px = (range_px + CORNER_MARGIN_PX).min(MAX_MARGIN_FRACTION * len_px);
    let t0 = margin_px / len_px;
    let t1 = 1.0 - t0;
    let wanted = ((len_px - 2.0 * margin_px) / SAMPLE_SPACING_PX).round();
    let n_samples = (wanted.max(0.0) as usize).clamp(MIN_SAMPLES, MAX_SAMPLES);
    let dir = sub(b, a);
    let len_w = norm(dir);
    let t_w = [dir[0] / len_w, dir[1] / len_w];
    let (half, reach) = reach_for(range_px, final_cycle);
    for k in 0..n_samples {
        let t = t0 + (t1 - t0) * (k as f64 + 0.5) / n_samples as f64;
        let q = [a[0] + t * dir[0], a[1] + t * dir[1]];
        let (p, j) = space.pixel_and_jacobian(q);
        let tan_p = mat_vec(&j, t_w);
        let tan_len = norm(tan_p);
        let out_p = mat_vec(&j, out);
        let mut n_p = [-tan_p[1] / tan_len, tan_p[0] / tan_len];
        if n_p[0] * out_p[0] + n_p[1] * out_p[1] < 0.0 {
            n_p = [-n_p[0], -n_p[1]];
        }
        // Pixels per fitting-space unit across the edge: area scale over tangent stretch.
        let scale = (j[0][0] * j[1][1] - j[0][1] * j[1][0]).abs() / tan_len;
        push_probe(image, (q, p, j, n_p, scale), half, reach, probes, profiles);
    }
    n_samples
}

/// Samples the profile across the edge at pixel `p` along unit normal `n_p` (the probe's
/// place: fitting-space point q, pixel p, Jacobian j, normal, scale) and appends the probe.
pub(super) fn push_probe(
    image: &GrayImage<'_>,
    (q, p, j, n_p, scale): (P2, P2, M2, P2, f64),
    half: usize,
    reach: usize,
    probes: &mut Vec<Probe>,
    profiles: &mut Vec<f64>,
) {
    let count = 2 * reach + 1;
    let start = profiles.len();
    profiles.resize(start + count, 0.0);
    let sampled = if count > MAX_PROFILE {
        None
    } else {
        profile_at(image, p, n_p, half, reach, &mut profiles[start..])
    };
    let (strength, centroid, ok) = sampled.unwrap_or((0.0, 0.0, false));
    probes.push(Probe {
        q,
        p,
        j,
        n_p,
        scale,
        strength,
        centroid,
        ok,
        start,
        reach,
    });
}

/// A probe's bright level: the median of its samples LEVEL_NEAR..LEVEL_FAR outside the edge.
pub(super) fn bright_level(profile: &[f64], reach: usize) -> f64 {
    let mut outside = [0.0f64; LEVEL_FAR_STEPS - LEVEL_NEAR_STEPS + 1];
    outside.copy_from_slice(&profile[reach + LEVEL_NEAR_STEPS..=reach + LEVEL_FAR_STEPS]);
    *outside
        .select_nth_unstable_by((LEVEL_FAR_STEPS - LEVEL_NEAR_STEPS) / 2, f64::total_cmp)
        .1
}

/// The quad's dark level. A thin border next to white code cells never reaches its black
/// once blurred, so the level is pooled over the whole quad: a low quantile of the samples
/// LEVEL_NEAR..LEVEL_FAR inside every edge (where black cells next to the border lie),
/// moved up by the amount a low quantile of clean, noisy black samples lies below their
/// centre (the noise measured on the flat bright side, NOISE_NEAR..LEVEL_FAR outside).
/// None without usable probes.
pub(super) fn dark_level(
    probes: &[Probe],
    brights: &[f64],
    profiles: &[f64],
    pool: &mut Vec<f64>,
    devs: &mut Vec<f64>,
) -> Option<f64> {
    pool.clear();
    devs.clear();
    for (pr, bright) in probes.iter().zip(brights).filter(|(pr, _)| pr.ok) {
        let c = pr.start + pr.reach;
        pool.extend_from_slice(&profiles[c - LEVEL_FAR_STEPS..=c - LEVEL_NEAR_STEPS]);
        devs.extend(
            profiles[c + NOISE_NEAR_STEPS..=c + LEVEL_FAR_STEPS]
                .iter()
                .map(|v| (v - bright).abs()),
        );
    }
    if pool.is_empty() {
        return None;
    }
    let k = (DARK_QUANTILE * (pool.len() - 1) as f64).floor() as usize;
    let (_, low, _) = pool.select_nth_unstable_by(k, f64::total_cmp);
    let low = *low;
    // The lower median (an O(n) selection; the count is even and large).
    let m = (devs.len() - 1) / 2;
    let (_, mad, _) = devs.select_nth_unstable_by(m, f64::total_cmp);
    Some(low + DARK_NOISE_Z * (MAD_TO_SIGMA * *mad))
}

/// The offset (pixels) where the profile rises through the midpoint between the dark level
/// and the probe's bright level, nearest the window centre. For a symmetric blur of a step
/// that is the step, however wide the blur, and the code cells next to a narrow border do
/// not pull it outward as they pull the derivative's centroid.
pub(super) fn crossing(profile: &[f64], reach: usize, bright: f64, dark: f64) -> Option<f64> {
    if bright - dark < MIN_LEVEL_CONTRAST {
        return None;
    }
    let level = 0.5 * (dark + bright);
    let mut best: Option<f64> = None;
    let mut best_dist = f64::INFINITY;
    for k in 0..2 * reach {
        let (lo, hi) = (profile[k], profile[k + 1]);
        if lo < level && level <= hi {
            let s = (k as f64 - reach as f64) * PROFILE_STEP_PX;
            let x = s + (level - lo) / (hi - lo) * PROFILE_STEP_PX;
            if x.abs() < best_dist {
                best_dist = x.abs();
                best = Some(x);
            }
        }
    }
    best
}

/// The edge point a probe finds at `offset` along its normal, in the fitting space.
pub(super) fn edge_point(space: Space<'_>, pr: &Probe, offset: f64) -> Option<EdgePoint> {
    let (q, j, n_p) = (pr.q, pr.j, pr.n_p);
    let e_p = [pr.p[0] + offset * n_p[0], pr.p[1] + offset * n_p[1]];
    // First-order guess q + J^-1 (offset n_p): Newton then needs one or two steps.
    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    let (sx, sy) = (offset * n_p[0], offset * n_p[1]);
    let guess = [
        q[0] + (j[1][1] * sx - j[0][1] * sy) / det,
        q[1] + (j[0][0] * sy - j[1][0] * sx) / det,
    ];
    let e_q = space.point_of_pixel(e_p, guess)?;
    Some(EdgePoint {
        q: e_q,
        weight: pr.strength * pr.scale * pr.scale,
        scale: pr.scale,
    })
}
