//! The line-fit stage: weighted total-least-squares lines with outliers removed, and
//! their intersections.

use super::profile::EdgePoint;
use super::vec2::P2;

/// An edge needs this fraction of its points (and at least MIN_EDGE_POINTS) as inliers.
pub const MIN_INLIER_FRACTION: f64 = 0.4;
pub const MIN_EDGE_POINTS: usize = 5;
/// Outliers lie further than max(OUTLIER_FLOOR_PX, OUTLIER_MADS * 1.4826 * MAD) from the line.
pub const OUTLIER_FLOOR_PX: f64 = 0.5;
pub const OUTLIER_MADS: f64 = 3.0;
/// Scale from the median absolute deviation to a Gaussian sigma.
pub(super) const MAD_TO_SIGMA: f64 = 1.4826;
/// A fitted edge whose inliers scatter more than this (RMS, pixels) is not a straight border.
pub const MAX_EDGE_RMS_PX: f64 = 1.0;
/// Neighbouring edge lines must cross at an angle whose sine exceeds this.
pub const MIN_LINE_SINE: f64 = 0.05;
/// A line n . q = d with unit normal n.
#[derive(Debug, Clone, Copy)]
pub(super) struct Line {
    pub(super) n: P2,
    pub(super) d: f64,
}

/// Median of a non-empty slice (the mean of the two middle values for an even count), in the
/// order `f64::total_cmp` gives; reorders the slice (a selection, not a sort: the same values).
pub(super) fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    let (below, &mut upper, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        return upper;
    }
    // The lower middle value is the largest of those below the upper one.
    let lower = below
        .iter()
        .copied()
        .max_by(f64::total_cmp)
        .unwrap_or(upper);
    0.5 * (lower + upper)
}

/// Weighted total-least-squares line through the points flagged in `keep`.
pub(super) fn fit_line(points: &[EdgePoint], keep: &[bool]) -> Option<Line> {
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
pub(super) struct Fit<M> {
    pub(super) model: M,
    pub(super) rms_px: f64,
    pub(super) inliers: usize,
}

/// Fits `model` to all points, drops those further than max(OUTLIER_FLOOR_PX, OUTLIER_MADS
/// sigma from the MAD) from it, refits (the straight lines here and the curved arms of
/// `curves` share it). `residual` is in pixels; `keep` ends up flagging the inliers and
/// `scratch` is reused for the residuals. Err(points available) when fewer than `needed`
/// remain.
pub(super) fn fit_robustly<P, M>(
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
pub(super) fn line_residual(line: &Line, pt: &EdgePoint) -> f64 {
    (line.n[0] * pt.q[0] + line.n[1] * pt.q[1] - line.d) * pt.scale
}

pub(super) fn intersect(a: &Line, b: &Line) -> Option<P2> {
    let det = a.n[0] * b.n[1] - a.n[1] * b.n[0];
    if det.abs() < MIN_LINE_SINE {
        return None;
    }
    Some([
        (a.d * b.n[1] - a.n[1] * b.d) / det,
        (a.n[0] * b.d - a.d * b.n[0]) / det,
    ])
}

#[cfg(test)]
mod tests {
    use super::median;

    /// The median as a full sort gives it (the reference the selection must equal).
    fn sorted_median(values: &[f64]) -> f64 {
        let mut v = values.to_vec();
        v.sort_unstable_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    }

    #[test]
    fn the_selected_median_is_the_sorted_one_to_the_bit() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for n in 1..40 {
            for _ in 0..50 {
                // few distinct values (ties), signed zeros and the odd NaN or infinity
                let values: Vec<f64> = (0..n)
                    .map(|_| match next() % 23 {
                        0 => -0.0,
                        1 => 0.0,
                        2 => f64::INFINITY,
                        3 if n > 8 => f64::NAN,
                        k => (k as f64 - 11.0) * 0.37,
                    })
                    .collect();
                let want = sorted_median(&values);
                let got = median(&mut values.clone());
                assert_eq!(got.to_bits(), want.to_bits(), "{values:?}");
            }
        }
    }
}
