//! `pacer.PacerError` and the capture of the library's `tracing` warnings, so they reach
//! Python's `warnings` instead of a log nobody reads in a notebook.

use std::io::Write;
use std::sync::{Arc, Mutex};

use pyo3::exceptions::{PyUserWarning, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    pacer,
    PacerError,
    PyValueError,
    "An error pacer reports: bad input (an array's dtype, shape or values, a file, a context \
     that does not fit the model) or a failed operation. The message is the CLI's, prefixed \
     with the argument it is about."
);

/// A `PacerError` of `message`.
pub fn err(message: impl Into<String>) -> PyErr {
    PacerError::new_err(message.into())
}

/// A `PacerError` about argument `arg`: `"arg: problem"`.
pub fn arg_err(arg: &str, problem: impl std::fmt::Display) -> PyErr {
    PacerError::new_err(format!("{arg}: {problem}"))
}

/// The lines a scoped subscriber wrote.
#[derive(Clone, Default)]
struct Lines(Arc<Mutex<Vec<u8>>>);

impl Write for Lines {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let Ok(mut v) = self.0.lock() {
            v.extend_from_slice(buf);
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Runs `f` with the library's warnings on this thread collected, and returns them (one
/// message a line) with its result. Only the calling thread's events are seen: the warnings
/// that matter (the BEV size rule, camera coverage) are raised before any worker pool runs.
pub fn collect_warnings<T>(f: impl FnOnce() -> T) -> (T, Vec<String>) {
    let lines = Lines::default();
    let writer = lines.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::WARN)
        .without_time()
        .with_level(false)
        .with_target(false)
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .finish();
    let out = tracing::subscriber::with_default(subscriber, f);
    let text = lines
        .0
        .lock()
        .map(|v| String::from_utf8_lossy(&v).into_owned())
        .unwrap_or_default();
    let warnings = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect();
    (out, warnings)
}

/// Issues each of `warnings` as a Python `UserWarning`, `prefix: message`.
pub fn warn_all(py: Python<'_>, prefix: &str, warnings: &[String]) -> PyResult<()> {
    let category = py.get_type::<PyUserWarning>();
    for w in warnings {
        let msg = std::ffi::CString::new(format!("{prefix}: {w}"))
            .unwrap_or_else(|_| c"pacer warning".to_owned());
        PyErr::warn(py, category.as_any(), &msg, 1)?;
    }
    Ok(())
}
