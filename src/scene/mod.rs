//! Scenes: the TOML format of `docs/scenes.md`, the built-in scenes, `--set` overrides and
//! quality presets, and the construction of a [`Model`] and initial [`State`] from them.

pub mod builtin;
pub mod overrides;
pub mod resources;
mod spec;

pub use spec::{
    Camera, HandleSpec, MembraneSpec, MeshSource, ObstacleSpec, OutputParams, PartSpec, Region,
    Scene, Transform,
};

use crate::contact::{certify, InitialIntersections};
use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::mesh::{self, generators, TriMesh};
use crate::model::{Model, ModelBuilder, State};
use std::path::{Path, PathBuf};
use toml::Value;

/// The table of a resolved `scene.toml` that records how the run was made (pericloth
/// version, git commit, solver method, threads, backend); ignored when the scene is loaded.
pub const PROVENANCE_KEY: &str = "provenance";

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
    /// Where the scene came from, for messages (`built-in scene `NAME`` or the file's path).
    pub source: String,
}

/// Loads a built-in scene by name, or a scene file by path, and applies `overrides`
/// (`key=value`). The key `quality` picks a preset (`ci`, `default`, `paper`).
pub fn load(name_or_path: &str, overrides: &[String]) -> Result<LoadedScene> {
    let (scene_value, source, base_dir) = load_value(name_or_path)?;
    resolve(scene_value, &source, overrides, base_dir)
}

/// The parsed TOML of a built-in scene or a scene file, before presets and overrides, with
/// its source (for messages) and base directory (see [`resolve`]).
pub fn load_value(name_or_path: &str) -> Result<(Value, String, PathBuf)> {
    if let Some(loaded) = load_builtin_value(name_or_path) {
        return loaded;
    }
    let path = Path::new(name_or_path);
    if !path.exists() {
        return Err(Error::Scene(format!(
            "`{name_or_path}` is neither a built-in scene ({}) nor a scene file",
            builtin::names().join(", ")
        )));
    }
    load_file_value(path)
}

/// [`load_value`] of a built-in scene (None when `name` is not one).
pub fn load_builtin_value(name: &str) -> Option<Result<(Value, String, PathBuf)>> {
    let text = builtin::get(name)?;
    let source = format!("built-in scene `{name}`");
    Some(parse_text(text, &source).map(|v| (v, source, PathBuf::from("."))))
}

/// [`load_value`] of a scene file (relative mesh paths start from its directory).
pub fn load_file_value(path: &Path) -> Result<(Value, String, PathBuf)> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Scene(format!("{}: {e}", path.display())))?;
    let source = path.display().to_string();
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    Ok((parse_text(&text, &source)?, source, base))
}

/// A scene given as TOML text (not a file): parsed, with `source` naming it in messages.
/// Relative mesh paths of such a scene start from the working directory.
pub fn parse_text(text: &str, source: &str) -> Result<Value> {
    Ok(Value::Table(
        text.parse::<toml::Table>()
            .map_err(|e| Error::Scene(format!("{source}: {e}")))?,
    ))
}

/// Applies the quality preset and the overrides (`key=value`, as `--set`) to a parsed scene
/// and checks it.
pub fn resolve(
    value: Value,
    source: &str,
    overrides: &[String],
    base_dir: PathBuf,
) -> Result<LoadedScene> {
    let mut assignments = Vec::new();
    for o in overrides {
        assignments.push(overrides::parse_assignment(o).map_err(Error::Scene)?);
    }
    resolve_assignments(value, source, assignments, base_dir)
}

/// [`resolve`] with the overrides already parsed: dotted keys and TOML values (the key
/// `quality` picks the preset).
pub fn resolve_assignments(
    mut value: Value,
    source: &str,
    assignments: Vec<(String, Value)>,
    base_dir: PathBuf,
) -> Result<LoadedScene> {
    // the quality preset first, so that explicit overrides win over it
    let requested = assignments
        .iter()
        .rev()
        .find(|(k, _)| k == "quality")
        .and_then(|(_, v)| v.as_str().map(str::to_string));
    let presets = value.as_table_mut().and_then(|t| t.remove("presets"));
    // a run's record of how it was made, not part of the scene
    if let Some(t) = value.as_table_mut() {
        t.remove(PROVENANCE_KEY);
    }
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
        source: source.to_string(),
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
    /// Where each membrane of the model (one per layer) came from, in model order.
    pub membranes: Vec<BuiltMembrane>,
}

/// One membrane of the built model: a layer of a `[[membrane]]` entry of the scene.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BuiltMembrane {
    /// Index of the `[[membrane]]` entry in the scene.
    pub spec: usize,
    /// Layer of that entry (0 when it has one layer).
    pub layer: usize,
    /// Its triangles in [`BuiltScene::triangles`].
    pub triangles: std::ops::Range<usize>,
    /// Its vertices in the model (contiguous).
    pub vertices: std::ops::Range<usize>,
}

impl BuiltScene {
    /// The membrane of the model a triangle (index in [`BuiltScene::triangles`]) belongs to,
    /// and the triangle's index within that membrane's mesh.
    pub fn locate_triangle(&self, t: usize) -> Option<(&BuiltMembrane, usize)> {
        self.membranes
            .iter()
            .find(|m| m.triangles.contains(&t))
            .map(|m| (m, t - m.triangles.start))
    }

    /// The intersecting pairs of triangles that share no vertex, over all membranes at their
    /// initial positions (exact test, [`certify::intersecting_pairs`]).
    pub fn initial_intersections(&self) -> Vec<(u32, u32)> {
        certify::intersecting_pairs(&self.state.positions, &self.triangles)
    }
}

