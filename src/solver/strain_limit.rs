//! The strain limit's guarantee (`material::strain_limit`): at the end of every step no triangle
//! of a limited membrane has a principal stretch outside its bounds.
//!
//! The solve's barrier acts on the vertices' deformation gradients, which are not the
//! triangles'; what it leaves outside is pulled back here. The step's start is inside the bounds
//! (the rest mesh is, and so is every step's end by induction). A triangle outside them at the
//! end moves its free vertices back along their step segments, `y ← y⁰ + t (y − y⁰)`, to the
//! largest `t` at which it is inside (bisection, keeping a feasible end). Vertices shared by
//! several such triangles take the smallest `t`, which can push a neighbour out, so the sweep
//! repeats; after [`BISECTION_ROUNDS`] rounds the free vertices of triangles still outside go
//! back to `y⁰`, round by round, which ends: each round puts at least one more vertex at its
//! start, and a triangle whose vertices all are at their start is inside. Only a triangle that
//! kinematic vertices alone stretch beyond the bounds stays outside (`unresolved`).
//!
//! Self-contact: the pull-back moves vertices along their own segments from the step's start,
//! the same segments the time-of-impact clamp certifies, so the solver clamps again from the
//! start after a pull-back, and repeats until neither moves a vertex (`Solver::step`).

use crate::math::{Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;

/// Rounds of bisection pull-backs before vertices go back to their start.
pub const BISECTION_ROUNDS: usize = 8;

/// Rounds of pull-back and contact clamp before a step that still has not settled ends at its
/// start (where both hold).
pub const CONTACT_ROUNDS: usize = 16;

/// Bisection steps per triangle (`t` to 2⁻³⁰).
const BISECTIONS: usize = 30;

/// One limited triangle: its vertices, the inverse of its rest Gram matrix `G⁰ = [eₐ·e_b]` as
/// `(a, b, c)` for `[[a, b], [b, c]]`, and the bounds on the squared stretches.
#[derive(Clone, Copy, Debug)]
struct LimitedTriangle {
    vertices: [u32; 3],
    rest_gram_inverse: (Real, Real, Real),
    bounds: (Real, Real),
}

/// What a pull-back did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StrainOutcome {
    /// Vertex pull-backs (a vertex counted once per round it moved).
    pub limited: usize,
    /// Triangles left outside their bounds (only kinematic vertices stretch them).
    pub unresolved: usize,
}

/// The triangles of every membrane with a strain limit.
#[derive(Clone, Debug, Default)]
pub struct StrainLimiter {
    triangles: Vec<LimitedTriangle>,
}

/// The squared principal stretches `(λ_min², λ_max²)` of a triangle with rest Gram inverse `g`
/// and deformed edges `d1, d2`: the eigenvalues of `(G⁰)⁻¹ G` (`G = [dₐ·d_b]`), frame-free.
#[inline]
fn squared_stretches(g: (Real, Real, Real), d1: Vec3, d2: Vec3) -> (Real, Real) {
    let (s11, s12, s22) = (d1.dot(d1), d1.dot(d2), d2.dot(d2));
    let (a, b, c) = g;
    let trace = a * s11 + 2.0 * b * s12 + c * s22;
    let det = (a * c - b * b) * (s11 * s22 - s12 * s12);
    let half = 0.5 * trace;
    let root = (half * half - det).max(0.0).sqrt();
    (half - root, half + root)
}

/// The smallest and largest principal stretch over the triangles of `model` at `positions`.
pub fn stretch_range(model: &Model, positions: &[Vec3]) -> (Real, Real) {
    model
        .triangles
        .iter()
        .fold((Real::INFINITY, 0.0), |(lo, hi), t| {
            let rest = t.map(|v| model.rest_positions[v as usize]);
            let (a, b) = triangle_stretches(rest, t.map(|v| positions[v as usize]));
            (lo.min(a), hi.max(b))
        })
}

