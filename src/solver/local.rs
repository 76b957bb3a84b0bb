//! Local step for rigid obstacles: keep every free vertex at distance ≥ thickness from each
//! obstacle (projection onto the thickened surface; [`project_obstacles_swept`] also stops
//! vertices that would pass through an obstacle within the step), then Coulomb friction at the
//! end of a step.
//! Self-contact (issue #3) is a further local step after this one.

use crate::math::{Mat3, Real, Vec3};
use crate::model::obstacle::advancement_tolerance;
use crate::model::obstacle_frame::{ObstacleFrame, PartCull};
use crate::model::Model;
use rayon::prelude::*;

/// The obstacle a vertex touched in the last projection.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ObstacleContact {
    /// Obstacle index + 1 (0: none).
    pub obstacle: u32,
    /// Outward normal of the obstacle where the vertex touched it.
    pub normal: Vec3,
}

/// The Jacobi update `Δ` (`= D⁻¹ r` after one sweep) of a vertex resting on an obstacle,
/// restricted so that it does not push into the obstacle: if `Δ·n < 0`, `Δ ← Δ + λ D⁻¹ n` with
/// `λ ≥ 0` chosen so that `Δ·n = 0` (the constrained minimiser of the local quadratic model). At a fixed point
/// `r = −λ n`: the residual force is a pure contact reaction, as the KKT conditions require.
/// Without it the projection undoes the same inward step every iteration and the iteration
/// never converges for resting contact.
#[inline]
pub fn constrain_update(contact: &ObstacleContact, inverse_diagonal: &Mat3, delta: Vec3) -> Vec3 {
    if contact.obstacle == 0 {
        return delta;
    }
    let n = contact.normal;
    let inward = delta.dot(n);
    if inward >= 0.0 {
        return delta;
    }
    let dn = *inverse_diagonal * n;
    let stiffness = n.dot(dn);
    if stiffness <= 0.0 {
        return delta;
    }
    delta - dn * (inward / stiffness)
}

/// Pushes free vertices out of the thickened obstacles at time `t` and records, per vertex, the
/// obstacle it now rests on (distance within [`touching_tolerance`]), or none.
/// (The solver calls [`project_obstacles_swept`]; the Newton reference projects its line
/// search with this static form.)
pub fn project_obstacles(model: &Model, y: &mut [Vec3], contacts: &mut [ObstacleContact], t: Real) {
    if model.obstacles.is_empty() {
        return;
    }
    y.par_iter_mut()
        .zip(contacts.par_iter_mut())
        .enumerate()
        .for_each(|(i, (p, c))| {
            *c = ObstacleContact::default();
            if model.kinematic[i] {
                return;
            }
            *c = project_vertex(model, model.membrane(i).thickness, p, t);
        });
}

/// Vertex `v`'s position `p` pushed out of the thickened obstacles at time `t` (unchanged for
/// a kinematic vertex or one that is clear): the feasible-set projection of the self-contact
/// local step ([`crate::contact::local_step::barrier_descent`]).
pub fn obstacle_clear_position(model: &Model, v: usize, p: Vec3, t: Real) -> Vec3 {
    let mut q = p;
    if !model.kinematic[v] {
        project_vertex(model, model.membrane(v).thickness, &mut q, t);
    }
    q
}

/// The static projection of one free vertex of membrane thickness `xi` at time `t`, and the
/// obstacle it then rests on.
fn project_vertex(model: &Model, xi: Real, p: &mut Vec3, t: Real) -> ObstacleContact {
    // a few rounds so that a vertex between two obstacles satisfies both when it can
    for _ in 0..3 {
        let mut pushed = false;
        for o in &model.obstacles {
            let (d, n) = o.distance_at(*p, t);
            let d = d - xi;
            if d < 0.0 {
                *p -= n * d;
                pushed = true;
            }
        }
        if !pushed {
            break;
        }
    }
    let mut contact = ObstacleContact::default();
    for (k, o) in model.obstacles.iter().enumerate() {
        let (d, n) = o.distance_at(*p, t);
        if d - xi <= touching_tolerance(o.thickness + xi) {
            contact = ObstacleContact {
                obstacle: k as u32 + 1,
                normal: n,
            };
        }
    }
    contact
}

