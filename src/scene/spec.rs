//! The typed scene description (serde). Every struct denies unknown keys, so a typo is an error
//! that names the key.

use crate::io::MeshFormat;
use crate::material::{Material, StrainLimit, StretchClamp};
use crate::math::{Mat3, Real, Vec3};
use crate::mesh::{generators, TriMesh};
use crate::model::{sdf, Air, MembraneParams, Obstacle, RigidMotion, Shape, SignedDistanceGrid};
use crate::solver::{SolverMethod, SolverParams};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Named vertex groups of a generated mesh (`edge-z-min`, `ring-top`, …).
pub type Groups = BTreeMap<String, Vec<usize>>;

/// A whole scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name.
    pub name: String,
    /// One line for `pericloth scenes`.
    #[serde(default)]
    pub description: String,
    /// The quality preset that was applied (informational once resolved).
    #[serde(default)]
    pub quality: Option<String>,
    /// Gravity as a multiple of 9.8 m/s², pointing to −Y.
    #[serde(default = "one")]
    pub gravity_scale: Real,
    /// Overrides every membrane's `layers` when set.
    #[serde(default)]
    pub layers: Option<usize>,
    /// Solver settings.
    #[serde(default)]
    pub solver: SolverParams,
    /// Output settings.
    #[serde(default)]
    pub output: OutputParams,
    /// The membranes.
    #[serde(rename = "membrane")]
    pub membranes: Vec<MembraneSpec>,
    /// Rigid obstacles.
    #[serde(default, rename = "obstacle")]
    pub obstacles: Vec<ObstacleSpec>,
    /// The air: linear drag and wind (`[air]`; none by default).
    #[serde(default)]
    pub air: Air,
    /// Camera for previews.
    #[serde(default)]
    pub camera: Option<Camera>,
}

fn one() -> Real {
    1.0
}

impl Scene {
    /// Checks values serde cannot; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.solver.validate()?;
        if self.membranes.is_empty() {
            return Err("the scene needs at least one [[membrane]]".into());
        }
        if !self.gravity_scale.is_finite() {
            return Err("gravity_scale must be a number".into());
        }
        self.air.validate()?;
        if !(self.output.frame_rate.is_finite() && self.output.frame_rate > 0.0) {
            return Err(format!(
                "output.frame_rate must be > 0, got {}",
                self.output.frame_rate
            ));
        }
        if self.layers == Some(0) {
            return Err("layers must be ≥ 1".into());
        }
        for (m, spec) in self.membranes.iter().enumerate() {
            spec.mesh
                .validate()
                .map_err(|e| format!("membrane.{m}.mesh: {e}"))?;
            if spec.layers == 0 {
                return Err(format!("membrane.{m}.layers must be ≥ 1"));
            }
            let limit = spec.strain_limit;
            limit.validate().map_err(|e| format!("membrane.{m}.{e}"))?;
            if limit.is_set() {
                if self.solver.method != SolverMethod::NewtonPcg {
                    return Err(format!(
                        "membrane.{m}.strain_limit needs solver.method = \"newton-pcg\", got \
                         \"{}\" (the limit's barrier makes the fixed-point methods' Jacobi \
                         iteration diverge)",
                        self.solver.method
                    ));
                }
                let (lo, hi) = limit.bounds();
                if limit.min.is_some_and(|v| v <= spec.clamp.min)
                    || limit.max.is_some_and(|v| v >= spec.clamp.max)
                {
                    return Err(format!(
                        "membrane.{m}.strain_limit [{lo}, {hi}] must lie inside membrane.{m}.clamp \
                         [{}, {}]",
                        spec.clamp.min, spec.clamp.max
                    ));
                }
            }
            for (h, handle) in spec.handles.iter().enumerate() {
                handle
                    .check_selection()
                    .map_err(|e| format!("membrane.{m}.handle.{h}: {e}"))?;
            }
        }
        for (k, o) in self.obstacles.iter().enumerate() {
            o.check().map_err(|e| format!("obstacle.{k}: {e}"))?;
        }
        Ok(())
    }

    /// Time steps per output frame: the fewest steps of at most `solver.time_step` that fill a
    /// frame exactly, where a `time_step` within a millionth of a whole divisor of the frame
    /// counts as that divisor (`0.0083333333` at 60 fps is 2 steps of 1/120 s, not 3 of 1/180).
    pub fn steps_per_frame(&self) -> usize {
        ((1.0 / (self.output.frame_rate * self.solver.time_step)) * (1.0 - 1e-6))
            .ceil()
            .max(1.0) as usize
    }

    /// The solver settings with the time step shortened so that frames fall on whole steps.
    pub fn solver_params(&self) -> SolverParams {
        SolverParams {
            time_step: 1.0 / (self.output.frame_rate * self.steps_per_frame() as Real),
            frame_steps: self.steps_per_frame(),
            ..self.solver
        }
    }
}

