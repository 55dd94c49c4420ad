//! PID controller for the outer loops (thesis 4.8, 5.3): real dt from timestamps, setpoint
//! weight beta on P (beta = 0 is the thesis's proportional-on-measurement, eq. 5.1), derivative
//! on measurement through a first-order low-pass, anti-windup by conditional integration or
//! back-calculation, output limits, an output rate limit and a feed-forward term (eq. 5.2).
//!
//! One step at time t with error e = r - y and dt = t - t_prev:
//!   P = kp (beta r - y)
//!   I = I_prev + ki e dt
//!   D = D_prev + dt / (tau + dt) (-kd (y - y_prev) / dt - D_prev)
//!   v = P + I + D + ff,  u = limits(rate_limit(clamp(v)))
//! The first step after construction or `reset` has no dt: no integration, D = 0, no rate
//! limit. The integral is held in output units, so gains can be read off the components.

use crate::error::{CoreError, CoreResult};

/// How the integrator is kept from winding up while the output saturates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AntiWindup {
    /// Conditional integration: the step's integration is dropped when the output saturates
    /// and the error pushes further into saturation.
    Clamp,
    /// The integrator is driven back by (u - v) / Tt (Astrom & Hagglund).
    BackCalculation,
}

impl AntiWindup {
    pub fn parse(name: &str) -> CoreResult<Self> {
        match name {
            "clamp" => Ok(Self::Clamp),
            "back_calculation" => Ok(Self::BackCalculation),
            other => Err(CoreError::invalid(
                "anti_windup",
                format!("expected 'clamp' or 'back_calculation', got '{other}'"),
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Clamp => "clamp",
            Self::BackCalculation => "back_calculation",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidConfig {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Setpoint weight on the proportional term, in [0, 1].
    pub beta: f64,
    /// Time constant of the derivative's low-pass, s (0 = unfiltered).
    pub derivative_tau_s: f64,
    pub output_min: f64,
    pub output_max: f64,
    /// Largest change of the output per second (inf = none).
    pub rate_limit: f64,
    pub anti_windup: AntiWindup,
    /// Back-calculation tracking time, s; 0 picks sqrt(Ti Td), or Ti without D.
    pub tracking_time_s: f64,
}

impl PidConfig {
    /// A P, I, D controller without limits or filtering.
    pub fn new(kp: f64, ki: f64, kd: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            beta: 1.0,
            derivative_tau_s: 0.0,
            output_min: f64::NEG_INFINITY,
            output_max: f64::INFINITY,
            rate_limit: f64::INFINITY,
            anti_windup: AntiWindup::Clamp,
            tracking_time_s: 0.0,
        }
    }

    /// Checks ranges (naming the field) and returns the effective tracking time.
    pub fn validate(&self) -> CoreResult<f64> {
        for (name, value) in [("kp", self.kp), ("ki", self.ki), ("kd", self.kd)] {
            non_negative(name, value)?;
        }
        if !(0.0..=1.0).contains(&self.beta) {
            return Err(CoreError::invalid(
                "beta",
                format!("must be in [0, 1], got {}", self.beta),
            ));
        }
        non_negative("derivative_tau_s", self.derivative_tau_s)?;
        non_negative("tracking_time_s", self.tracking_time_s)?;
        for (name, value) in [
            ("output_min", self.output_min),
            ("output_max", self.output_max),
        ] {
            if value.is_nan() {
                return Err(CoreError::invalid(name, "must not be NaN"));
            }
        }
        if self.output_min >= self.output_max {
            return Err(CoreError::invalid(
                "output_min",
                format!(
                    "must be below output_max, got output_min = {} >= output_max = {}",
                    self.output_min, self.output_max
                ),
            ));
        }
        if self.rate_limit.is_nan() || self.rate_limit <= 0.0 {
            return Err(CoreError::invalid(
                "rate_limit",
                format!("must be positive (inf = none), got {}", self.rate_limit),
            ));
        }
        self.tracking_time()
    }

    fn tracking_time(&self) -> CoreResult<f64> {
        if self.tracking_time_s > 0.0 {
            return Ok(self.tracking_time_s);
        }
        if self.ki == 0.0 {
            return Ok(f64::INFINITY); // no integrator to track
        }
        // sqrt(Ti Td) = sqrt(kd / ki) with Ti = kp / ki and Td = kd / kp; Ti without D.
        let tt = if self.kd > 0.0 {
            (self.kd / self.ki).sqrt()
        } else {
            self.kp / self.ki
        };
        if tt > 0.0 {
            // inf (a vanishing ki) means no correction, as without an integrator.
            Ok(tt)
        } else if self.anti_windup == AntiWindup::BackCalculation {
            Err(CoreError::invalid(
                "tracking_time_s",
                format!(
                    "must be given (> 0) for back_calculation when kp = {} and kd = {} \
                     leave Ti undefined",
                    self.kp, self.kd
                ),
            ))
        } else {
            Ok(f64::INFINITY)
        }
    }
}

fn non_negative(name: &'static str, value: f64) -> CoreResult<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(CoreError::invalid(
            name,
            format!("must be finite and >= 0, got {value}"),
        ))
    }
}

fn finite(name: &'static str, value: f64) -> CoreResult<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(CoreError::invalid(
            name,
            format!("must be finite, got {value}"),
        ))
    }
}

