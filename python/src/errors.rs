//! pericloth's errors as Python exceptions carrying the CLI's message: `PericlothError`, and
//! its subclasses by kind (`SceneError`, `MeshError`, `OutputError`, `DivergedError`).

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    pericloth,
    PericlothError,
    PyException,
    "An error of pericloth; the message is the one `pericloth` prints."
);
create_exception!(
    pericloth,
    SceneError,
    PericlothError,
    "A bad scene, override, model or argument (names the key, element or value)."
);
create_exception!(
    pericloth,
    MeshError,
    PericlothError,
    "A mesh file that cannot be read or is invalid (names the file and line or element)."
);
create_exception!(
    pericloth,
    OutputError,
    PericlothError,
    "Outputs that cannot be written or read back (names the file)."
);
create_exception!(
    pericloth,
    DivergedError,
    PericlothError,
    "The simulation blew up (names the step or frame and the vertex)."
);

/// The Python exception for a pericloth error.
pub fn to_py(e: pericloth::Error) -> PyErr {
    use pericloth::Error;
    let message = e.to_string();
    match e {
        Error::Scene(_) | Error::Model(_) => SceneError::new_err(message),
        Error::Mesh(_) => MeshError::new_err(message),
        Error::Output(_) => OutputError::new_err(message),
        Error::Diverged(_) => DivergedError::new_err(message),
    }
}

/// A `PericlothError` with a plain message (the CLI's for the same failure).
pub fn message(m: String) -> PyErr {
    PericlothError::new_err(m)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PericlothError", py.get_type::<PericlothError>())?;
    m.add("SceneError", py.get_type::<SceneError>())?;
    m.add("MeshError", py.get_type::<MeshError>())?;
    m.add("OutputError", py.get_type::<OutputError>())?;
    m.add("DivergedError", py.get_type::<DivergedError>())?;
    Ok(())
}