/// The principal stretches `(λ_min, λ_max)` of triangle `rest` deformed to `now`.
pub fn triangle_stretches(rest: [Vec3; 3], now: [Vec3; 3]) -> (Real, Real) {
    let g = rest_gram_inverse(rest).unwrap_or((Real::NAN, Real::NAN, Real::NAN));
    let (lo, hi) = squared_stretches(g, now[1] - now[0], now[2] - now[0]);
    (lo.max(0.0).sqrt(), hi.sqrt())
}

fn rest_gram_inverse(rest: [Vec3; 3]) -> Option<(Real, Real, Real)> {
    let (e1, e2) = (rest[1] - rest[0], rest[2] - rest[0]);
    let (m11, m12, m22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let det = m11 * m22 - m12 * m12;
    (det > 1e-24 * (m11 + m22).powi(2)).then(|| (m22 / det, -m12 / det, m11 / det))
}

impl StrainLimiter {
    /// The limited triangles of `model` (`None` when no membrane has a strain limit).
    pub fn new(model: &Model) -> Option<Self> {
        let triangles: Vec<LimitedTriangle> = model
            .triangles
            .iter()
            .filter_map(|t| {
                let limit = model.membrane(t[0] as usize).strain_limit;
                if !limit.is_set() {
                    return None;
                }
                let rest = t.map(|v| model.rest_positions[v as usize]);
                let (lo, hi) = limit.bounds();
                Some(LimitedTriangle {
                    vertices: *t,
                    // a degenerate rest triangle has no stretch to limit
                    rest_gram_inverse: rest_gram_inverse(rest)?,
                    bounds: (lo * lo, hi * hi),
                })
            })
            .collect();
        (!triangles.is_empty()).then_some(StrainLimiter { triangles })
    }

    /// Whether triangle `k` is inside its bounds at positions `y`.
    #[inline]
    fn inside(&self, k: usize, y: impl Fn(u32) -> Vec3) -> bool {
        let t = &self.triangles[k];
        let [a, b, c] = t.vertices.map(y);
        let (lo, hi) = squared_stretches(t.rest_gram_inverse, b - a, c - a);
        lo >= t.bounds.0 && hi <= t.bounds.1
    }

    /// The triangles outside their bounds at `y`.
    pub fn outside(&self, y: &[Vec3]) -> Vec<u32> {
        (0..self.triangles.len())
            .into_par_iter()
            .filter(|&k| !self.inside(k, |v| y[v as usize]))
            .map(|k| k as u32)
            .collect()
    }

    /// The largest `t ∈ [0, 1]` found at which triangle `k` is inside, its free vertices at
    /// `start + t (end − start)` (0 when it is outside even there).
    fn largest_inside(&self, k: usize, start: &[Vec3], end: &[Vec3], kinematic: &[bool]) -> Real {
        let at = |t: Real| {
            move |v: u32| {
                let v = v as usize;
                if kinematic[v] {
                    end[v]
                } else {
                    start[v] + (end[v] - start[v]) * t
                }
            }
        };
        if !self.inside(k, at(0.0)) {
            return 0.0;
        }
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..BISECTIONS {
            let mid = 0.5 * (lo + hi);
            if self.inside(k, at(mid)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// Pulls `end` back towards `start` until every limited triangle is inside its bounds (or
    /// only kinematic vertices keep it outside); module docs.
    pub fn limit(&self, start: &[Vec3], end: &mut [Vec3], kinematic: &[bool]) -> StrainOutcome {
        let mut outcome = StrainOutcome::default();
        let mut fraction: Vec<Real> = Vec::new();
        let mut round = 0;
        loop {
            let outside = self.outside(end);
            if outside.is_empty() {
                return outcome;
            }
            let cuts: Vec<Real> = if round < BISECTION_ROUNDS {
                let end_ref: &[Vec3] = end;
                outside
                    .par_iter()
                    .map(|&k| self.largest_inside(k as usize, start, end_ref, kinematic))
                    .collect()
            } else {
                vec![0.0; outside.len()]
            };
            if fraction.len() != end.len() {
                fraction = vec![1.0; end.len()];
            }
            let mut touched = Vec::new();
            for (&k, &t) in outside.iter().zip(&cuts) {
                for v in self.triangles[k as usize].vertices {
                    let v = v as usize;
                    if kinematic[v] || end[v] == start[v] {
                        continue;
                    }
                    if fraction[v] == 1.0 {
                        touched.push(v);
                    }
                    fraction[v] = fraction[v].min(t);
                }
            }
            if touched.is_empty() {
                // every free vertex of these triangles is at its start
                outcome.unresolved = outside.len();
                return outcome;
            }
            for &v in &touched {
                end[v] = start[v] + (end[v] - start[v]) * fraction[v];
                fraction[v] = 1.0;
            }
            outcome.limited += touched.len();
            round += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::StrainLimit;
    use crate::mesh::generators;
    use crate::model::{MembraneParams, ModelBuilder};

    fn limited_sheet(limit: StrainLimit) -> Model {
        let mesh = generators::jittered_grid(1.0, 1.0, 8, 8, 0.3, 5);
        let mut b = ModelBuilder::new();
        let params = MembraneParams {
            strain_limit: limit,
            ..Default::default()
        };
        b.add_membrane(&mesh, &params).unwrap();
        b.build().unwrap()
    }

    #[test]
    fn stretches_of_a_triangle_are_its_singular_values() {
        let rest = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.3, 0.0, 0.8),
        ];
        // x stretched by 1.2, z by 0.9, then rotated: principal stretches 0.9 and 1.2
        let r = crate::math::Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let now = rest.map(|p| r * Vec3::new(1.2 * p.x, 0.0, 0.9 * p.z) + Vec3::ONE);
        let (lo, hi) = triangle_stretches(rest, now);
        assert!(
            (lo - 0.9).abs() < 1e-12 && (hi - 1.2).abs() < 1e-12,
            "{lo} {hi}"
        );
    }

    #[test]
    fn pull_back_leaves_every_triangle_inside_and_moves_only_along_segments() {
        let limit = StrainLimit {
            min: Some(0.9),
            max: Some(1.05),
        };
        let model = limited_sheet(limit);
        let limiter = StrainLimiter::new(&model).unwrap();
        let start = model.rest_positions.clone();
        let mut s = 9u64;
        let mut noise = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
        };
        let proposal: Vec<Vec3> = start
            .iter()
            .map(|p| {
                Vec3::new(1.3 * p.x, 0.2 * p.x * p.z, p.z)
                    + Vec3::new(noise(), noise(), noise()) * 0.02
            })
            .collect();
        assert!(!limiter.outside(&proposal).is_empty());
        let mut end = proposal.clone();
        let kinematic = vec![false; end.len()];
        let out = limiter.limit(&start, &mut end, &kinematic);
        assert!(out.limited > 0 && out.unresolved == 0);
        assert!(limiter.outside(&end).is_empty());
        for ((&e, &p), &x) in end.iter().zip(&proposal).zip(&start) {
            // on the segment from the start to the proposal
            let d = p - x;
            let t = if d.length() > 0.0 {
                (e - x).dot(d) / d.length_squared()
            } else {
                0.0
            };
            assert!((-1e-12..=1.0 + 1e-12).contains(&t));
            assert!((x + d * t - e).length() < 1e-12);
        }
        for t in &model.triangles {
            let (lo, hi) =
                triangle_stretches(t.map(|v| start[v as usize]), t.map(|v| end[v as usize]));
            assert!(limit.admits(lo) && limit.admits(hi), "{lo} {hi}");
        }
    }

    #[test]
    fn kinematic_stretch_is_reported_unresolved() {
        let model = limited_sheet(StrainLimit {
            min: None,
            max: Some(1.05),
        });
        let limiter = StrainLimiter::new(&model).unwrap();
        let start = model.rest_positions.clone();
        let mut end: Vec<Vec3> = start
            .iter()
            .map(|p| Vec3::new(1.5 * p.x, p.y, p.z))
            .collect();
        let kinematic = vec![true; end.len()];
        let out = limiter.limit(&start, &mut end, &kinematic);
        assert_eq!(out.limited, 0);
        assert!(out.unresolved > 0);
        assert!(StrainLimiter::new(&limited_sheet(StrainLimit::default())).is_none());
    }
}
