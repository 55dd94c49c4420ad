//! One call per frame: corners -> pose (ambiguity resolved against the filter) -> Kalman ->
//! PID velocity command. The frame conversions mirror `python/cfvision/frames.py`
//! (docs/frames.md) operation for operation; a parity test holds them together.
//!
//! Time: the filter lives at the frames' capture times (predict to `t_capture`, then update
//! or mark the frame missed); the controller acts on the state predicted to `t_now`, the
//! moment the setpoint goes out, which compensates the video latency.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Vector3};

use crate::error::{ensure_finite, ensure_finite_result, ensure_positive, CoreError, CoreResult};
use crate::geometry::{wrap_angle, CameraModel, LensDistortion};
use crate::kalman::{KalmanConfig, KalmanSnapshot, PoseKalman};
use crate::marker_set::{solve_marker_set_pose, MarkerPlacement, MarkerView};
use crate::pid::{AntiWindup, Pid, PidConfig};
use crate::pose::select_pose;
use noise::{measurement_covariance, MeasNoiseModel};

const YAW: usize = 0;
const LATERAL: usize = 1;
const FORWARD: usize = 2;

/// Columns are the C axes in B (frames.R_B_C_LEVEL): x_C = -y_B, y_C = -z_B, z_C = x_B.
fn r_b_c_level() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
}

/// Columns are the O axes in M (frames.R_M_O): x_O = y_M, y_O = z_M, z_O = x_M.
fn r_m_o() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
}

/// Columns are the O axes in a floor marker's M (frames.R_M_O_FLOOR): x_O = -y_M, y_O = x_M,
/// z_O = z_M.
fn r_m_o_floor() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

/// Where the marker is (frames.MarkerGeometry): on a wall stand, approached face on, or lying
/// face up on the floor, landed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MarkerGeometry {
    #[default]
    Wall,
    Floor,
}

