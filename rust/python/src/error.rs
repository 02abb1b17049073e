//! The one place where core errors become Python exceptions.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::PyErr;

use coopsearch_core::CoreError;

/// Bad input (config, actions, serialised state) is a `ValueError`; a call in
/// the wrong state (step before reset, after the end) is a `RuntimeError`.
pub fn to_py(err: CoreError) -> PyErr {
    match err {
        CoreError::State(_) => PyRuntimeError::new_err(err.to_string()),
        _ => PyValueError::new_err(err.to_string()),
    }
}
