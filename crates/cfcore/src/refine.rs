//! Sub-pixel quad refinement on a borrowed u8 image.
//!
//! Rough corners of a dark-bordered square (from a detector that ran on a decimated frame or on
//! a region of interest) are refined at full resolution from the marker's four border edges:
//!
//! 1. points are spread along each whole edge (leaving out the corner zones, where two edges
//!    mix);
//! 2. at each point the intensity profile across the edge is sampled (bilinear) along the
//!    edge normal. The first cycle locates the edge by the derivative: the squared positive
//!    part of it (dark inside, bright outside) weights the offsets, whose weighted mean is the
//!    edge, robust to a search window well off the edge. The later cycles, centred on the
//!    edge, take the offset where the profile rises through the midpoint between the quad's
//!    dark level (pooled over all edges) and the point's bright level: exact for any
//!    symmetric blur, where the derivative's centroid is pushed outward on small markers by
//!    the white code cells that blur into a thin border (0.1-0.2 px at 2 px per module). The
//!    sum of squared derivatives is the point's weight in the fit (inverse variance: the
//!    offset's noise falls with contrast);
//! 3. a weighted total-least-squares line is fitted per edge, points further than a robust
//!    threshold from it are dropped and the line refitted;
//! 4. neighbouring lines are intersected; the whole cycle runs again around the new quad with a
//!    narrow search window.
//!
//! With a lens model the lines are fitted in undistorted normalised coordinates, where the
//! marker's straight border stays straight (in the distorted image it is a curve): points are
//! placed on the straight edge there, mapped into the image, searched along the normal of the
//! edge's image, and mapped back. Residuals are scaled to pixels with the local Jacobian so that
//! thresholds and weights are in image terms everywhere in the frame.
//!
//! A quad with a corner beyond the fold of the lens model (where it has no inverse), or close
//! to it (MIN_STRAIGHTENING_DET), is not straightened: its corners are refined from curved
//! edges in the image instead (`curves`).
//!
//! Pixel coordinates follow OpenCV: the centre of pixel (col, row) is at (col, row).

mod curves;
pub mod sampling;

use crate::error::{CoreError, CoreResult};
use crate::geometry::CameraModel;

/// Spacing of the intensity samples along an edge normal, in pixels.
pub const PROFILE_STEP_PX: f64 = 0.25;
/// The derivative across the edge is I(s + h) - I(s - h) with h = DIFF_STEPS * PROFILE_STEP_PX
/// (half a pixel: narrow enough not to merge the outer and inner edges of a 2.5 px border cell).
pub const DIFF_STEPS: usize = 2;
/// Number of refinement cycles (sample, fit, intersect); the first uses the caller's search range.
pub const PASSES: usize = 2;
/// Half-width of the search window across the edge after the first cycle, in pixels.
pub const LATER_SEARCH_PX: f64 = 1.5;
/// Corner zone left out at each end of an edge: the search range plus this, in pixels.
pub const CORNER_MARGIN_PX: f64 = 2.0;
/// ...but never more than this fraction of the edge at each end.
pub const MAX_MARGIN_FRACTION: f64 = 0.3;
/// Target spacing of the points along an edge, in pixels.
pub const SAMPLE_SPACING_PX: f64 = 1.0;
/// Fewest and most points per edge.
pub const MIN_SAMPLES: usize = 8;
pub const MAX_SAMPLES: usize = 48;
/// An edge needs this fraction of its points (and at least MIN_EDGE_POINTS) as inliers.
pub const MIN_INLIER_FRACTION: f64 = 0.4;
pub const MIN_EDGE_POINTS: usize = 5;
/// Outliers lie further than max(OUTLIER_FLOOR_PX, OUTLIER_MADS * 1.4826 * MAD) from the line.
pub const OUTLIER_FLOOR_PX: f64 = 0.5;
pub const OUTLIER_MADS: f64 = 3.0;
/// Scale from the median absolute deviation to a Gaussian sigma.
const MAD_TO_SIGMA: f64 = 1.4826;
/// A fitted edge whose inliers scatter more than this (RMS, pixels) is not a straight border.
pub const MAX_EDGE_RMS_PX: f64 = 1.0;
/// Smallest peak of the derivative across the edge (grey levels per pixel) that counts as an edge.
pub const MIN_EDGE_GRADIENT: f64 = 2.0;
/// Accepted range of the caller's search half-width, in pixels.
pub const MIN_SEARCH_PX: f64 = 0.5;
pub const MAX_SEARCH_PX: f64 = 16.0;
/// Refined corners may move at most the search range plus this from the rough ones, in pixels.
pub const SHIFT_SLACK_PX: f64 = 1.0;
/// Shortest quad side that can be refined, in pixels.
pub const MIN_SIDE_PX: f64 = 6.0;
/// Neighbouring edge lines must cross at an angle whose sine exceeds this.
pub const MIN_LINE_SINE: f64 = 0.05;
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
const MAX_PROFILE: usize = 160;
/// Smallest determinant of the distortion Jacobian an edge point may sit at: a margin before
/// the fold of a polynomial model (where it stops being one-to-one), in which the normals
/// and pixel scales of the fit would be ill-conditioned.
pub const MIN_DISTORTION_DET: f64 = 1e-3;
/// Below this determinant of the (normalised) distortion Jacobian at a rough corner the lens
/// model is not trusted to straighten the edges, and the curved-edge refinement is used: where
/// a polynomial model squeezes the image to half its area it is close to folding, and an error
/// of a few percent in its coefficients moves the undistorted corner by pixels (a polynomial
/// that folds describes no real lens there; the renderer leaves it at the same slope).
pub const MIN_STRAIGHTENING_DET: f64 = 0.5;