/// Output settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputParams {
    /// Number of frames to simulate (frame 0, the initial state, is written too).
    pub frames: usize,
    /// Frames per simulated second.
    pub frame_rate: Real,
    /// Mesh format of the per-frame files.
    pub format: MeshFormat,
}

impl Default for OutputParams {
    fn default() -> Self {
        OutputParams {
            frames: 120,
            frame_rate: 60.0,
            format: MeshFormat::Ply,
        }
    }
}

/// Preview camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Eye position [m].
    pub position: Vec3,
    /// Point looked at [m].
    pub target: Vec3,
    /// Vertical field of view [degrees].
    #[serde(default = "default_fov")]
    pub fov_degrees: Real,
}

fn default_fov() -> Real {
    40.0
}

/// Where a membrane's mesh comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "generator", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MeshSource {
    /// An OBJ or PLY file (relative to the scene file).
    File {
        /// Path.
        path: String,
    },
    /// A rectangle in the XZ plane, normal +Y: groups `edge-x-min`, `edge-x-max`,
    /// `edge-z-min`, `edge-z-max`, `corners`, `corners-z-min`, `corners-z-max`.
    Grid {
        /// Extent along X and Z [m].
        size: [Real; 2],
        /// Vertices along X and Z.
        resolution: [usize; 2],
        /// Irregular triangulation: in-plane jitter as a fraction of the spacing (0: regular).
        #[serde(default)]
        jitter: Real,
        /// Seed of the jitter.
        #[serde(default)]
        seed: u64,
    },
    /// A flat ring in the XZ plane (a skirt): groups `ring-inner`, `ring-outer`.
    Annulus {
        /// Inner radius [m].
        inner_radius: Real,
        /// Outer radius [m].
        outer_radius: Real,
        /// Vertices across and around.
        resolution: [usize; 2],
    },
    /// An open cylinder along Y: groups `ring-bottom`, `ring-top`.
    Tube {
        /// Radius [m].
        radius: Real,
        /// Length [m].
        length: Real,
        /// Vertices around and along.
        resolution: [usize; 2],
    },
    /// An open truncated cone along Y (a flared skirt or dress), radius linear in height:
    /// groups `ring-bottom`, `ring-top`.
    Cone {
        /// Radius of the bottom ring (y = −length/2) [m].
        bottom_radius: Real,
        /// Radius of the top ring (y = +length/2) [m].
        top_radius: Real,
        /// Length [m].
        length: Real,
        /// Vertices around and along.
        resolution: [usize; 2],
    },
    /// A closed icosphere shell.
    Sphere {
        /// Radius [m].
        radius: Real,
        /// Subdivisions of the icosahedron.
        subdivisions: u32,
    },
}

