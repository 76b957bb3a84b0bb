//! An [`Obstacle`] placed over one step `[t0, t1]`: its rigid transform at both ends evaluated
//! once (not per vertex query), and body-frame bounds that let a vertex skip an obstacle, or
//! the parts of a compound, that provably cannot change a result (issue #10).
//!
//! Every query returns bit for bit what the uncached [`Obstacle`] methods return:
//! - the rotations are those of [`RigidMotion::rotation`] at the same times;
//! - an obstacle is skipped only where a lower bound of its distance (the distance to its
//!   body-frame bounding box) already decides the caller's comparison, and comparisons are
//!   monotone under rounding;
//! - a compound's part is left out only where it can be the minimum nowhere in a ball around
//!   the query point ([`PartCull`]), so the minimum and the part that attains it (the first of
//!   the smallest, as in [`Shape::signed_distance`]) are unchanged.
//!
//! Bounds hold with a slack of `1e-9 × (1 + coordinate magnitude)` for rounding.

use super::motion::RigidMotion;
use super::obstacle::{
    advancement_tolerance, exact_first_contact, Obstacle, Shape, MAX_ADVANCEMENT_STEPS,
};
use crate::math::{Mat3, Real, Vec3};

/// Parts of a compound whose culling is tracked (later parts are always evaluated).
pub const MAX_CULLED_PARTS: usize = 64;

/// Relative slack of every bound against rounding.
const SLACK: Real = 1e-9;

/// An axis-aligned box in an obstacle's body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Aabb {
    lo: Vec3,
    hi: Vec3,
}

impl Aabb {
    /// The box around an analytic bounded shape (None: a plane, a mesh, an empty compound).
    fn of(shape: &Shape) -> Option<Aabb> {
        match *shape {
            Shape::Sphere { center, radius } => Some(Aabb {
                lo: center - Vec3::splat(radius),
                hi: center + Vec3::splat(radius),
            }),
            Shape::Capsule { a, b, radius } => Some(Aabb {
                lo: a.min(b) - Vec3::splat(radius),
                hi: a.max(b) + Vec3::splat(radius),
            }),
            Shape::Box {
                center,
                half_extents,
            } => {
                let h = half_extents.abs();
                Some(Aabb {
                    lo: center - h,
                    hi: center + h,
                })
            }
            Shape::Compound { ref parts } => {
                let mut boxes = parts.iter().map(Aabb::of);
                let first = boxes.next()??;
                boxes.try_fold(first, |acc, b| {
                    b.map(|b| Aabb {
                        lo: acc.lo.min(b.lo),
                        hi: acc.hi.max(b.hi),
                    })
                })
            }
            Shape::Plane { .. } | Shape::Mesh { .. } => None,
        }
    }

    /// Whether every point of the box is farther than `need` (≥ 0) from `q`, by more than the
    /// rounding slack (compared squared: no square root).
    #[inline]
    fn beyond(&self, q: Vec3, need: Real) -> bool {
        if need.is_nan() || need < 0.0 {
            return false;
        }
        let outside = (self.lo - q).max(q - self.hi).max(Vec3::ZERO);
        let scale = 1.0 + q.abs().max_element() + self.lo.abs().max(self.hi.abs()).max_element();
        let reach = need + SLACK * scale;
        outside.length_squared() > reach * reach * (1.0 + 1e-12)
    }
}

/// Whether a shape's signed distance is exact (1-Lipschitz), so that a compound may cull it.
fn exact(shape: &Shape) -> bool {
    matches!(
        shape,
        Shape::Sphere { .. } | Shape::Capsule { .. } | Shape::Box { .. } | Shape::Plane { .. }
    )
}

/// Per vertex and obstacle: the parts of a compound that can be the closest anywhere within
/// `radius` of `anchor` (body frame). Set at the first evaluation of a call; a query outside
/// the ball evaluates every part and re-anchors there.
#[derive(Clone, Copy, Debug)]
pub struct PartCull {
    anchor: Vec3,
    radius: Real,
    /// Bit `k`: part `k` may be the closest in the ball.
    mask: u64,
    anchored: bool,
    /// The radius of the next anchor: how far the queries of this vertex may spread [m].
    reach: Real,
}