/// Per free vertex, how far it can move from `start` within the step without any obstacle
/// deciding anything in [`project_obstacles_swept`] (no contact along the path, none at its
/// end): `min_k (d_k(start) − (thickness_k + ξ) − 2 tol_k) / L_k` over the obstacles, with
/// `tol_k` the advancement tolerance (above the touching tolerance) and `L_k` the distance's
/// Lipschitz bound; kinematic vertices get 0. Only for fixed obstacles: where one moves (it
/// can come to any vertex), or where there are none (the projection does nothing then),
/// `reach` is left empty, which skips no vertex. One distance per vertex and obstacle, once
/// per step, against several per iteration.
pub fn obstacle_free_reach(model: &Model, start: &[Vec3], reach: &mut Vec<Real>) {
    reach.clear();
    if model.obstacles.is_empty() || model.obstacles.iter().any(|o| !o.motion.is_fixed()) {
        return;
    }
    reach.resize(start.len(), 0.0);
    reach.par_iter_mut().enumerate().for_each(|(i, r)| {
        if model.kinematic[i] {
            return;
        }
        let xi = model.membrane(i).thickness;
        *r = model
            .obstacles
            .iter()
            .map(|o| {
                let clearance = o.thickness + xi;
                let (d, _) = o.distance_at(start[i], 0.0);
                let gap = d - xi - 2.0 * advancement_tolerance(clearance);
                (gap / o.shape.lipschitz()).max(0.0)
            })
            .fold(Real::INFINITY, Real::min);
        if !r.is_finite() {
            *r = 0.0; // a failed evaluation decides nothing
        }
    });
}

/// Swept (continuous) obstacle projection: like [`project_obstacles`], but a free vertex that
/// moves from `start[i]` (time `t0`, the step's start) to `y[i]` (time `t1`) and reaches a
/// thickened obstacle on the way ([`Obstacle::first_contact`](crate::model::Obstacle::first_contact), the earliest over all obstacles) is first
/// put back on the side it came from: at the contact point carried by the obstacle's motion to
/// `t1`, plus the rest of its displacement without its component into the obstacle (so it can
/// slide). That displacement is swept again against the obstacles at `t1` (a slide over a thin
/// edge stops there), then the static projection of [`project_obstacles`] runs at `t1` and
/// records the contacts in the same way. A fast vertex therefore cannot tunnel through a thin
/// or small obstacle within one step, which the static projection allows.
///
/// `Solver` calls it after the predictor and after every iteration, with `start` the positions
/// at the step's start.
///
/// Each obstacle's transforms at `t0` and `t1` are evaluated once per call
/// ([`ObstacleFrame`]); per vertex, obstacles whose bounding box is out of reach are skipped and
/// only the parts of a compound that can be the closest near the vertex are evaluated
/// ([`PartCull`]). The result is bit-identical to [`project_obstacles_swept_reference`].
///
/// A vertex that moved less than its `reach` ([`obstacle_free_reach`]; an empty `reach`: none)
/// from `start` is left alone: for it the projection provably changes nothing and records no
/// contact, so skipping it keeps the result bit-identical.
pub fn project_obstacles_swept(
    model: &Model,
    start: &[Vec3],
    reach: &[Real],
    y: &mut [Vec3],
    contacts: &mut [ObstacleContact],
    t0: Real,
    t1: Real,
) {
    if model.obstacles.is_empty() {
        return;
    }
    if model.obstacles.len() > MAX_CACHED_OBSTACLES {
        return project_obstacles_swept_reference(model, start, y, contacts, t0, t1);
    }
    let frames: Vec<ObstacleFrame> = model
        .obstacles
        .iter()
        .map(|o| ObstacleFrame::new(o, t0, t1))
        .collect();
    let frames = &frames[..];
    y.par_iter_mut()
        .zip(contacts.par_iter_mut())
        .enumerate()
        .for_each(|(i, (p, c))| {
            *c = ObstacleContact::default();
            if model.kinematic[i] || reach.get(i).is_some_and(|&r| (*p - start[i]).length() < r) {
                return;
            }
            let xi = model.membrane(i).thickness;
            // culling state on the stack, sized for the model (small models clear less)
            *c = if frames.len() <= 4 {
                swept_vertex::<4>(frames, xi, start[i], p, t0, t1)
            } else {
                swept_vertex::<MAX_CACHED_OBSTACLES>(frames, xi, start[i], p, t0, t1)
            };
        });
}

