//! A run gathered for export: the membranes' triangles and their positions at every selected
//! frame, the obstacles as meshes with a rigid transform per frame, and the scene's camera.

use crate::math::{Real, Vec3};
use crate::model::{Obstacle, Shape};
use crate::render::camera::Bounds;
use crate::render::geometry::{grid_spacing, ground_mesh, tessellate};
use crate::render::{scene_bounds, FrameRange, RenderError, RunDir, View};

/// Segments around the circle of exported spheres and capsules.
const DETAIL: usize = 48;

/// A rigid transform: `p ↦ rotation · p + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    /// Translation [m].
    pub translation: [f32; 3],
    /// Rotation as a unit quaternion `[x, y, z, w]` (glTF's order).
    pub rotation: [f32; 4],
}

/// An obstacle as a mesh in its t = 0 placement and where it is at each frame.
#[derive(Clone, Debug)]
pub struct ObstacleTrack {
    /// `sphere`, `box`, `capsule`, `compound` (all its parts in one mesh), `mesh` or `ground`.
    pub kind: &'static str,
    /// Vertex positions at t = 0 [m].
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals at t = 0.
    pub normals: Vec<[f32; 3]>,
    /// Triangles, counter-clockwise seen from outside (from above for the ground).
    pub triangles: Vec<[u32; 3]>,
    /// One transform per frame for a moving obstacle; `None` when it never moves.
    pub motion: Option<Vec<Rigid>>,
}

/// Everything the exporters write.
#[derive(Clone, Debug)]
pub struct Animation {
    /// The scene's name.
    pub name: String,
    /// Triangles of the membranes.
    pub triangles: Vec<[u32; 3]>,
    /// Positions of every vertex at every exported frame.
    pub frames: Vec<Vec<[f32; 3]>>,
    /// Frame indices of the exported frames (into the run's frames).
    pub frame_indices: Vec<usize>,
    /// Simulated time of each exported frame [s].
    pub times: Vec<f32>,
    /// Frames per second the exported frames are played at.
    pub frame_rate: f32,
    /// The obstacles (planes as a ground square).
    pub obstacles: Vec<ObstacleTrack>,
    /// The scene's camera, if it has one.
    pub camera: Option<View>,
    /// Bounds of the membranes over all exported frames and the finite obstacles.
    pub bounds: Bounds,
    /// Distance between ground grid lines [m] (viewers draw the grid).
    pub grid_spacing: f32,
}

impl Animation {
    /// Reads the frames of `run` in `range`, every `step`-th.
    pub fn from_run(
        run: &RunDir,
        range: &FrameRange,
        step: usize,
    ) -> Result<Animation, RenderError> {
        let selected = run.select(range, step)?;
        let mut frames: Vec<Vec<[f32; 3]>> = Vec::with_capacity(selected.len());
        let mut triangles = Vec::new();
        for (k, f) in selected.iter().enumerate() {
            let mesh = run.load(f)?;
            if k == 0 {
                triangles = mesh.triangles.clone();
            } else if mesh.positions.len() != frames[0].len() || mesh.triangles != triangles {
                return Err(RenderError::Input(format!(
                    "{}: its mesh differs from the first frame's ({} vertices); \
                     an animation needs the same mesh in every frame",
                    f.path.display(),
                    mesh.positions.len()
                )));
            }
            frames.push(
                mesh.positions
                    .iter()
                    .map(|p| p.as_vec3().to_array())
                    .collect(),
            );
        }
        let times: Vec<Real> = selected.iter().map(|f| f.time).collect();
        let obstacles_model = run.obstacles();
        let as_dvec = |p: &Vec<[f32; 3]>| -> Vec<Vec3> {
            p.iter().map(|q| glam::Vec3::from(*q).as_dvec3()).collect()
        };
        let mut bounds = Bounds::EMPTY;
        for (p, &t) in frames.iter().zip(&times) {
            let pts = as_dvec(p);
            bounds.union(&scene_bounds([(&pts[..], t)], &obstacles_model));
        }
        let spacing = grid_spacing(bounds.radius().max(0.05));
        let obstacles = obstacles_model
            .iter()
            .filter_map(|o| track(o, &times, &bounds, spacing))
            .collect();
        Ok(Animation {
            name: run.scene.scene.name.clone(),
            triangles,
            frames,
            frame_indices: selected.iter().map(|f| f.index).collect(),
            times: times.iter().map(|&t| t as f32).collect(),
            frame_rate: (run.frame_rate() / step as Real) as f32,
            obstacles,
            camera: run.scene.scene.camera.as_ref().map(View::from_scene),
            bounds,
            grid_spacing: spacing as f32,
        })
    }

    /// One frame of a simulation in memory (the live viewer's first view): `positions` of
    /// the membranes' `triangles` at `time`, the obstacles placed at `time`; with the index in
    /// `obstacles` of each drawn obstacle.
    pub fn snapshot(
        name: &str,
        triangles: &[[u32; 3]],
        positions: &[Vec3],
        obstacles: &[Obstacle],
        camera: Option<View>,
        time: Real,
    ) -> (Animation, Vec<usize>) {
        let bounds = scene_bounds([(positions, time)], obstacles);
        let spacing = grid_spacing(bounds.radius().max(0.05));
        let (drawn, tracks): (Vec<usize>, Vec<ObstacleTrack>) = obstacles
            .iter()
            .enumerate()
            .filter_map(|(k, o)| Some((k, track(o, &[time], &bounds, spacing)?)))
            .unzip();
        let anim = Animation {
            name: name.to_string(),
            triangles: triangles.to_vec(),
            frames: vec![positions.iter().map(|p| p.as_vec3().to_array()).collect()],
            frame_indices: vec![0],
            times: vec![time as f32],
            frame_rate: 60.0,
            obstacles: tracks,
            camera,
            bounds,
            grid_spacing: spacing as f32,
        };
        (anim, drawn)
    }

