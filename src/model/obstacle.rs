//! Signed-distance obstacles (analytic plane, sphere, box, capsule; closed triangle meshes through
//! a [`SignedDistanceGrid`]; compounds: the union of several of these, e.g. an avatar built from
//! capsules, spheres and boxes) with thickness, friction and scripted rigid motion. The solver
//! keeps membrane vertices at distance ≥ `thickness`.

use super::motion::RigidMotion;
use super::sdf::SignedDistanceGrid;
use crate::math::{Real, Vec3};
use std::sync::Arc;

/// The shape of an obstacle, in its t = 0 placement [m].
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Half-space `{p : (p − point)·normal ≤ 0}` is solid.
    Plane {
        /// A point on the plane.
        point: Vec3,
        /// Outward normal (normalised on use).
        normal: Vec3,
    },
    /// Solid ball.
    Sphere {
        /// Centre.
        center: Vec3,
        /// Radius.
        radius: Real,
    },
    /// Solid axis-aligned box (rotate it with its motion).
    Box {
        /// Centre.
        center: Vec3,
        /// Half the edge lengths.
        half_extents: Vec3,
    },
    /// Solid capsule: all points within `radius` of the segment `a`–`b`.
    Capsule {
        /// First end of the axis.
        a: Vec3,
        /// Second end of the axis.
        b: Vec3,
        /// Radius.
        radius: Real,
    },
    /// Solid bounded by a closed triangle mesh, as a sampled signed distance field (shared, so
    /// that cloning a model does not copy the grid). The grid holds the mesh for drawing.
    Mesh {
        /// The field, built from the mesh in its t = 0 placement.
        grid: Arc<SignedDistanceGrid>,
    },
    /// The union of rigidly joined parts (an avatar of capsules, spheres and boxes): the signed
    /// distance is the minimum over the parts and the normal that of the closest part. Outside
    /// every part this is the exact distance to the union (and its gradient), inside it is
    /// negative (the depth in the deepest part, not the distance to the union's surface); it is
    /// `max λ_part`-Lipschitz everywhere, so conservative advancement stays conservative.
    /// Parts moving relative to each other are separate obstacles, one compound per rigid
    /// group (see `scene::ObstacleSpec::to_obstacles_in`).
    Compound {
        /// The parts, in their t = 0 placement (never empty when built from a scene).
        parts: Arc<[Shape]>,
    },
}

impl Shape {
    /// A mesh shape from its grid.
    pub fn mesh(grid: SignedDistanceGrid) -> Shape {
        Shape::Mesh {
            grid: Arc::new(grid),
        }
    }

    /// The union of `parts`.
    pub fn compound(parts: Vec<Shape>) -> Shape {
        Shape::Compound {
            parts: parts.into(),
        }
    }

    /// A bound `L ≥ ‖∇d‖` of the signed distance: 1 for the exact analytic distances,
    /// [`SignedDistanceGrid::LIPSCHITZ`] for interpolated grids, the largest of its parts' for a
    /// compound (a minimum of L-Lipschitz functions is L-Lipschitz). Conservative advancement
    /// divides its steps by it.
    pub fn lipschitz(&self) -> Real {
        match self {
            Shape::Mesh { .. } => SignedDistanceGrid::LIPSCHITZ,
            Shape::Compound { parts } => parts.iter().map(Shape::lipschitz).fold(1.0, Real::max),
            _ => 1.0,
        }
    }

