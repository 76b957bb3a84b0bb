//! `pericloth._pericloth`: the native part of the Python package (pyo3, abi3). Scenes
//! ([`scene::Scene`]), simulations ([`simulation::Simulation`]), run directories
//! (`check`, `read_checkpoint`); NumPy arrays in and out ([`arrays`]). The Python side
//! (`pericloth/__init__.py`) re-exports these and adds the sweeps.

mod arrays;
mod errors;
mod scene;
mod simulation;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// Per frame file of a run directory (or the files given): the intersecting non-adjacent
/// triangle pairs (exact test) and the smallest non-adjacent distance, as `pericloth check`
/// prints them. Returns a list of dicts `{"path", "intersections", "min_distance"}`.
#[pyfunction]
fn check(py: Python<'_>, path: PathBuf) -> PyResult<Vec<Py<PyDict>>> {
    let files = pericloth::run::check::frame_files(&[path]).map_err(errors::message)?;
    let mut out = Vec::with_capacity(files.len());
    for file in files {
        let c = py
            .detach(|| pericloth::run::check::check_frame(&file))
            .map_err(errors::message)?;
        let d = PyDict::new(py);
        d.set_item("path", c.path.display().to_string())?;
        d.set_item("intersections", c.intersections)?;
        d.set_item("min_distance", c.min_distance)?;
        out.push(d.unbind());
        py.check_signals()?;
    }
    Ok(out)
}

/// The state a run directory's `checkpoint.bin` holds (its last written frame): `frame`,
/// `time`, `positions` and `velocities` as `(n, 3)` float64 arrays (the exact values, unlike
/// the float32 frame files).
#[pyfunction]
fn read_checkpoint(py: Python<'_>, run_dir: PathBuf) -> PyResult<Py<PyDict>> {
    let ck = pericloth::run::checkpoint::read(&run_dir).map_err(errors::to_py)?;
    let d = PyDict::new(py);
    d.set_item("frame", ck.frame)?;
    d.set_item("time", ck.time)?;
    d.set_item("positions", arrays::vectors_to_array(py, &ck.positions))?;
    d.set_item("velocities", arrays::vectors_to_array(py, &ck.velocities))?;
    Ok(d.unbind())
}

/// The names of the built-in scenes.
#[pyfunction]
fn builtin_scenes() -> Vec<String> {
    pericloth::scene::builtin::names()
        .iter()
        .map(|s| s.to_string())
        .collect()
}

#[pymodule]
fn _pericloth(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", pericloth::run::VERSION)?;
    m.add("GIT_COMMIT", pericloth::run::GIT_COMMIT)?;
    m.add_class::<scene::Scene>()?;
    m.add_class::<simulation::Simulation>()?;
    m.add_function(wrap_pyfunction!(check, m)?)?;
    m.add_function(wrap_pyfunction!(read_checkpoint, m)?)?;
    m.add_function(wrap_pyfunction!(builtin_scenes, m)?)?;
    errors::register(m)?;
    Ok(())
}