type P2 = [f64; 2];
type M2 = [[f64; 2]; 2];

/// A borrowed 8-bit grey image: `height` rows of `width` pixels, rows `row_stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    row_stride: usize,
}

impl<'a> GrayImage<'a> {
    /// Checks that `data` holds `height` rows of `width` pixels `row_stride` apart.
    pub fn new(data: &'a [u8], width: usize, height: usize, row_stride: usize) -> CoreResult<Self> {
        if width < 2 || height < 2 {
            return Err(CoreError::invalid(
                "image",
                format!("must be at least 2x2 pixels, got {height}x{width}"),
            ));
        }
        if row_stride < width {
            return Err(CoreError::invalid(
                "image",
                format!("row stride {row_stride} is smaller than the width {width}"),
            ));
        }
        let needed = (height - 1) * row_stride + width;
        if data.len() < needed {
            return Err(CoreError::invalid(
                "image",
                format!(
                    "buffer holds {} bytes, {height}x{width} with stride {row_stride} needs {needed}",
                    data.len()
                ),
            ));
        }
        Ok(Self {
            data,
            width,
            height,
            row_stride,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Whether (x, y) lies in the pixel centres' hull (false for NaN).
    #[inline]
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64
    }

    /// Bilinear intensity at (x, y), or None outside the pixel centres' hull.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f64> {
        self.contains(x, y).then(|| self.bilinear_inside(x, y))
    }

    /// Bilinear intensity at a point that `contains` accepts (a point outside reads a clamped,
    /// wrong value, never out of bounds).
    #[inline(always)]
    fn bilinear_inside(&self, x: f64, y: f64) -> f64 {
        debug_assert!(self.contains(x, y));
        // Inside, truncation is the floor (libm's floor is a call on the baseline x86-64
        // target, and this is the refinement's inner loop); `as` saturates.
        let x0 = (x as usize).min(self.width - 1);
        let y0 = (y as usize).min(self.height - 1);
        let fx = x - x0 as f64;
        let fy = y - y0 as f64;
        // At the last column/row the weight of the next one is zero; clamp the index.
        let x1 = (x0 + 1).min(self.width - 1);
        let r0 = y0 * self.row_stride;
        let r1 = (y0 + 1).min(self.height - 1) * self.row_stride;
        // SAFETY: the clamps above keep every index at most (height - 1) row_stride + width - 1,
        // inside `data` (checked in `new`), whatever x and y are.
        let at = |i: usize| f64::from(unsafe { *self.data.get_unchecked(i) });
        let (a, b) = (at(r0 + x0), at(r0 + x1));
        let (c, d) = (at(r1 + x0), at(r1 + x1));
        let top = a + fx * (b - a);
        let bottom = c + fx * (d - c);
        top + fy * (bottom - top)
    }
}

/// Tuning of one refinement call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineConfig {
    /// Half-width of the first search window across each edge, in pixels: about the error of
    /// the rough corners (decimation factor + 1 is a good choice).
    pub search_px: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self { search_px: 2.0 }
    }
}

/// Why a refinement was refused; `ok` results carry `Refined`.
#[derive(Debug, Clone, PartialEq)]
pub enum RefineStatus {
    Refined,
    /// The rough quad has a side shorter than MIN_SIDE_PX or crosses itself.
    BadQuad {
        reason: String,
    },
    /// An edge had too few usable points (cut by the image border, occluded, no contrast).
    TooFewPoints {
        edge: usize,
        inliers: usize,
        needed: usize,
    },
    /// An edge's inliers do not lie on a line.
    EdgeNotStraight {
        edge: usize,
        rms_px: f64,
    },
    /// Two neighbouring edge lines are (nearly) parallel.
    ParallelEdges {
        corner: usize,
    },
    /// The refined quad is not convex or turned inside out.
    NotConvex,
    /// A corner moved further than the search range allows.
    CornerMoved {
        corner: usize,
        shift_px: f64,
    },
}

impl RefineStatus {
    pub fn is_ok(&self) -> bool {
        matches!(self, Self::Refined)
    }