impl MarkerGeometry {
    pub fn parse(name: &str) -> CoreResult<Self> {
        match name {
            "wall" => Ok(Self::Wall),
            "floor" => Ok(Self::Floor),
            other => Err(CoreError::invalid(
                "marker_geometry",
                format!("expected 'wall' or 'floor', got '{other}'"),
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Wall => "wall",
            Self::Floor => "floor",
        }
    }

    /// R_M_O of this geometry.
    pub fn r_m_o(self) -> Matrix3<f64> {
        match self {
            Self::Wall => r_m_o(),
            Self::Floor => r_m_o_floor(),
        }
    }

    /// The body yaw in M at which the relative yaw is zero.
    pub fn yaw_offset_rad(self) -> f64 {
        match self {
            Self::Wall => PI,
            Self::Floor => 0.0,
        }
    }
}

fn rot_y(angle_rad: f64) -> Matrix3<f64> {
    let (s, c) = angle_rad.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

fn rot_z(angle_rad: f64) -> Matrix3<f64> {
    let (s, c) = angle_rad.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Where the camera sits on the body (frames.CameraMount): a positive pitch tilts the optical
/// axis up; `t_b_c` is the camera centre in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    pub t_b_c: Vector3<f64>,
    pub r_b_c: Matrix3<f64>,
}

impl CameraMount {
    pub fn new(pitch_up_rad: f64, t_b_c: Vector3<f64>) -> Self {
        // Pitching the camera up is a rotation about body y by -pitch (y is left).
        Self {
            t_b_c,
            r_b_c: rot_y(-pitch_up_rad) * r_b_c_level(),
        }
    }
}

/// The body relative to the marker, as the filter measures it (frames.RelativePose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativePose {
    pub yaw_rel_rad: f64,
    pub lateral_m: f64,
    pub forward_m: f64,
    pub up_m: f64,
}

impl RelativePose {
    pub fn as_array(&self) -> [f64; 4] {
        [self.yaw_rel_rad, self.lateral_m, self.forward_m, self.up_m]
    }
}

/// frames.relative_pose_from_marker_pose: T_M_B = T_M_O T_C_O^-1 T_C_B.
pub fn relative_pose_from_marker_pose(
    r_c_o: &Matrix3<f64>,
    t_c_o: &Vector3<f64>,
    mount: &CameraMount,
    geometry: MarkerGeometry,
) -> RelativePose {
    let r_o_c = r_c_o.transpose();
    let p_o_c = -(r_o_c * t_c_o);
    let r_m_c = geometry.r_m_o() * r_o_c;
    let p_m_c = geometry.r_m_o() * p_o_c;
    let r_m_b = r_m_c * mount.r_b_c.transpose();
    let p_m_b = p_m_c - r_m_b * mount.t_b_c;
    let yaw = r_m_b[(1, 0)].atan2(r_m_b[(0, 0)]);
    RelativePose {
        yaw_rel_rad: wrap_angle(yaw - geometry.yaw_offset_rad()),
        lateral_m: p_m_b[1],
        forward_m: p_m_b[0],
        up_m: p_m_b[2],
    }
}

/// The marker pose R_C_O a level body at relative yaw `yaw_rel_rad` would see: the reference
/// that resolves the IPPE ambiguity.
pub fn expected_marker_rotation(
    yaw_rel_rad: f64,
    mount: &CameraMount,
    geometry: MarkerGeometry,
) -> Matrix3<f64> {
    let r_m_b = rot_z(yaw_rel_rad + geometry.yaw_offset_rad());
    let r_m_c = r_m_b * mount.r_b_c;
    r_m_c.transpose() * geometry.r_m_o()
}

/// frames.body_velocity_from_marker_velocity: horizontal velocity in M -> body (vx, vy).
pub fn body_velocity_from_marker_velocity(
    vx_m_mps: f64,
    vy_m_mps: f64,
    yaw_rel_rad: f64,
    geometry: MarkerGeometry,
) -> (f64, f64) {
    let yaw = wrap_angle(yaw_rel_rad + geometry.yaw_offset_rad());
    let (s, c) = yaw.sin_cos();
    (c * vx_m_mps + s * vy_m_mps, -s * vx_m_mps + c * vy_m_mps)
}

/// The Python configuration's name of loop `i`'s PID setting `name` (`kp` of the yaw loop is
/// `yaw_kp`), so that an error of a loop's controller names the field to change. A missing
/// tracking time (back-calculation with kp = kd = 0) is blamed on kp; the output and rate
/// limits come from the `max_*` fields, which are checked before the loops are built.
fn loop_field(i: usize, name: &'static str) -> &'static str {
    const FIELDS: [[&str; 5]; 3] = [
        ["yaw_kp", "yaw_ki", "yaw_kd", "yaw_beta", "yaw_tau_s"],
        [
            "lateral_kp",
            "lateral_ki",
            "lateral_kd",
            "lateral_beta",
            "lateral_tau_s",
        ],
        [
            "forward_kp",
            "forward_ki",
            "forward_kd",
            "forward_beta",
            "forward_tau_s",
        ],
    ];
    let column = match name {
        "kp" | "tracking_time_s" => 0,
        "ki" => 1,
        "kd" => 2,
        "beta" => 3,
        "derivative_tau_s" => 4,
        _ => return name,
    };
    FIELDS[i][column]
}

/// Gains of one loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub beta: f64,
    pub derivative_tau_s: f64,
}

/// Everything the per-frame core needs; documented defaults live in the Python
/// `cfvision.core.frame.FrameCoreConfig`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameCoreConfig {
    pub camera_matrix: Matrix3<f64>,
    /// The lens model and its coefficients.
    pub lens: LensDistortion,
    pub marker_length_m: f64,
    pub standoff_m: f64,
    pub mount_pitch_up_rad: f64,
    pub t_b_c_m: Vector3<f64>,
    /// Wall stand or floor (frames.MarkerGeometry); on the floor the forward setpoint is 0.
    pub marker_geometry: MarkerGeometry,
    pub ambiguity_ratio: f64,
    /// Per axis (yaw, lateral, forward, up): white-noise acceleration variance.
    pub accel_noise: [f64; 4],
    /// Per axis: measurement variance (at the reference distance with the distance model).
    pub meas_noise: [f64; 4],
    /// How the measurement's covariance follows where it was taken (`frame::noise`).
    pub meas_noise_model: MeasNoiseModel,
    pub gate_nis: f64,
    pub max_rejections: u32,
    pub decay_alpha: f64,
    pub n_max: u32,
    pub initial_var: f64,
    /// Per loop (yaw, lateral, forward).
    pub gains: [LoopGains; 3],
    pub anti_windup: AntiWindup,
    /// The lateral and forward loops integrate only while the estimated horizontal speed
    /// relative to the marker is at most this (inf: always): an integrator is for a steady
    /// offset, and the errors of a transient (the approach's deceleration, a noisy far
    /// estimate) only wind it up.
    pub integrate_max_speed_mps: f64,
    pub max_speed_mps: f64,
    pub max_yaw_rate_rad_s: f64,
    pub max_accel_mps2: f64,
    pub max_yaw_accel_rad_s2: f64,
}

/// Which loops a frame runs. A loop that does not run outputs 0 with its integrator frozen
/// (`Pid::hold`): a mission that is not servoing (take-off, search) must not let the yaw
/// integrator wind up on the errors it is not acting on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Loops {
    /// None: the estimate only.
    Off,
    /// Yaw and lateral; forward held (the forward gate shut).
    NoForward,
    /// Yaw, lateral and forward.
    All,
}

