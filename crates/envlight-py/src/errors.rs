//! envlight's errors as Python exceptions, carrying the library's messages (which name the file).
//! Missing files and refused overwrites map onto Python's own `FileNotFoundError` /
//! `FileExistsError` so `except` clauses read naturally; everything else is `EnvlightError`.

use pyo3::create_exception;
use pyo3::exceptions::{
    PyException, PyFileExistsError, PyFileNotFoundError, PyTypeError, PyValueError,
};
use pyo3::PyErr;

create_exception!(
    _envlight,
    EnvlightError,
    PyException,
    "An envlight operation failed (unreadable or corrupt file, unsupported input, failed capture…); the message names the file and the problem."
);

/// An envlight-core error.
pub fn core_err(e: envlight_core::error::Error) -> PyErr {
    use envlight_core::error::Error;
    match &e {
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        Error::Exists { .. } => PyFileExistsError::new_err(e.to_string()),
        _ => EnvlightError::new_err(e.to_string()),
    }
}

/// Any other library error, by its message.
pub fn lib_err(e: impl std::fmt::Display) -> PyErr {
    EnvlightError::new_err(e.to_string())
}

/// A bad argument value (shape, range, non-finite numbers).
pub fn value(msg: &str) -> PyErr {
    PyValueError::new_err(msg.to_string())
}

/// A bad argument type (dtype, not an array).
pub fn type_err(msg: &str) -> PyErr {
    PyTypeError::new_err(msg.to_string())
}

/// Should not happen (a shape we built ourselves); reported rather than panicking.
pub fn internal(e: impl std::fmt::Display) -> PyErr {
    EnvlightError::new_err(format!("internal error: {e}"))
}
