//! Corner refinement along curved edges in image pixels, for quads the lens model cannot
//! straighten.
//!
//! A polynomial lens model that folds back (the thesis calibration does ~220 px from the
//! principal point) has no inverse beyond the fold and is not to be trusted close to it, so a
//! marker with a corner out there cannot have its border fitted as straight lines in
//! undistorted coordinates, and straight lines in the distorted image miss the corners of
//! such a curved border by pixels. Near a corner any smooth curve is close to a parabola, so
//! each corner is refined from the two edges that meet there, fitted locally in the image:
//!
//! - an *arm* runs from the corner along each of its two edges, at most ARM_PX long; in its
//!   own frame (t along the edge from the corner, s across it, outward) the edge is
//!   s = a0 + a1 t + a2 t^2;
//! - the arm grows in stages (the schedule's `grow_px`, then its full length): each stage
//!   samples profiles across the current curve, takes the derivative's centroid (as the first
//!   cycle of the straight-line refinement does), fits the curve (a line in the first stage)
//!   with one round of outlier removal;
//! - the two arms of each corner are intersected (Newton on the two curve parameters);
//! - the schedule's `final_cycles` more cycles sample along the fitted curves from the new
//!   corners and locate each edge point by the profile's integral between the quad's dark level and the point's
//!   bright level, over a window that shrinks with the marker (a small marker's border is
//!   thin, with white code cells behind it). For a step with any blur that fits in the window
//!   the integral is exactly its bright part, whatever the pixel phase; the midpoint crossing
//!   of a bilinear profile is biased by up to ~0.1 px with the phase, which a whole-edge line
//!   fit averages out over many phases, but a short arm on a nearly axis-aligned edge sees
//!   only one.
//!
//! The corners found this way need no lens model: they are the corners in the image (whether
//! they have a ray, and so a pose, is the caller's question).

use super::{
    area2, bright_level, dark_level, failed, fit_robustly, is_convex, norm, push_probe, reach_for,
    sub, GrayImage, Probe, RefineMethod, RefineOutput, RefineStatus, CORNER_MARGIN_PX,
    LATER_SEARCH_PX, MAX_EDGE_RMS_PX, MAX_SAMPLES, MIN_EDGE_POINTS, MIN_INLIER_FRACTION,
    MIN_LEVEL_CONTRAST, MIN_LINE_SINE, MIN_SAMPLES, PROFILE_STEP_PX, SAMPLE_SPACING_PX,
    SHIFT_SLACK_PX,
};

type P2 = [f64; 2];

/// Longest arm along an edge from its corner, pixels: long enough to average the noise, short
/// enough that the edge is a parabola over it.
pub const ARM_PX: f64 = 24.0;
/// ...and at most this fraction of the edge (the two arms of an edge never overlap).
pub const ARM_FRACTION: f64 = 0.5;
/// How the arms are grown and how often they are measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Lengths of the arms' first growth stages, pixels (a line over the first, a parabola
    /// after), before the full length.
    pub grow_px: &'static [f64],
    /// Cycles along the fitted curves that locate the edge by the profile's integral.
    pub final_cycles: usize,
}

/// For a quad the lens model cannot straighten (a corner at or beyond its fold): the curvature
/// there is strong, and both the short first stage and the second integral cycle matter (with
/// either left out the bench's 0.15 m bin, across the thesis lens's fold, misses its corners
/// by 0.11-0.19 px RMS instead of 0.08-0.09).
pub const AT_FOLD: Schedule = Schedule {
    grow_px: &[12.0],
    final_cycles: 2,
};

/// For a caller without a calibration: the curve is a mild lens's bow (a sagitta well under a
/// module on a marker of 48 px and more), a line along the whole arm locates it and one
/// integral cycle measures it, in about half AT_FOLD's time (on rendered near-range frames of
/// the thesis lens the corners came out as close to the truth, 0.057 against 0.059 px p50).
pub const MILD: Schedule = Schedule {
    grow_px: &[],
    final_cycles: 1,
};
/// Half-width of the window the profile is integrated over: the marker's extent across the
/// edge times INTEGRAL_HALF_PER_EXTENT (a quarter of an 8-module border, so that the white
/// code cells behind a small marker's thin border stay out of it), within MIN..MAX pixels (the
/// blur of the edge must fit inside; the dark and bright levels are read further out).
pub const INTEGRAL_HALF_PER_EXTENT: f64 = 1.0 / 30.0;
pub const MIN_INTEGRAL_HALF_PX: f64 = 0.75;
pub const MAX_INTEGRAL_HALF_PX: f64 = 2.0;
/// The corner zone left out at the corner end of an arm is at most this fraction of it.
pub const MAX_ARM_MARGIN_FRACTION: f64 = 0.5;
/// Newton iterations intersecting two arms, and the step that ends them, pixels.
const MEET_ITERATIONS: usize = 20;
const MEET_TOLERANCE_PX: f64 = 1e-12;

