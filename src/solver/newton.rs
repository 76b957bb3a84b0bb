//! The reference solver `y*` of Fig. 12 (`solver.method = "newton"`): one inexact Newton step
//! per iteration on the incremental potential `G(y) = Σ ½ m ‖y − ỹ‖² + h² E(y)`.
//!
//! - Direction: preconditioned conjugate gradients on `∇²G p = −∇G`, the Hessian applied by
//!   central differences of the exact gradient, `∇²G v ≈ M v + h² (∇E(y + εv) − ∇E(y − εv)) / 2ε`
//!   (error O(ε²); ε moves no vertex more than 1e-7 of the model's size), the 3×3 blocks `D_i` as
//!   preconditioner, the forcing term `min(½, √‖∇G‖/‖∇G₀‖)` (Eisenstat–Walker), and truncation
//!   at negative curvature (Steihaug), so the direction is a descent direction.
//! - Kinematic vertices do not move. Obstacles by an active set: a vertex resting on an
//!   obstacle (the last projection) that descent would push into it moves only in the tangent
//!   plane; one that descent pulls away is free.
//! - Step: Armijo backtracking on `G` (a global sum per trial) along the path projected out of
//!   the obstacles (projected search).
//!
//! It costs two gradient evaluations per CG iteration and is meant as a reference, not a
//! simulation method: it converges quadratically near the solution, where the fixed-point
//! methods converge linearly.

use super::{incremental_potential, method::dot, Solver};
use crate::math::{Mat3, Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;

/// Most CG iterations per Newton step.
const MAX_CG: usize = 500;
/// Most halvings of the Newton step.
const MAX_BACKTRACKS: usize = 30;

impl Solver {
    /// One Newton iteration (module docs); returns `max_i |Δy_i|` (0 if no step decreased `G`).
    pub(crate) fn newton_iteration(&mut self, model: &Model, t1: Real) -> Real {
        let h = self.params.time_step;
        let h2 = h * h;
        let y = self.iterate.clone();
        let (predicted, inertia) = (&self.predicted, &self.inertia);
        let elastic = super::elastic_gradient_and_blocks(model, &y);
        let full_gradient: Vec<Vec3> = (0..y.len())
            .into_par_iter()
            .map(|j| (y[j] - predicted[j]) * inertia[j] + elastic[j].0 * h2)
            .collect();
        // the active set: a vertex on an obstacle that descent would push into it moves only
        // tangentially; one that descent pulls away is free (its multiplier would be negative)
        let constrained: Vec<Option<Vec3>> = (0..y.len())
            .map(|j| {
                let c = &self.contacts[j];
                (c.obstacle != 0 && full_gradient[j].dot(c.normal) > 0.0).then_some(c.normal)
            })
            .collect();
        let project = |j: usize, v: Vec3| -> Vec3 {
            if model.kinematic[j] {
                Vec3::ZERO
            } else if let Some(n) = constrained[j] {
                v - n * n.dot(v)
            } else {
                v
            }
        };
        let gradient: Vec<Vec3> = (0..y.len())
            .into_par_iter()
            .map(|j| project(j, full_gradient[j]))
            .collect();
        let preconditioner: Vec<Mat3> = (0..y.len())
            .into_par_iter()
            .map(|j| (Mat3::from_diagonal(Vec3::splat(inertia[j])) + elastic[j].1 * h2).inverse())
            .collect();
        let gradient_norm = dot(&gradient, &gradient).sqrt();
        if !gradient_norm.is_finite() {
            return Real::NAN;
        }
        if gradient_norm == 0.0 {
            return 0.0;
        }
        let size = model_size(model);
        let hessian_product = |v: &[Vec3]| -> Vec<Vec3> {
            let largest = v.iter().fold(0.0 as Real, |m, p| m.max(p.length()));
            if largest == 0.0 {
                return vec![Vec3::ZERO; v.len()];
            }
            let eps = 1e-7 * size / largest;
            let plus: Vec<Vec3> = y.par_iter().zip(v).map(|(p, d)| *p + *d * eps).collect();
            let minus: Vec<Vec3> = y.par_iter().zip(v).map(|(p, d)| *p - *d * eps).collect();
            let gp = super::elastic_gradient(model, &plus);
            let gm = super::elastic_gradient(model, &minus);
            (0..v.len())
                .into_par_iter()
                .map(|j| {
                    let hv = v[j] * inertia[j] + (gp[j] - gm[j]) * (h2 / (2.0 * eps));
                    project(j, hv)
                })
                .collect()
        };
        let apply_preconditioner = |r: &[Vec3]| -> Vec<Vec3> {
            (0..r.len())
                .into_par_iter()
                .map(|j| project(j, preconditioner[j] * r[j]))
                .collect()
        };

        // PCG on H p = −g
        let scale = self.acceleration.newton_initial_gradient.max(gradient_norm);
        if self.acceleration.newton_initial_gradient == 0.0 {
            self.acceleration.newton_initial_gradient = gradient_norm;
        }
        let forcing = (gradient_norm / scale).sqrt().min(0.5);
        let mut x = vec![Vec3::ZERO; y.len()];
        let mut r: Vec<Vec3> = gradient.iter().map(|g| -*g).collect();
        let mut z = apply_preconditioner(&r);
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        for it in 0..MAX_CG {
            let hp = hessian_product(&p);
            let curvature = dot(&p, &hp);
            if curvature.is_nan() || curvature <= 0.0 {
                if it == 0 {
                    x.clone_from(&p);
                }
                break;
            }
            let a = rz / curvature;
            axpy(&mut x, a, &p);
            axpy(&mut r, -a, &hp);
            if dot(&r, &r).sqrt() <= forcing * gradient_norm {
                break;
            }
            z = apply_preconditioner(&r);
            let rz_next = dot(&r, &z);
            let beta = rz_next / rz;
            rz = rz_next;
            p.par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(p, z)| *p = *z + *p * beta);
        }

        // Armijo backtracking along the path projected onto the obstacles' outside
        let mut trial_contacts = self.contacts.clone();
        let g0 = incremental_potential(model, inertia, predicted, &y, h);
        let slope = dot(&gradient, &x);
        if slope.is_nan() || slope >= 0.0 {
            return 0.0;
        }
        let mut t = 1.0;
        for _ in 0..MAX_BACKTRACKS {
            let mut trial: Vec<Vec3> = y.par_iter().zip(&x).map(|(p, d)| *p + *d * t).collect();
            super::local::project_obstacles(model, &mut trial, &mut trial_contacts, t1);
            let g = incremental_potential(model, inertia, predicted, &trial, h);
            if g <= g0 + 1e-4 * t * slope {
                let moved = super::max_change(&y, &trial);
                self.iterate.copy_from_slice(&trial);
                return moved;
            }
            t *= 0.5;
        }
        0.0
    }
}

/// The diagonal of the rest configuration's bounding box [m] (at least 1 mm).
fn model_size(model: &Model) -> Real {
    let (lo, hi) = model.rest_positions.iter().fold(
        (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    (hi - lo).length().max(1e-3)
}

/// `y += a x`.
fn axpy(y: &mut [Vec3], a: Real, x: &[Vec3]) {
    y.par_iter_mut()
        .zip(x.par_iter())
        .for_each(|(y, x)| *y += *x * a);
}
