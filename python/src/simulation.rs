//! `Simulation`: a scene's model, state and solver in a thread pool of its own, stepped from
//! Python with the GIL released; positions, velocities and handle targets as NumPy arrays.

use crate::arrays::{array_to_vectors, triangles_to_array, vectors_to_array};
use crate::errors::{to_py, SceneError};
use crate::scene::Scene;
use numpy::PyArray2;
use pericloth::run::simulation::Simulation as Inner;
use pericloth::run::RunOptions;
use pericloth::solver::StepReport;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::RecvTimeoutError;
use std::sync::Arc;
use std::time::Duration;

/// A simulation of a `Scene`, advanced by `step()` (one time step) or `advance(frames)`.
/// Each has its own thread pool of `threads` workers (default: one per core). Arrays read
/// from it (`positions`, `velocities`, `triangles`) are copies.
#[pyclass(module = "pericloth._pericloth")]
pub struct Simulation {
    inner: Inner,
    pool: Arc<rayon::ThreadPool>,
}

fn report_dict<'py>(
    py: Python<'py>,
    r: &StepReport,
    tolerance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("iterations", r.iterations)?;
    d.set_item("linear_iterations", r.linear_iterations)?;
    d.set_item("residual", r.residual)?;
    d.set_item("force_residual", r.force_residual)?;
    d.set_item("mean_force_residual", r.mean_force_residual)?;
    d.set_item("force_tolerance", tolerance)?;
    d.set_item("solved", r.force_residual <= tolerance)?;
    d.set_item("at_cap", r.at_cap)?;
    d.set_item("obstacle_contacts", r.obstacle_contacts)?;
    d.set_item("contact_pairs", r.contact_pairs)?;
    d.set_item("candidate_pairs", r.candidate_pairs)?;
    d.set_item("clamped_vertices", r.clamped_vertices)?;
    d.set_item("strain_limited", r.strain_limited)?;
    d.set_item("strain_unresolved", r.strain_unresolved)?;
    let t = PyDict::new(py);
    t.set_item("global", r.timings.global)?;
    t.set_item("broad_phase", r.timings.broad_phase)?;
    t.set_item("ccd", r.timings.ccd)?;
    t.set_item("local", r.timings.local)?;
    d.set_item("timings", t)?;
    Ok(d)
}

/// A frame's statistics as a dict (the keys of a `stats.jsonl` line).
fn stats_dict<'py>(py: Python<'py>, s: &pericloth::io::FrameStats) -> PyResult<Bound<'py, PyAny>> {
    let line = s
        .to_json_line(std::path::Path::new("stats"))
        .map_err(|e| to_py(e.into()))?;
    py.import("json")?.call_method1("loads", (line,))
}

/// Runs `f` in `pool` with the GIL released, on a scoped thread, while this thread handles
/// Python's signals (they are only handled on the main thread) every 20 ms: a signal sets
/// `stop`, which `f` polls, and its error (`KeyboardInterrupt`) comes back beside `f`'s result.
fn interruptible<T: Send>(
    py: Python<'_>,
    pool: &rayon::ThreadPool,
    stop: &AtomicBool,
    f: impl FnOnce() -> T + Send,
) -> (T, Option<PyErr>) {
    let mut interrupted = None;
    let value = py.detach(|| {
        std::thread::scope(|scope| {
            let (done, finished) = std::sync::mpsc::channel();
            let worker = scope.spawn(move || {
                let value = pool.install(f);
                let _ = done.send(());
                value
            });
            while let Err(RecvTimeoutError::Timeout) = finished.recv_timeout(SIGNAL_POLL) {
                if interrupted.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        interrupted = Some(e);
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            }
            worker.join().expect("the simulation thread does not panic")
        })
    });
    (value, interrupted)
}

/// How often a long call checks for Ctrl-C.
const SIGNAL_POLL: Duration = Duration::from_millis(20);