impl Loops {
    /// From the Python flags: `servo` false turns every loop off, else `enable_forward`
    /// says whether the forward loop runs.
    pub fn from_flags(servo: bool, enable_forward: bool) -> Self {
        match (servo, enable_forward) {
            (false, _) => Self::Off,
            (true, false) => Self::NoForward,
            (true, true) => Self::All,
        }
    }
}

/// `true`: all loops, `false`: the forward loop held (the older `enable_forward` flag).
impl From<bool> for Loops {
    fn from(enable_forward: bool) -> Self {
        Self::from_flags(true, enable_forward)
    }
}

/// The result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameOutput {
    /// Corners were given and a pose was solved from them.
    pub has_measurement: bool,
    /// The measurement entered the filter (or (re)initialised it).
    pub accepted: bool,
    /// Accepted only because of too many consecutive gate rejections.
    pub forced: bool,
    /// NIS of the update (NaN without one, or when the measurement initialised the filter).
    pub nis: f64,
    /// The two IPPE solutions had too similar reprojection errors to tell apart.
    pub ambiguous: bool,
    /// Of the chosen solution (NaN without a measurement).
    pub reprojection_error_px: f64,
    /// How many markers the measurement rests on (0 without one).
    pub markers_used: u32,
    /// The relative pose measured in this frame (NaN without one).
    pub measured: [f64; 4],
    /// The filtered state predicted to `t_now` (NaN before the filter is initialised).
    pub state: [f64; 8],
    /// The velocity command in the marker frame, after the speed clamp.
    pub vx_marker_mps: f64,
    pub vy_marker_mps: f64,
    pub vx_body_mps: f64,
    pub vy_body_mps: f64,
    pub yaw_rate_rad_s: f64,
    /// (p, i, d, feedforward) of the yaw, lateral and forward loops.
    pub pid: [[f64; 4]; 3],
    /// No usable estimate: never initialised, or more than n_max frames without a marker.
    pub lost: bool,
    /// Why the corners gave no pose (empty otherwise).
    pub pose_error: String,
}

pub struct FrameCore {
    config: FrameCoreConfig,
    camera: CameraModel,
    mount: CameraMount,
    kalman: PoseKalman,
    // Where `process` keeps the filter's state to undo a failed frame (no allocation per frame).
    undo_kalman: KalmanSnapshot,
    pids: [Pid; 3],
    last_capture_s: Option<f64>,
    last_now_s: Option<f64>,
    /// The target marker at the origin of T, as `process` observes it.
    target: MarkerPlacement,
    /// Every mapped marker's placement in T, for `process_markers` (empty until set).
    marker_map: Vec<MarkerPlacement>,
}

