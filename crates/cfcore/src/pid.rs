//! PID controller with setpoint weighting, filtered derivative, anti-windup.