impl PartCull {
    /// Nothing known yet.
    pub const NONE: PartCull = PartCull {
        anchor: Vec3::ZERO,
        radius: 0.0,
        mask: 0,
        anchored: false,
        reach: 0.0,
    };
}

impl Default for PartCull {
    fn default() -> Self {
        Self::NONE
    }
}

/// An obstacle over one step: its motion evaluated at the step's ends and its bounds.
#[derive(Clone, Debug)]
pub struct ObstacleFrame<'a> {
    /// The obstacle.
    pub obstacle: &'a Obstacle,
    t0: Real,
    t1: Real,
    r0: Mat3,
    r1: Mat3,
    c0: Vec3,
    c1: Vec3,
    linear_speed: Real,
    spin: Real,
    lipschitz: Real,
    bounds: Option<Aabb>,
    /// The parts of a compound (empty otherwise).
    parts: &'a [Shape],
}

impl<'a> ObstacleFrame<'a> {
    /// `obstacle` over the step from `t0` to `t1`.
    pub fn new(obstacle: &'a Obstacle, t0: Real, t1: Real) -> Self {
        let m = &obstacle.motion;
        let parts: &[Shape] = match &obstacle.shape {
            Shape::Compound { parts } => parts,
            _ => &[],
        };
        ObstacleFrame {
            obstacle,
            t0,
            t1,
            r0: m.rotation(t0),
            r1: m.rotation(t1),
            c0: m.center_at(t0),
            c1: m.center_at(t1),
            linear_speed: m.velocity.length(),
            spin: m.max_angular_speed(),
            lipschitz: obstacle.shape.lipschitz(),
            bounds: Aabb::of(&obstacle.shape),
            parts,
        }
    }

    /// The obstacle's motion.
    #[inline]
    pub fn motion(&self) -> &RigidMotion {
        &self.obstacle.motion
    }

    /// [`RigidMotion::rotation`] at `t`, from the cache at the step's ends.
    #[inline]
    fn rotation(&self, t: Real) -> Mat3 {
        if t == self.t1 {
            self.r1
        } else if t == self.t0 {
            self.r0
        } else {
            self.obstacle.motion.rotation(t)
        }
    }

    /// The rotation at `t1`.
    #[inline]
    pub fn rotation_at_end(&self) -> Mat3 {
        self.r1
    }

    /// `motion.inverse_apply(p, t0)`.
    #[inline]
    pub fn body_point_at_start(&self, p: Vec3) -> Vec3 {
        self.motion().inverse_apply_by(&self.r0, p, self.t0)
    }

    /// `motion.inverse_apply(p, t)` for `t` in the step.
    #[inline]
    pub fn body_point(&self, p: Vec3, t: Real) -> Vec3 {
        self.motion().inverse_apply_by(&self.rotation(t), p, t)
    }

    /// `motion.apply(body, t1)`.
    #[inline]
    pub fn world_point_at_end(&self, body: Vec3) -> Vec3 {
        self.motion().apply_by(&self.r1, body, self.t1)
    }

    /// `shape.signed_distance(q)` (body frame), evaluating only the parts of a compound that
    /// `cull` keeps for `q`.
    pub fn shape_distance(&self, q: Vec3, cull: &mut PartCull) -> (Real, Vec3) {
        if self.parts.is_empty() {
            return self.obstacle.shape.signed_distance(q);
        }
        if cull.anchored && (q - cull.anchor).length_squared() <= cull.radius * cull.radius {
            let mut best = (Real::MAX, Vec3::Y);
            let mut mask = cull.mask;
            while mask != 0 {
                let k = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let (d, n) = self.parts[k].signed_distance(q);
                if d < best.0 {
                    best = (d, n);
                }
            }
            for part in self.parts.iter().skip(MAX_CULLED_PARTS) {
                let (d, n) = part.signed_distance(q);
                if d < best.0 {
                    best = (d, n);
                }
            }
            return best;
        }
        self.anchor(q, cull)
    }