/// One edge near one corner: origin `c`, unit direction `u` along the edge away from the
/// corner, unit outward normal `n`; the edge is c + t u + s(t) n with s(t) = a0 + a1 t + a2 t^2.
#[derive(Debug, Clone, Copy)]
struct Arm {
    c: P2,
    u: P2,
    n: P2,
    len: f64,
    a: [f64; 3],
    /// The corner's parameter t on this arm (0 at the rough corner).
    t0: f64,
    /// Half-width of the integral across the edge, profile samples.
    window: usize,
}

impl Arm {
    fn offset(&self, t: f64) -> f64 {
        self.a[0] + t * (self.a[1] + t * self.a[2])
    }

    fn slope(&self, t: f64) -> f64 {
        self.a[1] + 2.0 * self.a[2] * t
    }

    fn point(&self, t: f64) -> P2 {
        let s = self.offset(t);
        [
            self.c[0] + t * self.u[0] + s * self.n[0],
            self.c[1] + t * self.u[1] + s * self.n[1],
        ]
    }

    fn tangent(&self, t: f64) -> P2 {
        let m = self.slope(t);
        [self.u[0] + m * self.n[0], self.u[1] + m * self.n[1]]
    }
}

/// Where an arm's probe sits on its curve: parameter, offset, slope and sqrt(1 + slope^2).
#[derive(Debug, Clone, Copy)]
struct Place {
    t: f64,
    s: f64,
    m: f64,
    h: f64,
}

/// An edge point in an arm's frame, with its fit weight.
#[derive(Debug, Clone, Copy)]
struct ArmPoint {
    t: f64,
    s: f64,
    weight: f64,
}

/// Probes across the arm's current curve from its corner (plus the corner zone) to `length`
/// past it; appends them and their profiles, returns how many points were placed.
#[allow(clippy::too_many_arguments)]
fn probe_arm(
    image: &GrayImage<'_>,
    arm: &Arm,
    length: f64,
    range_px: f64,
    final_cycle: bool,
    places: &mut Vec<Place>,
    probes: &mut Vec<Probe>,
    profiles: &mut Vec<f64>,
) -> usize {
    let margin = (range_px + CORNER_MARGIN_PX).min(MAX_ARM_MARGIN_FRACTION * length);
    let span = length - margin;
    let wanted = (span / SAMPLE_SPACING_PX).round();
    let n_samples = (wanted.max(0.0) as usize).clamp(MIN_SAMPLES, MAX_SAMPLES);
    let (half, reach) = reach_for(range_px, final_cycle);
    for k in 0..n_samples {
        let t = arm.t0 + margin + span * (k as f64 + 0.5) / n_samples as f64;
        let s = arm.offset(t);
        let m = arm.slope(t);
        let h = (1.0 + m * m).sqrt();
        let p = arm.point(t);
        let n_p = [(arm.n[0] - m * arm.u[0]) / h, (arm.n[1] - m * arm.u[1]) / h];
        let identity = [[1.0, 0.0], [0.0, 1.0]];
        push_probe(
            image,
            (p, p, identity, n_p, 1.0),
            half,
            reach,
            probes,
            profiles,
        );
        places.push(Place { t, s, m, h });
    }
    n_samples
}

/// Half-width in profile samples of the integral across an edge of a marker whose extent
/// across that edge is `across_px`.
fn integral_window(across_px: f64) -> usize {
    let half_px =
        (INTEGRAL_HALF_PER_EXTENT * across_px).clamp(MIN_INTEGRAL_HALF_PX, MAX_INTEGRAL_HALF_PX);
    (half_px / PROFILE_STEP_PX).round() as usize
}