impl MeshSource {
    fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: Real| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be > 0, got {v}"))
            }
        };
        match self {
            MeshSource::File { path } if path.is_empty() => Err("path is empty".into()),
            MeshSource::File { .. } => Ok(()),
            MeshSource::Grid {
                size,
                resolution,
                jitter,
                ..
            } => {
                positive("size", size[0].min(size[1]))?;
                if resolution[0] < 2 || resolution[1] < 2 {
                    return Err(format!(
                        "resolution must be ≥ 2 along each side, got {resolution:?}"
                    ));
                }
                if !(0.0..0.5).contains(jitter) {
                    return Err(format!("jitter must be in [0, 0.5), got {jitter}"));
                }
                Ok(())
            }
            MeshSource::Annulus {
                inner_radius,
                outer_radius,
                resolution,
            } => {
                positive("inner_radius", *inner_radius)?;
                if outer_radius <= inner_radius {
                    return Err("outer_radius must exceed inner_radius".into());
                }
                if resolution[0] < 2 || resolution[1] < 3 {
                    return Err(format!(
                        "resolution must be at least [2, 3], got {resolution:?}"
                    ));
                }
                Ok(())
            }
            MeshSource::Tube {
                radius,
                length,
                resolution,
            } => {
                positive("radius", *radius)?;
                positive("length", *length)?;
                if resolution[0] < 3 || resolution[1] < 2 {
                    return Err(format!(
                        "resolution must be at least [3, 2], got {resolution:?}"
                    ));
                }
                Ok(())
            }
            MeshSource::Cone {
                bottom_radius,
                top_radius,
                length,
                resolution,
            } => {
                positive("bottom_radius", *bottom_radius)?;
                positive("top_radius", *top_radius)?;
                positive("length", *length)?;
                if resolution[0] < 3 || resolution[1] < 2 {
                    return Err(format!(
                        "resolution must be at least [3, 2], got {resolution:?}"
                    ));
                }
                Ok(())
            }
            MeshSource::Sphere { radius, .. } => positive("radius", *radius),
        }
    }

    /// The generated mesh (not for `File`).
    pub fn generate(&self) -> TriMesh {
        match *self {
            MeshSource::File { .. } => TriMesh::default(),
            MeshSource::Grid {
                size,
                resolution,
                jitter,
                seed,
            } => super::grid(size, resolution, jitter, seed),
            MeshSource::Annulus {
                inner_radius,
                outer_radius,
                resolution,
            } => generators::annulus(inner_radius, outer_radius, resolution[0], resolution[1]),
            MeshSource::Tube {
                radius,
                length,
                resolution,
            } => generators::tube(radius, length, resolution[0], resolution[1]),
            MeshSource::Cone {
                bottom_radius,
                top_radius,
                length,
                resolution,
            } => generators::cone(
                bottom_radius,
                top_radius,
                length,
                resolution[0],
                resolution[1],
            ),
            MeshSource::Sphere {
                radius,
                subdivisions,
            } => generators::sphere_shell(radius, subdivisions),
        }
    }

    /// Named vertex groups of the mesh in generator coordinates.
    pub fn groups(&self, mesh: &TriMesh) -> Groups {
        let mut groups = Groups::new();
        let (lo, hi) = mesh.bounding_box();
        let tol = 1e-9 * (hi - lo).length().max(1.0);
        let select = |f: &dyn Fn(Vec3) -> bool| -> Vec<usize> {
            (0..mesh.vertex_count())
                .filter(|&v| f(mesh.positions[v]))
                .collect()
        };
        match self {
            MeshSource::Grid { .. } => {
                groups.insert("edge-x-min".into(), select(&|p| p.x < lo.x + tol));
                groups.insert("edge-x-max".into(), select(&|p| p.x > hi.x - tol));
                groups.insert("edge-z-min".into(), select(&|p| p.z < lo.z + tol));
                groups.insert("edge-z-max".into(), select(&|p| p.z > hi.z - tol));
                let corner_x = |p: Vec3| p.x < lo.x + tol || p.x > hi.x - tol;
                groups.insert(
                    "corners-z-min".into(),
                    select(&|p| p.z < lo.z + tol && corner_x(p)),
                );
                groups.insert(
                    "corners-z-max".into(),
                    select(&|p| p.z > hi.z - tol && corner_x(p)),
                );
                groups.insert(
                    "corners".into(),
                    select(&|p| (p.z < lo.z + tol || p.z > hi.z - tol) && corner_x(p)),
                );
            }
            MeshSource::Tube { resolution, .. } | MeshSource::Cone { resolution, .. } => {
                let rings = resolution[1].max(2);
                groups.insert(
                    "ring-bottom".into(),
                    generators::tube_ring(resolution[0], 0).collect(),
                );
                groups.insert(
                    "ring-top".into(),
                    generators::tube_ring(resolution[0], rings - 1).collect(),
                );
            }
            MeshSource::Annulus {
                inner_radius,
                outer_radius,
                ..
            } => {
                let r = |p: Vec3| (p.x * p.x + p.z * p.z).sqrt();
                let tol_r = 1e-6 * outer_radius;
                groups.insert(
                    "ring-inner".into(),
                    select(&|p| r(p) < inner_radius + tol_r),
                );
                groups.insert(
                    "ring-outer".into(),
                    select(&|p| r(p) > outer_radius - tol_r),
                );
            }
            MeshSource::File { .. } | MeshSource::Sphere { .. } => {}
        }
        groups
    }
}

