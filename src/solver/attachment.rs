//! Attachments: stiff springs that pull a vertex toward a target point (the live viewer's
//! grab). A spring adds `½ k ‖y_i − p‖²` to the energy of the step. Together with the inertial
//! term it is again one quadratic in `y_i`:
//!
//! `½ m_i ‖y_i − ỹ_i‖² + h² ½ k ‖y_i − p‖² = ½ (m_i + h² k) ‖y_i − ỹ'_i‖² + const`,
//! with `ỹ'_i = (m_i ỹ_i + h² k p) / (m_i + h² k)`,
//!
//! so the solver folds it into the step's inertia weight `m'_i = m_i + h² k` and target `ỹ'_i`
//! ([`fold`]): every method (its residual, blocks, Hessian products, energy and line search)
//! solves the step with the spring in it, exactly, and the attached vertex stays a free vertex
//! that the CCD and the contact barriers treat as any other. The force residual stays relative
//! to the vertex's weight `m_i g₀` (its true mass).

use crate::math::{Real, Vec3};
use crate::model::Model;

/// A spring from vertex `vertex` to the fixed point `target` for the next steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attachment {
    /// The vertex pulled.
    pub vertex: usize,
    /// Where it is pulled to [m].
    pub target: Vec3,
    /// Spring stiffness k [N/m].
    pub stiffness: Real,
}

impl Attachment {
    /// Checks the attachment against `model`; the message names what is wrong.
    pub fn validate(&self, model: &Model) -> Result<(), String> {
        let n = model.vertex_count();
        if self.vertex >= n {
            return Err(format!(
                "vertex {} is out of range (the model has {n} vertices)",
                self.vertex
            ));
        }
        if model.kinematic[self.vertex] {
            return Err(format!(
                "vertex {} is driven by a handle and cannot be pulled",
                self.vertex
            ));
        }
        if !self.target.is_finite() {
            return Err(format!("the target {} is not finite", self.target));
        }
        if !(self.stiffness.is_finite() && self.stiffness >= 0.0) {
            return Err(format!(
                "the stiffness {} must be a finite number ≥ 0",
                self.stiffness
            ));
        }
        Ok(())
    }
}

/// Folds the attachments into the step's inertia weights and targets (module docs):
/// `inertia` must hold the masses on entry, `predicted` the inertial prediction `ỹ`.
pub fn fold(attachments: &[Attachment], h2: Real, inertia: &mut [Real], predicted: &mut [Vec3]) {
    for a in attachments {
        let (m, w) = (inertia[a.vertex], h2 * a.stiffness);
        predicted[a.vertex] = (predicted[a.vertex] * m + a.target * w) / (m + w);
        inertia[a.vertex] = m + w;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::{elastic_energy, Solver};

    /// `∂E/∂y_i` by central differences of the elastic energy.
    fn energy_gradient(model: &Model, y: &[Vec3], i: usize) -> Vec3 {
        let eps = 1e-7;
        let mut g = Vec3::ZERO;
        for d in 0..3 {
            let (mut plus, mut minus) = (y.to_vec(), y.to_vec());
            plus[i][d] += eps;
            minus[i][d] -= eps;
            g[d] = (elastic_energy(model, &plus) - elastic_energy(model, &minus)) / (2.0 * eps);
        }
        g
    }

    /// A solved step with a spring on the hanging cloth's lowest free vertex satisfies that
    /// vertex's equation with the spring force in it, `m (y − ỹ)/h² + ∇E + k (y − p) = 0`
    /// (∇E by finite differences), under the paper's iteration and under Newton; the spring
    /// matters (its force is a large part of the vertex's weight) and pulls the vertex toward p.
    #[test]
    fn a_solved_step_balances_the_spring_force() {
        for method in ["newton-pcg", "ppd"] {
            let sets = [
                "quality=ci".to_string(),
                format!("solver.method={method}"),
                "solver.force_tolerance=1e-6".into(),
                "solver.max_iterations=20000".into(),
            ];
            let loaded = crate::scene::load("hanging-cloth", &sets).unwrap();
            let built = loaded.build().unwrap();
            let (model, start) = (built.model, built.state);
            let params = loaded.scene.solver_params();
            let h = params.time_step;
            let i = (0..model.vertex_count())
                .filter(|&j| !model.kinematic[j])
                .min_by(|&a, &b| start.positions[a].y.total_cmp(&start.positions[b].y))
                .unwrap();
            let weight = model.masses[i] * 9.81;
            let target = start.positions[i] + Vec3::new(0.02, 0.0, 0.01);
            let stiffness = 200.0 * weight / 0.02;
            let spring = Attachment {
                vertex: i,
                target,
                stiffness,
            };
            let mut free = start.clone();
            Solver::new(&model, params, &start)
                .step(&model, &mut free)
                .unwrap();
            let mut solver = Solver::new(&model, params, &start);
            solver.set_attachments(&model, vec![spring]).unwrap();
            let mut state = start.clone();
            let report = solver.step(&model, &mut state).unwrap();
            assert!(report.force_residual <= 1e-6, "{method}: {report:?}");
            let y = &state.positions;
            let predicted = start.positions[i] + start.velocities[i] * h + model.gravity * (h * h);
            let pull = (target - y[i]) * stiffness;
            let unbalanced = (y[i] - predicted) * (model.masses[i] / (h * h))
                + energy_gradient(&model, y, i)
                - pull;
            assert!(
                pull.length() > 10.0 * weight,
                "{method}: spring force {pull}"
            );
            assert!(
                unbalanced.length() <= 1e-4 * pull.length(),
                "{method}: unbalanced {unbalanced} against the spring's {pull}"
            );
            assert!(
                (y[i] - target).length() < (free.positions[i] - target).length(),
                "{method}: the spring did not pull"
            );
        }
    }

    #[test]
    fn invalid_attachments_are_refused_with_the_reason() {
        let loaded = crate::scene::load("hanging-cloth", &["quality=ci".into()]).unwrap();
        let built = loaded.build().unwrap();
        let model = built.model;
        let mut solver = Solver::new(&model, loaded.scene.solver_params(), &built.state);
        let pinned = model.kinematic.iter().position(|&k| k).unwrap();
        let free = model.kinematic.iter().position(|&k| !k).unwrap();
        let n = model.vertex_count();
        let bad = [
            (n, Vec3::ZERO, 1.0, "out of range"),
            (pinned, Vec3::ZERO, 1.0, "handle"),
            (free, Vec3::new(Real::NAN, 0.0, 0.0), 1.0, "not finite"),
            (free, Vec3::ZERO, -1.0, "stiffness"),
        ];
        for (vertex, target, stiffness, reason) in bad {
            let a = Attachment {
                vertex,
                target,
                stiffness,
            };
            let e = solver.set_attachments(&model, vec![a]).unwrap_err();
            assert!(e.contains(reason), "{e}");
            assert!(solver.attachments().is_empty());
        }
    }
}