    /// Signed distance (negative inside) and outward unit normal at `p`.
    pub fn signed_distance(&self, p: Vec3) -> (Real, Vec3) {
        match *self {
            Shape::Mesh { ref grid } => grid.signed_distance(p),
            Shape::Compound { ref parts } => {
                // an empty compound is nowhere (a large finite distance, not infinity, which
                // conservative advancement would read as a failed evaluation)
                let mut best = (Real::MAX, Vec3::Y);
                for part in parts.iter() {
                    let (d, n) = part.signed_distance(p);
                    if d < best.0 {
                        best = (d, n);
                    }
                }
                best
            }
            Shape::Plane { point, normal } => {
                let n = normal.normalize();
                ((p - point).dot(n), n)
            }
            Shape::Sphere { center, radius } => {
                let d = p - center;
                let len = d.length();
                let n = if len > 0.0 { d / len } else { Vec3::Y };
                (len - radius, n)
            }
            Shape::Box {
                center,
                half_extents,
            } => box_distance(p - center, half_extents),
            Shape::Capsule { a, b, radius } => {
                let ab = b - a;
                let t = if ab.length_squared() > 0.0 {
                    ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = p - (a + ab * t);
                let len = d.length();
                let n = if len > 0.0 { d / len } else { Vec3::Y };
                (len - radius, n)
            }
        }
    }
}

fn box_distance(q: Vec3, h: Vec3) -> (Real, Vec3) {
    let d = q.abs() - h;
    let outside = d.max(Vec3::ZERO);
    let out_len = outside.length();
    if out_len > 0.0 {
        let n = (outside * q.signum()) / out_len;
        return (out_len, n);
    }
    // inside: nearest face
    let (axis, dist) = if d.x >= d.y && d.x >= d.z {
        (0, d.x)
    } else if d.y >= d.z {
        (1, d.y)
    } else {
        (2, d.z)
    };
    let mut n = Vec3::ZERO;
    n[axis] = if q[axis] >= 0.0 { 1.0 } else { -1.0 };
    (dist, n)
}

/// Most conservative-advancement steps per vertex and obstacle; a path still approaching after
/// that many counts as touching where it got to (the safe answer).
pub const MAX_ADVANCEMENT_STEPS: usize = 64;

/// Where a gap affine in s — `g0` at 0, `g1` at 1 — comes within `tolerance`: 0 where it starts
/// within, else the first `s ∈ [0, 1]` where it is `tolerance/2`, the middle of the band that
/// conservative advancement stops in (`Some(None)`: never; `None`: a gap is not finite). A static path against
/// a plane has such a gap, where conservative advancement would crawl: a path along the plane
/// at a small gap takes [`MAX_ADVANCEMENT_STEPS`] advances of `gap/|b − a|`, then counts as a
/// contact where there is none.
pub fn affine_first_contact(g0: Real, g1: Real, tolerance: Real) -> Option<Option<Real>> {
    if !(g0.is_finite() && g1.is_finite()) {
        return None;
    }
    let level = 0.5 * tolerance;
    Some(if g0 <= tolerance {
        Some(0.0)
    } else if g1 > level {
        None
    } else {
        Some((g0 - level) / (g0 - g1))
    })
}

/// Where a point moving linearly from `qa` to `qb` in the body frame of a plane or a sphere
/// comes within `clearance + tolerance` of it, exactly, as [`affine_first_contact`] answers
/// (`Some(None)`: never; `None`: another shape, or a position that is not finite): the gap of
/// a plane is affine in s, a sphere's first reaches `tolerance/2` at a root of
/// `|w + s u|² = ρ²`. Where the
/// path runs along the surface at a small gap, conservative advancement crawls (up to
/// [`MAX_ADVANCEMENT_STEPS`] advances of `gap/|b − a|`, then a contact where there is none).
pub fn exact_first_contact(
    shape: &Shape,
    (qa, qb): (Vec3, Vec3),
    clearance: Real,
    tolerance: Real,
) -> Option<Option<Real>> {
    match *shape {
        Shape::Plane { .. } => {
            let gap = |q: Vec3| shape.signed_distance(q).0 - clearance;
            affine_first_contact(gap(qa), gap(qb), tolerance)
        }
        Shape::Sphere { center, radius } => {
            let (w, u) = (qa - center, qb - qa);
            if !(w.is_finite() && u.is_finite()) {
                return None;
            }
            if w.length() - radius - clearance <= tolerance {
                return Some(Some(0.0));
            }
            let rho = radius + clearance + 0.5 * tolerance;
            let (a, b, c) = (u.dot(u), w.dot(u), w.dot(w) - rho * rho);
            let disc = b * b - a * c;
            if b >= 0.0 || disc < 0.0 {
                // moving away, or passing by
                return Some(None);
            }
            // the entering root, in the form without cancellation
            let s = c / (-b + disc.sqrt());
            Some((s <= 1.0).then_some(s))
        }
        _ => None,
    }
}

/// How close to the thickened surface conservative advancement stops [m], for clearance `c`:
/// a tenth of it (and at least 1 µm), so grazing paths end in a few steps.
#[inline]
pub fn advancement_tolerance(clearance: Real) -> Real {
    (0.1 * clearance).max(1e-6)
}

/// A rigid obstacle the membranes collide with.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Its shape at t = 0.
    pub shape: Shape,
    /// Extra distance kept between the surface and membrane vertices, on top of the membrane's
    /// own thickness [m].
    pub thickness: Real,
    /// Coulomb friction coefficient μ.
    pub friction: Real,
    /// Scripted motion.
    pub motion: RigidMotion,
}

