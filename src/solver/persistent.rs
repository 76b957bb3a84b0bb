//! What a [`Solver`] carries from one step to the next, for checkpoints (`run --resume`).
//!
//! Everything else in the solver is either rebuilt at the start of every step (the predictor,
//! the iterate, pass A–C buffers, obstacle contacts, the per-step state of the accelerations:
//! Chebyshev's ω and sequence, checkpoints, Anderson's history) or fixed at construction (the
//! settings, the t = 0 positions the handles move). So a solver made with [`Solver::new`] from
//! the same model, settings and initial state, given this state and the [`State`] of the
//! step's start, takes the same step bit for bit.
//!
//! [`State`]: crate::model::State

use super::self_contact::SelfContactState;
use super::Solver;
use crate::math::{Real, Vec3};

/// The solver's state across steps (module docs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PersistentState {
    /// Wang & Yang's step length α of the descent methods (kept across steps; 0: not set yet).
    pub descent_step: Real,
    /// Chebyshev's ρ as it stands (today reset to `solver.chebyshev_rho` at every step start;
    /// kept so that a checkpoint stays complete if it is ever carried over).
    pub chebyshev_rho: Real,
    /// `newton-pcg`'s velocities at the start of the last step, which its start guess
    /// extrapolates from (empty before the first step and under other methods).
    pub previous_velocities: Vec<Vec3>,
    /// `solver.integrator = "bdf2"`: the positions at the start of the last step (empty
    /// before the first step and under implicit Euler).
    pub previous_positions: Vec<Vec3>,
    /// … and that step's correction to its prediction, `y − ỹ` (the next start guess).
    pub previous_correction: Vec<Vec3>,
    /// Self-contact's broad phase, certified configuration and distance bounds (None when
    /// self-contact is off).
    pub self_contact: Option<SelfContactState>,
}

impl Solver {
    /// The state the next step needs beyond the [`State`](crate::model::State) (module docs).
    pub fn persistent_state(&self) -> PersistentState {
        let mut state = PersistentState::default();
        self.save_persistent_state(&mut state);
        state
    }

    /// [`Self::persistent_state`] into `out`, reusing its buffers (a split step's save,
    /// before every try).
    pub fn save_persistent_state(&self, out: &mut PersistentState) {
        out.descent_step = self.acceleration.alpha;
        out.chebyshev_rho = self.acceleration.rho;
        out.previous_velocities
            .clone_from(&self.previous_velocities);
        out.previous_positions.clone_from(&self.previous_positions);
        out.previous_correction
            .clone_from(&self.previous_correction);
        match (self.self_contact.as_ref(), out.self_contact.as_mut()) {
            (Some(contact), Some(saved)) => contact.save_persistent_state(saved),
            (contact, _) => out.self_contact = contact.map(|c| c.persistent_state()),
        }
    }

    /// Forgets what was carried over from earlier steps — self-contact's certified
    /// configuration and broad phase, `newton-pcg`'s previous velocities (and BDF2's previous
    /// positions), the descent's step
    /// length — as a new solver has it, for a [`State`] that did not come from the last step
    /// (positions set from outside). The t = 0 positions the handles move are kept.
    ///
    /// [`State`]: crate::model::State
    pub fn forget_history(&mut self, model: &crate::model::Model) {
        self.self_contact = Self::new_self_contact(model, &self.params);
        self.previous_velocities.clear();
        self.previous_positions.clear();
        self.previous_correction.clear();
        self.acceleration = Default::default();
    }

    /// Continues from a saved [`PersistentState`] of a solver of the same model and settings.
    /// Refuses, changing nothing, one that does not fit (self-contact on in one and off in the
    /// other, other sizes).
    pub fn restore_persistent_state(&mut self, state: PersistentState) -> Result<(), String> {
        let (saved, n) = (state.previous_velocities.len(), self.iterate.len());
        if saved != 0 && saved != n {
            return Err(format!(
                "the saved state has previous velocities of {saved} vertices, the model {n}"
            ));
        }
        for (what, saved) in [
            ("previous positions", &state.previous_positions),
            ("previous corrections", &state.previous_correction),
        ] {
            if !saved.is_empty() && saved.len() != n {
                return Err(format!(
                    "the saved state has {what} of {} vertices, the model {n}",
                    saved.len()
                ));
            }
        }
        match (self.self_contact.as_mut(), state.self_contact) {
            (Some(contact), Some(saved)) => contact.restore_persistent_state(saved)?,
            (None, None) => {}
            (Some(_), None) => {
                return Err("self-contact is on, but the saved state has none".into())
            }
            (None, Some(_)) => {
                return Err("self-contact is off, but the saved state has some".into())
            }
        }
        self.acceleration.alpha = state.descent_step;
        self.acceleration.rho = state.chebyshev_rho;
        self.previous_velocities = state.previous_velocities;
        self.previous_positions = state.previous_positions;
        self.previous_correction = state.previous_correction;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The buffer-reusing save is the persistent state, on a fresh buffer and on one
    /// holding an earlier step's (two layers on the ball: self-contact pairs).
    #[test]
    fn the_saved_state_is_the_persistent_state() {
        let sets = ["quality=ci".to_string(), "layers=2".to_string()];
        let loaded = crate::scene::load("cloth-over-ball", &sets).unwrap();
        let built = loaded.build().unwrap();
        let (model, mut state) = (built.model, built.state);
        let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
        let mut saved = PersistentState::default();
        for step in 0..60 {
            solver.step(&model, &mut state).unwrap();
            if step % 20 == 0 || step == 59 {
                solver.save_persistent_state(&mut saved);
                assert_eq!(saved, solver.persistent_state(), "step {step}");
            }
        }
        assert!(saved.self_contact.is_some_and(|c| !c.pairs.is_empty()));
    }
}