    /// Every part at `q` (as [`Shape::signed_distance`]), and the parts that can be the
    /// closest within `cull.reach` of `q`: part `k` cannot where `d_k(q) − ρ` exceeds the
    /// smallest `d_j(q) + ρ` (each exact distance changes by at most ρ over the ball).
    fn anchor(&self, q: Vec3, cull: &mut PartCull) -> (Real, Vec3) {
        let mut d = [0.0; MAX_CULLED_PARTS];
        let mut best = (Real::MAX, Vec3::Y);
        let mut upper = Real::INFINITY;
        let rho = cull.reach;
        for (k, part) in self.parts.iter().enumerate() {
            let (dk, n) = part.signed_distance(q);
            if dk < best.0 {
                best = (dk, n);
            }
            if k < MAX_CULLED_PARTS {
                d[k] = dk;
                if exact(part) && dk.is_finite() {
                    upper = upper.min(dk + rho);
                }
            }
        }
        let slack = SLACK * (1.0 + q.abs().max_element() + rho);
        let mut mask = 0u64;
        for (k, part) in self.parts.iter().enumerate().take(MAX_CULLED_PARTS) {
            let culled = upper.is_finite() && exact(part) && d[k] - rho > upper + slack;
            if !culled {
                mask |= 1 << k;
            }
        }
        *cull = PartCull {
            anchor: q,
            radius: rho,
            mask,
            anchored: rho.is_finite() && q.is_finite(),
            reach: rho,
        };
        best
    }

    /// `obstacle.distance_at(p, t1)`.
    pub fn distance_at_end(&self, p: Vec3, cull: &mut PartCull) -> (Real, Vec3) {
        let q = self.motion().inverse_apply_by(&self.r1, p, self.t1);
        let (d, n) = self.shape_distance(q, cull);
        self.thickened(d, n)
    }

    /// `obstacle.distance_at(p, t1)`, or None where the bounds show that its distance less
    /// `xi`, `(d − thickness) − xi`, exceeds `limit` (≥ 0).
    pub fn distance_at_end_unless_beyond(
        &self,
        p: Vec3,
        xi: Real,
        limit: Real,
        cull: &mut PartCull,
    ) -> Option<(Real, Vec3)> {
        let q = self.motion().inverse_apply_by(&self.r1, p, self.t1);
        if let Some(b) = &self.bounds {
            // then `(d − thickness) − xi > limit` for the exact d, after rounding too
            if limit >= 0.0 && b.beyond(q, self.obstacle.thickness + xi + limit) {
                return None;
            }
        }
        let (d, n) = self.shape_distance(q, cull);
        Some(self.thickened(d, n))
    }

    /// As [`Obstacle::distance_at`] from the body-frame distance and normal.
    #[inline]
    fn thickened(&self, d: Real, n0: Vec3) -> (Real, Vec3) {
        if self.obstacle.motion.is_fixed() {
            (d - self.obstacle.thickness, n0)
        } else {
            (d - self.obstacle.thickness, self.r1 * n0)
        }
    }

    /// [`Obstacle::first_contact`] over the step (`a` at `t0`, `b` at `t1`).
    pub fn first_contact(&self, xi: Real, a: Vec3, b: Vec3, cull: &mut PartCull) -> Option<Real> {
        self.first_contact_of(xi, a, b, (b - a).length(), cull)
    }

    /// [`first_contact`](Self::first_contact) with `length == (b − a).length()` (shared by all
    /// obstacles a path is swept against).
    pub fn first_contact_of(
        &self,
        xi: Real,
        a: Vec3,
        b: Vec3,
        length: Real,
        cull: &mut PartCull,
    ) -> Option<Real> {
        let ends = ((self.t0, self.c0), (self.t1, self.c1));
        let tolerance = advancement_tolerance(self.obstacle.thickness + xi);
        self.first_contact_between((xi, tolerance), a, b, length, ends, cull)
    }

    /// [`Obstacle::first_contact`] for a path within the step's end (`t0 = t1 =` the end).
    pub fn first_contact_at_end(
        &self,
        xi: Real,
        a: Vec3,
        b: Vec3,
        cull: &mut PartCull,
    ) -> Option<Real> {
        let tolerance = advancement_tolerance(self.obstacle.thickness + xi);
        self.first_contact_at_end_within(xi, a, b, tolerance, cull)
    }