impl Obstacle {
    /// Signed distance to the thickened surface at time `t` (negative: too close) and normal.
    pub fn distance_at(&self, p: Vec3, t: Real) -> (Real, Vec3) {
        if self.motion.is_fixed() {
            let (d, n) = self.shape.signed_distance(self.motion.inverse_apply(p, t));
            return (d - self.thickness, n);
        }
        let r = self.motion.rotation(t);
        let (d, n0) = self
            .shape
            .signed_distance(self.motion.inverse_apply_by(&r, p, t));
        (d - self.thickness, r * n0)
    }

    /// The first fraction `s ∈ [0, 1]` of the step at which a vertex moving linearly from `a`
    /// (time `t0`) to `b` (time `t1`) comes within `xi` (membrane thickness) plus the obstacle's
    /// thickness of obstacle `o`, or `None` if it stays farther all step.
    ///
    /// Conservative advancement (Mirtich 1996; Tang et al. 2009 for deforming paths): in the
    /// obstacle's body frame the vertex follows `q(s) = M(t(s))⁻¹ p(s)`, whose speed is bounded by
    /// `L = ‖b − a‖ + Δt ‖v‖ + Δt |ω| r` (`r` bounds the distance from the moving rotation axis
    /// point over the step; `|ω|` is [`RigidMotion::max_angular_speed`], which includes a swing's
    /// `2π f A`). With `‖∇d‖ ≤ λ` ([`Shape::lipschitz`]) the distance
    /// falls by at most `λ L Δs` over `Δs`, so the step `Δs = (d − clearance) / (λ L)` never skips
    /// the thickened surface. For a compound `d` is the minimum over its parts, so the first
    /// contact found is the first contact with any part. A plane or a sphere at one time
    /// (`t0 = t1`) is answered exactly ([`exact_first_contact`]).
    pub fn first_contact(&self, xi: Real, a: Vec3, b: Vec3, t0: Real, t1: Real) -> Option<Real> {
        let m = &self.motion;
        if t0 == t1 {
            let clearance = self.thickness + xi;
            let ends = (m.inverse_apply(a, t0), m.inverse_apply(b, t0));
            let tolerance = advancement_tolerance(clearance);
            if let Some(found) = exact_first_contact(&self.shape, ends, clearance, tolerance) {
                return found;
            }
        }
        let dt = (t1 - t0).abs();
        let obstacle_travel = m.velocity.length() * dt;
        let spin = m.max_angular_speed();
        let r = (a - m.center_at(t0))
            .length()
            .max((b - m.center_at(t1)).length())
            + obstacle_travel;
        let speed = (b - a).length() + obstacle_travel + spin * dt * r;
        let rate = self.shape.lipschitz() * speed;
        let clearance = self.thickness + xi;
        let tolerance = advancement_tolerance(clearance);
        let mut s: Real = 0.0;
        for _ in 0..MAX_ADVANCEMENT_STEPS {
            let t = t0 + s * (t1 - t0);
            let q = m.inverse_apply(a + (b - a) * s, t);
            let gap = self.shape.signed_distance(q).0 - clearance;
            if !gap.is_finite() || gap <= tolerance {
                return Some(s);
            }
            if rate.is_nan() || rate <= 0.0 {
                return None;
            }
            s += gap / rate;
            if s >= 1.0 {
                return None;
            }
        }
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_normal(s: &Shape, p: Vec3) -> Vec3 {
        let h = 1e-6;
        let g = |d: Vec3| (s.signed_distance(p + d).0 - s.signed_distance(p - d).0) / (2.0 * h);
        Vec3::new(g(Vec3::X * h), g(Vec3::Y * h), g(Vec3::Z * h))
    }

    #[test]
    fn distances_and_normals_are_consistent() {
        let shapes = [
            Shape::Plane {
                point: Vec3::new(0.0, 0.5, 0.0),
                normal: Vec3::new(0.0, 2.0, 0.0),
            },
            Shape::Sphere {
                center: Vec3::new(0.1, 0.2, 0.3),
                radius: 0.5,
            },
            Shape::Box {
                center: Vec3::ZERO,
                half_extents: Vec3::new(0.5, 0.2, 0.3),
            },
            Shape::Capsule {
                a: Vec3::ZERO,
                b: Vec3::new(0.0, 1.0, 0.0),
                radius: 0.2,
            },
        ];
        let points = [
            Vec3::new(0.9, 0.8, 0.7),
            Vec3::new(-0.7, 1.3, 0.2),
            Vec3::new(0.05, 0.1, 0.02),
            Vec3::new(0.3, -0.9, 0.1),
        ];
        for s in &shapes {
            for &p in &points {
                let (d, n) = s.signed_distance(p);
                let fd = fd_normal(s, p);
                assert!(
                    (fd - n).length() < 1e-5,
                    "{s:?} at {p}: n {n} vs fd {fd} (d {d})"
                );
                // stepping along the normal by the distance lands on the surface
                let (d2, _) = s.signed_distance(p - n * d);
                assert!(d2.abs() < 1e-9, "{s:?} at {p}");
            }
        }
    }

    #[test]
    fn moving_obstacle_follows_its_motion() {
        let o = Obstacle {
            shape: Shape::Sphere {
                center: Vec3::ZERO,
                radius: 1.0,
            },
            thickness: 0.1,
            friction: 0.0,
            motion: RigidMotion {
                velocity: Vec3::new(1.0, 0.0, 0.0),
                ..Default::default()
            },
        };
        let (d, n) = o.distance_at(Vec3::new(3.0, 0.0, 0.0), 1.0);
        assert!((d - 0.9).abs() < 1e-12);
        assert!((n - Vec3::X).length() < 1e-12);
    }

    fn avatar_parts() -> Vec<Shape> {
        vec![
            Shape::Sphere {
                center: Vec3::new(0.0, 1.6, 0.0),
                radius: 0.1,
            },
            Shape::Capsule {
                a: Vec3::new(0.0, 1.1, 0.0),
                b: Vec3::new(0.0, 1.3, 0.0),
                radius: 0.14,
            },
            Shape::Capsule {
                a: Vec3::new(-0.07, 0.92, 0.0),
                b: Vec3::new(0.07, 0.92, 0.0),
                radius: 0.14,
            },
            Shape::Box {
                center: Vec3::new(0.1, 0.05, 0.05),
                half_extents: Vec3::new(0.05, 0.04, 0.12),
            },
        ]
    }

    fn points(seed: u64, n: usize, lo: Vec3, hi: Vec3) -> Vec<Vec3> {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as Real / (1u64 << 53) as Real
        };
        (0..n)
            .map(|_| lo + (hi - lo) * Vec3::new(next(), next(), next()))
            .collect()
    }