fn in_range(name: &'static str, value: f64, lo: f64, hi: f64) -> CoreResult<()> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(CoreError::invalid(
            name,
            format!("must be in [{lo}, {hi}], got {value}"),
        ))
    }
}

/// A positive limit (inf allowed, meaning none).
fn positive_limit(name: &'static str, value: f64) -> CoreResult<()> {
    if value.is_nan() || value <= 0.0 {
        Err(CoreError::invalid(
            name,
            format!("must be positive (inf = none), got {value}"),
        ))
    } else {
        Ok(())
    }
}

impl FrameCore {
    pub fn new(config: FrameCoreConfig) -> CoreResult<Self> {
        let camera = CameraModel::with_lens(&config.camera_matrix, config.lens)?;
        ensure_positive("marker_length_m", config.marker_length_m)?;
        ensure_positive("standoff_m", config.standoff_m)?;
        in_range(
            "mount_pitch_up_rad",
            config.mount_pitch_up_rad,
            -PI / 2.0,
            PI / 2.0,
        )?;
        ensure_finite("t_B_C_m", config.t_b_c_m.as_slice())?;
        in_range("ambiguity_ratio", config.ambiguity_ratio, 0.0, 1.0)?;
        ensure_positive("max_speed_mps", config.max_speed_mps)?;
        ensure_positive("max_yaw_rate_rad_s", config.max_yaw_rate_rad_s)?;
        positive_limit("max_accel_mps2", config.max_accel_mps2)?;
        positive_limit("max_yaw_accel_rad_s2", config.max_yaw_accel_rad_s2)?;
        positive_limit("integrate_max_speed_mps", config.integrate_max_speed_mps)?;
        if let Some(i) = config
            .meas_noise
            .iter()
            .position(|v| v.is_nan() || *v <= 0.0)
        {
            // A zero measurement variance would let S become singular after one update.
            return Err(CoreError::invalid(
                "meas_noise",
                format!("must be > 0, element {i} is {}", config.meas_noise[i]),
            ));
        }
        let kalman = PoseKalman::new(KalmanConfig {
            accel_noise: config.accel_noise.to_vec(),
            meas_noise: config.meas_noise.to_vec(),
            angular: vec![true, false, false, false],
            gate_nis: config.gate_nis,
            max_rejections: config.max_rejections,
            decay_alpha: config.decay_alpha,
            n_max: config.n_max,
            initial_var: config.initial_var,
        })?;
        let limits = [
            (config.max_yaw_rate_rad_s, config.max_yaw_accel_rad_s2),
            (config.max_speed_mps, config.max_accel_mps2),
            (config.max_speed_mps, config.max_accel_mps2),
        ];
        let make_pid = |i: usize| -> CoreResult<Pid> {
            let g = config.gains[i];
            let (limit, rate) = limits[i];
            Pid::new(PidConfig {
                kp: g.kp,
                ki: g.ki,
                kd: g.kd,
                beta: g.beta,
                derivative_tau_s: g.derivative_tau_s,
                output_min: -limit,
                output_max: limit,
                rate_limit: rate,
                anti_windup: config.anti_windup,
                tracking_time_s: 0.0,
            })
            .map_err(|err| {
                let to = loop_field(i, err.name());
                err.with_name(to)
            })
        };
        let pids = [make_pid(0)?, make_pid(1)?, make_pid(2)?];
        let mount = CameraMount::new(config.mount_pitch_up_rad, config.t_b_c_m);
        // The target's id is not the core's concern: it only names a marker in messages.
        let target = MarkerPlacement::target(-1, config.marker_length_m);
        Ok(Self {
            camera,
            mount,
            undo_kalman: kalman.snapshot(),
            kalman,
            pids,
            config,
            last_capture_s: None,
            last_now_s: None,
            target,
            marker_map: Vec::new(),
        })
    }

