//! Scenes: the TOML format of `docs/scenes.md`, the built-in scenes, `--set` overrides and
//! quality presets, and the construction of a [`Model`] and initial [`State`] from them.

pub mod builtin;
pub mod overrides;
mod spec;

pub use spec::{
    Camera, HandleSpec, MembraneSpec, MeshSource, ObstacleSpec, OutputParams, Region, Scene,
    Transform,
};

use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::mesh::{self, generators, TriMesh};
use crate::model::{Model, ModelBuilder, State};
use std::path::{Path, PathBuf};
use toml::Value;

/// The quality presets every built-in scene defines.
pub const QUALITIES: [&str; 3] = ["ci", "default", "paper"];

/// A scene ready to build: the typed description, its resolved TOML (written next to the
/// output, enough to re-run exactly) and the directory relative mesh paths start from.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    /// The typed scene.
    pub scene: Scene,
    /// The resolved TOML (presets and overrides applied, the `presets` table removed).
    pub resolved: String,
    /// Where relative mesh file paths are looked up.
    pub base_dir: PathBuf,
}

/// Loads a built-in scene by name, or a scene file by path, and applies `overrides`
/// (`key=value`). The key `quality` picks a preset (`ci`, `default`, `paper`).
pub fn load(name_or_path: &str, overrides: &[String]) -> Result<LoadedScene> {
    let (text, source, base_dir) = if let Some(text) = builtin::get(name_or_path) {
        (
            text.to_string(),
            format!("built-in scene `{name_or_path}`"),
            PathBuf::from("."),
        )
    } else {
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(Error::Scene(format!(
                "`{name_or_path}` is neither a built-in scene ({}) nor a scene file",
                builtin::names().join(", ")
            )));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Scene(format!("{}: {e}", path.display())))?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        (text, path.display().to_string(), base)
    };
    let scene_value: Value = Value::Table(
        text.parse::<toml::Table>()
            .map_err(|e| Error::Scene(format!("{source}: {e}")))?,
    );
    resolve(scene_value, &source, overrides, base_dir)
}

/// Applies the quality preset and the overrides to a parsed scene and checks it.
pub fn resolve(
    mut value: Value,
    source: &str,
    overrides: &[String],
    base_dir: PathBuf,
) -> Result<LoadedScene> {
    let mut assignments = Vec::new();
    for o in overrides {
        assignments.push(overrides::parse_assignment(o).map_err(Error::Scene)?);
    }
    // the quality preset first, so that explicit overrides win over it
    let requested = assignments
        .iter()
        .rev()
        .find(|(k, _)| k == "quality")
        .and_then(|(_, v)| v.as_str().map(str::to_string));
    let presets = value.as_table_mut().and_then(|t| t.remove("presets"));
    // A resolved scene has no presets left: its `quality` only records what was applied.
    let quality = match (&requested, &presets) {
        (Some(q), _) => Some(q.clone()),
        (None, Some(_)) => value
            .get("quality")
            .and_then(|v| v.as_str())
            .map(str::to_string),
        (None, None) => None,
    };
    if let Some(q) = &quality {
        let known: Vec<String> = presets
            .as_ref()
            .and_then(|p| p.as_table())
            .map(|t| t.keys().cloned().collect())
            .unwrap_or_default();
        match presets.as_ref().and_then(|p| p.get(q.as_str())) {
            Some(Value::Table(preset)) => {
                for (k, v) in preset {
                    overrides::set_path(&mut value, k, v.clone())
                        .map_err(|e| Error::Scene(format!("{source}: preset `{q}`: {e}")))?;
                }
            }
            Some(_) => {
                return Err(Error::Scene(format!(
                    "{source}: preset `{q}` is not a table"
                )));
            }
            None => {
                return Err(Error::Scene(format!(
                    "{source}: unknown quality `{q}` (this scene has: {})",
                    if known.is_empty() {
                        "none".to_string()
                    } else {
                        known.join(", ")
                    }
                )));
            }
        }
    }
    for (k, v) in assignments {
        overrides::set_path(&mut value, &k, v).map_err(|e| Error::Scene(format!("--set {e}")))?;
    }
    absolute_obstacle_meshes(&mut value, &base_dir);
    let resolved = toml::to_string(&value)
        .map_err(|e| Error::Scene(format!("{source}: cannot write the resolved scene: {e}")))?;
    let scene: Scene = toml::from_str(&resolved)
        .map_err(|e| Error::Scene(format!("{source}: {}", e.message_with_key(&resolved))))?;
    scene
        .validate()
        .map_err(|e| Error::Scene(format!("{source}: {e}")))?;
    Ok(LoadedScene {
        scene,
        resolved,
        base_dir,
    })
}