/// Placement of a membrane: scale, then rotations about X, Y, Z (degrees), then translation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Transform {
    /// Uniform scale.
    pub scale: Real,
    /// Rotation angles about X, Y, Z [degrees], applied in that order.
    pub rotate: [Real; 3],
    /// Translation [m].
    pub translate: Vec3,
}

impl Default for Transform {
    fn default() -> Self {
        Transform {
            scale: 1.0,
            rotate: [0.0; 3],
            translate: Vec3::ZERO,
        }
    }
}

impl Transform {
    /// The linear part.
    pub fn matrix(&self) -> Mat3 {
        let [x, y, z] = self.rotate.map(Real::to_radians);
        Mat3::from_rotation_z(z) * Mat3::from_rotation_y(y) * Mat3::from_rotation_x(x) * self.scale
    }

    /// Applies the transform to every vertex.
    pub fn apply(&self, mesh: &TriMesh) -> TriMesh {
        let m = self.matrix();
        TriMesh {
            positions: mesh
                .positions
                .iter()
                .map(|&p| m * p + self.translate)
                .collect(),
            triangles: mesh.triangles.clone(),
        }
    }
}

/// An axis-aligned box in scene coordinates [m].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

/// Pinned or scripted vertices of a membrane: exactly one of `group`, `region`, `vertices`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandleSpec {
    /// A named group of the generator (e.g. `edge-z-min`, `ring-top`).
    #[serde(default)]
    pub group: Option<String>,
    /// Every vertex inside a box (scene coordinates, after the transform).
    #[serde(default)]
    pub region: Option<Region>,
    /// Explicit vertex indices of the membrane's mesh (0-based).
    #[serde(default)]
    pub vertices: Option<Vec<usize>>,
    /// The motion (default: pinned in place).
    #[serde(default)]
    pub motion: RigidMotion,
}

impl HandleSpec {
    fn check_selection(&self) -> Result<(), String> {
        let count = self.group.is_some() as u8
            + self.region.is_some() as u8
            + self.vertices.is_some() as u8;
        if count != 1 {
            return Err("give exactly one of `group`, `region` or `vertices`".into());
        }
        Ok(())
    }

    /// The selected vertices of `mesh` (placed), given the generator's groups.
    pub fn select(&self, mesh: &TriMesh, groups: &Groups) -> Result<Vec<usize>, String> {
        let chosen = if let Some(g) = &self.group {
            groups.get(g).cloned().ok_or_else(|| {
                let known: Vec<&str> = groups.keys().map(String::as_str).collect();
                format!(
                    "unknown group `{g}` (this mesh has: {})",
                    if known.is_empty() {
                        "none".into()
                    } else {
                        known.join(", ")
                    }
                )
            })?
        } else if let Some(r) = &self.region {
            (0..mesh.vertex_count())
                .filter(|&v| {
                    let p = mesh.positions[v];
                    p.cmpge(r.min).all() && p.cmple(r.max).all()
                })
                .collect()
        } else {
            let vs = self.vertices.clone().unwrap_or_default();
            if let Some(&bad) = vs.iter().find(|&&v| v >= mesh.vertex_count()) {
                return Err(format!(
                    "vertex {bad} does not exist (the mesh has {} vertices)",
                    mesh.vertex_count()
                ));
            }
            vs
        };
        if chosen.is_empty() {
            return Err("the selection contains no vertex".into());
        }
        Ok(chosen)
    }
}

