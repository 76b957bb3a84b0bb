//! `Scene`: a resolved scene (built-in, file or TOML text, with a quality preset and
//! overrides), as `pericloth run` resolves it.

use crate::errors::{to_py, SceneError};
use pericloth::scene::{self, LoadedScene};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;
use toml::Value;

/// A scene ready to simulate: presets and overrides applied, checked. Built with
/// `Scene.builtin`, `Scene.from_file` or `Scene.from_toml`; `to_toml()` is the resolved scene
/// a run writes as `scene.toml`.
#[pyclass(module = "pericloth._pericloth", frozen)]
#[derive(Clone)]
pub struct Scene {
    pub loaded: LoadedScene,
}

/// A Python value as a TOML value (bool, int, float, str, list/tuple, dict), or an error that
/// names the override key.
fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Value> {
    let bad = |what: String| SceneError::new_err(format!("override `{key}`: {what}"));
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| bad(format!("{v} does not fit in a 64-bit integer")))?;
        return Ok(Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        let x: f64 = v.extract()?;
        if !x.is_finite() {
            return Err(bad(format!("{x} is not a finite number")));
        }
        return Ok(Value::Float(x));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()?
            .map(|item| to_toml(key, &item?))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(Value::Array(items));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, item) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| bad("table keys must be strings".into()))?;
            t.insert(k, to_toml(key, &item)?);
        }
        return Ok(Value::Table(t));
    }
    // NumPy scalars and other numbers: through float() / int()
    if let Ok(x) = v.extract::<f64>() {
        if x.is_finite() {
            return Ok(Value::Float(x));
        }
    }
    Err(bad(format!(
        "cannot use a {} as a scene value (bool, int, float, str, list or dict)",
        v.get_type().name()?
    )))
}

/// `quality` and `overrides` as the assignments of `scene::resolve_assignments`.
fn assignments(
    quality: Option<&str>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<(String, Value)>> {
    let mut out = Vec::new();
    if let Some(q) = quality {
        out.push(("quality".to_string(), Value::String(q.into())));
    }
    if let Some(d) = overrides {
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| {
                SceneError::new_err(format!("override keys must be dotted strings, got {k}"))
            })?;
            out.push((key.clone(), to_toml(&key, &v)?));
        }
    }
    Ok(out)
}

fn resolve(
    value: Value,
    source: &str,
    quality: Option<&str>,
    overrides: Option<&Bound<'_, PyDict>>,
    base_dir: PathBuf,
) -> PyResult<Scene> {
    let a = assignments(quality, overrides)?;
    // absolute, so that a scene sent to another process (a sweep's workers) finds its meshes
    // (a file in the working directory has the empty path as its parent)
    let base_dir = if base_dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        base_dir
    };
    let base_dir = std::path::absolute(&base_dir).unwrap_or(base_dir);
    let loaded = scene::resolve_assignments(value, source, a, base_dir).map_err(to_py)?;
    Ok(Scene { loaded })
}

#[pymethods]
impl Scene {
    /// A built-in scene (`pericloth scenes`) at a quality preset (`ci`, `default`, `paper`,
    /// or one of the scene's own), with overrides `{"dotted.key": value}` as `--set`.
    #[staticmethod]
    #[pyo3(signature = (name, quality = None, overrides = None))]
    fn builtin(
        name: &str,
        quality: Option<&str>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let Some(loaded) = scene::load_builtin_value(name) else {
            return Err(SceneError::new_err(format!(
                "`{name}` is not a built-in scene ({})",
                scene::builtin::names().join(", ")
            )));
        };
        let (value, source, base) = loaded.map_err(to_py)?;
        resolve(value, &source, quality, overrides, base)
    }

    /// A scene file (TOML; relative mesh paths start from its directory).
    #[staticmethod]
    #[pyo3(signature = (path, quality = None, overrides = None))]
    fn from_file(
        path: PathBuf,
        quality: Option<&str>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        if !path.is_file() {
            return Err(SceneError::new_err(format!(
                "{}: no such scene file",
                path.display()
            )));
        }
        let (value, source, base) = scene::load_file_value(&path).map_err(to_py)?;
        resolve(value, &source, quality, overrides, base)
    }

    /// A scene from TOML text; relative mesh paths start from `base_dir` (default: the
    /// working directory).
    #[staticmethod]
    #[pyo3(signature = (text, quality = None, overrides = None, base_dir = None))]
    fn from_toml(
        text: &str,
        quality: Option<&str>,
        overrides: Option<&Bound<'_, PyDict>>,
        base_dir: Option<PathBuf>,
    ) -> PyResult<Self> {
        let source = "scene text";
        let value = scene::parse_text(text, source).map_err(to_py)?;
        resolve(
            value,
            source,
            quality,
            overrides,
            base_dir.unwrap_or_else(|| PathBuf::from(".")),
        )
    }

    /// This scene with more overrides applied (on the resolved scene: presets are already in).
    #[pyo3(signature = (overrides))]
    fn with_overrides(&self, overrides: &Bound<'_, PyDict>) -> PyResult<Self> {
        let value = scene::parse_text(&self.loaded.resolved, &self.loaded.source).map_err(to_py)?;
        resolve(
            value,
            &self.loaded.source,
            None,
            Some(overrides),
            self.loaded.base_dir.clone(),
        )
    }

    /// The resolved scene as TOML (what a run writes as `scene.toml`, less `[provenance]`).
    fn to_toml(&self) -> String {
        self.loaded.resolved.clone()
    }

    /// The scene's `name`.
    #[getter]
    fn name(&self) -> String {
        self.loaded.scene.name.clone()
    }

    /// Where it came from (`built-in scene `NAME``, a file path or `scene text`).
    #[getter]
    fn source(&self) -> String {
        self.loaded.source.clone()
    }

    /// The directory relative mesh paths start from (absolute).
    #[getter]
    fn base_dir(&self) -> PathBuf {
        self.loaded.base_dir.clone()
    }

    /// `output.frames`.
    #[getter]
    fn frames(&self) -> usize {
        self.loaded.scene.output.frames
    }

    /// `solver.time_step` [s].
    #[getter]
    fn time_step(&self) -> f64 {
        self.loaded.scene.solver_params().time_step
    }

    /// `solver.method`.
    #[getter]
    fn method(&self) -> String {
        self.loaded.scene.solver.method.name().to_string()
    }

    /// Pickling (Ray and process pools send scenes to workers): the resolved TOML.
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (String, String, PathBuf))> {
        let this = slf.get();
        let rebuild = slf.get_type().getattr("_from_resolved")?;
        Ok((
            rebuild,
            (
                this.loaded.resolved.clone(),
                this.loaded.source.clone(),
                this.loaded.base_dir.clone(),
            ),
        ))
    }

    #[staticmethod]
    fn _from_resolved(resolved: &str, source: &str, base_dir: PathBuf) -> PyResult<Self> {
        let value = scene::parse_text(resolved, source).map_err(to_py)?;
        resolve(value, source, None, None, base_dir)
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene({:?} from {}, {} frames, h = {} s, {})",
            self.loaded.scene.name,
            self.loaded.source,
            self.loaded.scene.output.frames,
            self.loaded.scene.solver.time_step,
            self.loaded.scene.solver.method.name()
        )
    }
}
