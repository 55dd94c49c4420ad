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
//!
//! The stages, a file each: `image` (the borrowed image and its bilinear samples), `sampling`
//! (samples through a quad's homography, for code reading), `profile` (probes across the edges
//! and the crossing of each profile), `fit` (robust lines and their intersections), `curves`
//! (corners from curved arms) and `vec2`; this file holds the quad: `refine_quad`, its checks
//! and its outcome.

mod curves;
mod fit;
mod image;
mod profile;
pub mod sampling;
mod vec2;

use crate::error::{CoreError, CoreResult};
use crate::geometry::CameraModel;
use fit::{
    fit_line, fit_robustly, intersect, line_residual, Line, MAX_EDGE_RMS_PX, MIN_EDGE_POINTS,
    MIN_INLIER_FRACTION, MIN_LINE_SINE,
};
pub use image::GrayImage;
use profile::{
    bright_level, crossing, dark_level, edge_point, probe_edge, push_probe, reach_for, EdgePoint,
    Probe, Space, CORNER_MARGIN_PX, MAX_SAMPLES, MIN_LEVEL_CONTRAST, MIN_SAMPLES, PROFILE_STEP_PX,
    SAMPLE_SPACING_PX,
};
use vec2::{area2, is_convex, norm, sub, P2};

/// Number of refinement cycles (sample, fit, intersect); the first uses the caller's search range.
pub const PASSES: usize = 2;
/// Half-width of the search window across the edge after the first cycle, in pixels.
pub const LATER_SEARCH_PX: f64 = 1.5;
/// Accepted range of the caller's search half-width, in pixels.
pub const MIN_SEARCH_PX: f64 = 0.5;
pub const MAX_SEARCH_PX: f64 = 16.0;
/// Refined corners may move at most the search range plus this from the rough ones, in pixels.
pub const SHIFT_SLACK_PX: f64 = 1.0;
/// Shortest quad side that can be refined, in pixels.
pub const MIN_SIDE_PX: f64 = 6.0;
/// Below this determinant of the (normalised) distortion Jacobian at a rough corner the lens
/// model is not trusted to straighten the edges, and the curved-edge refinement is used: where
/// a polynomial model squeezes the image to half its area it is close to folding, and an error
/// of a few percent in its coefficients moves the undistorted corner by pixels (a polynomial
/// that folds describes no real lens there; the renderer leaves it at the same slope).
pub const MIN_STRAIGHTENING_DET: f64 = 0.5;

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
    Ok(curves::refine_curved(
        image,
        rough_px,
        search_px,
        curves::MILD,
    ))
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
                    None => {
                        return Ok(curves::refine_curved(
                            image,
                            rough_px,
                            search_px,
                            curves::AT_FOLD,
                        ))
                    }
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
mod tests;
