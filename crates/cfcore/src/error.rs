//! Errors of the core. Every variant names the argument at fault and quotes the bad value,
//! so the message that reaches Python says what to fix.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// An argument has the wrong shape, is not finite, or is out of its range.
    #[error("{name}: {reason}")]
    InvalidArgument { name: &'static str, reason: String },
    /// The input is geometrically degenerate (collinear points, zero-area quad, ...).
    #[error("{name}: degenerate input: {reason}")]
    Degenerate { name: &'static str, reason: String },
    /// A matrix that must be inverted is singular or not positive definite.
    #[error("{name}: singular matrix: {reason}")]
    Singular { name: &'static str, reason: String },
}

pub type CoreResult<T> = Result<T, CoreError>;

impl CoreError {
    /// The same error blamed on another argument (a caller's, for an error of a step it
    /// drives, e.g. a filter prediction whose dt comes from the caller's times).
    pub fn renamed(self, to: &'static str) -> Self {
        match self {
            Self::InvalidArgument { reason, name } => Self::InvalidArgument {
                name: to,
                reason: format!("{name}: {reason}"),
            },
            Self::Degenerate { reason, name } => Self::Degenerate {
                name: to,
                reason: format!("{name}: {reason}"),
            },
            Self::Singular { reason, name } => Self::Singular {
                name: to,
                reason: format!("{name}: {reason}"),
            },
        }
    }
    /// The argument at fault.
    pub fn name(&self) -> &'static str {
        match self {
            Self::InvalidArgument { name, .. }
            | Self::Degenerate { name, .. }
            | Self::Singular { name, .. } => name,
        }
    }
    /// The same error under another name for the same setting (the caller's name for it).
    pub fn with_name(self, to: &'static str) -> Self {
        match self {
            Self::InvalidArgument { reason, .. } => Self::InvalidArgument { name: to, reason },
            Self::Degenerate { reason, .. } => Self::Degenerate { name: to, reason },
            Self::Singular { reason, .. } => Self::Singular { name: to, reason },
        }
    }
    pub fn invalid(name: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidArgument {
            name,
            reason: reason.into(),
        }
    }
    pub fn degenerate(name: &'static str, reason: impl Into<String>) -> Self {
        Self::Degenerate {
            name,
            reason: reason.into(),
        }
    }
    pub fn singular(name: &'static str, reason: impl Into<String>) -> Self {
        Self::Singular {
            name,
            reason: reason.into(),
        }
    }
}

/// Checks that every value is finite; `name` is the argument reported on failure.
pub fn ensure_finite(name: &'static str, values: &[f64]) -> CoreResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(CoreError::invalid(
            name,
            format!("must be finite, element {i} is {}", values[i]),
        )),
        None => Ok(()),
    }
}

/// Checks `value > 0` and finite.
pub fn ensure_positive(name: &'static str, value: f64) -> CoreResult<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(CoreError::invalid(
            name,
            format!("must be positive and finite, got {value}"),
        ))
    }
}

/// Checks that a computed result is finite: finite inputs can still overflow, and the core
/// refuses to hand on inf or NaN (`name` is the argument that drove it there).
pub fn ensure_finite_result(name: &'static str, what: &str, values: &[f64]) -> CoreResult<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(CoreError::invalid(
            name,
            format!("the {what} overflows the float64 range (inputs too extreme)"),
        ))
    }
}
