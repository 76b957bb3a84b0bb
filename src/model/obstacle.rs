//! Signed-distance obstacles (analytic plane, sphere, box, capsule; closed triangle meshes through
//! a [`SignedDistanceGrid`]) with thickness, friction and scripted rigid motion. The solver keeps
//! membrane vertices at distance ≥ `thickness`.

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
}

impl Shape {
    /// A mesh shape from its grid.
    pub fn mesh(grid: SignedDistanceGrid) -> Shape {
        Shape::Mesh {
            grid: Arc::new(grid),
        }
    }

    /// A bound `L ≥ ‖∇d‖` of the signed distance: 1 for the exact analytic distances,
    /// [`SignedDistanceGrid::LIPSCHITZ`] for interpolated grids. Conservative advancement divides
    /// its steps by it.
    pub fn lipschitz(&self) -> Real {
        match self {
            Shape::Mesh { .. } => SignedDistanceGrid::LIPSCHITZ,
            _ => 1.0,
        }
    }

    /// Signed distance (negative inside) and outward unit normal at `p`.
    pub fn signed_distance(&self, p: Vec3) -> (Real, Vec3) {
        match *self {
            Shape::Mesh { ref grid } => grid.signed_distance(p),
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
        let p0 = self.motion.inverse_apply(p, t);
        let (d, n0) = self.shape.signed_distance(p0);
        (d - self.thickness, self.motion.rotation(t) * n0)
    }

    /// The first fraction `s ∈ [0, 1]` of the step at which a vertex moving linearly from `a`
    /// (time `t0`) to `b` (time `t1`) comes within `xi` (membrane thickness) plus the obstacle's
    /// thickness of obstacle `o`, or `None` if it stays farther all step.
    ///
    /// Conservative advancement (Mirtich 1996; Tang et al. 2009 for deforming paths): in the
    /// obstacle's body frame the vertex follows `q(s) = M(t(s))⁻¹ p(s)`, whose speed is bounded by
    /// `L = ‖b − a‖ + Δt ‖v‖ + Δt |ω| r` (`r` bounds the distance from the moving rotation axis
    /// point over the step). With `‖∇d‖ ≤ λ` ([`Shape::lipschitz`]) the distance
    /// falls by at most `λ L Δs` over `Δs`, so the step `Δs = (d − clearance) / (λ L)` never skips
    /// the thickened surface.
    pub fn first_contact(&self, xi: Real, a: Vec3, b: Vec3, t0: Real, t1: Real) -> Option<Real> {
        let m = &self.motion;
        let dt = (t1 - t0).abs();
        let obstacle_travel = m.velocity.length() * dt;
        let spin = if m.axis.length_squared() > 0.0 {
            m.angular_velocity.abs()
        } else {
            0.0
        };
        let r = (a - m.apply(m.center, t0))
            .length()
            .max((b - m.apply(m.center, t1)).length())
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
}