    /// [`first_contact_at_end`](Self::first_contact_at_end) that advances until the gap is
    /// within `tolerance` (> 0) instead of a tenth of the clearance.
    pub fn first_contact_at_end_within(
        &self,
        xi: Real,
        a: Vec3,
        b: Vec3,
        tolerance: Real,
        cull: &mut PartCull,
    ) -> Option<Real> {
        let ends = ((self.t1, self.c1), (self.t1, self.c1));
        self.first_contact_between((xi, tolerance), a, b, (b - a).length(), ends, cull)
    }

    /// A query at one time against a plane or a sphere, exactly ([`exact_first_contact`];
    /// `None`: not such a query). Conservative advancement crawled along the ground: a cloth
    /// corner sliding on it 1 µm above the barrier's singularity was held to ~50 µm per Newton
    /// iteration by `newton-pcg`'s step bound, and its step to the cap.
    fn exact_contact(
        &self,
        (xi, tolerance): (Real, Real),
        a: Vec3,
        b: Vec3,
        ((t0, c0), (t1, c1)): ((Real, Vec3), (Real, Vec3)),
    ) -> Option<Option<Real>> {
        if t0 != t1 || c0 != c1 || !self.parts.is_empty() {
            return None;
        }
        let (m, rotation) = (&self.obstacle.motion, self.rotation(t0));
        let ends = (
            m.inverse_apply_by(&rotation, a, t0),
            m.inverse_apply_by(&rotation, b, t0),
        );
        let clearance = self.obstacle.thickness + xi;
        exact_first_contact(&self.obstacle.shape, ends, clearance, tolerance)
    }

