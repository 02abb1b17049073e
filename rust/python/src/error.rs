//! The one place where core errors become Python exceptions.

use numpy::BorrowError;
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

use coopsearch_core::CoreError;

/// Bad input (config, actions, serialised state) is a `ValueError`; a call in
/// the wrong state (step before reset, after the end) is a `RuntimeError`;
/// asking for more memory than there is, a `MemoryError`.
pub fn to_py(err: CoreError) -> PyErr {
    match err {
        CoreError::State(_) => PyRuntimeError::new_err(err.to_string()),
        CoreError::OutOfMemory(_) => PyMemoryError::new_err(err.to_string()),
        _ => PyValueError::new_err(err.to_string()),
    }
}

/// A numpy array argument `name` that cannot be borrowed: read-only where the
/// call writes, or being written by a call on another thread (rust-numpy's
/// borrow checker refuses it; unwrapping the borrow would panic instead).
pub fn borrow_refused(name: &str, err: BorrowError) -> PyErr {
    match err {
        BorrowError::NotWriteable => PyValueError::new_err(format!(
            "{name}: the array is read-only; pass a writable array (this call writes into it)"
        )),
        _ => PyValueError::new_err(format!(
            "{name}: the array is in use by a call on another thread; pass an array that no \
             running call reads or writes"
        )),
    }
}