/// One membrane (possibly stacked in layers) and its physical parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MembraneSpec {
    /// The mesh.
    pub mesh: MeshSource,
    /// Placement.
    #[serde(default)]
    pub transform: Transform,
    /// Copies stacked along +Y.
    #[serde(default = "one_layer")]
    pub layers: usize,
    /// Gap between stacked layers [m].
    #[serde(default)]
    pub layer_gap: Real,
    /// Initial velocity [m/s].
    #[serde(default)]
    pub velocity: Vec3,
    /// Stretching law.
    #[serde(default)]
    pub material: Material,
    /// Bending stiffness `k_b` as a multiple of `s₀`.
    #[serde(default)]
    pub bending: Real,
    /// Bending reference length [m] (default: `model::DEFAULT_BENDING_LENGTH`, 7 mm).
    #[serde(default)]
    pub bending_length: Option<Real>,
    /// Thickness ξ [m].
    #[serde(default = "default_thickness")]
    pub thickness: Real,
    /// Areal density [kg/m²].
    #[serde(default = "default_density")]
    pub density: Real,
    /// Strain limiter.
    #[serde(default)]
    pub clamp: StretchClamp,
    /// Strict strain limits `{ min = …, max = … }` on the triangles' principal stretches.
    #[serde(default)]
    pub strain_limit: StrainLimit,
    /// Hourglass control (multiple of `s₀`).
    #[serde(default = "default_stabilization")]
    pub stabilization: Real,
    /// Self-contact Coulomb friction coefficient μ (a pair uses the larger of its two).
    #[serde(default = "default_friction")]
    pub friction: Real,
    /// Pins and scripted handles.
    #[serde(default, rename = "handle")]
    pub handles: Vec<HandleSpec>,
}

fn one_layer() -> usize {
    1
}

fn default_thickness() -> Real {
    MembraneParams::default().thickness
}

fn default_density() -> Real {
    MembraneParams::default().density
}

fn default_friction() -> Real {
    MembraneParams::default().friction
}

fn default_stabilization() -> Real {
    MembraneParams::default().stabilization
}

impl MembraneSpec {
    /// The physical parameters for the model builder.
    pub fn params(&self) -> MembraneParams {
        MembraneParams {
            material: self.material,
            bending: self.bending,
            bending_length: self.bending_length,
            thickness: self.thickness,
            density: self.density,
            clamp: self.clamp,
            strain_limit: self.strain_limit,
            stabilization: self.stabilization,
            friction: self.friction,
        }
    }
}

/// A rigid obstacle as written in a scene: `shape` names the kind and decides which of the
/// geometric keys are needed (plane: `point`, `normal`; sphere: `center`, `radius`; box:
/// `center`, `half_extents`; capsule: `a`, `b`, `radius`; mesh: `mesh`, optionally `transform`
/// and `resolution`; compound: its `[[obstacle.part]]` list).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// `plane`, `sphere`, `box`, `capsule`, `mesh` or `compound`.
    pub shape: String,
    /// Compound: its parts (spheres, boxes, capsules), each moving with the compound's `motion`,
    /// with a named joint's or with its own.
    #[serde(default, rename = "part", skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<PartSpec>,
    /// Compound: named motions (`left-leg = { axis = …, center = …, swing = … }`) that parts
    /// refer to with `joint = "left-leg"`, so a limb of several parts has its motion written
    /// (and overridden with `--set obstacle.N.joints.left-leg.…`) once.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub joints: BTreeMap<String, RigidMotion>,
    /// Mesh: a closed OBJ/PLY surface, a path relative to the scene file's directory (or
    /// absolute), or `builtin:NAME` for a mesh compiled into the program ([`BUILTIN_MESHES`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<String>,
    /// Mesh: placement of the file's coordinates (scale, rotations, translation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transform: Option<Transform>,
    /// Mesh: cells of the signed distance grid along the longest side of the mesh's box
    /// (default [`sdf::DEFAULT_RESOLUTION`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution: Option<usize>,
    /// Plane: a point on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point: Option<Vec3>,
    /// Plane: outward normal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<Vec3>,
    /// Sphere, box: centre.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<Vec3>,
    /// Sphere, capsule: radius.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<Real>,
    /// Box: half edge lengths.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_extents: Option<Vec3>,
    /// Capsule: first end of the axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<Vec3>,
    /// Capsule: second end of the axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Vec3>,
    /// Extra distance kept on top of the membrane thickness [m].
    #[serde(default)]
    pub thickness: Real,
    /// Coulomb friction coefficient.
    #[serde(default)]
    pub friction: Real,
    /// Scripted rigid motion (of a compound: of the parts that have no `motion` of their own).
    #[serde(default)]
    pub motion: RigidMotion,
}