/// Whether `sys.stderr` is a terminal.
fn is_terminal(py: Python<'_>) -> bool {
    py.import("sys")
        .and_then(|sys| sys.getattr("stderr"))
        .and_then(|e| e.call_method0("isatty"))
        .and_then(|t| t.is_truthy())
        .unwrap_or(false)
}

/// `run`'s default progress on `sys.stderr`: one line rewritten per frame on a terminal,
/// otherwise (logs) a line at every tenth of the run and at its end.
fn print_progress(py: Python<'_>, frame: usize, total: usize) -> PyResult<()> {
    let line = if is_terminal(py) {
        format!("\rpericloth: frame {frame}/{total}")
    } else if frame == total || frame % total.div_ceil(10).max(1) == 0 {
        format!("pericloth: frame {frame}/{total}\n")
    } else {
        return Ok(());
    };
    py.import("sys")?
        .getattr("stderr")?
        .call_method1("write", (line,))
        .map(|_| ())
}

impl Simulation {
    /// Runs `f` on this simulation in its pool with the GIL released.
    fn detached<T: Send>(&mut self, py: Python<'_>, f: impl FnOnce(&mut Inner) -> T + Send) -> T {
        let (pool, inner) = (&self.pool, &mut self.inner);
        py.detach(|| pool.install(|| f(inner)))
    }
}

#[pymethods]
impl Simulation {
    /// A simulation of `scene` at its start, in a pool of `threads` workers (default: one per
    /// core). Raises `SceneError` where its meshes intersect (as `pericloth run` does).
    #[new]
    #[pyo3(signature = (scene, threads = None))]
    fn new(py: Python<'_>, scene: &Scene, threads: Option<usize>) -> PyResult<Self> {
        if threads == Some(0) {
            return Err(PyValueError::new_err("threads must be at least 1"));
        }
        let pool = Arc::new(pericloth::run::thread_pool(threads).map_err(SceneError::new_err)?);
        let loaded = scene.loaded.clone();
        let inner = py
            .detach(|| pool.install(|| Inner::new(loaded)))
            .map_err(to_py)?;
        Ok(Simulation { inner, pool })
    }