/// One free vertex of [`project_obstacles_swept`] (`N ≥ frames.len()`).
fn swept_vertex<const N: usize>(
    frames: &[ObstacleFrame],
    xi: Real,
    start: Vec3,
    p: &mut Vec3,
    t0: Real,
    t1: Real,
) -> ObstacleContact {
    let mut culls = [PartCull::NONE; N];
    let culls = &mut culls[..frames.len()];
    if let Some((s, k)) = earliest_contact_in(frames, culls, xi, 1.0, start, *p, false) {
        let f = &frames[k];
        let ts = t0 + s * (t1 - t0);
        let body = f.body_point(start + (*p - start) * s, ts);
        let (_, n0) = f.shape_distance(body, &mut culls[k]);
        let q = f.world_point_at_end(body);
        let n = f.rotation_at_end() * n0;
        let rest = *p - q;
        let leaving = rest.dot(n) >= 0.0;
        let slide = rest - n * rest.dot(n).min(0.0);
        // see project_obstacles_swept_reference
        let g =
            earliest_contact_in(frames, culls, xi, 0.5, q, q + slide, true).map_or(1.0, |(g, _)| g);
        *p = q + slide * g;
        let o = f.obstacle;
        let (d, n) = f.distance_at_end(*p, &mut culls[k]);
        let d = d - xi;
        if d < advancement_tolerance(o.thickness + xi) && !leaving {
            *p -= n * d;
        }
    }
    project_vertex_in(frames, culls, xi, p)
}

/// Obstacles a vertex keeps [`PartCull`]s for on the stack; models with more take the
/// uncached path.
const MAX_CACHED_OBSTACLES: usize = 16;

/// [`earliest_contact_reference`] through the frames: over the step, or (`at_end`) within
/// its end.
fn earliest_contact_in(
    frames: &[ObstacleFrame],
    culls: &mut [PartCull],
    xi: Real,
    fraction: Real,
    a: Vec3,
    b: Vec3,
    at_end: bool,
) -> Option<(Real, usize)> {
    let mut best: Option<(Real, usize)> = None;
    let length = (b - a).length();
    for (k, (f, cull)) in frames.iter().zip(culls.iter_mut()).enumerate() {
        let thickness = f.obstacle.thickness;
        let xi = fraction * (thickness + xi) - thickness;
        let found = if at_end {
            f.first_contact_at_end(xi, a, b, cull)
        } else {
            f.first_contact_of(xi, a, b, length, cull)
        };
        if let Some(s) = found {
            if best.is_none_or(|(b, _)| s < b) {
                best = Some((s, k));
            }
        }
    }
    best
}

/// [`project_vertex`] at the step's end through the frames. Obstacles provably beyond the
/// touching tolerance are not evaluated, and a round that pushed nothing leaves the final
/// contact pass the values it already has.
fn project_vertex_in(
    frames: &[ObstacleFrame],
    culls: &mut [PartCull],
    xi: Real,
    p: &mut Vec3,
) -> ObstacleContact {
    let mut seen = [None; MAX_CACHED_OBSTACLES];
    let mut settled = false;
    for _ in 0..3 {
        let mut pushed = false;
        for (k, (f, cull)) in frames.iter().zip(culls.iter_mut()).enumerate() {
            let limit = touching_tolerance(f.obstacle.thickness + xi);
            let found = f.distance_at_end_unless_beyond(*p, xi, limit, cull);
            seen[k] = found;
            if let Some((d, n)) = found {
                let d = d - xi;
                if d < 0.0 {
                    *p -= n * d;
                    pushed = true;
                }
            }
        }
        if !pushed {
            settled = true;
            break;
        }
    }
    let mut contact = ObstacleContact::default();
    for (k, (f, cull)) in frames.iter().zip(culls.iter_mut()).enumerate() {
        let limit = touching_tolerance(f.obstacle.thickness + xi);
        let found = if settled {
            seen[k]
        } else {
            f.distance_at_end_unless_beyond(*p, xi, limit, cull)
        };
        if let Some((d, n)) = found {
            if d - xi <= limit {
                contact = ObstacleContact {
                    obstacle: k as u32 + 1,
                    normal: n,
                };
            }
        }
    }
    contact
}

