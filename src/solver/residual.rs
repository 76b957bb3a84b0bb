//! The force residual of a step: how far an iterate is from solving the implicit Euler
//! equations `m_i (y_i − ỹ_i)/h² + ∇_i E(y) − f_contact,i = 0`.
//!
//! Per free vertex, with `r_i = m_i (ỹ_i − y_i) − h² ∇_i E(y)` (+ the self-contact barrier's
//! push, `m_i` times its displacement, see [`super::self_contact::SelfContact::add_barrier_forces`])
//! the force is `r_i / h²`. On an obstacle (the last projection's contact, normal `n`) the
//! obstacle supplies a reaction `λ n`, `λ = max(0, −r_i·n)/h²`, and Coulomb friction up to
//! `μ λ` against the tangential part; the residual is what those cannot balance:
//!
//! ```text
//! ρ_i = |r_i|                                  if r_i·n ≥ 0 or no contact
//! ρ_i = max(0, |r_i − (r_i·n) n| − μ |r_i·n|)  otherwise
//! ```
//!
//! reported relative to the weight at standard gravity, `ρ_i / (h² m_i g₀)` with
//! `g₀ = 9.81 m/s²` (so scenes with scaled or no gravity share the scale): 1 means an
//! unbalanced force as large as the vertex's weight. `solver.force_tolerance` bounds the
//! largest of them. Under `newton-pcg` the obstacles are a barrier with friction in the step's
//! equations (`super::obstacle_barrier`): their forces are added to `r_i` and no reaction is
//! left free (`ρ_i = |r_i|`).

use super::local::ObstacleContact;
use crate::math::{Real, Vec3};
use crate::model::Model;

/// `g₀` [m/s²], the scale of the relative force residual.
pub const STANDARD_GRAVITY: Real = 9.81;

/// `ρ_j` of the module docs (in the units of `r`).
#[inline]
pub fn constrained_residual(model: &Model, contact: &ObstacleContact, r: Vec3) -> Real {
    if contact.obstacle == 0 {
        return r.length();
    }
    let n = contact.normal;
    let normal = r.dot(n);
    if normal >= 0.0 {
        return r.length();
    }
    let friction = model.obstacles[contact.obstacle as usize - 1].friction;
    ((r - n * normal).length() - friction * -normal).max(0.0)
}

/// The relative force residual of vertex `j` (module docs) from its `r_j`.
#[inline]
pub fn relative_residual(
    model: &Model,
    contact: &ObstacleContact,
    r: Vec3,
    h2: Real,
    j: usize,
) -> Real {
    if model.kinematic[j] {
        return 0.0;
    }
    constrained_residual(model, contact, r) / (h2 * model.masses[j] * STANDARD_GRAVITY)
}