/// One part of a compound obstacle (`[[obstacle.part]]`): a sphere (`center`, `radius`), box
/// (`center`, `half_extents`) or capsule (`a`, `b`, `radius`) in scene coordinates at t = 0,
/// and optionally a motion of its own (a leg swinging about its hip), given inline (`motion`)
/// or by the name of one of the compound's `joints` (`joint`), which replaces the compound's
/// motion for this part (it is not applied on top of it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// `sphere`, `box` or `capsule`.
    pub shape: String,
    /// Sphere, box: centre.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<Vec3>,
    /// Sphere, capsule: radius.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<Real>,
    /// Box: half edge lengths.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_extents: Option<Vec3>,
    /// Capsule: first end of the axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<Vec3>,
    /// Capsule: second end of the axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Vec3>,
    /// The part's motion (default: the compound's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<RigidMotion>,
    /// The name of the compound's joint whose motion the part follows (instead of `motion`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<String>,
}

/// The geometric keys of an analytic shape (an obstacle's or a compound part's).
#[derive(Clone, Copy)]
struct AnalyticKeys {
    point: Option<Vec3>,
    normal: Option<Vec3>,
    center: Option<Vec3>,
    radius: Option<Real>,
    half_extents: Option<Vec3>,
    a: Option<Vec3>,
    b: Option<Vec3>,
}

/// An analytic shape of kind `s` from its keys, checked; `Ok(None)` when `s` is no analytic
/// kind.
fn analytic_shape(s: &str, k: AnalyticKeys) -> Result<Option<Shape>, String> {
    fn need<T: Copy>(v: Option<T>, shape: &str, key: &str) -> Result<T, String> {
        v.ok_or_else(|| format!("a {shape} needs `{key}`"))
    }
    let shape = match s {
        "plane" => Shape::Plane {
            point: need(k.point, s, "point")?,
            normal: need(k.normal, s, "normal")?,
        },
        "sphere" => Shape::Sphere {
            center: need(k.center, s, "center")?,
            radius: need(k.radius, s, "radius")?,
        },
        "box" => Shape::Box {
            center: need(k.center, s, "center")?,
            half_extents: need(k.half_extents, s, "half_extents")?,
        },
        "capsule" => Shape::Capsule {
            a: need(k.a, s, "a")?,
            b: need(k.b, s, "b")?,
            radius: need(k.radius, s, "radius")?,
        },
        _ => return Ok(None),
    };
    let finite = match shape {
        Shape::Plane { point, normal } => point.is_finite() && normal.is_finite(),
        Shape::Sphere { center, .. } | Shape::Box { center, .. } => center.is_finite(),
        Shape::Capsule { a, b, .. } => a.is_finite() && b.is_finite(),
        _ => true,
    };
    if !finite {
        return Err(format!("the {s}'s coordinates must be finite"));
    }
    match shape {
        Shape::Plane { normal, .. } if normal.length() == 0.0 => {
            return Err("the plane's normal must not be zero".into())
        }
        Shape::Sphere { radius, .. } | Shape::Capsule { radius, .. }
            if !(radius.is_finite() && radius > 0.0) =>
        {
            return Err(format!("radius must be > 0, got {radius}"))
        }
        Shape::Box { half_extents, .. }
            if !(half_extents.is_finite() && half_extents.min_element() > 0.0) =>
        {
            return Err("half_extents must be > 0".into())
        }
        _ => {}
    }
    Ok(Some(shape))
}

impl PartSpec {
    /// The part's shape, checked.
    fn to_shape(&self) -> Result<Shape, String> {
        if !matches!(self.shape.as_str(), "sphere" | "box" | "capsule") {
            return Err(format!(
                "unknown part shape `{}` (sphere, box, capsule)",
                self.shape
            ));
        }
        let keys = AnalyticKeys {
            point: None,
            normal: None,
            center: self.center,
            radius: self.radius,
            half_extents: self.half_extents,
            a: self.a,
            b: self.b,
        };
        Ok(analytic_shape(&self.shape, keys)?.expect("an analytic kind"))
    }
}

/// Meshes compiled into the program, for `mesh = "builtin:NAME"` (so that built-in scenes and
/// an installed binary need no asset files).
pub const BUILTIN_MESHES: &[(&str, &str)] =
    &[("spot", include_str!("../../assets/meshes/spot.obj"))];

/// Prefix of built-in mesh names in `mesh = "…"`.
pub const BUILTIN_PREFIX: &str = "builtin:";

