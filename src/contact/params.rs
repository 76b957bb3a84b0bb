//! Settings of self-contact (the scene's `[solver.contact]` table).

use crate::math::Real;
use serde::{Deserialize, Serialize};

/// What `run` does when the input meshes already intersect at t = 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialIntersections {
    /// Refuse to run; the error names the first intersecting triangle pair.
    #[default]
    Error,
    /// Run anyway: pairs that intersect at the start are never separated by the barrier
    /// (it cannot tell the sides apart) and the certificate keeps reporting them.
    Allow,
}

/// Settings of the contact local step (Algorithm 2) and its broad phase.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// Self-contact on (vertex–triangle and edge–edge pairs of all membranes).
    pub enabled: bool,
    /// Barrier support `d̂` beyond the thickness, as a multiple of ξ (paper: 4): the barrier
    /// acts on pairs whose gap `f(d) − ξ` is below `d̂`.
    pub barrier_support: Real,
    /// Minimal separation multiplier ε of Eq. 51 and the step bound of Eq. 53.
    pub separation: Real,
    /// Barrier stiffness: a pair at a gap of ξ beyond its thickness (distance 2ξ) is pushed
    /// apart as hard as an acceleration of `stiffness × 9.81 m/s²` would move it in one time
    /// step. Eq. 47's weight of the pair is then `μ = stiffness · h² · 9.81 / |B′(ξ)|`: it scales
    /// with h² and the thickness, not with the mesh (the objective is per vertex, mass-free).
    pub stiffness: Real,
    /// Run the local step (clamp, barrier descent, clamp) after every `frequency`-th global
    /// iteration, clamping after the others, and always after the last one; 0 (the default):
    /// only once, after the last iteration (the final CCD pass still covers the whole step). Why not every iteration as in Algorithm 1: the Jacobi global
    /// step restores a uniformly displaced sheet only by `m / D` of the displacement per
    /// iteration, so pushes applied every iteration add up over the iterations (a cloth
    /// resting on another was launched at 1.4 m/s in its first step with 40 iterations).
    pub frequency: usize,
    /// Gradient-descent iterations of one local step (Algorithm 2's `max_ite`).
    pub iterations: usize,
    /// Time-of-impact threshold of Algorithm 2, line 14: inside the iterations a vertex is
    /// clamped to its time of impact only when that time is above this value (otherwise the
    /// rescaled barrier is left to separate it). 0 clamps every time. The final pass over the
    /// whole step always clamps.
    pub toi_threshold: Real,
    /// Broad-phase margin as a multiple of the barrier's reach `ξ + d̂ξ`: candidate pairs are
    /// re-queried when a vertex leaves the box it was queried with, grown by this margin.
    pub margin: Real,
    /// What to do when the input meshes intersect.
    pub initial_intersections: InitialIntersections,
    /// `newton-pcg`: CG's product takes the pairs' exact Hessian (`κ Ψ″ ∇d ∇dᵀ + κ Ψ′ ∇²d` and
    /// the mollifier's every term, applied analytically per pair) instead of its Gauss–Newton
    /// part, which leaves out `κ Ψ′ ∇²d`: where many pairs push hard at distances comparable
    /// to the edges, that term is a large part of the contact stiffness and Newton converges
    /// only linearly (`solver::self_contact::newton`). Default on; false gives the
    /// Gauss–Newton product.
    pub exact_hessian: bool,
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            enabled: true,
            barrier_support: 4.0,
            separation: 0.1,
            stiffness: 10.0,
            frequency: 0,
            iterations: 4,
            toi_threshold: 0.0,
            margin: 0.25,
            initial_intersections: InitialIntersections::Error,
            exact_hessian: true,
        }
    }
}

impl ContactParams {
    /// Checks the settings; the message names the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = [
            ("barrier_support", self.barrier_support),
            ("stiffness", self.stiffness),
            ("margin", self.margin),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("solver.contact.{key} must be > 0, got {v}"));
            }
        }
        if !(self.separation > 0.0 && self.separation < 1.0) {
            return Err(format!(
                "solver.contact.separation must be in (0, 1), got {}",
                self.separation
            ));
        }
        if !(self.toi_threshold >= 0.0 && self.toi_threshold < 1.0) {
            return Err(format!(
                "solver.contact.toi_threshold must be in [0, 1), got {}",
                self.toi_threshold
            ));
        }
        if self.iterations == 0 {
            return Err("solver.contact.iterations must be ≥ 1".into());
        }
        Ok(())
    }
}