/// The uncached reference of [`project_obstacles_swept`]: the same projection through the
/// plain [`Obstacle`](crate::model::Obstacle) queries (every transform evaluated per query,
/// every part of a compound per evaluation). Tests check that both agree bit for bit.
pub fn project_obstacles_swept_reference(
    model: &Model,
    start: &[Vec3],
    y: &mut [Vec3],
    contacts: &mut [ObstacleContact],
    t0: Real,
    t1: Real,
) {
    if model.obstacles.is_empty() {
        return;
    }
    y.par_iter_mut()
        .zip(contacts.par_iter_mut())
        .enumerate()
        .for_each(|(i, (p, c))| {
            *c = ObstacleContact::default();
            if model.kinematic[i] {
                return;
            }
            let xi = model.membrane(i).thickness;
            if let Some((s, k)) = earliest_contact_reference(model, xi, 1.0, start[i], *p, t0, t1) {
                let o = &model.obstacles[k];
                let ts = t0 + s * (t1 - t0);
                let body = o.motion.inverse_apply(start[i] + (*p - start[i]) * s, ts);
                let (_, n0) = o.shape.signed_distance(body);
                let q = o.motion.apply(body, t1);
                let n = o.motion.rotation(t1) * n0;
                let rest = *p - q;
                let leaving = rest.dot(n) >= 0.0;
                let slide = rest - n * rest.dot(n).min(0.0);
                // the slide, swept against the obstacles as they are at t1; it starts on the
                // thickened surface, so it is stopped only where it would come within half the
                // clearance of an obstacle (across a thin edge, say), and the static projection
                // below handles the rest from the right side
                let f = earliest_contact_reference(model, xi, 0.5, q, q + slide, t1, t1)
                    .map_or(1.0, |(f, _)| f);
                *p = q + slide * f;
                // advancement stops within its tolerance of the surface: land on it — unless
                // the vertex was leaving (a vertex starting within the tolerance would
                // otherwise be put back on the surface every iteration: sticking)
                let (d, n) = o.distance_at(*p, t1);
                let d = d - xi;
                if d < advancement_tolerance(o.thickness + xi) && !leaving {
                    *p -= n * d;
                }
            }
            *c = project_vertex(model, xi, p, t1);
        });
}

/// The earliest [`Obstacle::first_contact`](crate::model::Obstacle::first_contact) over all
/// obstacles, `(s, obstacle index)`, for the clearance `fraction × (obstacle thickness + xi)`.
fn earliest_contact_reference(
    model: &Model,
    xi: Real,
    fraction: Real,
    a: Vec3,
    b: Vec3,
    t0: Real,
    t1: Real,
) -> Option<(Real, usize)> {
    let mut best: Option<(Real, usize)> = None;
    for (k, o) in model.obstacles.iter().enumerate() {
        let xi = fraction * (o.thickness + xi) - o.thickness;
        if let Some(s) = o.first_contact(xi, a, b, t0, t1) {
            if best.is_none_or(|(b, _)| s < b) {
                best = Some((s, k));
            }
        }
    }
    best
}

/// Distance from the thickened surface below which a vertex counts as resting on it [m].
#[inline]
pub fn touching_tolerance(clearance: Real) -> Real {
    1e-3 * clearance.max(1e-6)
}