/// The edge's offset from the window centre by the profile's integral over `w` samples either
/// side: with g the profile scaled to 0 at `dark` and 1 at `bright`, a step at s0 has
/// integral W - s0 over [-W, W].
fn integral_offset(profile: &[f64], reach: usize, w: usize, bright: f64, dark: f64) -> Option<f64> {
    if bright - dark < MIN_LEVEL_CONTRAST || w > reach {
        return None;
    }
    let half_px = w as f64 * PROFILE_STEP_PX;
    let g = |k: usize| (profile[k] - dark) / (bright - dark);
    let (lo, hi) = (reach - w, reach + w);
    let sum: f64 = (lo..=hi).map(g).sum();
    let integral = PROFILE_STEP_PX * (sum - 0.5 * (g(lo) + g(hi)));
    let offset = half_px - integral;
    (offset.abs() <= half_px).then_some(offset)
}

/// Weighted least-squares polynomial of the given degree (1 or 2) through the kept points.
fn fit_poly(points: &[ArmPoint], keep: &[bool], degree: usize) -> Option<[f64; 3]> {
    let n = degree + 1;
    let mut ata = [[0.0; 3]; 3];
    let mut atb = [0.0; 3];
    for (pt, _) in points.iter().zip(keep).filter(|(_, k)| **k) {
        let basis = [1.0, pt.t, pt.t * pt.t];
        for r in 0..n {
            atb[r] += pt.weight * basis[r] * pt.s;
            for c in 0..n {
                ata[r][c] += pt.weight * basis[r] * basis[c];
            }
        }
    }
    let coef = solve(&mut ata, &mut atb, n)?;
    let mut out = [0.0; 3];
    out[..n].copy_from_slice(&coef[..n]);
    Some(out)
}