    /// The arithmetic of [`Obstacle::first_contact`], with the cached transforms, the box
    /// bound deciding the first advancement step where it can, and culled compound parts.
    fn first_contact_between(
        &self,
        (xi, tolerance): (Real, Real),
        a: Vec3,
        b: Vec3,
        length: Real,
        ((t0, c0), (t1, c1)): ((Real, Vec3), (Real, Vec3)),
        cull: &mut PartCull,
    ) -> Option<Real> {
        let m = &self.obstacle.motion;
        let dt = (t1 - t0).abs();
        let obstacle_travel = self.linear_speed * dt;
        let turn = self.spin * dt;
        let speed = if turn == 0.0 && a.is_finite() && b.is_finite() {
            // `+ 0 × r` with a finite r adds nothing: skip the two lengths of r
            length + obstacle_travel + 0.0
        } else {
            let r = (a - c0).length().max((b - c1).length()) + obstacle_travel;
            length + obstacle_travel + turn * r
        };
        let rate = self.lipschitz * speed;
        let clearance = self.obstacle.thickness + xi;
        // the body-frame path stays within `speed` of its start; later static queries of the
        // vertex land within a few clearances of it
        cull.reach = cull.reach.max(2.0 * speed + 4.0 * clearance.abs());
        if let Some(s) = self.exact_contact((xi, tolerance), a, b, ((t0, c0), (t1, c1))) {
            return s;
        }
        let mut s: Real = 0.0;
        for step in 0..MAX_ADVANCEMENT_STEPS {
            let t = t0 + s * (t1 - t0);
            let q = m.inverse_apply_by(&self.rotation(t), a + (b - a) * s, t);
            if step == 0 {
                // where the box shows `d − clearance > tolerance` and `≥ rate` for the exact d,
                // the advancement ends in one step (no contact): skip the evaluation
                if let Some(bounds) = &self.bounds {
                    let rate_ok = !(rate.is_nan() || rate <= 0.0);
                    let margin = if rate_ok {
                        tolerance.max(rate)
                    } else {
                        tolerance
                    };
                    if bounds.beyond(q, clearance + margin) {
                        return None;
                    }
                }
            }
            let gap = self.shape_distance(q, cull).0 - clearance;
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
    use crate::model::motion::Swing;

    fn leg() -> Obstacle {
        Obstacle {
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
                Shape::Box {
                    center: Vec3::new(0.1, 0.04, 0.05),
                    half_extents: Vec3::new(0.045, 0.035, 0.11),
                },
                Shape::Sphere {
                    center: Vec3::new(0.1, 0.3, 0.2),
                    radius: 0.004,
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
        }
    }

    fn uniform(seed: &mut u64) -> Real {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as Real / (1u64 << 53) as Real
    }

    /// First contacts and distances through a frame (cached rotations, box bound, culled
    /// parts) are those of the plain obstacle, bit for bit, and parts do get culled.
    #[test]
    fn frame_queries_match_the_obstacle_bit_for_bit() {
        let o = leg();
        let xi = 0.002;
        let mut seed = 5u64;
        let mut culled = 0;
        for k in 0..2000 {
            let (t0, t1) = (0.01 * (k % 37) as Real, 0.01 * (k % 37) as Real + 0.003);
            let f = ObstacleFrame::new(&o, t0, t1);
            let mut r = || uniform(&mut seed);
            let a = Vec3::new(r() * 0.6 - 0.2, r(), r() * 0.6 - 0.3);
            let m = Vec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * (0.3 * r() * r());
            let b = a + m;
            let mut cull = PartCull::NONE;
            assert_eq!(
                f.first_contact(xi, a, b, &mut cull),
                o.first_contact(xi, a, b, t0, t1),
                "path {k}"
            );
            let at_end = f.first_contact_at_end(0.5 * xi, b, b + m * 0.1, &mut cull);
            assert_eq!(at_end, o.first_contact(0.5 * xi, b, b + m * 0.1, t1, t1));
            for p in [b, b + m * 0.01, a] {
                let bits = |(d, n): (Real, Vec3)| (d.to_bits(), n.to_array().map(Real::to_bits));
                let exact = o.distance_at(p, t1);
                assert_eq!(bits(f.distance_at_end(p, &mut cull)), bits(exact), "{k}");
                let limit = 1e-6;
                match f.distance_at_end_unless_beyond(p, xi, limit, &mut cull) {
                    Some(d) => assert_eq!(bits(d), bits(exact)),
                    None => assert!(exact.0 - xi > limit),
                }
            }
            culled += (cull.mask & 0b1111).count_zeros() - 60;
        }
        assert!(culled > 1000, "{culled} parts culled");
    }

    /// Against a plane the first contact at the step's end is exact, through the frame and the
    /// plain obstacle alike: none for a point sliding along it 1 µm outside the clearance
    /// (conservative advancement stopped after its 64 advances at s ≈ 0.05), the crossing of
    /// half the tolerance (the middle of the band the advancement stops in) for a point
    /// moving in.
    #[test]
    fn plane_contacts_at_the_end_are_exact() {
        let o = Obstacle {
            shape: Shape::Plane {
                point: Vec3::new(0.0, -0.25, 0.0),
                normal: Vec3::new(0.0, 2.0, 0.0),
            },
            thickness: 0.0,
            friction: 0.0,
            motion: RigidMotion::fixed(),
        };
        let f = ObstacleFrame::new(&o, 0.1, 0.2);
        let (xi, tolerance) = (1.35e-3, 1e-8);
        let mut cull = PartCull::NONE;
        let a = Vec3::new(0.4, -0.25 + xi + 1e-6, 0.4);
        let slide = a + Vec3::new(0.0, 1e-9, 1e-3);
        assert_eq!(
            f.first_contact_at_end_within(xi, a, slide, tolerance, &mut cull),
            None
        );
        let mut crawl: Real = 0.0;
        for _ in 0..MAX_ADVANCEMENT_STEPS {
            crawl += (1e-6 - tolerance) / 1e-3;
        }
        assert!(crawl < 0.1, "the advancement would stop at {crawl}");
        // moving in by 2 µm over the path: the gap of 1 µm reaches half the tolerance half-way
        let down = a + Vec3::new(1e-3, -2e-6, 0.0);
        let s = f
            .first_contact_at_end_within(xi, a, down, tolerance, &mut cull)
            .expect("a contact");
        assert!((s - (1e-6 - 0.5 * tolerance) / 2e-6).abs() < 1e-9, "{s}");
        // already within the tolerance
        let touching = Vec3::new(0.0, -0.25 + xi + 0.5 * tolerance, 0.0);
        let at =
            f.first_contact_at_end_within(xi, touching, touching + Vec3::X, tolerance, &mut cull);
        assert_eq!(at, Some(0.0));
        // a steep approach: the gap is above half the tolerance before the contact, at it there
        let (a, b) = (Vec3::new(0.4, -0.2, 0.4), Vec3::new(0.45, -0.3, 0.41));
        assert_first_crossing(&o, xi, a, b);
    }

    /// The exact contact at the end (t = 0.2) of the path `a`–`b` is where the gap first
    /// reaches half the tolerance, through the frame and the plain obstacle alike.
    fn assert_first_crossing(o: &Obstacle, xi: Real, a: Vec3, b: Vec3) {
        let f = ObstacleFrame::new(o, 0.1, 0.2);
        let (tol, mut cull) = (advancement_tolerance(xi), PartCull::NONE);
        let s = f
            .first_contact_at_end(xi, a, b, &mut cull)
            .expect("a contact");
        let gap = |s: Real| o.distance_at(a + (b - a) * s, 0.2).0 - xi;
        assert!((gap(s) - 0.5 * tol).abs() < 1e-12, "{}", gap(s));
        assert!((0..1000).all(|k| gap(s * k as Real / 1000.0) > 0.5 * tol));
        assert_eq!(o.first_contact(xi, a, b, 0.2, 0.2), Some(s));
    }

    /// The same for a sphere: none along a chord 1 µm outside the clearance, the entering
    /// root for a path through it, 0 from within.
    #[test]
    fn sphere_contacts_at_the_end_are_exact() {
        let o = Obstacle {
            shape: Shape::Sphere {
                center: Vec3::new(0.1, 0.0, -0.2),
                radius: 0.25,
            },
            thickness: 0.0,
            friction: 0.0,
            motion: RigidMotion::fixed(),
        };
        let f = ObstacleFrame::new(&o, 0.1, 0.2);
        let xi = 1.35e-3;
        let tol = advancement_tolerance(xi);
        let mut cull = PartCull::NONE;
        let top = Vec3::new(0.1, 0.25 + xi + tol + 1e-6, -0.2);
        // a tangent chord at the top, 1 µm outside the tolerance: the sphere falls away
        let chord = (top - Vec3::X * 1e-3, top + Vec3::X * 1e-3);
        assert_eq!(
            f.first_contact_at_end(xi, chord.0, chord.1, &mut cull),
            None
        );
        assert_eq!(o.first_contact(xi, chord.0, chord.1, 0.2, 0.2), None);
        // through the sphere: the gap is above half the tolerance before the contact, at it there
        let (a, b) = (Vec3::new(0.5, 0.3, -0.1), Vec3::new(0.0, 0.0, -0.2));
        assert_first_crossing(&o, xi, a, b);
        // from within the tolerance
        let inside = Vec3::new(0.1, 0.25 + xi + 0.5 * tol, -0.2);
        assert_eq!(f.first_contact_at_end(xi, inside, a, &mut cull), Some(0.0));
    }

    /// A fast path from next to the thigh through the small sphere 20 cm away keeps the
    /// sphere among its parts (and a slow one culls it); the first contact is the sphere's.
    #[test]
    fn a_part_a_fast_path_can_reach_is_never_culled() {
        let o = Obstacle {
            motion: RigidMotion::fixed(),
            ..leg()
        };
        let f = ObstacleFrame::new(&o, 0.0, 1e-3);
        let a = Vec3::new(0.1, 0.3, 0.062);
        let sphere = Vec3::new(0.1, 0.3, 0.2);
        let b = a + (sphere - a) * 2.0;
        let mut cull = PartCull::NONE;
        let s = f.first_contact(0.002, a, b, &mut cull).unwrap();
        assert_eq!(Some(s), o.first_contact(0.002, a, b, 0.0, 1e-3));
        assert!(cull.mask & 0b1000 != 0);
        let hit = a + (b - a) * s;
        assert!((hit - sphere).length() < 0.004 + 0.003 + 1e-3, "{hit}");
        let mut slow = PartCull::NONE;
        let near = a + Vec3::new(0.0, 0.0, 0.001);
        let found = f.first_contact(0.002, a, near, &mut slow);
        assert_eq!(found, o.first_contact(0.002, a, near, 0.0, 1e-3));
        assert_eq!(slow.mask & 0b1000, 0, "the far sphere is culled");
    }
}