    /// A short human-readable reason ("ok" when refined).
    pub fn describe(&self) -> String {
        match self {
            Self::Refined => "ok".to_string(),
            Self::BadQuad { reason } => format!("bad rough quad: {reason}"),
            Self::TooFewPoints {
                edge,
                inliers,
                needed,
            } => format!("edge {edge}: {inliers} usable points, need {needed}"),
            Self::EdgeNotStraight { edge, rms_px } => {
                format!("edge {edge}: points scatter {rms_px:.3} px RMS about the fitted edge")
            }
            Self::ParallelEdges { corner } => {
                format!("corner {corner}: neighbouring edges are nearly parallel")
            }
            Self::NotConvex => "refined quad is not convex".to_string(),
            Self::CornerMoved { corner, shift_px } => {
                format!("corner {corner} moved {shift_px:.2} px, more than the search range")
            }
        }
    }
}

/// How the edges were fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefineMethod {
    /// Straight lines along whole edges (in undistorted coordinates with a lens model).
    Lines,
    /// Parabolas near each corner in image pixels (a corner beyond or close to the lens
    /// model's fold).
    Curves,
}

impl RefineMethod {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Lines => "lines",
            Self::Curves => "curves",
        }
    }
}

/// Result of `refine_quad`. When not ok, `corners` are the rough corners unchanged.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineOutput {
    pub corners: [P2; 4],
    pub status: RefineStatus,
    pub method: RefineMethod,
    /// RMS distance of each edge's inliers from its line, pixels (NaN if never fitted).
    pub edge_rms_px: [f64; 4],
    /// Inlier points of each edge's final fit.
    pub edge_points: [usize; 4],
}

impl RefineOutput {
    pub fn ok(&self) -> bool {
        self.status.is_ok()
    }
}

/// One edge point found in the image, in the fitting space.
#[derive(Debug, Clone, Copy)]
struct EdgePoint {
    q: P2,
    /// Inverse-variance weight (squared gradient, scaled to the fitting space).
    weight: f64,
    /// Pixels per fitting-space unit across the edge at this point.
    scale: f64,
}

/// A line n . q = d with unit normal n.
#[derive(Debug, Clone, Copy)]
struct Line {
    n: P2,
    d: f64,
}

/// The space edges are fitted in: image pixels, or undistorted normalised coordinates.
#[derive(Debug, Clone, Copy)]
enum Space<'l> {
    Pixel,
    Undistorted(&'l CameraModel),
}

impl Space<'_> {
    fn pixel_of(&self, q: P2) -> P2 {
        match self {
            Space::Pixel => q,
            Space::Undistorted(lens) => lens.distort(q[0], q[1]),
        }
    }

    /// The pixel of q and the Jacobian d(pixel)/dq there.
    fn pixel_and_jacobian(&self, q: P2) -> (P2, M2) {
        match self {
            Space::Pixel => (q, [[1.0, 0.0], [0.0, 1.0]]),
            Space::Undistorted(lens) => {
                let (p, [j00, j01, j10, j11]) = lens.distort_with_jacobian(q[0], q[1]);
                (p, [[j00, j01], [j10, j11]])
            }
        }
    }

    fn point_of_pixel(&self, p: P2, guess: P2) -> Option<P2> {
        match self {
            Space::Pixel => Some(p),
            Space::Undistorted(lens) => lens
                .undistort_near(p[0], p[1], guess, MIN_DISTORTION_DET)
                .ok(),
        }
    }
}

fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn mat_vec(m: &M2, v: P2) -> P2 {
    [
        m[0][0] * v[0] + m[0][1] * v[1],
        m[1][0] * v[0] + m[1][1] * v[1],
    ]
}

fn norm(v: P2) -> f64 {
    v[0].hypot(v[1])
}

