//! The one configuration error of the crate: every `Config::validate` names the field and what it must satisfy.

use core::fmt;

use crate::Real;

/// A configuration value outside its valid range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// The name of the offending field (as spelled in the config struct, the CLI's `--config` file and Python).
    pub field: &'static str,
    /// What the field must satisfy.
    pub requirement: &'static str,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid configuration: `{}` must be {}", self.field, self.requirement)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ConfigError {}

/// `value` is finite and positive.
pub(crate) fn positive<T: Real>(value: T, field: &'static str) -> Result<(), ConfigError> {
    if value.is_finite() && value > T::zero() {
        Ok(())
    } else {
        Err(ConfigError { field, requirement: "finite and > 0" })
    }
}

/// `value`, when given, is finite and positive.
pub(crate) fn optional_positive<T: Real>(value: Option<T>, field: &'static str) -> Result<(), ConfigError> {
    value.map_or(Ok(()), |v| positive(v, field))
}

/// `true`, for `serde(default = …)` on settings that are on unless a file says otherwise.
#[cfg(feature = "serde")]
pub(crate) fn yes() -> bool {
    true
}