    /// The markers `process_markers` localises against: each one's placement in the target
    /// frame T (ids unique, half lengths positive, rotations proper, translations finite).
    /// Replaces the previous map; on error the map is unchanged.
    pub fn set_marker_map(&mut self, placements: Vec<MarkerPlacement>) -> CoreResult<()> {
        for (i, p) in placements.iter().enumerate() {
            p.check()?;
            if placements[..i].iter().any(|q| q.id == p.id) {
                return Err(CoreError::invalid(
                    "ids",
                    format!("marker {} appears twice in the map", p.id),
                ));
            }
        }
        self.marker_map = placements;
        Ok(())
    }

    pub fn marker_map(&self) -> &[MarkerPlacement] {
        &self.marker_map
    }

    pub fn config(&self) -> &FrameCoreConfig {
        &self.config
    }

    /// The forward loop's setpoint from the next frame on (`standoff_m` of the configuration
    /// until set): a mission that holds farther off a marker on the move. Positive and
    /// finite, else an error and nothing changes.
    pub fn set_standoff(&mut self, standoff_m: f64) -> CoreResult<()> {
        ensure_positive("standoff_m", standoff_m)?;
        self.config.standoff_m = standoff_m;
        Ok(())
    }

    pub fn standoff_m(&self) -> f64 {
        self.config.standoff_m
    }

    /// Forgets the filter, the loops and the time history.
    pub fn reset(&mut self) {
        // reset(None) cannot fail: it validates only a given z.
        let _ = self.kalman.reset(None);
        for pid in &mut self.pids {
            pid.reset();
        }
        self.last_capture_s = None;
        self.last_now_s = None;
    }

    fn check_times(&self, t_capture_s: f64, t_now_s: f64) -> CoreResult<()> {
        ensure_finite("t_capture_s", &[t_capture_s])?;
        ensure_finite("t_now_s", &[t_now_s])?;
        if t_now_s < t_capture_s {
            return Err(CoreError::invalid(
                "t_now_s",
                format!("must not precede t_capture_s, got {t_now_s} < {t_capture_s}"),
            ));
        }
        if let Some(prev) = self.last_capture_s {
            if t_capture_s <= prev {
                return Err(CoreError::invalid(
                    "t_capture_s",
                    format!("must increase from frame to frame, got {t_capture_s} after {prev}"),
                ));
            }
        }
        if let Some(prev) = self.last_now_s {
            if t_now_s <= prev {
                return Err(CoreError::invalid(
                    "t_now_s",
                    format!("must increase from frame to frame, got {t_now_s} after {prev}"),
                ));
            }
        }
        Ok(())
    }

    /// One frame. `corners_px`: the target's 4 corners (distorted pixels, OpenCV order) or
    /// None when it was not seen. Bad times are errors (and change nothing); corners from
    /// which no pose can be solved count as a frame without a measurement (`pose_error`).
    /// On error nothing changes (finite times can still overflow the filter or a loop; the
    /// error then names the time that drove it there).
    pub fn process(
        &mut self,
        corners_px: Option<&[[f64; 2]; 4]>,
        t_capture_s: f64,
        t_now_s: f64,
        loops: impl Into<Loops>,
    ) -> CoreResult<FrameOutput> {
        let view = corners_px.map(|c| MarkerView {
            placement: self.target,
            corners_px: *c,
        });
        self.process_views(view.as_slice(), t_capture_s, t_now_s, loops.into())
    }

    /// One frame from every marker seen: `ids[i]`'s corners are `corners_px[i]`. Markers
    /// not in the map (`set_marker_map`) are ignored; with none left the frame has no
    /// measurement. One pose of the target frame comes from all of them (`marker_set`); the
    /// planar ambiguity is resolved against the filter when it rests on a single marker.
    /// An id given twice is an error (as are the errors of `process`).
    pub fn process_markers(
        &mut self,
        ids: &[i64],
        corners_px: &[[[f64; 2]; 4]],
        t_capture_s: f64,
        t_now_s: f64,
        loops: impl Into<Loops>,
    ) -> CoreResult<FrameOutput> {
        if ids.len() != corners_px.len() {
            return Err(CoreError::invalid(
                "corners_px",
                format!(
                    "expected one quad per id ({}), got {}",
                    ids.len(),
                    corners_px.len()
                ),
            ));
        }
        for (i, id) in ids.iter().enumerate() {
            if ids[..i].contains(id) {
                return Err(CoreError::invalid(
                    "ids",
                    format!("marker {id} is observed twice"),
                ));
            }
        }
        let views: Vec<MarkerView> = ids
            .iter()
            .zip(corners_px)
            .filter_map(|(id, c)| {
                self.marker_map
                    .iter()
                    .find(|p| p.id == *id)
                    .map(|p| MarkerView {
                        placement: *p,
                        corners_px: *c,
                    })
            })
            .collect();
        self.process_views(&views, t_capture_s, t_now_s, loops.into())
    }