    /// Vertices per frame.
    pub fn vertex_count(&self) -> usize {
        self.frames.first().map_or(0, Vec::len)
    }
}

/// Where obstacle `o`'s t = 0 mesh is at time `t`.
pub fn placement(o: &Obstacle, t: Real) -> Rigid {
    let r = glam::DQuat::from_mat3(&o.motion.rotation(t)).normalize();
    Rigid {
        translation: o.motion.apply(Vec3::ZERO, t).as_vec3().to_array(),
        rotation: r.as_quat().to_array(),
    }
}

/// The mesh and per-frame placement of one obstacle.
fn track(o: &Obstacle, times: &[Real], bounds: &Bounds, spacing: Real) -> Option<ObstacleTrack> {
    let (kind, positions, normals, triangles) = match o.shape {
        Shape::Plane { .. } => {
            // the ground square at t = 0 (its motion, if any, is applied per frame as for the
            // other shapes)
            let fixed = Obstacle {
                motion: Default::default(),
                ..o.clone()
            };
            let half = (bounds.radius() * 3.0).max(0.5);
            let g = ground_mesh(&fixed, 0.0, bounds.center(), half, spacing)?;
            ("ground", g.positions, g.normals, g.triangles)
        }
        ref shape => {
            let (p, n, t) = tessellate(shape, DETAIL)?;
            let kind = match shape {
                Shape::Sphere { .. } => "sphere",
                Shape::Box { .. } => "box",
                Shape::Mesh { .. } => "mesh",
                Shape::Compound { .. } => "compound",
                _ => "capsule",
            };
            (kind, p, n, t)
        }
    };
    let motion = (!o.motion.is_fixed()).then(|| times.iter().map(|&t| placement(o, t)).collect());
    Some(ObstacleTrack {
        kind,
        positions: positions.iter().map(|p| p.to_array()).collect(),
        normals: normals.iter().map(|n| n.to_array()).collect(),
        triangles,
        motion,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::RigidMotion;

    #[test]
    fn moving_obstacles_get_a_transform_per_frame() {
        let o = Obstacle {
            shape: Shape::Sphere {
                center: Vec3::new(1.0, 0.0, 0.0),
                radius: 0.5,
            },
            thickness: 0.0,
            friction: 0.0,
            motion: RigidMotion {
                velocity: Vec3::new(0.0, 1.0, 0.0),
                axis: Vec3::Y,
                angular_velocity: 1.0,
                ..Default::default()
            },
        };
        let b = Bounds::of(&[Vec3::ZERO, Vec3::ONE]);
        let t = track(&o, &[0.0, 0.5], &b, 0.1).unwrap();
        let m = t.motion.unwrap();
        assert_eq!(m.len(), 2);
        // the transform maps the t = 0 centre to where the motion puts it
        let q = glam::Quat::from_array(m[1].rotation);
        let c = q * glam::Vec3::new(1.0, 0.0, 0.0) + glam::Vec3::from(m[1].translation);
        let expected = o.motion.apply(Vec3::new(1.0, 0.0, 0.0), 0.5).as_vec3();
        assert!((c - expected).length() < 1e-5, "{c} vs {expected}");
        let fixed = Obstacle {
            motion: RigidMotion::fixed(),
            ..o.clone()
        };
        assert!(track(&fixed, &[0.0], &b, 0.1).unwrap().motion.is_none());
    }

    #[test]
    fn a_swinging_compound_is_one_track_placed_by_its_motion() {
        let o = Obstacle {
            shape: Shape::compound(vec![
                Shape::Capsule {
                    a: Vec3::new(0.1, 0.9, 0.0),
                    b: Vec3::new(0.1, 0.5, 0.0),
                    radius: 0.08,
                },
                Shape::Sphere {
                    center: Vec3::new(0.1, 0.1, 0.0),
                    radius: 0.05,
                },
            ]),
            thickness: 0.0,
            friction: 0.0,
            motion: RigidMotion {
                axis: Vec3::X,
                center: Vec3::new(0.1, 0.9, 0.0),
                swing: crate::model::motion::Swing {
                    amplitude: 30.0,
                    frequency: 1.0,
                },
                ..Default::default()
            },
        };
        let b = Bounds::of(&[Vec3::ZERO, Vec3::ONE]);
        let times = [0.0, 0.1, 0.25, 0.6];
        let t = track(&o, &times, &b, 0.1).unwrap();
        assert_eq!(t.kind, "compound");
        let m = t.motion.unwrap();
        for (k, &time) in times.iter().enumerate() {
            let q = glam::Quat::from_array(m[k].rotation);
            for p in [Vec3::new(0.1, 0.1, 0.0), Vec3::new(0.18, 0.7, 0.0)] {
                let c = q * p.as_vec3() + glam::Vec3::from(m[k].translation);
                let expected = o.motion.apply(p, time).as_vec3();
                assert!(
                    (c - expected).length() < 1e-5,
                    "t {time}: {c} vs {expected}"
                );
            }
        }
    }
}
