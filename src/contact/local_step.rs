//! The barrier descent of the local step (Algorithm 2, lines 18–31; Eq. 47, 49, 53).
//!
//! Minimises `Φ(z) = Σ_i ½‖z_i − y_i‖² + μ Σ_pairs Ψ(d(z))` (Eq. 47 with the pair energy Ψ of
//! [`crate::contact::barrier`]) by gradient descent from the current positions:
//! `g_i = y_i − z_i − μ Σ Ψ′(d) c_k n` (Eq. 49: the push along the closest-point normal spread by
//! the barycentric coefficients `c_k`), step `λ = min(1, εξ / max_i ‖g_i‖)` (Eq. 53 with the
//! bound evaluated, not estimated: no vertex moves more than εξ), halved until `Φ` does not
//! increase (so the objective never goes up; the paper's bound alone does not promise that).
//! Only the vertices of the given pairs move; the pairs' distances are computed in parallel,
//! the per-vertex sums in pair order (deterministic).

use crate::contact::pairs::{ContactPair, PairGeometry};
use crate::math::{Real, Vec3};
use rayon::prelude::*;

/// Halvings of λ tried before the descent stops.
const MAX_HALVINGS: usize = 8;

/// What a descent did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DescentOutcome {
    /// Pairs within their barrier's reach at the end.
    pub active_pairs: usize,
    /// Accepted steps.
    pub steps: usize,
    /// `Φ` before the first step and after each accepted step (when tracing).
    pub objective: Vec<Real>,
}

/// Reusable buffers of [`barrier_descent`] (per-vertex, indexed by vertex id).
#[derive(Clone, Default)]
pub struct DescentScratch {
    local_of: Vec<u32>,
    involved: Vec<u32>,
    gradient: Vec<Vec3>,
    trial: Vec<Vec3>,
    /// Record `Φ` per step into [`DescentOutcome::objective`].
    pub trace: bool,
}

impl DescentScratch {
    /// Buffers that record `Φ` per step.
    pub fn tracing() -> Self {
        DescentScratch {
            trace: true,
            ..Default::default()
        }
    }
}

const NONE: u32 = u32::MAX;

