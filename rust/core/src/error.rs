//! Errors of the core. Every failure is a value, never a panic, so that the
//! Python binding can turn it into an exception that names the problem.

use thiserror::Error;

/// Anything the core refuses to do.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoreError {
    /// A config field has a value outside its allowed range.
    #[error("invalid config field `{field}`: got {value}, allowed {allowed}")]
    InvalidConfig {
        field: String,
        value: String,
        allowed: String,
    },
    /// The config text is not a valid config (syntax, unknown field, wrong type).
    #[error("invalid config: {0}")]
    ConfigParse(String),
    /// An action or control array is malformed.
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// A call made in the wrong state (step before reset, after the end, ...).
    #[error("{0}")]
    State(String),
    /// Serialised state that cannot be read back.
    #[error("corrupt serialised state: {0}")]
    Serialization(String),
    /// A learned policy's weights, or the observations given to it, that the
    /// core cannot use (the message names the layer or entry and the rule).
    #[error("{0}")]
    Policy(String),
    /// More memory asked for than the machine has (a vector env's `num_envs`).
    #[error("{0}")]
    OutOfMemory(String),
}

impl CoreError {
    pub(crate) fn config(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        CoreError::InvalidConfig {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, CoreError>;