    fn process_views(
        &mut self,
        views: &[MarkerView],
        t_capture_s: f64,
        t_now_s: f64,
        loops: Loops,
    ) -> CoreResult<FrameOutput> {
        self.check_times(t_capture_s, t_now_s)?;
        self.kalman.save(&mut self.undo_kalman);
        let saved = (self.pids.clone(), self.last_capture_s, self.last_now_s);
        let result = self.process_steps(views, t_capture_s, t_now_s, loops);
        if result.is_err() {
            self.kalman.restore(&self.undo_kalman);
            (self.pids, self.last_capture_s, self.last_now_s) = saved;
        }
        result
    }

    fn process_steps(
        &mut self,
        views: &[MarkerView],
        t_capture_s: f64,
        t_now_s: f64,
        loops: Loops,
    ) -> CoreResult<FrameOutput> {
        for v in views {
            ensure_finite("corners_px", v.corners_px.as_flattened())?;
        }
        // The filter to the capture time of this frame.
        if let Some(prev) = self.last_capture_s {
            if self.kalman.initialized() {
                self.kalman
                    .predict(t_capture_s - prev)
                    .map_err(|e| e.renamed("t_capture_s"))?;
            }
        }
        let tracking = self.kalman.initialized() && !self.kalman.lost();
        let mut out = FrameOutput {
            has_measurement: false,
            accepted: false,
            forced: false,
            nis: f64::NAN,
            ambiguous: false,
            reprojection_error_px: f64::NAN,
            markers_used: 0,
            measured: [f64::NAN; 4],
            state: [f64::NAN; 8],
            vx_marker_mps: 0.0,
            vy_marker_mps: 0.0,
            vx_body_mps: 0.0,
            vy_body_mps: 0.0,
            yaw_rate_rad_s: 0.0,
            pid: [[0.0; 4]; 3],
            lost: true,
            pose_error: String::new(),
        };
        let measurement = if views.is_empty() {
            None
        } else {
            match self.measure(views, tracking) {
                Ok(m) => Some(m),
                Err(err) => {
                    out.pose_error = err.to_string();
                    None
                }
            }
        };
        match measurement {
            Some((z, ambiguous, error_px, used)) => {
                out.has_measurement = true;
                out.ambiguous = ambiguous;
                out.reprojection_error_px = error_px;
                out.markers_used = used;
                out.measured = z;
                if tracking {
                    let r = measurement_covariance(
                        self.config.meas_noise_model,
                        &self.config.meas_noise,
                        &z,
                        self.config.marker_geometry,
                    );
                    let upd = self
                        .kalman
                        .update_with_noise(&z, None, r.as_ref())
                        .map_err(|e| e.renamed("corners_px"))?;
                    out.accepted = upd.accepted;
                    out.forced = upd.forced;
                    out.nis = upd.nis;
                } else {
                    // First sight, or re-acquired after being lost: start from the measurement.
                    self.kalman
                        .reset(Some(&z))
                        .map_err(|e| e.renamed("corners_px"))?;
                    out.accepted = true;
                }
            }
            None => {
                if self.kalman.initialized() {
                    self.kalman.mark_missed();
                }
            }
        }
        self.last_capture_s = Some(t_capture_s);
        self.last_now_s = Some(t_now_s);
        out.lost = !self.kalman.initialized() || self.kalman.lost();
        if self.kalman.initialized() {
            let ahead = self
                .kalman
                .predicted_state(t_now_s - t_capture_s)
                .map_err(|e| e.renamed("t_now_s"))?;
            out.state.copy_from_slice(ahead.as_slice());
        }
        if out.lost {
            // No estimate to servo on: command nothing and start the loops afresh later.
            for pid in &mut self.pids {
                pid.reset();
            }
            return Ok(out);
        }
        self.control(&mut out, t_now_s, loops)
            .map_err(|e| e.renamed("t_now_s"))?;
        Ok(out)
    }