    #[test]
    fn compound_distance_is_the_minimum_over_its_parts_with_the_closest_normal() {
        let parts = avatar_parts();
        let c = Shape::compound(parts.clone());
        assert_eq!(c.lipschitz(), 1.0);
        let pts = points(
            3,
            400,
            Vec3::new(-0.4, -0.1, -0.4),
            Vec3::new(0.4, 1.8, 0.4),
        );
        let mut inside = 0;
        for &p in &pts {
            let (d, n) = c.signed_distance(p);
            let (k, (dk, nk)) = parts
                .iter()
                .map(|s| s.signed_distance(p))
                .enumerate()
                .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
                .unwrap();
            assert_eq!(d, dk, "part {k} at {p}");
            assert_eq!(n, nk, "part {k} at {p}");
            inside += usize::from(d < 0.0);
            // the gradient by finite differences, away from the ridges where the closest part
            // changes (there the distance has a kink)
            let second = parts
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != k)
                .map(|(_, s)| s.signed_distance(p).0)
                .fold(Real::INFINITY, Real::min);
            if second - d > 1e-4 {
                let fd = fd_normal(&c, p);
                assert!((fd - n).length() < 1e-5, "at {p}: n {n} vs fd {fd}");
            }
            // outside, stepping back along the normal lands on the union's surface
            if d > 0.0 {
                let (d2, _) = c.signed_distance(p - n * d);
                assert!(d2.abs() < 1e-9, "at {p}: {d2}");
            }
        }
        assert!(
            inside > 10 && inside < 390,
            "{inside} of the samples inside"
        );
        let empty = Shape::compound(Vec::new());
        assert!(empty.signed_distance(Vec3::ZERO).0.is_finite());
        let o = Obstacle {
            shape: empty,
            thickness: 0.0,
            friction: 0.0,
            motion: RigidMotion::fixed(),
        };
        assert_eq!(o.first_contact(0.001, Vec3::ZERO, Vec3::X, 0.0, 0.1), None);
    }

    /// A leg (a capsule of a compound) swinging about its hip at the top: the first contact
    /// conservative advancement reports is never later than the first one sampled densely
    /// along the path, and at it the vertex is not yet inside the clearance.
    #[test]
    fn first_contact_with_a_swinging_compound_is_conservative() {
        use crate::model::motion::Swing;
        let leg = Obstacle {
            shape: Shape::compound(vec![
                Shape::Capsule {
                    a: Vec3::new(0.1, 0.88, 0.0),
                    b: Vec3::new(0.1, 0.48, 0.0),
                    radius: 0.08,
                },
                Shape::Capsule {
                    a: Vec3::new(0.1, 0.48, 0.0),
                    b: Vec3::new(0.1, 0.08, 0.0),
                    radius: 0.05,
                },
            ]),
            thickness: 0.001,
            friction: 0.5,
            motion: RigidMotion {
                axis: Vec3::X,
                center: Vec3::new(0.1, 0.88, 0.0),
                velocity: Vec3::new(0.0, 0.0, 0.2),
                swing: Swing {
                    amplitude: 40.0,
                    frequency: 2.0,
                },
                ..Default::default()
            },
        };
        let xi = 0.002;
        let clearance = xi + leg.thickness;
        let starts = points(7, 300, Vec3::new(-0.2, 0.1, -0.3), Vec3::new(0.4, 0.8, 0.3));
        let offsets = points(8, 300, Vec3::splat(-0.15), Vec3::splat(0.15));
        let (mut hits, mut misses) = (0, 0);
        for (k, (&a, &offset)) in starts.iter().zip(&offsets).enumerate() {
            // 30 ms steps: the leg turns by up to 0.3 rad in one
            let (t0, t1) = (0.001 * k as Real, 0.001 * k as Real + 0.03);
            if leg.distance_at(a, t0).0 <= clearance + advancement_tolerance(clearance) {
                continue; // starts in contact
            }
            // aimed past the leg's axis (where it is at t0), by up to 15 cm in each direction
            let axis_point = leg
                .motion
                .apply(Vec3::new(0.1, a.y.clamp(0.1, 0.88), 0.0), t0);
            let m = (axis_point + offset - a) * 2.0;
            let b = a + m;
            let found = leg.first_contact(xi, a, b, t0, t1);
            // dense sampling of the gap along the path
            let samples = 4000;
            let first = (0..=samples)
                .map(|i| i as Real / samples as Real)
                .find(|&s| leg.distance_at(a + m * s, t0 + s * (t1 - t0)).0 - xi < 0.0);
            match (found, first) {
                (Some(s), _) => {
                    hits += 1;
                    if let Some(f) = first {
                        assert!(s <= f + 1e-9, "path {k}: reported {s}, sampled {f}");
                    }
                    let gap = leg.distance_at(a + m * s, t0 + s * (t1 - t0)).0 - xi;
                    assert!(
                        gap >= -1e-12,
                        "path {k}: inside at the reported contact ({gap})"
                    );
                }
                (None, Some(f)) => panic!("path {k}: missed the contact sampled at {f}"),
                (None, None) => misses += 1,
            }
        }
        assert!(hits > 40 && misses > 40, "{hits} hits, {misses} misses");
    }
}