/// Runs `iterations` descent steps on `z` (module docs), each trial position of a vertex `v`
/// passed through `constrain(v, position)`: a projection onto the vertex's feasible set (the
/// solver's rigid obstacles, so that the barrier never pushes cloth into an obstacle's
/// clearance). The line search compares `Φ` at the constrained trials, so `Φ` still never
/// rises: a projected gradient descent. Pass `&|_, p| p` for no constraint.
///
/// # Arguments
/// - `pairs` — the pairs that may come within reach during the descent.
/// - `target` — `y`, the global step's iterate (the quadratic term's centre).
/// - `z` — current positions (intersection-free), updated in place.
/// - `kinematic` — prescribed vertices (never moved).
/// - `stiffness` — μ of Eq. 47, multiplying each pair's own [`ContactPair::weight`].
/// - `constrain` — the feasible-set projection of a vertex's trial position.
#[allow(clippy::too_many_arguments)]
pub fn barrier_descent(
    pairs: &[ContactPair],
    target: &[Vec3],
    z: &mut [Vec3],
    kinematic: &[bool],
    stiffness: Real,
    iterations: usize,
    scratch: &mut DescentScratch,
    constrain: &(dyn Fn(u32, Vec3) -> Vec3 + Sync),
) -> DescentOutcome {
    let mut outcome = DescentOutcome::default();
    if pairs.is_empty() {
        return outcome;
    }
    let n = z.len();
    if scratch.local_of.len() != n {
        scratch.local_of = vec![NONE; n];
    }
    // the moving vertices, in first-appearance order of the (sorted) pairs
    scratch.involved.clear();
    for p in pairs {
        for &v in &p.vertices {
            if scratch.local_of[v as usize] == NONE && !kinematic[v as usize] {
                scratch.local_of[v as usize] = scratch.involved.len() as u32;
                scratch.involved.push(v);
            }
        }
    }
    let m = scratch.involved.len();
    scratch.gradient.clear();
    scratch.gradient.resize(m, Vec3::ZERO);
    let min_thickness = pairs
        .iter()
        .map(|p| p.barrier.thickness * p.barrier.separation)
        .fold(Real::INFINITY, Real::min);

    let objective = |geometry: &[PairGeometry], x: &[Vec3], involved: &[u32]| -> Real {
        let quadratic: Real = involved
            .iter()
            .map(|&v| 0.5 * (x[v as usize] - target[v as usize]).length_squared())
            .sum();
        let barrier: Real = pairs
            .iter()
            .zip(geometry)
            .map(|(p, g)| p.weight * p.barrier.pair_energy(g.distance))
            .sum();
        quadratic + stiffness * barrier
    };
    let geometry_at =
        |x: &[Vec3]| -> Vec<PairGeometry> { pairs.par_iter().map(|p| p.geometry(x)).collect() };

    let mut geometry = geometry_at(z);
    let mut phi = objective(&geometry, z, &scratch.involved);
    if scratch.trace {
        outcome.objective.push(phi);
    }
    scratch.trial.clear();
    scratch.trial.extend_from_slice(z);
    for _ in 0..iterations {
        // G = ∂Φ/∂z over the moving vertices (Eq. 49 negated)
        for (k, &v) in scratch.involved.iter().enumerate() {
            scratch.gradient[k] = z[v as usize] - target[v as usize];
        }
        for (p, g) in pairs.iter().zip(&geometry) {
            let push = stiffness * p.weight * p.barrier.derivative(g.distance);
            if push == 0.0 {
                continue;
            }
            for (&v, &c) in p.vertices.iter().zip(&g.coefficients) {
                let k = scratch.local_of[v as usize];
                if k != NONE {
                    scratch.gradient[k as usize] += g.normal * (push * c);
                }
            }
        }
        let largest = scratch
            .gradient
            .iter()
            .map(|g| g.length())
            .fold(0.0, Real::max);
        if largest.is_nan() || largest <= 1e-6 * min_thickness {
            break; // converged (or no motion possible)
        }
        // Eq. 53: no vertex moves more than εξ
        let mut lambda = (min_thickness / largest).min(1.0);
        let mut accepted = None;
        for _ in 0..=MAX_HALVINGS {
            for (k, &v) in scratch.involved.iter().enumerate() {
                scratch.trial[v as usize] =
                    constrain(v, z[v as usize] - scratch.gradient[k] * lambda);
            }
            let trial_geometry = geometry_at(&scratch.trial);
            let trial_phi = objective(&trial_geometry, &scratch.trial, &scratch.involved);
            if trial_phi <= phi {
                accepted = Some((trial_geometry, trial_phi));
                break;
            }
            lambda *= 0.5;
        }
        let Some((g, p)) = accepted else {
            break;
        };
        for &v in &scratch.involved {
            z[v as usize] = scratch.trial[v as usize];
        }
        geometry = g;
        phi = p;
        outcome.steps += 1;
        if scratch.trace {
            outcome.objective.push(phi);
        }
    }
    outcome.active_pairs = pairs
        .iter()
        .zip(&geometry)
        .filter(|(p, g)| g.distance < p.barrier.reach())
        .count();
    for &v in &scratch.involved {
        scratch.local_of[v as usize] = NONE;
    }
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::barrier::Barrier;
    use crate::contact::pairs::PairKind;

    /// One vertex–triangle pair (ξ = 1 cm, d̂ = 4 cm) and the global step's positions: the
    /// vertex 2 mm above the triangle.
    fn vertex_over_triangle() -> ([ContactPair; 1], Vec<Vec3>) {
        let barrier = Barrier {
            thickness: 0.01,
            support: 0.04,
            separation: 0.1,
        };
        let pairs = [ContactPair {
            kind: PairKind::VertexTriangle,
            vertices: [0, 1, 2, 3],
            barrier,
            friction: 0.0,
            weight: 1.0,
        }];
        let target = vec![
            Vec3::new(0.2, 0.002, 0.2),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        (pairs, target)
    }

    fn assert_non_increasing(out: &DescentOutcome) {
        assert!(out.steps > 0);
        for w in out.objective.windows(2) {
            assert!(w[1] <= w[0], "{:?}", out.objective);
        }
    }

    /// 50 traced descent steps of the vertex over the triangle, within `constrain`.
    fn descend_over_triangle(
        constrain: &(dyn Fn(u32, Vec3) -> Vec3 + Sync),
    ) -> (Vec<Vec3>, Vec<Vec3>, DescentOutcome) {
        let (pairs, target) = vertex_over_triangle();
        let mut z = target.clone();
        let mut scratch = DescentScratch::tracing();
        let out = barrier_descent(
            &pairs,
            &target,
            &mut z,
            &[false; 4],
            1.0,
            50,
            &mut scratch,
            constrain,
        );
        (z, target, out)
    }

    #[test]
    fn a_vertex_inside_the_barrier_is_pushed_out_and_the_objective_never_rises() {
        // the triangle is free
        let (z, target, out) = descend_over_triangle(&|_, p| p);
        assert_non_increasing(&out);
        // pushed apart: vertex up, triangle down (momentum conserved: Σ c_k = 0)
        assert!(z[0].y - z[1].y > 0.002 + 0.004, "{z:?}");
        let total: Vec3 = z.iter().zip(&target).map(|(a, b)| *a - *b).sum();
        assert!(total.length() < 1e-12, "{total:?}");
    }

    #[test]
    fn a_constrained_descent_keeps_every_trial_feasible_and_never_raises_its_objective() {
        // the triangle lies on a floor y ≥ 0 (the feasible set): the barrier would push it
        // down, the floor holds it, so the vertex goes up
        let (z, _, out) = descend_over_triangle(&|_, p| Vec3::new(p.x, p.y.max(0.0), p.z));
        assert_non_increasing(&out);
        assert!(z[1..].iter().all(|p| p.y >= 0.0), "{z:?}");
        // the unconstrained descent splits the separation between the two sides; here the
        // triangle stays on the floor and the vertex takes all of it
        assert!(z[0].y > 0.002 + 0.006, "{z:?}");
    }
}