    /// Pose of the target frame from the views: of a single marker both IPPE solutions, the
    /// one consistent with the filter's predicted yaw when tracking; of several the joint
    /// fit. Converted to the relative pose.
    fn measure(
        &self,
        views: &[MarkerView],
        tracking: bool,
    ) -> CoreResult<([f64; 4], bool, f64, u32)> {
        let set = solve_marker_set_pose(views, &self.camera)?;
        let solutions = set.solutions;
        let reference = if tracking {
            Some(expected_marker_rotation(
                self.kalman.x()[2 * YAW],
                &self.mount,
                self.config.marker_geometry,
            ))
        } else {
            None
        };
        let choice = select_pose(&solutions, reference.as_ref(), self.config.ambiguity_ratio)?;
        let chosen = &solutions[choice.index];
        let rel = relative_pose_from_marker_pose(
            &chosen.rotation,
            &chosen.tvec,
            &self.mount,
            self.config.marker_geometry,
        );
        ensure_finite_result("corners_px", "relative pose", &rel.as_array())?;
        Ok((
            rel.as_array(),
            choice.ambiguous,
            chosen.reprojection_error_px,
            set.markers_used as u32,
        ))
    }

    fn control(&mut self, out: &mut FrameOutput, t_now_s: f64, loops: Loops) -> CoreResult<()> {
        let yaw_rel = out.state[2 * YAW];
        let lateral = out.state[2 * LATERAL];
        let forward = out.state[2 * FORWARD];
        if loops == Loops::Off {
            for (pid, measurement) in self.pids.iter_mut().zip([yaw_rel, lateral, forward]) {
                pid.hold(measurement, t_now_s)?;
            }
            return Ok(()); // out's commands and PID rows stay the zeros they start as
        }
        let yaw_rate = self.pids[YAW].step(0.0, yaw_rel, t_now_s, 0.0)?;
        let speed_mps = out.state[2 * FORWARD + 1].hypot(out.state[2 * LATERAL + 1]);
        let integrate = speed_mps <= self.config.integrate_max_speed_mps;
        let vy_m = self.pids[LATERAL].step_integrating(0.0, lateral, t_now_s, 0.0, integrate)?;
        let vx_m = if loops == Loops::All {
            // Over a floor marker the forward setpoint is its centre.
            let setpoint = match self.config.marker_geometry {
                MarkerGeometry::Wall => self.config.standoff_m,
                MarkerGeometry::Floor => 0.0,
            };
            self.pids[FORWARD].step_integrating(setpoint, forward, t_now_s, 0.0, integrate)?
        } else {
            self.pids[FORWARD].hold(forward, t_now_s)?;
            0.0
        };
        let speed = vx_m.hypot(vy_m);
        let scale = if speed > self.config.max_speed_mps {
            self.config.max_speed_mps / speed
        } else {
            1.0
        };
        let (vx_m, vy_m) = (vx_m * scale, vy_m * scale);
        let (vx_b, vy_b) =
            body_velocity_from_marker_velocity(vx_m, vy_m, yaw_rel, self.config.marker_geometry);
        out.vx_marker_mps = vx_m;
        out.vy_marker_mps = vy_m;
        out.vx_body_mps = vx_b;
        out.vy_body_mps = vy_b;
        out.yaw_rate_rad_s = yaw_rate;
        for (row, pid) in out.pid.iter_mut().zip(&self.pids) {
            let c = pid.components();
            *row = [c.p, c.i, c.d, c.ff];
        }
        Ok(())
    }
}

pub mod noise;
#[cfg(test)]
mod tests;