impl ObstacleSpec {
    /// Checks the keys without reading mesh files or building grids (scene validation).
    pub fn check(&self) -> Result<(), String> {
        if self.shape != "mesh" {
            return self.to_obstacles_in(Path::new("")).map(|_| ());
        }
        let path = self.mesh.as_deref().unwrap_or("");
        if path.is_empty() {
            return Err("a mesh needs `mesh` (a file path or `builtin:NAME`)".into());
        }
        if let Some(name) = path.strip_prefix(BUILTIN_PREFIX) {
            builtin_mesh(name)?;
        }
        let resolution = self.resolution.unwrap_or(sdf::DEFAULT_RESOLUTION);
        if !(sdf::MIN_RESOLUTION..=sdf::MAX_RESOLUTION).contains(&resolution) {
            return Err(format!(
                "resolution must be in {}..={}, got {resolution}",
                sdf::MIN_RESOLUTION,
                sdf::MAX_RESOLUTION
            ));
        }
        let transform = self.transform.unwrap_or_default();
        if !(transform.scale.is_finite() && transform.scale > 0.0) {
            return Err(format!(
                "transform.scale must be > 0, got {}",
                transform.scale
            ));
        }
        if !(transform.translate.is_finite() && transform.rotate.iter().all(|a| a.is_finite())) {
            return Err("transform.rotate and transform.translate must be finite".into());
        }
        if !(self.thickness >= 0.0 && self.friction >= 0.0) {
            return Err("thickness and friction must be ≥ 0".into());
        }
        Ok(())
    }

    /// Where a mesh obstacle's file is, relative paths taken from `base_dir`; `None` for
    /// analytic shapes and built-in meshes.
    pub fn mesh_path(&self, base_dir: &Path) -> Option<PathBuf> {
        let path = self.mesh.as_deref()?;
        if self.shape != "mesh" || path.starts_with(BUILTIN_PREFIX) {
            return None;
        }
        Some(if Path::new(path).is_absolute() {
            PathBuf::from(path)
        } else {
            base_dir.join(path)
        })
    }

    /// The placed surface of a mesh obstacle: read (file or built-in), validated, transformed.
    pub fn load_mesh(&self, base_dir: &Path) -> Result<(TriMesh, String), String> {
        let path = self.mesh.as_deref().unwrap_or("");
        let (mesh, source) = if let Some(name) = path.strip_prefix(BUILTIN_PREFIX) {
            let text = builtin_mesh(name)?;
            let mesh = crate::mesh::obj::parse_obj(text, path).map_err(|e| e.to_string())?;
            (mesh, path.to_string())
        } else {
            let full = self
                .mesh_path(base_dir)
                .ok_or("a mesh needs `mesh` (a file path or `builtin:NAME`)")?;
            let source = full.display().to_string();
            let mut mesh = crate::mesh::load(&full).map_err(|e| format!("mesh: {e}"))?;
            mesh.remove_unreferenced_vertices();
            (mesh, source)
        };
        Ok((self.transform.unwrap_or_default().apply(&mesh), source))
    }

    /// A mesh obstacle's signed distance grid before it is built: `(nodes, triangles)` of the
    /// grid [`SignedDistanceGrid::build`] would make (the mesh is loaded for its box); `None`
    /// for other shapes or when the mesh cannot be loaded (the build reports that).
    pub(crate) fn sdf_size(&self, base_dir: &Path) -> Option<(u128, u128)> {
        if self.shape != "mesh" {
            return None;
        }
        let (mesh, _) = self.load_mesh(base_dir).ok()?;
        let (lo, hi) = mesh.bounding_box();
        let extent = hi - lo;
        if !(extent.max_element().is_finite() && extent.max_element() > 0.0) {
            return None;
        }
        let resolution = self.resolution.unwrap_or(sdf::DEFAULT_RESOLUTION);
        let padding = self.thickness + default_thickness();
        let (_, _, dims) = sdf::grid_layout(extent, resolution, padding);
        let nodes = dims.iter().fold(1u128, |n, &d| n.saturating_mul(d as u128));
        Some((nodes, mesh.triangle_count() as u128))
    }

    /// The model's obstacles, mesh files looked up relative to the current directory.
    pub fn to_obstacles(&self) -> Result<Vec<Obstacle>, String> {
        self.to_obstacles_in(Path::new(""))
    }