    /// Advances one time step; returns its report (as `last_report`).
    fn step<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.detached(py, |s| s.step().map(|_| ())).map_err(to_py)?;
        self.last_report(py).map(|r| r.expect("a step was taken"))
    }

    /// Advances `frames` output frames (`steps_per_frame` steps each), all in one call into
    /// the pool. Ctrl-C stops it between two steps with `KeyboardInterrupt` (the steps taken
    /// are kept).
    #[pyo3(signature = (frames = 1))]
    fn advance(&mut self, py: Python<'_>, frames: usize) -> PyResult<()> {
        let stop = AtomicBool::new(false);
        let (pool, inner) = (&self.pool, &mut self.inner);
        let (result, interrupted) = interruptible(py, pool, &stop, || inner.advance(frames, &stop));
        result.map_err(to_py)?;
        interrupted.map_or(Ok(()), Err)
    }

    /// Writes the scene's run into `out_dir` exactly as `pericloth run SCENE --out OUT_DIR
    /// [--frames N] [--certify]` does (same files, bit for bit but for timings), then holds
    /// its last frame's state. Only from the scene's start (a new simulation). `progress`:
    /// True (the default, also None) prints the frame count to stderr, False nothing, and a
    /// callable `progress(stats: dict, frames: int)` is called after every frame. Ctrl-C stops
    /// the run after the frame being computed (its outputs stay complete and resumable) and
    /// raises `KeyboardInterrupt`.
    /// Returns `{"frames", "interrupted", "wall_seconds", "vertices", "out_dir", "warnings"}`.
    #[pyo3(signature = (out_dir, frames = None, certify = false, progress = None))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        out_dir: PathBuf,
        frames: Option<usize>,
        certify: bool,
        progress: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let options = RunOptions {
            out_dir,
            frames,
            certify,
            ..Default::default()
        };
        let callback: Option<Py<PyAny>> = progress
            .as_ref()
            .filter(|p| p.is_callable())
            .map(|p| p.clone().unbind());
        // not given (None) is the default, True
        let print = match &progress {
            Some(p) if !p.is_callable() => p.is_truthy()?,
            Some(_) => false,
            None => true,
        };
        let stop = AtomicBool::new(false);
        let callback_error: std::sync::Mutex<Option<PyErr>> = Default::default();
        let (pool, inner) = (&self.pool, &mut self.inner);
        let mut on_frame = |stats: &pericloth::io::FrameStats, total: usize| {
            if callback.is_none() && !print {
                return;
            }
            Python::attach(|py| {
                let result = if let Some(cb) = &callback {
                    stats_dict(py, stats).and_then(|d| cb.call1(py, (d, total)).map(|_| ()))
                } else {
                    print_progress(py, stats.frame, total)
                };
                if let Err(e) = result {
                    *callback_error.lock().unwrap() = Some(e);
                    stop.store(true, Ordering::Relaxed);
                }
            });
        };
        let (result, interrupted) = interruptible(py, pool, &stop, || {
            inner.run(&options, &stop, &mut on_frame)
        });
        if print && is_terminal(py) {
            let sys = py.import("sys")?;
            sys.getattr("stderr")?.call_method1("write", ("\n",))?;
        }
        let summary = result.map_err(to_py)?;
        if let Some(e) = callback_error.into_inner().unwrap() {
            return Err(e);
        }
        if let Some(e) = interrupted {
            return Err(e);
        }
        let d = PyDict::new(py);
        d.set_item("frames", summary.frames)?;
        d.set_item("interrupted", summary.interrupted)?;
        d.set_item("wall_seconds", summary.wall_seconds)?;
        d.set_item("vertices", summary.vertices)?;
        d.set_item("out_dir", summary.out_dir.display().to_string())?;
        d.set_item("warnings", summary.warnings)?;
        Ok(d)
    }

    /// Simulated time [s].
    #[getter]
    fn time(&self) -> f64 {
        self.inner.state().time
    }

    /// Time steps taken.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }

    /// Time steps per output frame.
    #[getter]
    fn steps_per_frame(&self) -> usize {
        self.inner.steps_per_frame()
    }

    /// The time step h [s] (the scene's, shortened so that frames fall on whole steps).
    #[getter]
    fn time_step(&self) -> f64 {
        self.inner.scene().scene.solver_params().time_step
    }

    /// Worker threads of its pool.
    #[getter]
    fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Vertices (all membranes).
    #[getter]
    fn vertex_count(&self) -> usize {
        self.inner.model().vertex_count()
    }

    /// The scene it simulates.
    #[getter]
    fn scene(&self) -> Scene {
        Scene {
            loaded: self.inner.scene().clone(),
        }
    }

    /// Positions `(n, 3)` float64 [m] (a copy).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vectors_to_array(py, &self.inner.state().positions)
    }

    /// Velocities `(n, 3)` float64 [m/s] (a copy).
    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vectors_to_array(py, &self.inner.state().velocities)
    }

    /// Rest positions `(n, 3)` float64 [m] (a copy).
    #[getter]
    fn rest_positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vectors_to_array(py, &self.inner.model().rest_positions)
    }

    /// Lumped masses `(n,)` float64 [kg] (a copy).
    #[getter]
    fn masses<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.model().masses)
    }

    /// Triangles `(m, 3)` int64, indices into `positions` (a copy).
    #[getter]
    fn triangles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        triangles_to_array(py, self.inner.triangles())
    }

    /// Each membrane of the model (a layer of a `[[membrane]]` entry of the scene), as a dict
    /// `{"membrane": entry, "layer": k, "vertices": slice, "triangles": slice}`:
    /// `sim.positions[m["vertices"]]` are its positions.
    #[getter]
    fn membranes<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let slice = |r: &std::ops::Range<usize>| {
            pyo3::types::PySlice::new(py, r.start as isize, r.end as isize, 1)
        };
        self.inner
            .membranes()
            .iter()
            .map(|m| {
                let d = PyDict::new(py);
                d.set_item("membrane", m.spec)?;
                d.set_item("layer", m.layer)?;
                d.set_item("vertices", slice(&m.vertices))?;
                d.set_item("triangles", slice(&m.triangles))?;
                Ok(d)
            })
            .collect()
    }

    /// Replaces every position (`(n, 3)` float64, finite; velocities are kept). The membranes
    /// are checked for intersections as at the start (`SceneError` naming the first pair;
    /// nothing changes then) and the certified contact state is reset. Handle vertices go
    /// back to their prescribed positions at the next step.
    fn set_positions(&mut self, py: Python<'_>, positions: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = self.inner.model().vertex_count();
        let p = array_to_vectors(positions, "positions", n)?;
        self.detached(py, |s| s.set_positions(p)).map_err(to_py)
    }

    /// Replaces every velocity (`(n, 3)` float64, finite).
    fn set_velocities(&mut self, velocities: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = self.inner.model().vertex_count();
        let v = array_to_vectors(velocities, "velocities", n)?;
        self.inner.set_velocities(v).map_err(to_py)
    }

    /// Handles (pins and scripted handles of the scene's membranes, in scene order).
    #[getter]
    fn handle_count(&self) -> usize {
        self.inner.handle_count()
    }

    /// The vertex indices of handle `h` (int64), in the order `set_handle_target` takes.
    fn handle_vertices<'py>(
        &self,
        py: Python<'py>,
        h: usize,
    ) -> PyResult<Bound<'py, numpy::PyArray1<i64>>> {
        let v: Vec<i64> = self
            .inner
            .handle_vertices(h)
            .map_err(to_py)?
            .iter()
            .map(|&v| i64::from(v))
            .collect();
        Ok(numpy::PyArray1::from_vec(py, v))
    }

    /// Where the vertices of handle `h` go (`(k, 3)` float64, one row per
    /// `handle_vertices(h)`), from the next step on, replacing the handle's scripted motion.
    /// The next step moves them there along the same swept, CCD-certified path as a scripted
    /// handle; move a handle in small steps, as a scripted one moves.
    fn set_handle_target(&mut self, h: usize, targets: &Bound<'_, PyAny>) -> PyResult<()> {
        let k = self.inner.handle_vertices(h).map_err(to_py)?.len();
        let t = array_to_vectors(targets, &format!("targets of handle {h}"), k)?;
        self.inner.set_handle_target(h, t).map_err(to_py)
    }

    /// Gives handle `h` its scripted motion back from the next step on (a handle moved
    /// elsewhere returns to its scripted position within that step).
    fn clear_handle_target(&mut self, h: usize) -> PyResult<()> {
        self.inner.clear_handle_target(h).map_err(to_py)
    }

    /// The last step's report as a dict (None before the first step): iterations, residuals
    /// (`force_residual` relative to the vertex weight, `solved`), contacts, timings [s].
    #[getter]
    fn last_report<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.inner
            .last_report()
            .map(|r| report_dict(py, r, self.inner.force_tolerance()))
            .transpose()
    }

    /// The current state's statistics as `stats.jsonl` has them (energies [J], largest
    /// stretch, lowest height); `frame` and `wall_ms` are 0.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        stats_dict(py, &self.inner.frame_stats())
    }

    /// Warnings of the initial check and of `set_positions`.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.inner.warnings().to_vec()
    }

    fn __repr__(&self) -> String {
        format!(
            "Simulation({:?}, {} vertices, t = {} s, {} steps, {} threads)",
            self.inner.scene().scene.name,
            self.inner.model().vertex_count(),
            self.inner.state().time,
            self.inner.steps(),
            self.pool.current_num_threads()
        )
    }
}