/// Median of a non-empty slice (the mean of the two middle values for an even count); sorts it.
fn median(values: &mut [f64]) -> f64 {
    values.sort_unstable_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// One place sampled across an edge: where, which way, and how the intensity runs there.
#[derive(Debug, Clone, Copy)]
struct Probe {
    /// Fitting-space point on the current edge line, its pixel, and d(pixel)/dq there.
    q: P2,
    p: P2,
    j: M2,
    /// Unit pixel normal, dark -> bright.
    n_p: P2,
    /// Pixels per fitting-space unit across the edge.
    scale: f64,
    /// Sum of squared positive derivatives across the edge (the fit weight before scaling).
    strength: f64,
    /// Derivative-weighted mean offset (the first cycle's estimate), pixels.
    centroid: f64,
    /// Inside the image with a strong enough edge.
    ok: bool,
    /// The profile is `profiles[start..start + 2 reach + 1]`, sample k at
    /// s = (k - reach) PROFILE_STEP_PX.
    start: usize,
    reach: usize,
}

/// Derivative offsets -half..=half and profile samples -reach..=reach for a search range.
fn reach_for(range_px: f64, final_cycle: bool) -> (usize, usize) {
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
fn profile_at(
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
    for (k, slot) in profile.iter_mut().enumerate() {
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
fn probe_edge(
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
fn push_probe(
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
fn bright_level(profile: &[f64], reach: usize) -> f64 {
    let mut outside = [0.0f64; LEVEL_FAR_STEPS - LEVEL_NEAR_STEPS + 1];
    outside.copy_from_slice(&profile[reach + LEVEL_NEAR_STEPS..=reach + LEVEL_FAR_STEPS]);
    outside.sort_unstable_by(f64::total_cmp);
    outside[(LEVEL_FAR_STEPS - LEVEL_NEAR_STEPS) / 2]
}

/// The quad's dark level. A thin border next to white code cells never reaches its black
/// once blurred, so the level is pooled over the whole quad: a low quantile of the samples
/// LEVEL_NEAR..LEVEL_FAR inside every edge (where black cells next to the border lie),
/// moved up by the amount a low quantile of clean, noisy black samples lies below their
/// centre (the noise measured on the flat bright side, NOISE_NEAR..LEVEL_FAR outside).
/// None without usable probes.
fn dark_level(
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
fn crossing(profile: &[f64], reach: usize, bright: f64, dark: f64) -> Option<f64> {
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
fn edge_point(space: Space<'_>, pr: &Probe, offset: f64) -> Option<EdgePoint> {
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

/// Weighted total-least-squares line through the points flagged in `keep`.
fn fit_line(points: &[EdgePoint], keep: &[bool]) -> Option<Line> {
    let mut sw = 0.0;
    let mut sx = 0.0;
    let mut sy = 0.0;
    for (pt, _) in points.iter().zip(keep).filter(|(_, k)| **k) {
        sw += pt.weight;
        sx += pt.weight * pt.q[0];
        sy += pt.weight * pt.q[1];
    }
    if sw <= 0.0 {
        return None;
    }
    let mx = sx / sw;
    let my = sy / sw;
    let mut cxx = 0.0;
    let mut cyy = 0.0;
    let mut cxy = 0.0;
    for (pt, _) in points.iter().zip(keep).filter(|(_, k)| **k) {
        let dx = pt.q[0] - mx;
        let dy = pt.q[1] - my;
        cxx += pt.weight * dx * dx;
        cyy += pt.weight * dy * dy;
        cxy += pt.weight * dx * dy;
    }
    // Direction of the largest spread; the normal is perpendicular to it.
    let theta = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    let n = [-theta.sin(), theta.cos()];
    Some(Line {
        n,
        d: n[0] * mx + n[1] * my,
    })
}

/// A fitted model with the RMS distance of its inliers (pixels) and their count.
struct Fit<M> {
    model: M,
    rms_px: f64,
    inliers: usize,
}

/// Fits `model` to all points, drops those further than max(OUTLIER_FLOOR_PX, OUTLIER_MADS
/// sigma from the MAD) from it, refits (the straight lines here and the curved arms of
/// `curves` share it). `residual` is in pixels; `keep` ends up flagging the inliers and
/// `scratch` is reused for the residuals. Err(points available) when fewer than `needed`
/// remain.
fn fit_robustly<P, M>(
    points: &[P],
    needed: usize,
    keep: &mut Vec<bool>,
    scratch: &mut Vec<f64>,
    model: impl Fn(&[P], &[bool]) -> Option<M>,
    residual: impl Fn(&M, &P) -> f64,
) -> Result<Fit<M>, usize> {
    keep.clear();
    keep.resize(points.len(), true);
    if points.len() < needed {
        return Err(points.len());
    }
    let first = model(points, keep).ok_or(points.len())?;
    scratch.clear();
    scratch.extend(points.iter().map(|p| residual(&first, p).abs()));
    let limit = (OUTLIER_MADS * MAD_TO_SIGMA * median(scratch)).max(OUTLIER_FLOOR_PX);
    for (k, p) in keep.iter_mut().zip(points) {
        *k = residual(&first, p).abs() <= limit;
    }
    let inliers = keep.iter().filter(|k| **k).count();
    if inliers < needed {
        return Err(inliers);
    }
    let fitted = model(points, keep).ok_or(inliers)?;
    let sum_sq: f64 = points
        .iter()
        .zip(keep.iter())
        .filter(|(_, k)| **k)
        .map(|(p, _)| residual(&fitted, p).powi(2))
        .sum();
    Ok(Fit {
        model: fitted,
        rms_px: (sum_sq / inliers as f64).sqrt(),
        inliers,
    })
}

/// Distance of an edge point from a line, in pixels.
fn line_residual(line: &Line, pt: &EdgePoint) -> f64 {
    (line.n[0] * pt.q[0] + line.n[1] * pt.q[1] - line.d) * pt.scale
}

fn intersect(a: &Line, b: &Line) -> Option<P2> {
    let det = a.n[0] * b.n[1] - a.n[1] * b.n[0];
    if det.abs() < MIN_LINE_SINE {
        return None;
    }
    Some([
        (a.d * b.n[1] - a.n[1] * b.d) / det,
        (a.n[0] * b.d - a.d * b.n[0]) / det,
    ])
}

/// Twice the signed area of a quad.
fn area2(c: &[P2; 4]) -> f64 {
    (0..4).map(|i| cross(c[i], c[(i + 1) % 4])).sum()
}

fn is_convex(c: &[P2; 4], sign: f64) -> bool {
    (0..4).all(|i| {
        let e1 = sub(c[(i + 1) % 4], c[i]);
        let e2 = sub(c[(i + 2) % 4], c[(i + 1) % 4]);
        cross(e1, e2) * sign > 0.0
    })
}

fn failed(
    method: RefineMethod,
    rough: &[P2; 4],
    status: RefineStatus,
    rms: [f64; 4],
    pts: [usize; 4],
) -> RefineOutput {
    RefineOutput {
        corners: *rough,
        status,
        method,
        edge_rms_px: rms,
        edge_points: pts,
    }
}

/// Refines the rough corners from curved edges in the image (`curves`), with no lens model:
/// for a caller without a calibration whose lens bends a near marker's border (straight lines
/// fitted to it miss the corners by the edges' sagitta). Checks as `refine_quad`.
pub fn refine_quad_curved(
    image: &GrayImage<'_>,
    rough_px: &[P2; 4],
    config: &RefineConfig,
) -> CoreResult<RefineOutput> {
    crate::error::ensure_finite("corners_px", rough_px.as_flattened())?;
    let search_px = config.search_px;
    if !(search_px.is_finite() && (MIN_SEARCH_PX..=MAX_SEARCH_PX).contains(&search_px)) {
        return Err(CoreError::invalid(
            "search_px",
            format!("must be in [{MIN_SEARCH_PX}, {MAX_SEARCH_PX}] pixels, got {search_px}"),
        ));
    }
    Ok(curves::refine_curved(image, rough_px, search_px))
}

/// Refines the rough corners (distorted image pixels) of a quad with a dark border on a
/// brighter background. Corner order is kept (either winding); edge i runs from corner i to
/// corner i + 1. With `lens`, edges are fitted as straight lines in undistorted coordinates,
/// or, when a rough corner lies beyond or close to the lens model's fold, as curves near each corner in
/// the image (`curves`; `method` says which).
/// A refinement that fails a check returns the rough corners with a status saying why.
pub fn refine_quad(
    image: &GrayImage<'_>,
    rough_px: &[P2; 4],
    lens: Option<&CameraModel>,
    config: &RefineConfig,
) -> CoreResult<RefineOutput> {
    crate::error::ensure_finite("corners_px", rough_px.as_flattened())?;
    let search_px = config.search_px;
    if !(search_px.is_finite() && (MIN_SEARCH_PX..=MAX_SEARCH_PX).contains(&search_px)) {
        return Err(CoreError::invalid(
            "search_px",
            format!("must be in [{MIN_SEARCH_PX}, {MAX_SEARCH_PX}] pixels, got {search_px}"),
        ));
    }
    let nan4 = [f64::NAN; 4];
    for i in 0..4 {
        let side = norm(sub(rough_px[(i + 1) % 4], rough_px[i]));
        if side < MIN_SIDE_PX {
            let reason = format!("side {i} is {side:.2} px, shorter than {MIN_SIDE_PX} px");
            return Ok(failed(
                RefineMethod::Lines,
                rough_px,
                RefineStatus::BadQuad { reason },
                nan4,
                [0; 4],
            ));
        }
    }
    let space = match lens {
        None => Space::Pixel,
        Some(l) => Space::Undistorted(l),
    };
    let mut corners = [[0.0; 2]; 4];
    for (i, c) in corners.iter_mut().enumerate() {
        match lens {
            None => *c = rough_px[i],
            Some(l) => {
                let (xd, yd) = l.pixel_to_distorted_norm(rough_px[i][0], rough_px[i][1]);
                // Beyond the fold (or close to it): no straight edges to fit, curved ones in
                // the image.
                let straight = space.point_of_pixel(rough_px[i], [xd, yd]).filter(|q| {
                    let [a, b, c, d] = l.distort_jacobian(q[0], q[1]);
                    a * d - b * c >= MIN_STRAIGHTENING_DET
                });
                match straight {
                    Some(q) => *c = q,
                    None => return Ok(curves::refine_curved(image, rough_px, search_px)),
                }
            }
        }
    }
    let orientation = area2(&corners).signum();
    if orientation == 0.0 || !is_convex(&corners, orientation) {
        let reason = "the rough corners do not form a convex quad".to_string();
        return Ok(failed(
            RefineMethod::Lines,
            rough_px,
            RefineStatus::BadQuad { reason },
            nan4,
            [0; 4],
        ));
    }

    let mut points: Vec<EdgePoint> = Vec::with_capacity(MAX_SAMPLES);
    let mut keep: Vec<bool> = Vec::with_capacity(MAX_SAMPLES);
    let mut scratch: Vec<f64> = Vec::with_capacity(MAX_SAMPLES);
    let mut probes: Vec<Probe> = Vec::with_capacity(4 * MAX_SAMPLES);
    let mut profiles: Vec<f64> = Vec::new();
    let mut pool: Vec<f64> = Vec::new();
    let mut devs: Vec<f64> = Vec::new();
    let mut brights: Vec<f64> = Vec::with_capacity(4 * MAX_SAMPLES);
    let mut rms = nan4;
    let mut inliers = [0usize; 4];
    for pass in 0..PASSES {
        let range_px = if pass == 0 {
            search_px
        } else {
            LATER_SEARCH_PX.min(search_px)
        };
        // The first cycle locates each edge by its derivative (robust to a window off the
        // edge); later cycles, centred on it, take the midpoint crossing (unbiased).
        let final_cycle = pass > 0;
        probes.clear();
        profiles.clear();
        let mut edge_start = [0usize; 5];
        let mut counts = [0usize; 4];
        for edge in 0..4 {
            let a = corners[edge];
            let b = corners[(edge + 1) % 4];
            let dir = sub(b, a);
            let len = norm(dir);
            // Right of travel for a counter-clockwise quad, left for a clockwise one.
            let out = [orientation * dir[1] / len, -orientation * dir[0] / len];
            counts[edge] = probe_edge(
                image,
                space,
                a,
                b,
                out,
                range_px,
                final_cycle,
                &mut probes,
                &mut profiles,
            );
            edge_start[edge + 1] = probes.len();
        }
        brights.clear();
        let dark = if final_cycle {
            brights.extend(probes.iter().map(|pr| {
                bright_level(&profiles[pr.start..pr.start + 2 * pr.reach + 1], pr.reach)
            }));
            dark_level(&probes, &brights, &profiles, &mut pool, &mut devs)
        } else {
            None
        };
        let mut lines = [Line {
            n: [0.0, 0.0],
            d: 0.0,
        }; 4];
        for edge in 0..4 {
            points.clear();
            for i in edge_start[edge]..edge_start[edge + 1] {
                let pr = &probes[i];
                if !pr.ok {
                    continue;
                }
                let offset = match dark {
                    None => Some(pr.centroid),
                    Some(level) => {
                        let profile = &profiles[pr.start..pr.start + 2 * pr.reach + 1];
                        crossing(profile, pr.reach, brights[i], level)
                    }
                };
                if let Some(point) = offset.and_then(|o| edge_point(space, pr, o)) {
                    points.push(point);
                }
            }
            let n_samples = counts[edge];
            let needed =
                MIN_EDGE_POINTS.max((MIN_INLIER_FRACTION * n_samples as f64).ceil() as usize);
            match fit_robustly(
                &points,
                needed,
                &mut keep,
                &mut scratch,
                fit_line,
                line_residual,
            ) {
                Ok(fit) => {
                    lines[edge] = fit.model;
                    rms[edge] = fit.rms_px;
                    inliers[edge] = fit.inliers;
                }
                Err(got) => {
                    inliers[edge] = got;
                    let status = RefineStatus::TooFewPoints {
                        edge,
                        inliers: got,
                        needed,
                    };
                    return Ok(failed(RefineMethod::Lines, rough_px, status, rms, inliers));
                }
            }
        }
        let mut next = [[0.0; 2]; 4];
        for (i, c) in next.iter_mut().enumerate() {
            match intersect(&lines[(i + 3) % 4], &lines[i]) {
                Some(p) => *c = p,
                None => {
                    let status = RefineStatus::ParallelEdges { corner: i };
                    return Ok(failed(RefineMethod::Lines, rough_px, status, rms, inliers));
                }
            }
        }
        if !is_convex(&next, orientation) {
            return Ok(failed(
                RefineMethod::Lines,
                rough_px,
                RefineStatus::NotConvex,
                rms,
                inliers,
            ));
        }
        corners = next;
    }
    for (edge, r) in rms.iter().enumerate() {
        if *r > MAX_EDGE_RMS_PX {
            let status = RefineStatus::EdgeNotStraight { edge, rms_px: *r };
            return Ok(failed(RefineMethod::Lines, rough_px, status, rms, inliers));
        }
    }
    let mut out_px = [[0.0; 2]; 4];
    for i in 0..4 {
        out_px[i] = space.pixel_of(corners[i]);
        let shift_px = norm(sub(out_px[i], rough_px[i]));
        if shift_px.is_nan() || shift_px > search_px + SHIFT_SLACK_PX {
            let status = RefineStatus::CornerMoved {
                corner: i,
                shift_px,
            };
            return Ok(failed(RefineMethod::Lines, rough_px, status, rms, inliers));
        }
    }
    Ok(RefineOutput {
        corners: out_px,
        status: RefineStatus::Refined,
        method: RefineMethod::Lines,
        edge_rms_px: rms,
        edge_points: inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Renders a dark square (value `dark`) on `bright`, with each pixel the area-weighted mean
    /// (supersampled `ss` x `ss`), so the true edge sits exactly on the geometric line.
    fn render_square(w: usize, h: usize, corners: &[P2; 4], ss: usize) -> Vec<u8> {
        let inside = |x: f64, y: f64| {
            let mut sign = 0.0;
            for i in 0..4 {
                let a = corners[i];
                let b = corners[(i + 1) % 4];
                let c = cross(sub(b, a), sub([x, y], a));
                if sign == 0.0 {
                    sign = c.signum();
                } else if c * sign < 0.0 {
                    return false;
                }
            }
            true
        };
        supersample(w, h, ss, inside)
    }

    /// A w x h image, 30 where `inside(x, y)` and 220 elsewhere, each pixel the mean of
    /// ss x ss point samples (pixel centres at integer coordinates).
    pub(super) fn supersample(
        w: usize,
        h: usize,
        ss: usize,
        inside: impl Fn(f64, f64) -> bool,
    ) -> Vec<u8> {
        let mut img = vec![0u8; w * h];
        for r in 0..h {
            for c in 0..w {
                let mut acc = 0.0;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let x = c as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64;
                        let y = r as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64;
                        acc += if inside(x, y) { 30.0 } else { 220.0 };
                    }
                }
                img[r * w + c] = (acc / (ss * ss) as f64).round() as u8;
            }
        }
        img
    }

    fn max_err(a: &[P2; 4], b: &[P2; 4]) -> f64 {
        (0..4).map(|i| norm(sub(a[i], b[i]))).fold(0.0, f64::max)
    }

    #[test]
    fn crossing_finds_the_midpoint_nearest_the_centre() {
        // A step from 20 to 200 blurred into a linear ramp over s in [-0.5, 0.5] around
        // s = 0.3, sampled every PROFILE_STEP_PX from -3 to 3 px.
        let reach = LEVEL_FAR_STEPS;
        let edge = 0.3;
        let profile: Vec<f64> = (0..=2 * reach)
            .map(|k| {
                let s = (k as f64 - reach as f64) * PROFILE_STEP_PX;
                20.0 + 180.0 * (s - edge + 0.5).clamp(0.0, 1.0)
            })
            .collect();
        let bright = bright_level(&profile, reach);
        assert_eq!(bright, 200.0);
        let x = crossing(&profile, reach, bright, 20.0).unwrap();
        assert!((x - edge).abs() < 1e-12, "{x}");
        // Too little contrast: no crossing.
        assert!(crossing(&profile, reach, bright, 195.0).is_none());
    }

    #[test]
    fn bilinear_interpolates_and_refuses_outside() {
        let data = [0u8, 100, 50, 150];
        let img = GrayImage::new(&data, 2, 2, 2).unwrap();
        assert_eq!(img.bilinear(0.5, 0.0), Some(50.0));
        assert_eq!(img.bilinear(0.5, 0.5), Some(75.0));
        assert_eq!(img.bilinear(1.0, 1.0), Some(150.0));
        assert_eq!(img.bilinear(-0.01, 0.0), None);
        assert_eq!(img.bilinear(0.0, 1.01), None);
    }

    #[test]
    fn image_rejects_short_buffer() {
        let data = [0u8; 10];
        assert!(GrayImage::new(&data, 4, 3, 4).is_err());
        assert!(GrayImage::new(&data, 4, 2, 3).is_err());
    }

    #[test]
    fn refines_a_rotated_square_to_a_small_fraction_of_a_pixel() {
        let truth = [[40.3, 30.7], [90.1, 38.2], [82.6, 88.0], [32.8, 80.5]];
        let img = render_square(128, 120, &truth, 8);
        let image = GrayImage::new(&img, 128, 120, 128).unwrap();
        let rough = [[41.3, 29.9], [89.2, 39.0], [83.5, 87.1], [32.0, 81.6]];
        let out = refine_quad(&image, &rough, None, &RefineConfig::default()).unwrap();
        assert!(out.ok(), "{}", out.status.describe());
        assert!(max_err(&out.corners, &truth) < 0.05, "{:?}", out.corners);
    }

    #[test]
    fn keeps_clockwise_and_counter_clockwise_order() {
        let truth = [[20.0, 20.0], [60.0, 20.0], [60.0, 60.0], [20.0, 60.0]];
        let img = render_square(80, 80, &truth, 4);
        let image = GrayImage::new(&img, 80, 80, 80).unwrap();
        let mut rev = truth;
        rev.reverse();
        for quad in [truth, rev] {
            let out = refine_quad(&image, &quad, None, &RefineConfig::default()).unwrap();
            assert!(out.ok(), "{}", out.status.describe());
            assert!(max_err(&out.corners, &quad) < 0.05);
        }
    }

    #[test]
    fn fails_cleanly_when_the_quad_leaves_the_image() {
        let truth = [[-10.0, 20.0], [40.0, 20.0], [40.0, 60.0], [-10.0, 60.0]];
        let img = render_square(80, 80, &truth, 2);
        let image = GrayImage::new(&img, 80, 80, 80).unwrap();
        let out = refine_quad(&image, &truth, None, &RefineConfig::default()).unwrap();
        assert!(!out.ok());
        assert_eq!(out.corners, truth);
    }

    #[test]
    fn fails_on_a_flat_image() {
        let img = vec![128u8; 64 * 64];
        let image = GrayImage::new(&img, 64, 64, 64).unwrap();
        let quad = [[10.0, 10.0], [50.0, 10.0], [50.0, 50.0], [10.0, 50.0]];
        let out = refine_quad(&image, &quad, None, &RefineConfig::default()).unwrap();
        assert!(matches!(out.status, RefineStatus::TooFewPoints { .. }));
    }

    #[test]
    fn rejects_bad_arguments() {
        let img = vec![0u8; 16];
        let image = GrayImage::new(&img, 4, 4, 4).unwrap();
        let quad = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [f64::NAN, 3.0]];
        assert!(refine_quad(&image, &quad, None, &RefineConfig::default()).is_err());
        let quad = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]];
        let config = RefineConfig { search_px: 100.0 };
        assert!(refine_quad(&image, &quad, None, &config).is_err());
    }

    fn thesis_lens() -> CameraModel {
        let k = nalgebra::Matrix3::new(
            248.1442, -0.263, 308.4223, 0.0, 244.0496, 255.108, 0.0, 0.0, 1.0,
        );
        CameraModel::new(&k, &[0.2141, -0.2542, -0.0035, 0.0015, -0.0708]).unwrap()
    }

    #[test]
    fn refines_a_curved_square_in_undistorted_space() {
        let lens = thesis_lens();
        // A square in undistorted normalised coordinates, rendered through the lens.
        let sq = [[0.15, -0.25], [0.55, -0.22], [0.52, 0.18], [0.12, 0.15]];
        let (w, h) = (640usize, 480usize);
        let bbox: Vec<P2> = sq.iter().map(|q| lens.distort(q[0], q[1])).collect();
        let (x_lo, x_hi) = (
            bbox.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min) - 4.5,
            bbox.iter().map(|p| p[0]).fold(0.0, f64::max) + 4.5,
        );
        let (y_lo, y_hi) = (
            bbox.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min) - 4.5,
            bbox.iter().map(|p| p[1]).fold(0.0, f64::max) + 4.5,
        );
        // Only samples near the square are undistorted (the rest of the frame is bright).
        let img = supersample(w, h, 4, |x, y| {
            if x < x_lo || x > x_hi || y < y_lo || y > y_hi {
                return false;
            }
            let q = lens.undistort(x, y).unwrap();
            (0..4).all(|i| cross(sub(sq[(i + 1) % 4], sq[i]), sub(q, sq[i])) > 0.0)
        });
        let image = GrayImage::new(&img, w, h, w).unwrap();
        let truth: [P2; 4] = [bbox[0], bbox[1], bbox[2], bbox[3]];
        let rough = [
            [truth[0][0] + 1.0, truth[0][1] - 0.8],
            [truth[1][0] - 0.7, truth[1][1] + 0.9],
            [truth[2][0] + 0.6, truth[2][1] + 1.0],
            [truth[3][0] - 1.0, truth[3][1] - 0.5],
        ];
        let with_lens = refine_quad(&image, &rough, Some(&lens), &RefineConfig::default()).unwrap();
        assert!(with_lens.ok(), "{}", with_lens.status.describe());
        let err_lens = max_err(&with_lens.corners, &truth);
        assert!(err_lens < 0.05, "with lens: {err_lens}");
        let plain = refine_quad(&image, &rough, None, &RefineConfig::default()).unwrap();
        if plain.ok() {
            assert!(max_err(&plain.corners, &truth) > 2.0 * err_lens);
        }
        // With no lens model, curved edges fitted in the image find the corners too.
        let curved = refine_quad_curved(&image, &rough, &RefineConfig::default()).unwrap();
        assert!(curved.ok(), "{}", curved.status.describe());
        assert_eq!(curved.method, RefineMethod::Curves);
        let err_curved = max_err(&curved.corners, &truth);
        assert!(err_curved < 0.1, "curved, no lens: {err_curved}");
        if plain.ok() {
            assert!(err_curved < max_err(&plain.corners, &truth));
        }
        let bad = RefineConfig { search_px: 100.0 };
        assert!(refine_quad_curved(&image, &rough, &bad).is_err());
    }
}