/// Rewrites relative `mesh` paths of mesh obstacles as absolute ones (from `base_dir`), so that
/// the resolved scene written next to a run (read back by `render` and `export`, whose base is
/// the run directory) still finds them. `builtin:` names are left alone.
fn absolute_obstacle_meshes(value: &mut Value, base_dir: &Path) {
    let Some(Value::Array(obstacles)) = value.get_mut("obstacle") else {
        return;
    };
    for o in obstacles.iter_mut().filter_map(Value::as_table_mut) {
        let Some(Value::String(path)) = o.get("mesh") else {
            continue;
        };
        if path.starts_with(spec::BUILTIN_PREFIX) || Path::new(path).is_absolute() {
            continue;
        }
        let joined = base_dir.join(path);
        let absolute = std::path::absolute(&joined).unwrap_or(joined);
        o.insert(
            "mesh".into(),
            Value::String(absolute.to_string_lossy().into_owned()),
        );
    }
}

trait MessageWithKey {
    fn message_with_key(&self, text: &str) -> String;
}

impl MessageWithKey for toml::de::Error {
    /// The deserialiser's message plus the line it points at.
    fn message_with_key(&self, text: &str) -> String {
        match self.span() {
            Some(span) => {
                let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                let snippet = text.lines().nth(line - 1).unwrap_or("").trim();
                format!(
                    "{} (resolved scene line {line}: `{snippet}`)",
                    self.message()
                )
            }
            None => self.message().to_string(),
        }
    }
}

/// The pieces of a built scene.
pub struct BuiltScene {
    /// The static model.
    pub model: Model,
    /// The initial state.
    pub state: State,
    /// Triangles of all membranes (global indices) for output.
    pub triangles: Vec<[u32; 3]>,
}

impl LoadedScene {
    /// Builds the model and the initial state.
    pub fn build(&self) -> Result<BuiltScene> {
        let scene = &self.scene;
        let mut builder = ModelBuilder::new();
        builder.gravity(Vec3::new(0.0, -9.8 * scene.gravity_scale, 0.0));
        let mut velocities = Vec::new();
        for (m, spec) in scene.membranes.iter().enumerate() {
            let (layer, groups) = self.membrane_mesh(m, spec)?;
            let placed = spec.transform.apply(&layer);
            let count = scene.layers.unwrap_or(spec.layers);
            for k in 0..count {
                let offset = Vec3::new(0.0, spec.layer_gap * k as f64, 0.0);
                let mesh = placed.translated(offset);
                let range = builder.add_membrane(&mesh, &spec.params())?;
                for (h, handle) in spec.handles.iter().enumerate() {
                    let local = handle
                        .select(&mesh, &groups)
                        .map_err(|e| Error::Scene(format!("membrane {m} handle {h}: {e}")))?;
                    let global = local.iter().map(|&v| (v + range.start) as u32).collect();
                    builder.add_handle(global, handle.motion);
                }
                velocities.extend(std::iter::repeat_n(spec.velocity, mesh.vertex_count()));
            }
        }
        for (k, o) in scene.obstacles.iter().enumerate() {
            let obstacle = o
                .to_obstacle_in(&self.base_dir)
                .map_err(|e| Error::Scene(format!("obstacle.{k}: {e}")))?;
            builder.add_obstacle(obstacle);
        }
        let model = builder.build()?;
        let mut state = State::at_rest(&model);
        state.velocities = velocities;
        let triangles = model.triangles.clone();
        Ok(BuiltScene {
            model,
            state,
            triangles,
        })
    }

    /// The mesh of one layer of membrane `m` in its own coordinates, with its named groups.
    fn membrane_mesh(&self, m: usize, spec: &MembraneSpec) -> Result<(TriMesh, spec::Groups)> {
        let label = format!("membrane {m}");
        let mesh = match &spec.mesh {
            MeshSource::File { path } => {
                let full = if Path::new(path).is_absolute() {
                    PathBuf::from(path)
                } else {
                    self.base_dir.join(path)
                };
                let mut mesh = mesh::load(&full)?;
                mesh.remove_unreferenced_vertices();
                mesh
            }
            source => source.generate(),
        };
        mesh.validate(&label)?;
        let groups = spec.mesh.groups(&mesh);
        Ok((mesh, groups))
    }
}

/// Generator helpers shared by [`MeshSource`].
pub(crate) fn grid(size: [f64; 2], resolution: [usize; 2], jitter: f64, seed: u64) -> TriMesh {
    if jitter > 0.0 {
        generators::jittered_grid(size[0], size[1], resolution[0], resolution[1], jitter, seed)
    } else {
        generators::rectangle_grid(size[0], size[1], resolution[0], resolution[1])
    }
}