    /// The model's obstacles, relative mesh paths taken from `base_dir` (the scene file's
    /// directory); the message names a missing or bad key, or the mesh file.
    ///
    /// Every shape but a compound is one obstacle. A compound is one obstacle per rigid group
    /// of its parts: the parts that move alike (the same `motion`, their own or the
    /// compound's), in the order their groups first appear, each group a [`Shape::Compound`]
    /// with the compound's thickness and friction. So every obstacle of the model is rigid,
    /// which is what the solver's swept projection and friction assume (they carry contact
    /// points and measure slip with the obstacle's one motion); the union of the groups is
    /// what the solver keeps vertices out of (the earliest contact over all obstacles).
    pub fn to_obstacles_in(&self, base_dir: &Path) -> Result<Vec<Obstacle>, String> {
        if !(self.thickness >= 0.0 && self.friction >= 0.0) {
            return Err("thickness and friction must be ≥ 0".into());
        }
        if self.shape != "compound" {
            if !self.parts.is_empty() || !self.joints.is_empty() {
                return Err(format!(
                    "`part` and `joints` belong to shape = \"compound\", not to a {}",
                    self.shape
                ));
            }
            return Ok(vec![self.to_single_obstacle(base_dir)?]);
        }
        if self.parts.is_empty() {
            return Err("a compound needs at least one [[obstacle.part]]".into());
        }
        let mut groups: Vec<(RigidMotion, Vec<Shape>)> = Vec::new();
        for (j, part) in self.parts.iter().enumerate() {
            let shape = part.to_shape().map_err(|e| format!("part.{j}: {e}"))?;
            let motion = match (&part.joint, part.motion) {
                (Some(_), Some(_)) => {
                    return Err(format!("part.{j}: give `motion` or `joint`, not both"))
                }
                (Some(name), None) => *self.joints.get(name).ok_or_else(|| {
                    let known: Vec<&str> = self.joints.keys().map(String::as_str).collect();
                    format!(
                        "part.{j}: unknown joint `{name}` (this compound has: {})",
                        if known.is_empty() {
                            "none".into()
                        } else {
                            known.join(", ")
                        }
                    )
                })?,
                (None, Some(m)) => m,
                (None, None) => self.motion,
            };
            match groups.iter_mut().find(|(m, _)| *m == motion) {
                Some((_, shapes)) => shapes.push(shape),
                None => groups.push((motion, vec![shape])),
            }
        }
        Ok(groups
            .into_iter()
            .map(|(motion, shapes)| Obstacle {
                shape: Shape::compound(shapes),
                thickness: self.thickness,
                friction: self.friction,
                motion,
            })
            .collect())
    }

    /// The obstacle of a shape other than a compound.
    fn to_single_obstacle(&self, base_dir: &Path) -> Result<Obstacle, String> {
        let s = self.shape.as_str();
        let keys = AnalyticKeys {
            point: self.point,
            normal: self.normal,
            center: self.center,
            radius: self.radius,
            half_extents: self.half_extents,
            a: self.a,
            b: self.b,
        };
        let shape = match s {
            "mesh" => {
                self.check()?;
                let (mesh, source) = self.load_mesh(base_dir)?;
                let resolution = self.resolution.unwrap_or(sdf::DEFAULT_RESOLUTION);
                let padding = self.thickness + default_thickness();
                let grid = SignedDistanceGrid::build(&mesh, resolution, padding, &source)
                    .map_err(|e| format!("mesh: {e}"))?;
                Shape::mesh(grid)
            }
            other => analytic_shape(other, keys)?.ok_or_else(|| {
                format!("unknown shape `{other}` (plane, sphere, box, capsule, mesh, compound)")
            })?,
        };
        Ok(Obstacle {
            shape,
            thickness: self.thickness,
            friction: self.friction,
            motion: self.motion,
        })
    }
}

/// The text of a built-in mesh (`builtin:NAME`).
fn builtin_mesh(name: &str) -> Result<&'static str, String> {
    BUILTIN_MESHES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| *text)
        .ok_or_else(|| {
            let known: Vec<String> = BUILTIN_MESHES
                .iter()
                .map(|(n, _)| format!("{BUILTIN_PREFIX}{n}"))
                .collect();
            format!(
                "unknown built-in mesh `{BUILTIN_PREFIX}{name}` (there is: {})",
                known.join(", ")
            )
        })
}