/// Coulomb friction for vertices in obstacle contact: the tangential displacement relative to
/// the obstacle over the step is reduced by `μ δₙ`, where `δₙ = (y − ỹ)·n ≥ 0` is how far the
/// contact pushed the vertex out along the normal (h² × normal force / m); if it is smaller than
/// `μ δₙ` the vertex sticks. Returns the number of vertices in contact.
pub fn apply_friction(
    model: &Model,
    start: &[Vec3],
    predicted: &[Vec3],
    y: &mut [Vec3],
    contacts: &[ObstacleContact],
    t0: Real,
    t1: Real,
) -> usize {
    if model.obstacles.is_empty() {
        return 0;
    }
    let frames: Vec<ObstacleFrame> = model
        .obstacles
        .iter()
        .map(|o| ObstacleFrame::new(o, t0, t1))
        .collect();
    let touching: Vec<bool> = y
        .par_iter_mut()
        .enumerate()
        .map(|(i, p)| {
            let c = contacts[i];
            if model.kinematic[i] || c.obstacle == 0 {
                return false;
            }
            let f = &frames[c.obstacle as usize - 1];
            let o = f.obstacle;
            let mut cull = PartCull::NONE;
            let xi = model.membrane(i).thickness;
            let (d, n) = f.distance_at_end(*p, &mut cull);
            if d - xi > touching_tolerance(o.thickness + xi) {
                return false;
            }
            let push = (*p - predicted[i]).dot(n).max(0.0);
            // displacement relative to the obstacle's material point that was under the vertex
            let body_point = f.body_point_at_start(start[i]);
            let relative = *p - f.world_point_at_end(body_point);
            let tangential = relative - n * relative.dot(n);
            let slip = tangential.length();
            let limit = o.friction * push;
            if slip <= limit {
                *p -= tangential;
            } else if slip > 0.0 {
                *p -= tangential * (limit / slip);
            }
            // friction moves along the tangent plane; stay outside curved obstacles
            let (d, n) = f.distance_at_end(*p, &mut cull);
            let d = d - xi;
            if d < 0.0 {
                *p -= n * d;
            }
            true
        })
        .collect();
    touching.iter().filter(|&&b| b).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generators;
    use crate::model::{
        MembraneParams, ModelBuilder, Obstacle, RigidMotion, Shape, SignedDistanceGrid,
    };

    const XI: Real = 0.001;
    const H: Real = 1.0 / 60.0;

    fn model_with(shape: Shape, motion: RigidMotion) -> Model {
        let mut b = ModelBuilder::new();
        let params = MembraneParams {
            thickness: XI,
            ..Default::default()
        };
        b.add_membrane(&generators::rectangle_grid(0.01, 0.01, 3, 3), &params)
            .unwrap();
        b.add_obstacle(Obstacle {
            shape,
            thickness: 0.0,
            friction: 0.0,
            motion,
        });
        b.build().unwrap()
    }

    fn shapes() -> Vec<(&'static str, Shape)> {
        vec![
            (
                "thin box",
                Shape::Box {
                    center: Vec3::ZERO,
                    half_extents: Vec3::new(0.5, 0.002, 0.5),
                },
            ),
            (
                "small sphere",
                Shape::Sphere {
                    center: Vec3::ZERO,
                    radius: 0.02,
                },
            ),
            (
                "mesh ball",
                Shape::mesh(
                    SignedDistanceGrid::build(&generators::sphere_shell(0.02, 3), 24, 0.01, "b")
                        .unwrap(),
                ),
            ),
        ]
    }

    /// Vertices shot downwards at 9 m/s through the obstacle within one step.
    fn shot(model: &Model) -> (Vec<Vec3>, Vec<Vec3>) {
        let start: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| *p + Vec3::new(0.0, 0.08, 0.0))
            .collect();
        let end = model
            .rest_positions
            .iter()
            .map(|p| *p - Vec3::new(0.0, 0.07, 0.0))
            .collect();
        (start, end)
    }

    #[test]
    fn the_static_projection_lets_fast_vertices_tunnel() {
        for (name, shape) in shapes() {
            let model = model_with(shape, RigidMotion::fixed());
            let (_, mut y) = shot(&model);
            let before = y.clone();
            let mut contacts = vec![ObstacleContact::default(); y.len()];
            project_obstacles(&model, &mut y, &mut contacts, H);
            assert_eq!(
                y, before,
                "{name}: the end points are outside, nothing moves"
            );
            assert!(y.iter().all(|p| p.y < -0.05), "{name}: tunnelled");
        }
    }

    #[test]
    fn the_swept_projection_stops_them_on_the_side_they_came_from() {
        for (name, shape) in shapes() {
            let model = model_with(shape, RigidMotion::fixed());
            let (start, mut y) = shot(&model);
            let mut contacts = vec![ObstacleContact::default(); y.len()];
            project_obstacles_swept(&model, &start, &[], &mut y, &mut contacts, 0.0, H);
            let o = &model.obstacles[0];
            for (i, p) in y.iter().enumerate() {
                let gap = o.distance_at(*p, H).0 - XI;
                assert!(p.y > 0.0, "{name}: vertex {i} went through to {p}");
                assert!(gap >= -1e-9, "{name}: vertex {i} inside ({gap})");
                // off-centre vertices of the round shapes slide off along the tangent plane;
                // the one hitting the top head-on (the centre, 4) and all on the box stay on it
                // (on the faceted, interpolated ball the normal at the top tilts a little, so
                // even the centre vertex slides a bit)
                if name != "mesh ball" && (i == 4 || name == "thin box") {
                    assert!(gap <= 0.2 * XI, "{name}: vertex {i} stopped early ({gap})");
                    assert_eq!(contacts[i].obstacle, 1, "{name}: vertex {i}");
                } else {
                    continue;
                }
                assert!(contacts[i].normal.y > 0.5, "{name}: vertex {i}");
            }
        }
    }

    #[test]
    fn swept_projection_handles_moving_obstacles_sliding_and_misses() {
        // a thin box rising at 12 m/s sweeps through resting vertices within one step
        let thin = Shape::Box {
            center: Vec3::new(0.0, -0.05, 0.0),
            half_extents: Vec3::new(0.5, 0.002, 0.5),
        };
        let rising = RigidMotion {
            velocity: Vec3::new(0.0, 12.0, 0.0),
            ..Default::default()
        };
        let model = model_with(thin.clone(), rising);
        let start = model.rest_positions.clone();
        let mut y = start.clone();
        let mut contacts = vec![ObstacleContact::default(); y.len()];
        project_obstacles(&model, &mut y.clone(), &mut contacts, H);
        assert!(
            contacts.iter().all(|c| c.obstacle == 0),
            "the box is past them at t1"
        );
        project_obstacles_swept(&model, &start, &[], &mut y, &mut contacts, 0.0, H);
        let top = -0.05 + 12.0 * H + 0.002;
        for p in &y {
            assert!((p.y - (top + XI)).abs() < 0.2 * XI, "carried on top: {p}");
        }
        // resting on a fixed box and sliding along it: the slide is kept
        let model = model_with(thin, RigidMotion::fixed());
        let start: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| Vec3::new(p.x, -0.05 + 0.002 + XI, p.z))
            .collect();
        let mut y: Vec<Vec3> = start
            .iter()
            .map(|p| *p + Vec3::new(0.01, -0.001, 0.0))
            .collect();
        project_obstacles_swept(&model, &start, &[], &mut y, &mut contacts, 0.0, H);
        for (p, s) in y.iter().zip(&start) {
            assert!(
                (p.x - s.x - 0.01).abs() < 1e-9 && (p.y - s.y).abs() < 1e-9,
                "{p}"
            );
        }
        // paths beside a small sphere are left alone
        let model = model_with(
            Shape::Sphere {
                center: Vec3::new(0.5, 0.0, 0.0),
                radius: 0.02,
            },
            RigidMotion::fixed(),
        );
        let (start, mut y) = shot(&model);
        let before = y.clone();
        project_obstacles_swept(&model, &start, &[], &mut y, &mut contacts, 0.0, H);
        assert_eq!(y, before);
        assert!(contacts.iter().all(|c| c.obstacle == 0));
    }

    /// A vertex resting 1 cm above a big part of a compound and shot through a small part
    /// 10 cm above it within one step is stopped below the small part (the culling keeps every
    /// part the path can reach), fixed and swinging, and bit for bit as the reference.
    #[test]
    fn a_fast_vertex_is_stopped_by_a_small_part_far_from_its_closest_one() {
        use crate::model::motion::Swing;
        let compound = Shape::compound(vec![
            Shape::Sphere {
                center: Vec3::new(0.0, -0.3, 0.0),
                radius: 0.29,
            },
            Shape::Capsule {
                a: Vec3::new(1.5, 0.0, 0.0),
                b: Vec3::new(1.6, 0.0, 0.0),
                radius: 0.05,
            },
            Shape::Sphere {
                center: Vec3::new(0.0, 0.1, 0.0),
                radius: 0.004,
            },
        ]);
        let swinging = RigidMotion {
            axis: Vec3::Z,
            center: Vec3::new(0.0, -0.3, 0.0),
            swing: Swing {
                amplitude: 1.0,
                frequency: 2.0,
            },
            ..Default::default()
        };
        for motion in [RigidMotion::fixed(), swinging] {
            let model = model_with(compound.clone(), motion);
            let start = model.rest_positions.clone();
            let (t0, t1) = (0.1, 0.1 + H);
            let small = Vec3::new(0.0, 0.1, 0.0);
            let aim = (motion.apply(small, 0.5 * (t0 + t1)) - start[4]) * 2.0;
            let y: Vec<Vec3> = start.iter().map(|p| *p + aim).collect();
            let (mut a, mut b) = (y.clone(), y.clone());
            let mut ca = vec![ObstacleContact::default(); y.len()];
            let mut cb = ca.clone();
            project_obstacles_swept(&model, &start, &[], &mut a, &mut ca, t0, t1);
            project_obstacles_swept_reference(&model, &start, &mut b, &mut cb, t0, t1);
            assert_eq!(a, b, "{motion:?}");
            // the centre vertex heads straight at the small sphere
            let o = &model.obstacles[0];
            let centre = motion.apply(small, t1);
            assert!(
                a[4].y < centre.y - 0.004,
                "{motion:?}: went through to {}",
                a[4]
            );
            assert!(
                o.distance_at(a[4], t1).0 - XI >= -1e-9,
                "{motion:?}: inside"
            );
            assert_eq!(ca[4].obstacle, 1, "{motion:?}");
            assert!(ca[4].normal.y < -0.5, "{motion:?}: {}", ca[4].normal);
        }
    }

    /// Skipping the vertices that moved less than their obstacle-free reach changes nothing:
    /// on the cloth-over-ball's states over its first steps, with iterates pushed by up to 0.6 m,
    /// 3 cm or 3 mm in random directions (into the ball and the ground, past it, along it), the positions
    /// and contacts are bit for bit those of the uncached reference, while most vertices of
    /// the falling cloth are skipped; a moving obstacle gives every vertex a reach of 0.
    #[test]
    fn skipping_vertices_out_of_every_obstacles_reach_changes_nothing() {
        use crate::solver::Solver;
        let loaded = crate::scene::load(
            "cloth-over-ball",
            &[
                "quality=ci".to_string(),
                "membrane.transform.translate=[0.0, 0.255, 0.0]".into(),
            ],
        )
        .unwrap();
        let built = loaded.build().unwrap();
        let model = &built.model;
        let mut state = built.state.clone();
        let mut solver = Solver::new(model, loaded.scene.solver_params(), &state);
        let (mut skipped, mut projected, mut reach) = (0, 0, Vec::new());
        let mut seed = 12345_u64;
        let mut random = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for step in 0..30 {
            let (t0, t1) = (state.time, state.time + H);
            obstacle_free_reach(model, &state.positions, &mut reach);
            let scale = [0.6, 0.03, 0.003][step % 3];
            let y: Vec<Vec3> = state
                .positions
                .iter()
                .map(|p| *p + Vec3::new(random(), random() - 0.3, random()) * scale)
                .collect();
            let (mut a, mut b) = (y.clone(), y.clone());
            let mut ca = vec![ObstacleContact::default(); y.len()];
            let mut cb = ca.clone();
            project_obstacles_swept(model, &state.positions, &reach, &mut a, &mut ca, t0, t1);
            project_obstacles_swept_reference(model, &state.positions, &mut b, &mut cb, t0, t1);
            let differ = (0..y.len()).find(|&i| a[i] != b[i] || ca[i] != cb[i]);
            assert!(
                differ.is_none(),
                "step {step}, vertex {differ:?}: {:?} vs the reference's {:?}",
                differ.map(|i| (a[i], ca[i])),
                differ.map(|i| (b[i], cb[i]))
            );
            for (i, p) in y.iter().enumerate() {
                if (*p - state.positions[i]).length() < reach[i] {
                    skipped += 1;
                } else {
                    projected += 1;
                }
            }
            solver.step(model, &mut state).unwrap();
        }
        assert!(projected > 1000, "{projected} vertices were projected");
        assert!(skipped > 1000, "{skipped} vertices were skipped");
        // a moving obstacle can come to any vertex
        let moving = model_with(
            Shape::Sphere {
                center: Vec3::ZERO,
                radius: 0.1,
            },
            RigidMotion {
                velocity: Vec3::new(0.0, 1.0, 0.0),
                ..Default::default()
            },
        );
        obstacle_free_reach(&moving, &moving.rest_positions, &mut reach);
        assert!(reach.iter().all(|&r| r == 0.0));
    }

    /// The solver's swept obstacle projection (transforms cached per call, far obstacles and
    /// compound parts culled) gives bit for bit the positions and contacts of the uncached
    /// reference, on the skirt's states over its first steps (the legs swinging) and on iterates
    /// pulled into the avatar and perturbed by up to 5 cm, so that vertices cross parts within a
    /// step.
    #[test]
    fn the_culled_swept_projection_matches_the_uncached_reference_on_the_skirt() {
        use crate::solver::Solver;
        let loaded = crate::scene::load("skirt", &["quality=ci".to_string()]).unwrap();
        let built = loaded.build().unwrap();
        let model = &built.model;
        let mut state = built.state.clone();
        let params = loaded.scene.solver_params();
        let h = params.time_step;
        let mut solver = Solver::new(model, params, &state);
        let mut seed = 11u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as Real / (1u64 << 53) as Real - 0.5
        };
        let n = model.vertex_count();
        let (mut touched, mut moved) = (0, 0);
        for step in 0..120 {
            if step % 10 == 0 {
                let (t0, t1) = (state.time, state.time + h);
                for (scale, pull) in [(0.0, 0.0), (0.002, 0.3), (0.02, 0.6), (0.1, 0.3)] {
                    // towards the avatar's axis and down (by up to 18 cm), into its parts
                    let start = state.positions.clone();
                    let y: Vec<Vec3> = start
                        .iter()
                        .zip(&state.velocities)
                        .map(|(p, v)| {
                            let towards = Vec3::new(-p.x, -0.3, -p.z) * pull;
                            *p + *v * h + towards + Vec3::new(next(), next(), next()) * scale
                        })
                        .collect();
                    let (mut a, mut b) = (y.clone(), y.clone());
                    let mut ca = vec![ObstacleContact::default(); n];
                    let mut cb = ca.clone();
                    project_obstacles_swept(model, &start, &[], &mut a, &mut ca, t0, t1);
                    project_obstacles_swept_reference(model, &start, &mut b, &mut cb, t0, t1);
                    for i in 0..n {
                        let at = format!("step {step}, scale {scale}, pull {pull}: vertex {i}");
                        let bits = |v: Vec3| v.to_array().map(Real::to_bits);
                        assert_eq!(bits(a[i]), bits(b[i]), "{at}");
                        assert_eq!(ca[i].obstacle, cb[i].obstacle, "{at}");
                        assert_eq!(bits(ca[i].normal), bits(cb[i].normal), "{at}");
                    }
                    touched += ca.iter().filter(|c| c.obstacle != 0).count();
                    moved += a.iter().zip(&y).filter(|(p, q)| p != q).count();
                }
            }
            solver.step(model, &mut state).unwrap();
        }
        assert!(
            touched > 200 && moved > 1000,
            "{touched} contacts, {moved} moved"
        );
    }
}