/// Gaussian elimination with partial pivoting on the leading n x n block.
fn solve(a: &mut [[f64; 3]; 3], b: &mut [f64; 3], n: usize) -> Option<[f64; 3]> {
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        let p = a[pivot][col];
        if p == 0.0 || !p.is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let pivot_row = a[col];
        for row in col + 1..n {
            let f = a[row][col] / pivot_row[col];
            for (v, pv) in a[row].iter_mut().zip(pivot_row).take(n).skip(col) {
                *v -= f * pv;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..n).rev() {
        let mut acc = b[row];
        for k in row + 1..n {
            acc -= a[row][k] * x[k];
        }
        x[row] = acc / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Distance of a point from the curve across it (offset over sqrt(1 + slope^2)), pixels.
fn residual(a: &[f64; 3], pt: &ArmPoint) -> f64 {
    let m = a[1] + 2.0 * a[2] * pt.t;
    (pt.s - (a[0] + pt.t * (a[1] + pt.t * a[2]))) / (1.0 + m * m).sqrt()
}

/// The point where two arms of one corner meet, with its parameter on each; None when they
/// cross at too shallow an angle or Newton does not settle.
fn meet(a: &Arm, b: &Arm) -> Option<(P2, f64, f64)> {
    let (mut ta, mut tb) = (a.t0, b.t0);
    for _ in 0..MEET_ITERATIONS {
        let f = sub(a.point(ta), b.point(tb));
        let da = a.tangent(ta);
        let db = b.tangent(tb);
        // Solve [da, -db] [dta, dtb]^T = f.
        let det = -da[0] * db[1] + db[0] * da[1];
        if det.abs() < MIN_LINE_SINE * norm(da) * norm(db) {
            return None;
        }
        let step_a = (-f[0] * db[1] + db[0] * f[1]) / det;
        let step_b = (da[0] * f[1] - da[1] * f[0]) / det;
        ta -= step_a;
        tb -= step_b;
        if step_a.abs().max(step_b.abs()) < MEET_TOLERANCE_PX {
            return Some((a.point(ta), ta, tb));
        }
    }
    None
}

/// Corners of the quad from the arms' curves (arms[2 i] and arms[2 i + 1] meet at corner i);
/// updates each arm's corner parameter. Err(corner) when two arms do not meet.
fn intersect_arms(arms: &mut [Arm; 8]) -> Result<[P2; 4], usize> {
    let mut out = [[0.0; 2]; 4];
    for (i, c) in out.iter_mut().enumerate() {
        let (p, ta, tb) = meet(&arms[2 * i], &arms[2 * i + 1]).ok_or(i)?;
        arms[2 * i].t0 = ta;
        arms[2 * i + 1].t0 = tb;
        *c = p;
    }
    Ok(out)
}

/// Refines `rough_px` (distorted pixels, either winding) from curved edges near each corner;
/// see the module docstring. The result's per-edge figures combine the edge's two arms (RMS:
/// the larger; points: the sum).
pub(super) fn refine_curved(
    image: &GrayImage<'_>,
    rough_px: &[P2; 4],
    search_px: f64,
    schedule: Schedule,
) -> RefineOutput {
    let nan4 = [f64::NAN; 4];
    let orientation = area2(rough_px).signum();
    if orientation == 0.0 || !is_convex(rough_px, orientation) {
        let reason = "the rough corners do not form a convex quad".to_string();
        return failed(
            RefineMethod::Curves,
            rough_px,
            RefineStatus::BadQuad { reason },
            nan4,
            [0; 4],
        );
    }
    // Arm 2 i runs from corner i toward corner i - 1 (along edge i - 1), arm 2 i + 1 toward
    // corner i + 1 (along edge i); `edge_of` maps an arm to its edge.
    let edge_of = |k: usize| if k % 2 == 0 { (k / 2 + 3) % 4 } else { k / 2 };
    let mut arms = [Arm {
        c: [0.0; 2],
        u: [0.0; 2],
        n: [0.0; 2],
        len: 0.0,
        a: [0.0; 3],
        t0: 0.0,
        window: 0,
    }; 8];
    for (k, arm) in arms.iter_mut().enumerate() {
        let i = k / 2;
        let j = if k % 2 == 0 { (i + 3) % 4 } else { (i + 1) % 4 };
        let d = sub(rough_px[j], rough_px[i]);
        let len = norm(d);
        let u = [d[0] / len, d[1] / len];
        // Outward is right of travel along the edge for a counter-clockwise quad; an arm
        // toward the previous corner travels the edge backwards.
        let sign = if k % 2 == 0 {
            -orientation
        } else {
            orientation
        };
        // The marker's extent across this edge, near this corner: the corner's other edge.
        let other = if k % 2 == 0 { (i + 1) % 4 } else { (i + 3) % 4 };
        *arm = Arm {
            c: rough_px[i],
            u,
            n: [sign * u[1], -sign * u[0]],
            len: ARM_PX.min(ARM_FRACTION * len),
            a: [0.0; 3],
            t0: 0.0,
            window: integral_window(norm(sub(rough_px[other], rough_px[i]))),
        };
    }

    let mut places: Vec<Place> = Vec::with_capacity(8 * MAX_SAMPLES);
    let mut probes: Vec<Probe> = Vec::with_capacity(8 * MAX_SAMPLES);
    let mut profiles: Vec<f64> = Vec::new();
    let mut points: Vec<ArmPoint> = Vec::with_capacity(MAX_SAMPLES);
    let mut keep: Vec<bool> = Vec::with_capacity(MAX_SAMPLES);
    let mut scratch: Vec<f64> = Vec::with_capacity(MAX_SAMPLES);
    let mut brights: Vec<f64> = Vec::with_capacity(8 * MAX_SAMPLES);
    let mut pool: Vec<f64> = Vec::new();
    let mut devs: Vec<f64> = Vec::new();
    let mut arm_rms = [f64::NAN; 8];
    let mut arm_inliers = [0usize; 8];
    let summary = |arm_rms: &[f64; 8], arm_inliers: &[usize; 8]| {
        let mut rms = nan4;
        let mut pts = [0usize; 4];
        for k in 0..8 {
            let e = edge_of(k);
            rms[e] = if rms[e].is_nan() {
                arm_rms[k]
            } else {
                rms[e].max(arm_rms[k])
            };
            pts[e] += arm_inliers[k];
        }
        (rms, pts)
    };

    let later = LATER_SEARCH_PX.min(search_px);
    let n_grow = schedule.grow_px.len() + 1;
    let mut corners = *rough_px;
    for cycle in 0..n_grow + schedule.final_cycles {
        let growing = cycle < n_grow;
        let range_px = if cycle == 0 { search_px } else { later };
        let degree = if cycle == 0 { 1 } else { 2 };
        places.clear();
        probes.clear();
        profiles.clear();
        let mut arm_start = [0usize; 9];
        let mut counts = [0usize; 8];
        for (k, arm) in arms.iter().enumerate() {
            let length = match schedule.grow_px.get(cycle) {
                Some(stage) => stage.min(arm.len),
                None => arm.len,
            };
            counts[k] = probe_arm(
                image,
                arm,
                length,
                range_px,
                !growing,
                &mut places,
                &mut probes,
                &mut profiles,
            );
            arm_start[k + 1] = probes.len();
        }
        brights.clear();
        let dark = if growing {
            None
        } else {
            brights.extend(probes.iter().map(|pr| {
                bright_level(&profiles[pr.start..pr.start + 2 * pr.reach + 1], pr.reach)
            }));
            dark_level(&probes, &brights, &profiles, &mut pool, &mut devs)
        };
        for k in 0..8 {
            points.clear();
            for i in arm_start[k]..arm_start[k + 1] {
                let (pr, pl) = (&probes[i], &places[i]);
                if !pr.ok {
                    continue;
                }
                let offset = match dark {
                    None => Some(pr.centroid),
                    Some(level) => {
                        let profile = &profiles[pr.start..pr.start + 2 * pr.reach + 1];
                        integral_offset(profile, pr.reach, arms[k].window, brights[i], level)
                    }
                };
                if let Some(o) = offset {
                    // The edge point p + o n_p in the arm's frame.
                    points.push(ArmPoint {
                        t: pl.t - o * pl.m / pl.h,
                        s: pl.s + o / pl.h,
                        weight: pr.strength,
                    });
                }
            }
            let needed =
                MIN_EDGE_POINTS.max((MIN_INLIER_FRACTION * counts[k] as f64).ceil() as usize);
            let fit_arm = |pts: &[ArmPoint], keep: &[bool]| fit_poly(pts, keep, degree);
            match fit_robustly(&points, needed, &mut keep, &mut scratch, fit_arm, residual) {
                Ok(fit) => {
                    arms[k].a = fit.model;
                    arm_rms[k] = fit.rms_px;
                    arm_inliers[k] = fit.inliers;
                }
                Err(got) => {
                    arm_inliers[k] = got;
                    let (rms, pts) = summary(&arm_rms, &arm_inliers);
                    let status = RefineStatus::TooFewPoints {
                        edge: edge_of(k),
                        inliers: got,
                        needed,
                    };
                    return failed(RefineMethod::Curves, rough_px, status, rms, pts);
                }
            }
        }
        // The corners move only once the arms have grown to full length.
        if cycle + 1 >= n_grow {
            let (rms, pts) = summary(&arm_rms, &arm_inliers);
            match intersect_arms(&mut arms) {
                Ok(next) => corners = next,
                Err(corner) => {
                    return failed(
                        RefineMethod::Curves,
                        rough_px,
                        RefineStatus::ParallelEdges { corner },
                        rms,
                        pts,
                    );
                }
            }
            if !is_convex(&corners, orientation) {
                return failed(
                    RefineMethod::Curves,
                    rough_px,
                    RefineStatus::NotConvex,
                    rms,
                    pts,
                );
            }
        }
    }
    let (rms, pts) = summary(&arm_rms, &arm_inliers);
    for (edge, r) in rms.iter().enumerate() {
        if *r > MAX_EDGE_RMS_PX {
            let status = RefineStatus::EdgeNotStraight { edge, rms_px: *r };
            return failed(RefineMethod::Curves, rough_px, status, rms, pts);
        }
    }
    for (i, c) in corners.iter().enumerate() {
        let shift_px = norm(sub(*c, rough_px[i]));
        if shift_px.is_nan() || shift_px > search_px + SHIFT_SLACK_PX {
            let status = RefineStatus::CornerMoved {
                corner: i,
                shift_px,
            };
            return failed(RefineMethod::Curves, rough_px, status, rms, pts);
        }
    }
    RefineOutput {
        corners,
        status: RefineStatus::Refined,
        method: RefineMethod::Curves,
        edge_rms_px: rms,
        edge_points: pts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CENTRE: P2 = [308.0, 255.0];
    const WARP_K: f64 = 1.5e-6;

    /// Flat coordinates of pixel p: straight flat edges are curves in the image.
    fn warp(p: P2) -> P2 {
        let d = sub(p, CENTRE);
        let g = 1.0 + WARP_K * (d[0] * d[0] + d[1] * d[1]);
        [CENTRE[0] + d[0] * g, CENTRE[1] + d[1] * g]
    }

    /// The pixel of a flat point (Newton on the radius).
    fn unwarp(f: P2) -> P2 {
        let d = sub(f, CENTRE);
        let big_r = norm(d);
        let mut r = big_r;
        for _ in 0..50 {
            r -= (r * (1.0 + WARP_K * r * r) - big_r) / (1.0 + 3.0 * WARP_K * r * r);
        }
        [CENTRE[0] + d[0] * r / big_r, CENTRE[1] + d[1] * r / big_r]
    }

    fn render(flat: &[P2; 4], w: usize, h: usize, ss: usize) -> Vec<u8> {
        super::super::tests::supersample(w, h, ss, |x, y| {
            let f = warp([x, y]);
            (0..4).all(|i| {
                let (a, b) = (flat[i], flat[(i + 1) % 4]);
                (b[0] - a[0]) * (f[1] - a[1]) - (b[1] - a[1]) * (f[0] - a[0]) > 0.0
            })
        })
    }

    #[test]
    fn refines_corners_of_bowed_edges() {
        let flat = [[95.0, 70.0], [505.0, 58.0], [520.0, 445.0], [110.0, 450.0]];
        let (w, h) = (640, 480);
        let img = render(&flat, w, h, 8);
        let image = GrayImage::new(&img, w, h, w).unwrap();
        let truth: Vec<P2> = flat.iter().map(|f| unwarp(*f)).collect();
        let rough = [
            [truth[0][0] + 1.2, truth[0][1] - 0.8],
            [truth[1][0] - 0.9, truth[1][1] + 1.0],
            [truth[2][0] + 0.7, truth[2][1] + 1.1],
            [truth[3][0] - 1.1, truth[3][1] - 0.6],
        ];
        for schedule in [AT_FOLD, MILD] {
            let out = refine_curved(&image, &rough, 2.5, schedule);
            assert!(out.ok(), "{schedule:?}: {}", out.status.describe());
            for (i, (got, want)) in out.corners.iter().zip(&truth).enumerate() {
                let err = norm(sub(*got, *want));
                assert!(err < 0.05, "{schedule:?}, corner {i}: {err} px");
            }
        }
        // The edges bow by pixels, so lines through the whole edges miss the corners.
        // (Here they refuse the edges as not straight; were they to pass, they must miss.)
        let lines = super::super::refine_quad(&image, &rough, None, &Default::default()).unwrap();
        let worst = (0..4)
            .map(|i| norm(sub(lines.corners[i], truth[i])))
            .fold(0.0, f64::max);
        assert!(
            !lines.ok() || worst > 0.2,
            "lines found the corners to {worst} px"
        );
    }

    #[test]
    fn integral_offset_is_exact_for_a_step_at_any_phase() {
        let reach = 12;
        for k in 0..8 {
            let edge = -0.6 + 0.17 * k as f64;
            // A step from 20 to 200 blurred into a linear ramp one pixel wide.
            let profile: Vec<f64> = (0..=2 * reach)
                .map(|i| {
                    let s = (i as f64 - reach as f64) * PROFILE_STEP_PX;
                    20.0 + 180.0 * (s - edge + 0.5).clamp(0.0, 1.0)
                })
                .collect();
            // Exact while the ramp lies inside the window.
            for w in [4, 8]
                .into_iter()
                .filter(|w| edge.abs() + 0.5 <= *w as f64 * PROFILE_STEP_PX)
            {
                let got = integral_offset(&profile, reach, w, 200.0, 20.0).unwrap();
                assert!((got - edge).abs() < 1e-12, "{edge}, {w}: {got}");
            }
        }
        let flat = vec![100.0; 2 * reach + 1];
        assert!(integral_offset(&flat, reach, 8, 104.0, 100.0).is_none());
        assert_eq!(integral_window(20.0), 3);
        assert_eq!(integral_window(45.0), 6);
        assert_eq!(integral_window(300.0), 8);
    }
}