/// Per-term contributions of the last output (before saturation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidComponents {
    pub p: f64,
    pub i: f64,
    pub d: f64,
    pub ff: f64,
}

#[derive(Debug, Clone)]
pub struct Pid {
    config: PidConfig,
    tracking_time_s: f64,
    integral: f64,
    d_state: f64,
    prev_t_s: Option<f64>,
    prev_measurement: f64,
    last_output: f64,
    components: PidComponents,
}

impl Pid {
    pub fn new(config: PidConfig) -> CoreResult<Self> {
        let tracking_time_s = config.validate()?;
        Ok(Self {
            config,
            tracking_time_s,
            integral: 0.0,
            d_state: 0.0,
            prev_t_s: None,
            prev_measurement: 0.0,
            last_output: 0.0,
            components: PidComponents::default(),
        })
    }

    pub fn components(&self) -> PidComponents {
        self.components
    }
    pub fn last_output(&self) -> f64 {
        self.last_output
    }
    /// The integrator's value (output units), as it enters the next step.
    pub fn integral(&self) -> f64 {
        self.integral
    }
    /// The back-calculation tracking time in use (inf when there is no integrator).
    pub fn tracking_time_s(&self) -> f64 {
        self.tracking_time_s
    }

    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.d_state = 0.0;
        self.prev_t_s = None;
        self.prev_measurement = 0.0;
        self.last_output = 0.0;
        self.components = PidComponents::default();
    }

    /// dt since the previous call (None on the first), refusing a time that does not increase.
    fn dt_since_last(&self, t_s: f64) -> CoreResult<Option<f64>> {
        finite("t_s", t_s)?;
        match self.prev_t_s {
            None => Ok(None),
            Some(prev) => {
                let dt = t_s - prev;
                if dt > 0.0 {
                    Ok(Some(dt))
                } else {
                    Err(CoreError::invalid(
                        "t_s",
                        format!("must increase, got {t_s} after {prev}"),
                    ))
                }
            }
        }
    }

    fn filtered_derivative(&self, measurement: f64, dt: Option<f64>) -> f64 {
        match dt {
            None => 0.0,
            Some(dt) => {
                let raw = -self.config.kd * (measurement - self.prev_measurement) / dt;
                let tau = self.config.derivative_tau_s;
                if tau > 0.0 {
                    self.d_state + dt / (tau + dt) * (raw - self.d_state)
                } else {
                    raw
                }
            }
        }
    }

    fn limit(&self, v: f64, dt: Option<f64>) -> f64 {
        let cfg = &self.config;
        let mut u = v.clamp(cfg.output_min, cfg.output_max);
        if let Some(dt) = dt {
            let step = cfg.rate_limit * dt;
            u = u.clamp(self.last_output - step, self.last_output + step);
        }
        u.clamp(cfg.output_min, cfg.output_max)
    }

    /// One update at `t_s`; returns the output. On error the controller is unchanged.
    pub fn step(
        &mut self,
        setpoint: f64,
        measurement: f64,
        t_s: f64,
        feedforward: f64,
    ) -> CoreResult<f64> {
        self.step_integrating(setpoint, measurement, t_s, feedforward, true)
    }

    /// `step`, integrating only when `integrate` is true (else the integrator keeps its value
    /// and still adds to the output): conditional integration on a condition the caller
    /// knows, such as the loop's state still moving toward the setpoint.
    pub fn step_integrating(
        &mut self,
        setpoint: f64,
        measurement: f64,
        t_s: f64,
        feedforward: f64,
        integrate: bool,
    ) -> CoreResult<f64> {
        finite("setpoint", setpoint)?;
        finite("measurement", measurement)?;
        finite("feedforward", feedforward)?;
        let dt = self.dt_since_last(t_s)?;
        let cfg = self.config;
        let error = setpoint - measurement;
        let p = cfg.kp * (cfg.beta * setpoint - measurement);
        let d = self.filtered_derivative(measurement, dt);
        let i_candidate = match dt {
            Some(dt) if integrate => self.integral + cfg.ki * error * dt,
            _ => self.integral,
        };
        let v = p + i_candidate + d + feedforward;
        let mut u = self.limit(v, dt);
        let mut i_used = i_candidate;
        let mut integral = self.integral;
        if let (Some(dt), true) = (dt, integrate) {
            match cfg.anti_windup {
                AntiWindup::Clamp => {
                    let push = cfg.ki * error;
                    if (v > u && push > 0.0) || (v < u && push < 0.0) {
                        // Drop this step's integration: it would only wind up further.
                        i_used = self.integral;
                        u = self.limit(p + i_used + d + feedforward, Some(dt));
                    }
                    integral = i_used;
                }
                AntiWindup::BackCalculation => {
                    // The correction never exceeds the saturation excess (dt > Tt is stable).
                    let gain = if cfg.ki > 0.0 {
                        (dt / self.tracking_time_s).min(1.0)
                    } else {
                        0.0
                    };
                    integral = i_candidate + (u - v) * gain;
                }
            }
        }
        // Finite inputs can still overflow (huge gains or values, a tiny dt): refuse the
        // step, unchanged, rather than carry inf or NaN into the next one.
        crate::error::ensure_finite_result(
            "measurement",
            "output (from setpoint, measurement, t_s and the gains)",
            &[p, i_used, d, v, u, integral],
        )?;
        self.integral = integral;
        self.d_state = d;
        self.prev_t_s = Some(t_s);
        self.prev_measurement = measurement;
        self.last_output = u;
        self.components = PidComponents {
            p,
            i: i_used,
            d,
            ff: feedforward,
        };
        Ok(u)
    }

    /// A step whose output is forced to 0 with the integrator frozen (a loop switched off):
    /// time, measurement and the derivative filter keep tracking, so the next `step` has a
    /// proper dt and derivative and is rate-limited from 0.
    pub fn hold(&mut self, measurement: f64, t_s: f64) -> CoreResult<()> {
        finite("measurement", measurement)?;
        let dt = self.dt_since_last(t_s)?;
        let d = self.filtered_derivative(measurement, dt);
        crate::error::ensure_finite_result("measurement", "derivative", &[d])?;
        self.d_state = d;
        self.prev_t_s = Some(t_s);
        self.prev_measurement = measurement;
        self.last_output = 0.0;
        self.components = PidComponents::default();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn hand_computed_pid_sequence() {
        let mut pid = Pid::new(PidConfig::new(2.0, 0.5, 0.1)).unwrap();
        // t = 0: P = 2 (1 - 0) = 2, no I or D yet.
        assert_relative_eq!(pid.step(1.0, 0.0, 0.0, 0.0).unwrap(), 2.0);
        // t = 0.1: e = 0.8 -> P = 1.6, I = 0.5 * 0.8 * 0.1 = 0.04, D = -0.1 * 0.2 / 0.1 = -0.2.
        assert_relative_eq!(pid.step(1.0, 0.2, 0.1, 0.0).unwrap(), 1.44, epsilon = 1e-12);
        // t = 0.3: e = 0.5 -> P = 1.0, I = 0.04 + 0.05 = 0.09, D = -0.1 * 0.3 / 0.2 = -0.15.
        assert_relative_eq!(pid.step(1.0, 0.5, 0.3, 0.0).unwrap(), 0.94, epsilon = 1e-12);
        let c = pid.components();
        assert_relative_eq!(c.p, 1.0, epsilon = 1e-12);
        assert_relative_eq!(c.i, 0.09, epsilon = 1e-12);
        assert_relative_eq!(c.d, -0.15, epsilon = 1e-12);
    }

    #[test]
    fn proportional_on_measurement_and_filtered_derivative() {
        let mut cfg = PidConfig::new(2.0, 0.5, 0.1);
        cfg.beta = 0.0;
        cfg.derivative_tau_s = 0.1;
        let mut pid = Pid::new(cfg).unwrap();
        assert_relative_eq!(pid.step(1.0, 0.0, 0.0, 0.0).unwrap(), 0.0);
        // P = -0.4, I = 0.04, D = 0 + 0.1 / 0.2 * (-0.2 - 0) = -0.1.
        assert_relative_eq!(
            pid.step(1.0, 0.2, 0.1, 0.0).unwrap(),
            -0.46,
            epsilon = 1e-12
        );
        // P = -1.0, I = 0.09, D = -0.1 + 0.2 / 0.3 * (-0.15 + 0.1) = -0.1 - 1 / 30.
        let want = -1.0 + 0.09 - 0.1 - 1.0 / 30.0;
        assert_relative_eq!(pid.step(1.0, 0.5, 0.3, 0.0).unwrap(), want, epsilon = 1e-12);
    }

    #[test]
    fn a_step_that_does_not_integrate_keeps_the_integral_in_the_output() {
        let mut pid = Pid::new(PidConfig::new(1.0, 1.0, 0.0)).unwrap();
        pid.step(1.0, 0.0, 0.0, 0.0).unwrap();
        // I = 0.5 after these two, then P = 0.8 with I kept at 0.5.
        pid.step(1.0, 0.0, 0.5, 0.0).unwrap();
        let u = pid.step_integrating(1.0, 0.2, 1.0, 0.0, false).unwrap();
        assert_relative_eq!(u, 1.3, epsilon = 1e-12);
        assert_relative_eq!(pid.integral(), 0.5, epsilon = 1e-12);
        // and integrates again when allowed: I = 0.5 + 0.8 * 0.5.
        pid.step_integrating(1.0, 0.2, 1.5, 0.0, true).unwrap();
        assert_relative_eq!(pid.integral(), 0.9, epsilon = 1e-12);
    }

    #[test]
    fn clamping_stops_integration_in_saturation() {
        let mut cfg = PidConfig::new(2.0, 1.0, 0.0);
        cfg.output_min = -1.0;
        cfg.output_max = 1.0;
        let mut pid = Pid::new(cfg).unwrap();
        assert_eq!(pid.step(1.0, 0.0, 0.0, 0.0).unwrap(), 1.0);
        for k in 1..10 {
            assert_eq!(pid.step(1.0, 0.0, 0.1 * k as f64, 0.0).unwrap(), 1.0);
            assert_eq!(pid.integral(), 0.0);
        }
        // Error reverses: integration resumes at once (no wound-up integral to unwind).
        let u = pid.step(1.0, 1.2, 1.0, 0.0).unwrap();
        assert_relative_eq!(u, 2.0 * -0.2 + 1.0 * -0.2 * 0.1, epsilon = 1e-12);
    }

    #[test]
    fn back_calculation_by_hand() {
        let mut cfg = PidConfig::new(1.0, 1.0, 0.0);
        cfg.output_min = -1.0;
        cfg.output_max = 1.0;
        cfg.anti_windup = AntiWindup::BackCalculation;
        cfg.tracking_time_s = 0.5;
        let mut pid = Pid::new(cfg).unwrap();
        assert_eq!(pid.step(2.0, 0.0, 0.0, 0.0).unwrap(), 1.0);
        assert_eq!(pid.step(2.0, 0.0, 0.1, 0.0).unwrap(), 1.0);
        // I = 0.2 used, then 0.2 + (1 - 2.2) * 0.1 / 0.5 = -0.04.
        assert_relative_eq!(pid.components().i, 0.2, epsilon = 1e-12);
        assert_relative_eq!(pid.integral(), -0.04, epsilon = 1e-12);
        pid.step(2.0, 0.0, 0.2, 0.0).unwrap();
        assert_relative_eq!(pid.integral(), 0.16 + (1.0 - 2.16) * 0.2, epsilon = 1e-12);
    }

    #[test]
    fn rate_limit_and_feedforward() {
        let mut cfg = PidConfig::new(1.0, 0.0, 0.0);
        cfg.rate_limit = 1.0;
        let mut pid = Pid::new(cfg).unwrap();
        assert_relative_eq!(pid.step(0.5, 0.0, 0.0, 0.0).unwrap(), 0.5);
        assert_relative_eq!(pid.step(2.0, 0.0, 0.1, 0.0).unwrap(), 0.6, epsilon = 1e-12);
        assert_relative_eq!(pid.step(2.0, 0.0, 0.2, 0.25).unwrap(), 0.7, epsilon = 1e-12);
        assert_relative_eq!(pid.components().ff, 0.25);
    }

    #[test]
    fn hold_freezes_integral_and_outputs_zero() {
        let mut pid = Pid::new(PidConfig::new(1.0, 1.0, 0.0)).unwrap();
        pid.step(1.0, 0.0, 0.0, 0.0).unwrap();
        pid.step(1.0, 0.0, 0.1, 0.0).unwrap();
        let i = pid.integral();
        pid.hold(0.5, 0.2).unwrap();
        pid.hold(0.5, 0.3).unwrap();
        assert_eq!(pid.integral(), i);
        assert_eq!(pid.last_output(), 0.0);
        // Resumes with dt = 0.1 from the last hold.
        let u = pid.step(1.0, 0.5, 0.4, 0.0).unwrap();
        assert_relative_eq!(u, 0.5 + i + 0.5 * 0.1, epsilon = 1e-12);
    }

    #[test]
    fn bad_input_names_the_argument() {
        let mut cfg = PidConfig::new(1.0, 0.0, 0.0);
        cfg.output_min = 1.0;
        cfg.output_max = -1.0;
        assert!(Pid::new(cfg)
            .unwrap_err()
            .to_string()
            .starts_with("output_min"));
        let cfg = PidConfig::new(1.0, -0.1, 0.0);
        assert!(Pid::new(cfg).unwrap_err().to_string().starts_with("ki"));
        let mut pid = Pid::new(PidConfig::new(1.0, 0.0, 0.0)).unwrap();
        pid.step(0.0, 0.0, 1.0, 0.0).unwrap();
        let err = pid.step(0.0, 0.0, 1.0, 0.0).unwrap_err();
        assert!(err.to_string().starts_with("t_s"), "{err}");
        assert!(pid
            .step(0.0, f64::NAN, 2.0, 0.0)
            .unwrap_err()
            .to_string()
            .starts_with("measurement"));
        assert!(AntiWindup::parse("none").is_err());
    }
}

#[cfg(test)]
mod robustness_tests {
    use super::*;

    #[test]
    fn an_overflowing_step_is_refused_and_changes_nothing() {
        let mut pid = Pid::new(PidConfig::new(1e300, 1.0, 0.0)).unwrap();
        assert_eq!(pid.step(0.0, 0.0, 0.0, 0.0).unwrap(), 0.0);
        let err = pid.step(1e10, 0.0, 1.0, 0.0).unwrap_err();
        assert!(err.to_string().starts_with("measurement: "), "{err}");
        assert_eq!(pid.last_output(), 0.0);
        assert_eq!(pid.integral(), 0.0);
        // The time was not taken either: the same t_s is still accepted.
        assert!(pid.step(0.0, 0.0, 1.0, 0.0).is_ok());
    }
}
