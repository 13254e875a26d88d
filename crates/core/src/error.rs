//! The error of a configuration value no run can use.

/// A configuration value no run can use, named by its field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("bad {name} `{value}`: {reason}")]
pub struct ConfigError {
    /// The setting, in words (e.g. "clip percentile").
    pub name: &'static str,
    /// The value given.
    pub value: String,
    /// What a valid value is.
    pub reason: String,
}

impl ConfigError {
    /// `Err` naming `name`, `value` and `reason`.
    pub fn bad<T>(name: &'static str, value: impl ToString, reason: &str) -> Result<T, Self> {
        Err(Self {
            name,
            value: value.to_string(),
            reason: reason.to_string(),
        })
    }
}