/// A triangle of the model (index in [`BuiltScene::triangles`]) for messages: its membrane,
/// layer and index within that membrane's mesh.
fn describe_triangle(membranes: &[BuiltMembrane], t: u32) -> String {
    let Some(m) = membranes
        .iter()
        .find(|m| m.triangles.contains(&(t as usize)))
    else {
        return format!("triangle {t}");
    };
    let local = t as usize - m.triangles.start;
    if membranes.iter().any(|o| o.spec == m.spec && o.layer > 0) {
        format!("membrane {} layer {} triangle {local}", m.spec, m.layer)
    } else {
        format!("membrane {} triangle {local}", m.spec)
    }
}

/// What [`LoadedScene::check_initial_intersections`] found.
#[derive(Clone, Debug, PartialEq)]
pub enum InitialCheck {
    /// No two non-adjacent triangles intersect.
    Clean,
    /// Some do, and the scene allows it (or self-contact is off): the warning to show.
    Warning(String),
}

impl LoadedScene {
    /// Builds the model and the initial state, after checking that the scene fits in memory
    /// ([`resources::check`]: nothing is allocated for a scene that would not).
    pub fn build(&self) -> Result<BuiltScene> {
        let scene = &self.scene;
        resources::check(scene, &self.base_dir, &self.label())?;
        let mut builder = ModelBuilder::new();
        builder.gravity(Vec3::new(0.0, -9.8 * scene.gravity_scale, 0.0));
        builder.air(scene.air);
        let mut velocities = Vec::new();
        let mut membranes = Vec::new();
        let mut triangle_count = 0;
        for (m, spec) in scene.membranes.iter().enumerate() {
            let (layer, groups) = self.membrane_mesh(m, spec)?;
            let placed = spec.transform.apply(&layer);
            let count = scene.layers.unwrap_or(spec.layers);
            for k in 0..count {
                let offset = Vec3::new(0.0, spec.layer_gap * k as f64, 0.0);
                let mesh = placed.translated(offset);
                let range = builder.add_membrane(&mesh, &spec.params())?;
                membranes.push(BuiltMembrane {
                    spec: m,
                    layer: k,
                    triangles: triangle_count..triangle_count + mesh.triangles.len(),
                    vertices: range.clone(),
                });
                triangle_count += mesh.triangles.len();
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
        // a compound whose parts move differently is several (rigid) obstacles of the model
        for (k, o) in scene.obstacles.iter().enumerate() {
            let obstacles = o
                .to_obstacles_in(&self.base_dir)
                .map_err(|e| Error::Scene(format!("obstacle.{k}: {e}")))?;
            for obstacle in obstacles {
                builder.add_obstacle(obstacle);
            }
        }
        let model = builder.build()?;
        let mut state = State::at_rest(&model);
        state.velocities = velocities;
        let triangles = model.triangles.clone();
        debug_assert_eq!(triangles.len(), triangle_count);
        Ok(BuiltScene {
            model,
            state,
            triangles,
            membranes,
        })
    }

    /// The scene for messages: the file or built-in it came from, and its `name`.
    pub fn label(&self) -> String {
        if self.source.contains(&format!("`{}`", self.scene.name)) {
            self.source.clone()
        } else {
            format!("{} (scene `{}`)", self.source, self.scene.name)
        }
    }

    /// Checks that no two non-adjacent triangles of the membranes intersect at the start.
    ///
    /// With `solver.contact.initial_intersections = "error"` (the default) and self-contact
    /// on, an intersection is an error naming the first pair (membrane, layer and triangle
    /// index within that membrane's mesh) and the scene; with `"allow"`, or with self-contact
    /// off, it is a warning to show.
    pub fn check_initial_intersections(&self, built: &BuiltScene) -> Result<InitialCheck> {
        self.check_intersections(
            &built.membranes,
            &built.triangles,
            &built.state.positions,
            "the initial meshes",
        )
    }

    /// [`check_initial_intersections`](Self::check_initial_intersections) for any positions of
    /// the built model's membranes (`what` names them in the message, e.g. "the positions
    /// set"): the same error or warning.
    pub fn check_intersections(
        &self,
        membranes: &[BuiltMembrane],
        triangles: &[[u32; 3]],
        positions: &[Vec3],
        what: &str,
    ) -> Result<InitialCheck> {
        let pairs = certify::intersecting_pairs(positions, triangles);
        let Some(&(a, b)) = pairs.first() else {
            return Ok(InitialCheck::Clean);
        };
        let contact = &self.scene.solver.contact;
        let what = format!(
            "{}: {what} intersect: {} intersecting triangle pair{}, the first {} and {}",
            self.label(),
            pairs.len(),
            if pairs.len() == 1 { "" } else { "s" },
            describe_triangle(membranes, a),
            describe_triangle(membranes, b)
        );
        match (contact.enabled, contact.initial_intersections) {
            (true, InitialIntersections::Error) => Err(Error::Scene(format!(
                "{what}; self-contact cannot separate them (move the meshes apart, or set \
                 solver.contact.initial_intersections = \"allow\" to run anyway)"
            ))),
            (true, InitialIntersections::Allow) => Ok(InitialCheck::Warning(format!(
                "{what}; running anyway (solver.contact.initial_intersections = \"allow\"): \
                 self-contact will not separate these pairs"
            ))),
            (false, _) => Ok(InitialCheck::Warning(format!(
                "{what} (self-contact is off)"
            ))),
        }
    }

    /// The mesh of one layer of membrane `m` in its own coordinates, with its named groups.
    fn membrane_mesh(&self, m: usize, spec: &MembraneSpec) -> Result<(TriMesh, spec::Groups)> {
        let label = format!("membrane {m}");
        let mesh = match &spec.mesh {
            MeshSource::File { path } => {
                let full =
                    if Path::new(path).is_absolute() || path.starts_with(mesh::BUILTIN_PREFIX) {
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
