//! The time step of Algorithm 1, with self-contact made safe ([`self_contact`]).
//!
//! ```text
//! predict     ỹ = yⁿ + h vⁿ + h² (g + f_ext/m)                          (method notes §1)
//! iterate     pass A: F_i, SVD, stresses            (kernels::gather_terms, Eq. 14, 18–23)
//!             pass B: r = m(ỹ − y) − h² ∂E/∂y, D = m + h² Σ A_ij, Δ = D⁻¹ r (Eq. 24–25, 43–44)
//!             optionally more Jacobi sweeps Δ += D⁻¹(r − HΔ)
//!             pass C: α_i = min(1, Δ_i·r_i / Δ_i·(HΔ)_i), y += α Δ       (Eq. 30–32, below)
//!             swept obstacle projection; self-contact local step every `frequency`-th
//!             iteration (default: none inside the loop)
//!             stop when the force residual (residual.rs) is within force_tolerance (or the
//!             iterate moved less than tolerance, if set), or after max_iterations
//! finalise    self-contact local step (clamp, barrier descent Eq. 47–53, clamp), friction
//!             (obstacles, membranes), final CCD pass from the last certified positions,
//!             vⁿ⁺¹ = (yⁿ⁺¹ − yⁿ)/h
//! ```
//!
//! **Step length (Eq. 30–32).** The local energy of vertex i is the norm of its residual in the
//! metric of its diagonal block, `E_i(y) = ‖r_i(y)‖_{D_i⁻¹}`: non-negative, zero exactly at the
//! solution of the implicit Euler step. Its first-order model along the Jacobi update, with the
//! linearised residual `r_i(y + αΔ) ≈ r_i − α (HΔ)_i`, is Eq. 31; Eq. 32 (the step that brings
//! the model to zero) then reads `α_i = min(1, Δ_i·r_i / Δ_i·(HΔ)_i)`. It is 1 for smooth
//! updates, ½ for the alternating (checkerboard) mode that makes plain Jacobi overshoot (Fig. 4),
//! and costs one more 1-ring gather, no global reduction.

pub mod air_drag;
pub mod assembly;
pub mod attachment;
pub mod cholesky;
pub mod convergence;
pub mod fixed_point;
pub mod hessian;
pub mod kernels;
mod local;
pub mod method;
pub mod multigrid;
mod newton;
mod obstacle_barrier;
pub mod ordering;
mod persistent;
mod projected_newton;
pub mod residual;
pub mod self_contact;
pub mod strain_barrier;
pub mod strain_limit;

use crate::contact::ContactParams;
use crate::error::{Error, Result};
use crate::math::{Mat3, Real, Sym3, Vec3};
use crate::model::{Model, State};
use kernels::{NeighborTerms, VertexTerms};
use method::{copy_into, Acceleration, CHECK_INTERVAL};
pub use method::{Integrator, Preconditioner, SolverMethod};
pub use persistent::PersistentState;
use rayon::prelude::*;
use self_contact::SelfContact;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of the global solver.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Time step h [s].
    pub time_step: Real,
    /// The time integrator (`implicit-euler`, `bdf2`; [`Integrator`]).
    pub integrator: Integrator,
    /// Most global iterations per step.
    pub max_iterations: usize,
    /// Convergence: stop when the largest force residual ([`residual`]) is at most this, relative
    /// to the vertex's weight at 9.81 m/s² (0: never on the force).
    pub force_tolerance: Real,
    /// Stagnation: also stop when every vertex moved less than this in an iteration [m] (0: off).
    pub tolerance: Real,
    /// Jacobi sweeps on the linearised system per global iteration (Fig. 5; default 1).
    pub jacobi_sweeps: usize,
    /// Per-vertex step length of Eq. 30–32 (off: plain semi-implicit substitution).
    pub step_length: bool,
    /// Self-contact (the local step of Algorithm 2).
    pub contact: ContactParams,
    /// The iteration (`ppd`, `ppd-chebyshev`, `ppd-anderson`, `descent`, `descent-chebyshev`,
    /// `newton`; [`method`]).
    pub method: SolverMethod,
    /// Chebyshev: the estimated spectral radius ρ of the plain iteration, in (0, 1).
    pub chebyshev_rho: Real,
    /// Chebyshev: plain iterations before the acceleration starts (Wang & Yang's S).
    pub chebyshev_delay: usize,
    /// Anderson: the number of past differences kept (m).
    pub anderson_window: usize,
    /// `newton-pcg`: the preconditioner of its CG.
    pub preconditioner: Preconditioner,
    /// `newton-pcg` under `"multigrid"`: a hierarchy set up in an earlier step is held, with
    /// the matrix-free product, until a CG preconditioned by it runs more than this many
    /// iterations (and at each output frame's first step); 0: set up at every step.
    pub multigrid_hold: usize,
    /// `newton-pcg`: a step that ends above the force tolerance is taken again from its start
    /// as two steps of h/2, each split again where it ends unsolved, at most this many times
    /// deep (0: off; [`Solver::step`]).
    pub split_unsolved: usize,
    /// Descent: the initial step length α of Wang & Yang's method.
    pub descent_step: Real,
    /// Where the steps run (`cpu`, `gpu`, `auto`; [`crate::gpu`]); `--backend` overrides it.
    pub backend: crate::gpu::Backend,
    /// Steps per output frame (set from the scene, not a key; 0: unknown): `newton-pcg`'s
    /// Cholesky factor (and held multigrid hierarchy), kept across steps, is refreshed at each
    /// frame's first step.
    #[serde(skip)]
    pub frame_steps: usize,
}

impl Default for SolverParams {
    fn default() -> Self {
        SolverParams {
            time_step: 1e-3,
            integrator: Integrator::ImplicitEuler,
            max_iterations: 50,
            force_tolerance: 1e-2,
            tolerance: 0.0,
            jacobi_sweeps: 1,
            step_length: true,
            contact: ContactParams::default(),
            method: SolverMethod::Ppd,
            chebyshev_rho: 0.95,
            chebyshev_delay: 10,
            anderson_window: 5,
            preconditioner: Preconditioner::default(),
            multigrid_hold: 0,
            split_unsolved: 3,
            descent_step: 1.0,
            backend: crate::gpu::Backend::Cpu,
            frame_steps: 0,
        }
    }
}

impl SolverParams {
    /// `ĥ`: the step that scales the incremental potential's energies by `ĥ²`
    /// ([`Integrator::potential_step`]).
    pub fn potential_step(&self) -> Real {
        self.integrator.potential_step(self.time_step)
    }

    /// Checks the settings; the message names the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(self.time_step.is_finite() && self.time_step > 0.0) {
            return Err(format!(
                "solver.time_step must be > 0, got {}",
                self.time_step
            ));
        }
        if self.integrator == Integrator::Bdf2 && self.method != SolverMethod::NewtonPcg {
            return Err(format!(
                "solver.integrator = \"bdf2\" needs solver.method = \"newton-pcg\", got \"{}\" \
                 (the other methods integrate with implicit Euler)",
                self.method.name()
            ));
        }
        if self.max_iterations == 0 {
            return Err("solver.max_iterations must be ≥ 1".into());
        }
        if !(self.force_tolerance.is_finite() && self.force_tolerance >= 0.0) {
            return Err(format!(
                "solver.force_tolerance must be ≥ 0, got {}",
                self.force_tolerance
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(format!(
                "solver.tolerance must be ≥ 0, got {}",
                self.tolerance
            ));
        }
        if self.jacobi_sweeps == 0 {
            return Err("solver.jacobi_sweeps must be ≥ 1".into());
        }
        if !(self.chebyshev_rho > 0.0 && self.chebyshev_rho < 1.0) {
            return Err(format!(
                "solver.chebyshev_rho must be in (0, 1), got {}",
                self.chebyshev_rho
            ));
        }
        if self.anderson_window == 0 {
            return Err("solver.anderson_window must be ≥ 1".into());
        }
        if !(self.descent_step.is_finite() && self.descent_step > 0.0) {
            return Err(format!(
                "solver.descent_step must be > 0, got {}",
                self.descent_step
            ));
        }
        self.contact.validate()
    }
}

/// What one step did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Global iterations taken.
    pub iterations: usize,
    /// Conjugate-gradient iterations of the step's linear solves, summed (`newton-pcg`; 0 for
    /// methods without one).
    pub linear_iterations: usize,
    /// `max_i |y_iᵏ⁺¹ − y_iᵏ|` of the last iteration [m].
    pub residual: Real,
    /// The largest relative force residual at the step's result ([`residual`]), measured after
    /// the local step and the final CCD pass.
    pub force_residual: Real,
    /// Its mean over the free vertices.
    pub mean_force_residual: Real,
    /// The iterations stopped at `max_iterations` without meeting a tolerance (in this step's
    /// first try or in one of its halves).
    pub at_cap: bool,
    /// Halvings of the step (`solver.split_unsolved`): 0 where its first try was solved.
    pub splits: usize,
    /// Vertices in contact with an obstacle at the end of the step.
    pub obstacle_contacts: usize,
    /// Self-contact pairs (vertex–triangle + edge–edge) active in the last local step.
    pub contact_pairs: usize,
    /// Candidate pairs of the broad phase at the end of the step (what the contact phases scan).
    pub candidate_pairs: usize,
    /// Vertices the final CCD pass had to clamp.
    pub clamped_vertices: usize,
    /// Vertex pull-backs of the strain limit's guarantee ([`strain_limit`]).
    pub strain_limited: usize,
    /// Triangles that only kinematic vertices keep outside their strain limit.
    pub strain_unresolved: usize,
    /// Where the step's time went [s].
    pub timings: StepTimings,
}

/// Wall time of one step by phase [s] (sums over the step's iterations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimings {
    /// Global step (passes A–C, obstacles).
    pub global: Real,
    /// Broad phase (candidate pairs).
    pub broad_phase: Real,
    /// Continuous collision detection and clamping.
    pub ccd: Real,
    /// The barrier gradient descent of the local step, and friction.
    pub local: Real,
    /// Of `global`, `newton-pcg`'s assembly of `M + h² H` and the multigrid set-up on it.
    pub assembly: Real,
    /// Of `global`, `newton-pcg`'s CG solves (products, preconditioner, vector updates).
    pub linear_solve: Real,
    /// Of `linear_solve`, the preconditioner (multigrid cycles or block inverses).
    pub preconditioner: Real,
    /// Of `global`, `newton-pcg`'s pass A (SVD, stresses, Hessian data) at the iterates and
    /// the line search's trials.
    pub elastic: Real,
}

impl std::ops::AddAssign for StepTimings {
    fn add_assign(&mut self, o: Self) {
        self.global += o.global;
        self.broad_phase += o.broad_phase;
        self.ccd += o.ccd;
        self.local += o.local;
        self.assembly += o.assembly;
        self.linear_solve += o.linear_solve;
        self.preconditioner += o.preconditioner;
        self.elastic += o.elastic;
    }
}

/// Vertices per parallel work item: large enough that rayon's splitting and the per-item
/// closure cost nothing, small enough to balance two to a few dozen threads.
const CHUNK: usize = 64;

/// Wang & Yang's preconditioner: pass A's Hessian data and the diagonal of `M + h² H`.
#[derive(Default)]
struct WangYangScratch {
    hessian: Vec<hessian::VertexHessian>,
    layout: assembly::HessianDiagonal,
    diagonal: Vec<Vec3>,
}

/// Which of a split level's saves ([`Solver::step`]): the level's start, or the end of its
/// whole step that ended unsolved.
#[derive(Clone, Copy)]
enum SplitSave {
    Start,
    WholeEnd,
}

/// Scratch buffers and settings; the [`Model`] is only read.
pub struct Solver {
    /// Settings.
    pub params: SolverParams,
    /// How deep inside split steps the current step is ([`Solver::step`]; 0: a whole step).
    split_depth: usize,
    /// The start of each level's try (state, persistent state), kept to reuse the buffers.
    split_saves: Vec<(State, PersistentState)>,
    /// Per depth, the end of the whole step that ended unsolved ([`Solver::step`]: kept where
    /// its halves end further from solved).
    split_wholes: Vec<(State, PersistentState)>,
    /// Positions at t = 0, to which handle motions are applied.
    initial_positions: Vec<Vec3>,
    predicted: Vec<Vec3>,
    iterate: Vec<Vec3>,
    /// Pass A's output that the gathers read (per vertex).
    neighbor_terms: Vec<NeighborTerms>,
    /// The blocks `B_i` of pass A (read by pass B and the system product).
    blocks: Vec<Sym3>,
    delta: Vec<Vec3>,
    /// `Δ_j · r_j`, the numerator of the step length (Eq. 32).
    delta_dot_residual: Vec<Real>,
    /// `r`, `D⁻¹` and `HΔ`, only allocated for more than one Jacobi sweep.
    residual: Vec<Vec3>,
    inverse_diagonal: Vec<Sym3>,
    product: Vec<Vec3>,
    contacts: Vec<local::ObstacleContact>,
    /// Self-contact (None when disabled), and the iterate before the current iteration.
    self_contact: Option<SelfContact>,
    previous: Vec<Vec3>,
    /// `newton-pcg`: the velocities at the start of the last step (empty before the first)
    /// and the step's start guess before the obstacles' projection.
    previous_velocities: Vec<Vec3>,
    /// `solver.integrator = "bdf2"`: the positions at the start of the last step (`x₋`; empty
    /// before the first).
    previous_positions: Vec<Vec3>,
    /// … and that step's `y − ỹ`, which the next step's start guess carries over
    /// ([`Solver::extrapolate_start`]).
    previous_correction: Vec<Vec3>,
    guess: Vec<Vec3>,
    /// Records the incremental potential after each iteration when set (tests, Fig. 4).
    pub potential_trace: Option<Vec<Real>>,
    /// The state of the accelerations and energy checks ([`method`]).
    acceleration: Acceleration,
    /// Buffers of `newton-pcg` ([`projected_newton`]).
    newton: projected_newton::NewtonScratch,
    /// CG iterations of the current step ([`StepReport::linear_iterations`]).
    linear_iterations: usize,
    /// The largest relative force residual at the iterate the last iteration started from
    /// (infinite when the method does not measure it).
    iteration_force_residual: Real,
    /// Per-vertex residual `r` of the final measurement.
    final_residual: Vec<Vec3>,
    /// Springs to targets for the coming steps ([`attachment`]).
    attachments: Vec<attachment::Attachment>,
    /// The step's inertia weights `m'_i`: the masses, with the attachments folded in.
    inertia: Vec<Real>,
    /// `descent`: the exact Hessian data of pass A and the diagonal of `M + h² H` (Wang &
    /// Yang's preconditioner; allocated on first use).
    wang_yang: WangYangScratch,
    /// Per vertex, how far it may move from the step's start before an obstacle can matter
    /// ([`local::obstacle_free_reach`]; empty — nothing skipped — where the method projects
    /// only once a step, or the obstacles move).
    obstacle_reach: Vec<Real>,
    /// The triangles under a strain limit (None without one).
    strain_limiter: Option<strain_limit::StrainLimiter>,
    /// The strain limit's barrier in `newton-pcg`'s potential (None without a limit).
    strain_barrier: Option<strain_barrier::StrainBarrier>,
}

impl Solver {
    /// A solver for `model`, whose handles move the positions of `initial` (the t = 0 state).
    pub fn new(model: &Model, params: SolverParams, initial: &State) -> Self {
        let n = model.vertex_count();
        Solver {
            params,
            initial_positions: initial.positions.clone(),
            predicted: vec![Vec3::ZERO; n],
            iterate: vec![Vec3::ZERO; n],
            neighbor_terms: vec![NeighborTerms::default(); n],
            blocks: vec![Sym3::ZERO; n],
            delta: vec![Vec3::ZERO; n],
            delta_dot_residual: vec![0.0; n],
            residual: Vec::new(),
            inverse_diagonal: Vec::new(),
            product: Vec::new(),
            contacts: vec![local::ObstacleContact::default(); n],
            self_contact: Self::new_self_contact(model, &params),
            previous: Vec::new(),
            previous_velocities: Vec::new(),
            previous_positions: Vec::new(),
            previous_correction: Vec::new(),
            guess: Vec::new(),
            potential_trace: None,
            acceleration: Acceleration::default(),
            newton: Default::default(),
            split_depth: 0,
            split_saves: Vec::new(),
            split_wholes: Vec::new(),
            linear_iterations: 0,
            iteration_force_residual: Real::INFINITY,
            final_residual: Vec::new(),
            attachments: Vec::new(),
            inertia: model.masses.clone(),
            obstacle_reach: Vec::new(),
            strain_limiter: strain_limit::StrainLimiter::new(model),
            strain_barrier: strain_barrier::StrainBarrier::new(model),
            wang_yang: WangYangScratch::default(),
        }
    }

    /// The self-contact state of a new solver (None when self-contact is off).
    fn new_self_contact(model: &Model, params: &SolverParams) -> Option<SelfContact> {
        SelfContact::new(
            model,
            &params.contact,
            // the pair weights are the barrier's share of G, scaled by ĥ²
            params.potential_step(),
            !params.method.has_contact_potential(),
        )
    }

    /// Sets the springs of the coming steps ([`attachment`]; empty: none), replacing the
    /// previous ones; nothing changes when one of them is invalid (the message says which).
    pub fn set_attachments(
        &mut self,
        model: &Model,
        attachments: Vec<attachment::Attachment>,
    ) -> std::result::Result<(), String> {
        for a in &attachments {
            a.validate(model)?;
        }
        self.attachments = attachments;
        Ok(())
    }

    /// The springs of the coming steps.
    pub fn attachments(&self) -> &[attachment::Attachment] {
        &self.attachments
    }

    /// Advances `state` by one time step. Under `newton-pcg`, a step that ends above the force
    /// tolerance is taken again from its start (the state and [`PersistentState`] restored)
    /// as two steps of h/2, each split again where it ends unsolved, down to
    /// h/2^`solver.split_unsolved`: implicit Euler (or BDF2, restarted from its first-step
    /// formula) at a smaller step, whose equations a Newton iteration that stalled at h can
    /// meet. The self-contact barrier keeps the whole step's pair weights (stiffer for the
    /// halves, never softer), and the history the next whole step reads (the start guess's
    /// previous velocities, BDF2's `x₋`) is the split step's start, one h back. Where the
    /// halves end further from solved than the whole step (a contact that a shorter step
    /// must stop harder), the whole step's end stands.
    pub fn step(&mut self, model: &Model, state: &mut State) -> Result<StepReport> {
        let levels = match self.params.method {
            SolverMethod::NewtonPcg => self.params.split_unsolved,
            _ => 0,
        };
        self.step_splitting(model, state, levels)
    }

    /// Saves `state` and the persistent state as split level `depth`'s `kind`, into its
    /// buffers once there.
    fn save_level(&mut self, kind: SplitSave, depth: usize, state: &State) {
        let mut saves = std::mem::take(self.split_buffers(kind));
        if saves.len() <= depth {
            saves.push((state.clone(), self.persistent_state()));
        } else {
            saves[depth].0.clone_from(state);
            self.save_persistent_state(&mut saves[depth].1);
        }
        *self.split_buffers(kind) = saves;
    }

    /// Puts `state` and the solver back to split level `depth`'s saved `kind`.
    fn restore_level(&mut self, kind: SplitSave, depth: usize, state: &mut State) -> Result<()> {
        let (saved, persistent) = &self.split_buffers(kind)[depth];
        state.clone_from(saved);
        let persistent = persistent.clone();
        self.restore_persistent_state(persistent).map_err(|e| {
            let what = match kind {
                SplitSave::Start => "a split step's start",
                SplitSave::WholeEnd => "a whole step's end",
            };
            Error::Diverged(format!("restoring {what}: {e}"))
        })
    }

    /// The buffers of the split levels' saves of `kind`, one per depth.
    fn split_buffers(&mut self, kind: SplitSave) -> &mut Vec<(State, PersistentState)> {
        match kind {
            SplitSave::Start => &mut self.split_saves,
            SplitSave::WholeEnd => &mut self.split_wholes,
        }
    }

    /// [`Solver::step`] with at most `levels` halvings.
    fn step_splitting(
        &mut self,
        model: &Model,
        state: &mut State,
        levels: usize,
    ) -> Result<StepReport> {
        if levels == 0 {
            return self.take_step(model, state);
        }
        // the start, saved into this level's buffers
        let depth = self.split_depth;
        self.save_level(SplitSave::Start, depth, state);
        let whole = self.take_step(model, state)?;
        if whole.force_residual <= self.params.force_tolerance {
            return Ok(whole);
        }
        // the whole step's end, kept where the halves end further from solved
        self.save_level(SplitSave::WholeEnd, depth, state);
        self.restore_level(SplitSave::Start, depth, state)?;
        let h = self.params.time_step;
        // BDF2's halves start from its first-step formula (its history is one h back)
        self.previous_positions.clear();
        self.params.time_step = 0.5 * h;
        self.split_depth += 1;
        let halves = self
            .step_splitting(model, state, levels - 1)
            .and_then(|first| {
                let second = self.step_splitting(model, state, levels - 1)?;
                Ok((first, second))
            });
        self.split_depth -= 1;
        self.params.time_step = h;
        let (first, second) = halves?;
        let mut timings = whole.timings;
        timings += first.timings;
        timings += second.timings;
        let iterations = whole.iterations + first.iterations + second.iterations;
        let linear_iterations =
            whole.linear_iterations + first.linear_iterations + second.linear_iterations;
        if first.force_residual.max(second.force_residual) > whole.force_residual {
            // the halves ended further from solved (a jam that a shorter step must stop
            // harder: the force m v/h it needs doubles): the whole step's end stands
            self.restore_level(SplitSave::WholeEnd, depth, state)?;
            return Ok(StepReport {
                iterations,
                linear_iterations,
                at_cap: whole.at_cap || first.at_cap || second.at_cap,
                splits: 1 + first.splits + second.splits,
                timings,
                ..whole
            });
        }
        // (the inner levels save into their own buffers: this level's start is intact)
        let start = &self.split_saves[depth].0;
        state.time = start.time + h;
        if !self.previous_velocities.is_empty() {
            self.previous_velocities.clone_from(&start.velocities);
        }
        if self.params.integrator == Integrator::Bdf2 {
            self.previous_positions.clone_from(&start.positions);
        }
        Ok(StepReport {
            iterations,
            linear_iterations,
            force_residual: first.force_residual.max(second.force_residual),
            mean_force_residual: 0.5 * (first.mean_force_residual + second.mean_force_residual),
            at_cap: whole.at_cap || first.at_cap || second.at_cap,
            splits: 1 + first.splits + second.splits,
            contact_pairs: first.contact_pairs.max(second.contact_pairs),
            candidate_pairs: first.candidate_pairs.max(second.candidate_pairs),
            clamped_vertices: first.clamped_vertices + second.clamped_vertices,
            strain_limited: first.strain_limited + second.strain_limited,
            timings,
            ..second
        })
    }

    /// One step of the solver's h (no split).
    fn take_step(&mut self, model: &Model, state: &mut State) -> Result<StepReport> {
        let h = self.params.time_step;
        let t1 = state.time + h;
        let clock = Instant::now();
        self.begin_step(model, state);
        let mut timings = StepTimings::default();
        // the predictor and obstacles count as global; the broad phase of begin_step is its own
        let begin = clock.elapsed().as_secs_f64()
            - self.self_contact.as_ref().map_or(0.0, |c| {
                c.timings.broad_phase + c.timings.ccd + c.timings.local
            });

        let mut report = StepReport {
            at_cap: true,
            ..Default::default()
        };
        let mut last_local_step = 0;
        self.linear_iterations = 0;
        let force_tolerance = self.params.force_tolerance;
        let contact_seconds = |s: &Self| {
            s.self_contact.as_ref().map_or(0.0, |c| {
                c.timings.broad_phase + c.timings.ccd + c.timings.local
            })
        };
        for k in 0..self.params.max_iterations {
            let clock = Instant::now();
            let in_contact = contact_seconds(self);
            let moved = self.iteration(model, state, k, &mut last_local_step);
            // the contact phases inside the iteration are counted as their own
            timings.global += clock.elapsed().as_secs_f64() - (contact_seconds(self) - in_contact);
            self.trace_potential(model);
            report.iterations = k + 1;
            report.residual = moved;
            if !moved.is_finite() {
                return Err(self.divergence(model, state.time));
            }
            if self.iteration_force_residual <= force_tolerance || moved < self.params.tolerance {
                report.at_cap = false;
                break;
            }
        }
        let clock = Instant::now();
        // newton-pcg has friction against obstacles in its solve
        report.obstacle_contacts = if self.params.method.has_obstacle_barrier() {
            self.contacts.iter().filter(|c| c.obstacle != 0).count()
        } else {
            local::apply_friction(
                model,
                &state.positions,
                &self.predicted,
                &mut self.iterate,
                &self.contacts,
                state.time,
                t1,
            )
        };
        timings.local += clock.elapsed().as_secs_f64();
        if self.iterate.iter().any(|p| !p.is_finite()) {
            return Err(self.divergence(model, state.time));
        }
        let in_potential = self.params.method.has_contact_potential();
        if let Some(contact) = self.self_contact.as_mut() {
            // newton-pcg has the self-contact barrier in its potential: no local step
            if last_local_step != report.iterations && !in_potential {
                local_step_on(contact, model, &mut self.iterate, &mut self.contacts, t1);
            }
            // newton-pcg has friction between membranes in its potential
            if !in_potential {
                contact.apply_friction(model, &state.positions, &self.predicted, &mut self.iterate);
            }
            report.clamped_vertices = contact.finish_step(model, &mut self.iterate);
            // newton-pcg: the inner barrier stiffened for the next steps where a pair ended
            // in its continuation (self_contact::newton)
            if in_potential {
                contact.adapt_inner_barrier(&self.iterate);
            }
            report.contact_pairs = contact.active_pairs;
            report.candidate_pairs = contact.candidates().len();
        }
        let clock = Instant::now();
        let ccd_before = contact_seconds(self);
        self.keep_strain_limits(model, state, &mut report);
        timings.local += clock.elapsed().as_secs_f64() - (contact_seconds(self) - ccd_before);
        if let Some(contact) = self.self_contact.as_ref() {
            timings += contact.timings;
        }
        let clock = Instant::now();
        // newton-pcg: its last pass B measured this iterate unless the step moved it since
        (report.force_residual, report.mean_force_residual) =
            match self.newton.residual_at(&self.iterate) {
                Some(measured) if in_potential => measured,
                _ => self.measure_force_residual(model, state),
            };
        timings.global += clock.elapsed().as_secs_f64();
        let inv_h = 1.0 / h;
        if self.params.method == SolverMethod::NewtonPcg {
            self.previous_velocities.clone_from(&state.velocities);
        }
        if self.params.integrator == Integrator::Bdf2 {
            // v' = (3y − 4x + x₋)/(2h), with the first step's x₋ = x − h v + h² a_ext/2
            let x = &state.positions;
            let history = self.previous_positions.len() == x.len();
            let (previous, g) = (&self.previous_positions, model.gravity);
            state
                .velocities
                .par_iter_mut()
                .enumerate()
                .for_each(|(j, v)| {
                    let before = if history {
                        previous[j]
                    } else {
                        first_step_history(model, g, x[j], *v, j, h)
                    };
                    *v = (self.iterate[j] * 3.0 - x[j] * 4.0 + before) * (0.5 * inv_h);
                });
            self.previous_positions.clone_from(&state.positions);
            self.previous_correction
                .resize(self.iterate.len(), Vec3::ZERO);
            self.previous_correction
                .par_iter_mut()
                .zip(self.iterate.par_iter().zip(self.predicted.par_iter()))
                .for_each(|(d, (y, p))| *d = *y - *p);
        } else {
            state
                .velocities
                .par_iter_mut()
                .zip(self.iterate.par_iter().zip(state.positions.par_iter()))
                .for_each(|(v, (y1, y0))| *v = (*y1 - *y0) * inv_h);
        }
        state.positions.copy_from_slice(&self.iterate);
        state.time = t1;
        timings.global += begin;
        let phases = &self.newton.phases;
        timings.assembly = phases.assembly;
        timings.linear_solve = phases.linear_solve;
        timings.preconditioner = phases.preconditioner;
        timings.elastic = phases.elastic;
        report.timings = timings;
        report.linear_iterations = self.linear_iterations;
        Ok(report)
    }

    /// The strain limit's guarantee at the step's end ([`strain_limit`]): pull back what is
    /// outside the bounds, then clamp the contact again from the step's start (both move
    /// vertices back along the same segments), until neither moves a vertex.
    fn keep_strain_limits(&mut self, model: &Model, state: &State, report: &mut StepReport) {
        let Some(limiter) = self.strain_limiter.as_ref() else {
            return;
        };
        let start = &state.positions;
        for round in 0.. {
            let out = limiter.limit(start, &mut self.iterate, &model.kinematic);
            report.strain_limited += out.limited;
            report.strain_unresolved = out.unresolved;
            if out.limited == 0 {
                break;
            }
            let Some(contact) = self.self_contact.as_mut() else {
                break;
            };
            if round == strain_limit::CONTACT_ROUNDS {
                // both guarantees hold at the start: end the step there
                for (y, (&x, &k)) in self
                    .iterate
                    .iter_mut()
                    .zip(start.iter().zip(&model.kinematic))
                {
                    if !k {
                        *y = x;
                    }
                }
            }
            let clamped = contact.recertify_from(model, start, &mut self.iterate);
            report.clamped_vertices += clamped;
            if clamped == 0 {
                break;
            }
        }
    }

    /// Iteration `k` of the step from `state`: the global iteration, the swept obstacle
    /// projection, and the self-contact local step when `contact.frequency` asks for one
    /// (`last_local_step` records it). Returns how far the iterate moved, `max_i |Δy_i|`.
    pub(crate) fn iteration(
        &mut self,
        model: &Model,
        state: &State,
        k: usize,
        last_local_step: &mut usize,
    ) -> Real {
        let t1 = state.time + self.params.time_step;
        let frequency = self.params.contact.frequency;
        // newton-pcg has the obstacles and self-contact in its potential: no projection, no
        // local step around its iteration
        let in_potential = self.params.method.has_contact_potential();
        if self.self_contact.is_some() && !in_potential {
            if self.previous.len() != self.iterate.len() {
                self.previous = vec![Vec3::ZERO; self.iterate.len()];
            }
            self.previous.copy_from_slice(&self.iterate);
        }
        self.iteration_force_residual = Real::INFINITY;
        let moved = match self.params.method {
            SolverMethod::Ppd => self.global_iteration(model),
            SolverMethod::NewtonPcg => self.newton_pcg_iteration(model, state, t1),
            SolverMethod::Newton => self.newton_iteration(model, t1),
            SolverMethod::PpdAnderson => self.anderson_iteration(model),
            _ => self.chebyshev_or_descent_iteration(model),
        };
        if in_potential {
            return moved;
        }
        self.project_obstacles(model, state, t1);
        let Some(contact) = self.self_contact.as_mut() else {
            return moved;
        };
        if moved.is_finite() {
            if frequency > 0 && (k + 1) % frequency == 0 {
                local_step_on(contact, model, &mut self.iterate, &mut self.contacts, t1);
                *last_local_step = k + 1;
            } else if frequency > 0 {
                // between descents keep the iterate on the safe side
                contact.clamp_iterate(model, &mut self.iterate);
            }
        }
        // the change of the iterate over the whole iteration (the local step may undo the
        // global step's move into a resting contact)
        max_change(&self.previous, &self.iterate)
    }

    /// Predictor (`ỹ`, the initial iterate `y⁰ = ỹ` — extrapolated under `newton-pcg` —,
    /// projected out of obstacles).
    pub fn begin_step(&mut self, model: &Model, state: &State) {
        let t1 = state.time + self.params.time_step;
        self.predict(model, state, t1);
        self.iterate.copy_from_slice(&self.predicted);
        if self.params.method == SolverMethod::NewtonPcg {
            self.extrapolate_start(model, state);
        }
        self.guess.clone_from(&self.iterate);
        if !self.params.method.has_obstacle_barrier() {
            // the iterations project every time: find once who is out of every obstacle's reach
            local::obstacle_free_reach(model, &state.positions, &mut self.obstacle_reach);
        }
        self.project_obstacles(model, state, t1);
        if self.params.method.has_obstacle_barrier() {
            self.keep_clear_predictions(model, state, t1);
        }
        if let Some(contact) = self.self_contact.as_mut() {
            contact.begin_step(model, &state.positions, &self.guess);
        }
        let method = self.params.method;
        self.acceleration.newton_initial_gradient = 0.0;
        // the Cholesky factor (and a held multigrid hierarchy) is refreshed at each output
        // frame's first step (where a run resumes: its checkpoints are written at frames)
        let index = (state.time / self.params.time_step).round() as usize;
        let frames = self.params.frame_steps;
        self.newton
            .begin_step(self.split_depth == 0 && frames > 0 && index % frames == 0);
        if method.checks_energy() || method == SolverMethod::PpdAnderson {
            let g0 = self.potential(model);
            let rho = self.params.chebyshev_rho;
            self.acceleration.begin_step(&self.iterate, g0, rho);
            if self.acceleration.alpha == 0.0 {
                self.acceleration.alpha = self.params.descent_step;
            }
        }
        self.trace_potential(model);
    }

    /// `G(yᵏ)` of the current iterate.
    fn potential(&self, model: &Model) -> Real {
        incremental_potential(
            model,
            &self.inertia,
            &self.predicted,
            &self.iterate,
            self.params.potential_step(),
        )
    }

    /// Wang & Yang's step length α as it stands (descent methods; [`method`]).
    pub fn descent_step_length(&self) -> Real {
        self.acceleration.alpha
    }

    /// Energy-check and safeguard rollbacks in the current step ([`method`]).
    pub fn rollbacks(&self) -> usize {
        self.acceleration.rollbacks
    }

    /// One iteration of `ppd-chebyshev`, `descent` or `descent-chebyshev` ([`method`]).
    fn chebyshev_or_descent_iteration(&mut self, model: &Model) -> Real {
        let method = self.params.method;
        copy_into(&mut self.acceleration.before, &self.iterate);
        let moved = if method.descent() {
            self.global_update(model, Some(self.acceleration.alpha))
        } else {
            self.global_iteration(model)
        };
        if !moved.is_finite() {
            return moved;
        }
        let acc = &mut self.acceleration;
        if method.chebyshev() {
            let omega = acc.next_omega(self.params.chebyshev_delay);
            if omega != 1.0 && acc.older.len() == self.iterate.len() {
                // yᵏ⁺¹ = ω (ŷᵏ⁺¹ − yᵏ⁻¹) + yᵏ⁻¹
                self.iterate
                    .par_iter_mut()
                    .zip(acc.older.par_iter())
                    .for_each(|(y, old)| *y = *old + (*y - *old) * omega);
            }
        }
        self.energy_check(model);
        let acc = &mut self.acceleration;
        let moved = max_change(&acc.before, &self.iterate);
        // yᵏ becomes yᵏ⁻¹ of the next iteration
        std::mem::swap(&mut acc.older, &mut acc.before);
        moved
    }

    /// The energy check of the descent and Chebyshev methods, every [`CHECK_INTERVAL`]
    /// iterations of the step ([`method`]): back to the last checkpoint if `G` rose since.
    fn energy_check(&mut self, model: &Model) {
        self.acceleration.since_check += 1;
        if self.acceleration.since_check < CHECK_INTERVAL {
            return;
        }
        self.acceleration.since_check = 0;
        let g = self.potential(model);
        let descent = self.params.method.descent();
        let acc = &mut self.acceleration;
        // (a rise within the rounding of the sum is no rise: near the solution it would
        // otherwise roll back, and shrink α, forever)
        if g <= acc.checkpoint_potential + 1e-12 * acc.checkpoint_potential.abs() {
            copy_into(&mut acc.checkpoint, &self.iterate);
            acc.checkpoint_potential = g;
            return;
        }
        self.iterate.copy_from_slice(&acc.checkpoint);
        acc.rollbacks += 1;
        acc.chebyshev_count = 0;
        if descent {
            acc.alpha *= 0.7;
        } else {
            acc.rho *= 0.9;
        }
    }

    /// One iteration of `ppd-anderson` ([`method`]).
    fn anderson_iteration(&mut self, model: &Model) -> Real {
        let g = self.potential(model);
        let acc = &mut self.acceleration;
        copy_into(&mut acc.older, &self.iterate);
        let mut current = g;
        if acc.extrapolated && (g.is_nan() || g > acc.last_potential) {
            // safeguard: the plain update of the previous iterate instead
            self.iterate.copy_from_slice(&acc.last_g);
            acc.reset_anderson();
            acc.rollbacks += 1;
            current = self.potential(model);
        }
        let acc = &mut self.acceleration;
        copy_into(&mut acc.before, &self.iterate);
        let moved = self.global_iteration(model);
        if !moved.is_finite() {
            return moved;
        }
        let acc = &mut self.acceleration;
        let mut out = std::mem::take(&mut acc.scratch);
        let before = std::mem::take(&mut acc.before);
        acc.extrapolated = acc.anderson(
            &before,
            &self.iterate,
            self.params.anderson_window,
            &mut out,
        );
        acc.before = before;
        self.iterate.copy_from_slice(&out);
        acc.scratch = out;
        acc.last_potential = current;
        // the move from the iterate this iteration started at
        max_change(&acc.older, &self.iterate)
    }

    /// `newton-pcg` starts each free vertex where the last step's acceleration would take it,
    /// `y⁰ = x + h (2v − v_prev)` (= `x + h v + h² a_prev`), not at the inertial prediction `ỹ`
    /// (which stays the potential's target): on the cloth draped over the ball 14 % fewer Newton
    /// iterations per step (4.28 → 3.66, frames 0–32). The first step, without a previous
    /// one, starts at `ỹ`. Under BDF2: `y⁰ = ỹ + (y_prev − ỹ_prev)`, the last step's
    /// correction to its prediction carried over (`ĥ² (a_prev − a_ext)`), which is the same
    /// start under implicit Euler, and exact under BDF2 wherever the forces stay as they were —
    /// a free fall, from any history (`x + h (3v − v_prev)/2`, exact for a free fall once the
    /// history is, still took 1.8 Newton iterations per free-fall step on drop2500 against
    /// implicit Euler's 1, its first step's history `x₋ = x − h v` being off by `h² g/2`).
    fn extrapolate_start(&mut self, model: &Model, state: &State) {
        if self.params.integrator == Integrator::Bdf2 {
            let correction = &self.previous_correction;
            if correction.len() == self.iterate.len() {
                self.iterate.par_iter_mut().enumerate().for_each(|(j, y)| {
                    if !model.kinematic[j] {
                        *y += correction[j];
                    }
                });
            }
            return;
        }
        if self.previous_velocities.len() != self.iterate.len() {
            return;
        }
        let h = self.params.time_step;
        let (x, v, previous) = (
            &state.positions,
            &state.velocities,
            &self.previous_velocities,
        );
        self.iterate.par_iter_mut().enumerate().for_each(|(j, y)| {
            if !model.kinematic[j] {
                *y = x[j] + (v[j] * 2.0 - previous[j]) * h;
            }
        });
    }

    /// `newton-pcg` starts a vertex that the projection moved from the way to its start guess,
    /// as far as the barrier's step bound allows, where its start is clear of the obstacles at
    /// the step's end (`obstacle_barrier`): the projection would move a loaded vertex resting
    /// inside the clearance back out to it, a disturbance that the first iterations undo (~50
    /// weights per step at cloth-on-table's edge).
    fn keep_clear_predictions(&mut self, model: &Model, state: &State, t1: Real) {
        let frames = obstacle_barrier::frames(model, state.time, t1);
        let (start, guess) = (&state.positions, &self.guess);
        self.iterate
            .par_iter_mut()
            .zip(self.contacts.par_iter_mut())
            .enumerate()
            .for_each(|(j, (y, c))| {
                if c.obstacle == 0 || model.kinematic[j] {
                    return;
                }
                let (a, b) = (start[j], guess[j]);
                if obstacle_barrier::is_clear(model, &frames, a, j) {
                    let keep = obstacle_barrier::INITIAL_KEEP;
                    let t = obstacle_barrier::vertex_step_bound(model, &frames, j, a, b - a, keep);
                    *y = a + (b - a) * t;
                    *c = local::ObstacleContact::default();
                }
            });
    }

    /// Swept obstacle projection of the iterate over the step from `state` to `t1`.
    fn project_obstacles(&mut self, model: &Model, state: &State, t1: Real) {
        local::project_obstacles_swept(
            model,
            &state.positions,
            &self.obstacle_reach,
            &mut self.iterate,
            &mut self.contacts,
            state.time,
            t1,
        );
    }

    /// The self-contact state (None when disabled).
    pub fn self_contact(&self) -> Option<&SelfContact> {
        self.self_contact.as_ref()
    }

    /// The energy [J] of the contact barriers at `state`: self-contact's
    /// ([`SelfContact::barrier_energy`]) and, under a method with obstacles in its potential,
    /// the obstacles' log barrier (friction, a dissipation, left out). The methods that project
    /// out of obstacles have no obstacle energy.
    pub fn barrier_energy(&self, model: &Model, state: &State) -> Real {
        let newton = self.params.method.has_contact_potential();
        let contact = self
            .self_contact
            .as_ref()
            .map_or(0.0, |c| c.barrier_energy(model, &state.positions, newton));
        let obstacles = if self.params.method.has_obstacle_barrier() && !model.obstacles.is_empty()
        {
            // the terms the potential sums, without friction (no lag)
            let frames = obstacle_barrier::frames(model, state.time, state.time);
            let n = state.positions.len();
            let mut terms = vec![obstacle_barrier::ObstacleTerm::default(); n];
            let no_friction = vec![obstacle_barrier::Lag::default(); n];
            let h = self.params.time_step;
            obstacle_barrier::terms(
                model,
                &frames,
                &state.positions,
                &no_friction,
                h,
                &mut terms,
            );
            terms.iter().map(|t| t.energy).sum()
        } else {
            0.0
        };
        contact + obstacles
    }

    /// The current iterate `yᵏ`.
    pub fn iterate(&self) -> &[Vec3] {
        &self.iterate
    }

    /// Bytes held by the solver's per-vertex buffers.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(self.initial_positions.as_slice())
            + size_of_val(self.predicted.as_slice())
            + size_of_val(self.iterate.as_slice())
            + size_of_val(self.previous_velocities.as_slice())
            + size_of_val(self.previous_positions.as_slice())
            + size_of_val(self.previous_correction.as_slice())
            + size_of_val(self.guess.as_slice())
            + size_of_val(self.neighbor_terms.as_slice())
            + size_of_val(self.blocks.as_slice())
            + size_of_val(self.delta.as_slice())
            + size_of_val(self.delta_dot_residual.as_slice())
            + size_of_val(self.residual.as_slice())
            + size_of_val(self.inverse_diagonal.as_slice())
            + size_of_val(self.product.as_slice())
            + size_of_val(self.contacts.as_slice())
            + size_of_val(self.obstacle_reach.as_slice())
    }

    /// `ỹ`; kinematic vertices get their prescribed position at `t1`.
    fn predict(&mut self, model: &Model, state: &State, t1: Real) {
        let h = self.params.time_step;
        let hat = self.params.potential_step();
        let g = model.gravity;
        let (x, v) = (&state.positions, &state.velocities);
        let bdf2 = self.params.integrator == Integrator::Bdf2;
        let (xp, vp) = (&self.previous_positions, &self.previous_velocities);
        let history = bdf2 && xp.len() == x.len() && vp.len() == x.len();
        self.predicted
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, p)| {
                let accel = g + model.external_forces[i] / model.masses[i];
                // implicit Euler: ỹ = x + h v + h² a; BDF2: ỹ = (4x − x₋)/3 + ĥ (4v − v₋)/3
                // + ĥ² a, which is x + h v + h² a/2 on its first step (Integrator docs)
                *p = if history {
                    (x[i] * 4.0 - xp[i]) / 3.0
                        + (v[i] * 4.0 - vp[i]) * (hat / 3.0)
                        + accel * (hat * hat)
                } else if bdf2 {
                    x[i] + v[i] * h + accel * (0.5 * h * h)
                } else {
                    x[i] + v[i] * h + accel * (h * h)
                };
            });
        for (v, target) in model.kinematic_targets(&self.initial_positions, t1) {
            self.predicted[v] = target;
        }
        // the springs in the inertial term: (m', ỹ') of attachment::fold
        self.inertia.copy_from_slice(&model.masses);
        attachment::fold(
            &self.attachments,
            hat * hat,
            &mut self.inertia,
            &mut self.predicted,
        );
        // the air's drag at the end velocity v' = (y − x̂)/ĥ, x̂ of the velocity update below
        air_drag::fold(
            model,
            hat,
            |i| {
                if history {
                    (x[i] * 4.0 - xp[i]) / 3.0
                } else if bdf2 {
                    (x[i] * 4.0 - first_step_history(model, g, x[i], v[i], i, h)) / 3.0
                } else {
                    x[i]
                }
            },
            &mut self.inertia,
            &mut self.predicted,
        );
    }

    /// One global iteration (passes A, B, sweeps, step length); returns `max |α Δ|`.
    ///
    /// Three parallel passes over the vertices for one Jacobi sweep: A (per-vertex terms), B
    /// (gather the gradient and the diagonal block, `Δ = D⁻¹ r`) and C (gather `HΔ`, step
    /// length, update). C can update `y` in place because it reads only `Δ` and the blocks.
    pub fn global_iteration(&mut self, model: &Model) -> Real {
        self.global_update(model, None)
    }

    /// The global iteration with the block preconditioner, the sweeps and the step length of
    /// the settings (`descent = None`), or Wang & Yang's descent step `Δ = α diag(D)⁻¹ r`
    /// (`Some(α)`: one sweep, no per-vertex step length).
    fn global_update(&mut self, model: &Model, descent: Option<Real>) -> Real {
        let h2 = self.params.potential_step().powi(2);
        let n = self.iterate.len();
        let sweeps = if descent.is_some() {
            1
        } else {
            self.params.jacobi_sweeps
        };
        let extra_sweeps = sweeps > 1;
        if extra_sweeps && self.product.len() != n {
            self.residual = vec![Vec3::ZERO; n];
            self.inverse_diagonal = vec![Sym3::ZERO; n];
            self.product = vec![Vec3::ZERO; n];
        }

        // pass A (with Wang & Yang's exact Hessian diagonal)
        if descent.is_some() {
            self.pass_a_wang_yang(model, h2);
        } else {
            self.pass_a(model);
        }
        let y = &self.iterate;
        let exact_diagonal = &self.wang_yang.diagonal;

        // pass B
        let (terms, blocks, predicted) = (&self.neighbor_terms, &self.blocks, &self.predicted);
        let inertia = &self.inertia;
        let (contacts, no_obstacles) = (&self.contacts, model.obstacles.is_empty());
        // r, D⁻¹, Δ and the relative force residual at y (solver::residual)
        let pass_b = |j: usize| -> (Vec3, Sym3, Vec3, Real) {
            if model.kinematic[j] {
                return (Vec3::ZERO, Sym3::ZERO, Vec3::ZERO, 0.0);
            }
            let (r, block) = residual_and_block(model, inertia, terms, blocks, predicted, y, h2, j);
            let force = residual::relative_residual(model, &contacts[j], r, h2, j);
            let dinv = match descent {
                None => block.inverse(),
                Some(alpha) => {
                    // Wang & Yang: P = diag(M + h² H); an entry the non-convex part made smaller
                    // than the inertia is raised to it (P stays positive)
                    let p = exact_diagonal[j].max(Vec3::splat(inertia[j]));
                    Sym3 {
                        xx: alpha / p.x,
                        yy: alpha / p.y,
                        zz: alpha / p.z,
                        ..Sym3::ZERO
                    }
                }
            };
            let d = dinv * r;
            // one sweep: the resting-contact restriction applies to this Δ (see below)
            let d = if extra_sweeps || no_obstacles || contacts[j].obstacle == 0 {
                d
            } else {
                local::constrain_update(&contacts[j], &dinv.to_mat3(), d)
            };
            (r, dinv, d, force)
        };
        self.iteration_force_residual = if extra_sweeps {
            self.residual
                .par_chunks_mut(CHUNK)
                .zip(self.delta.par_chunks_mut(CHUNK))
                .zip(self.inverse_diagonal.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, ((rs, ds), dinvs))| {
                    let mut worst: Real = 0.0;
                    for (k, ((r, d), dinv)) in rs.iter_mut().zip(ds).zip(dinvs).enumerate() {
                        let force;
                        (*r, *dinv, *d, force) = pass_b(c * CHUNK + k);
                        worst = max_or_nan(worst, force);
                    }
                    worst
                })
                .reduce(|| 0.0, max_or_nan)
        } else {
            // one sweep: keep only Δ and the step length's numerator Δ·r
            self.delta
                .par_chunks_mut(CHUNK)
                .zip(self.delta_dot_residual.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, (ds, drs))| {
                    let mut worst: Real = 0.0;
                    for (k, (d, dr)) in ds.iter_mut().zip(drs).enumerate() {
                        let (rj, _, dj, force) = pass_b(c * CHUNK + k);
                        (*d, *dr) = (dj, dj.dot(rj));
                        worst = max_or_nan(worst, force);
                    }
                    worst
                })
                .reduce(|| 0.0, max_or_nan)
        };

        // extra Jacobi sweeps Δ += D⁻¹ (r − HΔ)
        for _ in 1..sweeps {
            self.apply_system(model, h2);
            let (residual, dinv, product) = (&self.residual, &self.inverse_diagonal, &self.product);
            self.delta
                .par_chunks_mut(CHUNK)
                .enumerate()
                .for_each(|(c, ds)| {
                    for (k, d) in ds.iter_mut().enumerate() {
                        let j = c * CHUNK + k;
                        *d += dinv[j] * (residual[j] - product[j]);
                    }
                });
        }

        // resting obstacle contact: Δ may not point into the obstacle (local::constrain_update;
        // applied in pass B when there is one sweep); then the step length's numerator Δ·r
        if extra_sweeps {
            let (contacts, dinv, residual) =
                (&self.contacts, &self.inverse_diagonal, &self.residual);
            let no_obstacles = model.obstacles.is_empty();
            self.delta
                .par_chunks_mut(CHUNK)
                .zip(self.delta_dot_residual.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(c, (ds, drs))| {
                    for (k, (d, dr)) in ds.iter_mut().zip(drs).enumerate() {
                        let j = c * CHUNK + k;
                        if !no_obstacles {
                            *d = local::constrain_update(&contacts[j], &dinv[j].to_mat3(), *d);
                        }
                        *dr = d.dot(residual[j]);
                    }
                });
        }

        // pass C: step length (Eq. 30–32) and update
        let step_length = self.params.step_length && descent.is_none();
        let (numerator, delta, blocks) = (&self.delta_dot_residual, &self.delta, &self.blocks);
        let inertia = &self.inertia;
        self.iterate
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, ys)| {
                let mut moved: Real = 0.0;
                for (k, y) in ys.iter_mut().enumerate() {
                    let j = c * CHUNK + k;
                    if model.kinematic[j] {
                        continue; // Δ = 0
                    }
                    let d = delta[j];
                    let alpha = if step_length {
                        let product =
                            kernels::system_product_split(model, inertia, blocks, delta, h2, j);
                        step_length_from(numerator[j], d, product)
                    } else {
                        1.0
                    };
                    let step = d * alpha;
                    *y += step;
                    moved = max_or_nan(moved, step.length());
                }
                moved
            })
            .reduce(|| 0.0, max_or_nan)
    }

    /// The force residual ([`residual`]) of the step from `state` at the predictor `ỹ`
    /// (projected out of the obstacles): largest and mean relative value. For tests and
    /// diagnostics; the solver's state is that of a step begun and not advanced.
    pub fn predictor_force_residual(&mut self, model: &Model, state: &State) -> (Real, Real) {
        self.begin_step(model, state);
        self.measure_force_residual(model, state)
    }

    /// The force residual of the current iterate ([`residual`]): largest and mean relative value
    /// over the free vertices, with the obstacle reactions of the last projection and the
    /// self-contact barrier's push.
    fn measure_force_residual(&mut self, model: &Model, state: &State) -> (Real, Real) {
        let h2 = self.params.potential_step().powi(2);
        let n = self.iterate.len();
        self.pass_a(model);
        let y = &self.iterate;
        if self.final_residual.len() != n {
            self.final_residual = vec![Vec3::ZERO; n];
        }
        let (terms, blocks, predicted) = (&self.neighbor_terms, &self.blocks, &self.predicted);
        let inertia = &self.inertia;
        self.final_residual
            .par_iter_mut()
            .enumerate()
            .for_each(|(j, r)| {
                *r = if model.kinematic[j] {
                    Vec3::ZERO
                } else {
                    residual_and_block(model, inertia, terms, blocks, predicted, y, h2, j).0
                };
            });
        // newton-pcg's barriers (obstacles, self-contact, strain limit) and friction are forces of
        // its equations: no reaction is left free
        let barrier = self.params.method.has_obstacle_barrier();
        if let Some(contact) = self.self_contact.as_mut() {
            if barrier {
                let terms = &mut self.newton.contact;
                contact.newton_barrier(model, &self.iterate, terms);
                terms.add_forces(model, &mut self.final_residual);
                let friction = &mut self.newton.friction;
                friction.evaluate(&self.iterate, &state.positions, self.params.time_step);
                friction.add_forces(model, &mut self.final_residual);
            } else {
                contact.add_barrier_forces(model, &self.iterate, &mut self.final_residual);
            }
        }
        if barrier {
            if let Some(limit) = self.strain_barrier.as_mut() {
                limit.evaluate(&self.iterate);
                limit.add_forces(model, h2, &mut self.final_residual);
            }
            let (h, t1) = (self.params.time_step, state.time + self.params.time_step);
            projected_newton::add_obstacle_forces(
                &self.newton,
                model,
                state,
                t1,
                (h, h2),
                &self.iterate,
                &mut self.final_residual,
            );
        }
        let none = local::ObstacleContact::default();
        let contacts = &self.contacts;
        let partial: Vec<(Real, Real)> = self
            .final_residual
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, rs)| {
                rs.iter()
                    .enumerate()
                    .fold((0.0, 0.0), |(worst, sum), (k, r)| {
                        let j = c * CHUNK + k;
                        let c = if barrier { &none } else { &contacts[j] };
                        let rho = residual::relative_residual(model, c, *r, h2, j);
                        (max_or_nan(worst, rho), sum + rho)
                    })
            })
            .collect();
        let (worst, sum) = partial
            .iter()
            .fold((0.0, 0.0), |(w, s), &(pw, ps)| (max_or_nan(w, pw), s + ps));
        (worst, sum / free_count(model))
    }

    /// Pass A at the iterate: the terms the gathers read and the blocks `B_i`.
    fn pass_a(&mut self, model: &Model) {
        let y = &self.iterate;
        self.neighbor_terms
            .par_chunks_mut(CHUNK)
            .zip(self.blocks.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (terms, blocks))| {
                for (k, (t, b)) in terms.iter_mut().zip(blocks).enumerate() {
                    (*t, *b) = kernels::gather_terms(model, y, c * CHUNK + k);
                }
            });
    }

    /// Pass A with the Hessian data, then the diagonal of `M + h² H` at the iterate
    /// ([`assembly::HessianDiagonal`]): Wang & Yang's Jacobi preconditioner, evaluated at every
    /// iteration as theirs is.
    fn pass_a_wang_yang(&mut self, model: &Model, h2: Real) {
        let n = self.iterate.len();
        let w = &mut self.wang_yang;
        if w.diagonal.len() != n {
            w.hessian = vec![hessian::VertexHessian::default(); n];
            w.layout = assembly::HessianDiagonal::new(model);
            w.diagonal = vec![Vec3::ZERO; n];
        }
        let y = &self.iterate;
        self.neighbor_terms
            .par_chunks_mut(CHUNK)
            .zip(self.blocks.par_chunks_mut(CHUNK))
            .zip(w.hessian.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, ((terms, blocks), hessians))| {
                for (k, ((t, b), h)) in terms.iter_mut().zip(blocks).zip(hessians).enumerate() {
                    (*t, *b) = kernels::hessian_terms(model, y, c * CHUNK + k, h);
                }
            });
        w.layout.compute(
            model,
            &self.inertia,
            y,
            &w.hessian,
            &self.neighbor_terms,
            h2,
            &mut w.diagonal,
        );
    }

    /// `product = H delta` (kinematic rows zero).
    fn apply_system(&mut self, model: &Model, h2: Real) {
        let (blocks, delta, inertia) = (&self.blocks, &self.delta, &self.inertia);
        self.product
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, ps)| {
                for (k, p) in ps.iter_mut().enumerate() {
                    let j = c * CHUNK + k;
                    *p = if model.kinematic[j] {
                        Vec3::ZERO
                    } else {
                        kernels::system_product_split(model, inertia, blocks, delta, h2, j)
                    };
                }
            });
    }

    fn trace_potential(&mut self, model: &Model) {
        if self.potential_trace.is_some() {
            let g = self.potential(model);
            self.potential_trace.get_or_insert_with(Vec::new).push(g);
        }
    }

    fn divergence(&self, model: &Model, time: Real) -> Error {
        // the per-iteration buffers keep no energies: evaluate them at the failing iterate
        let terms = vertex_terms_at(model, &self.iterate);
        let bad = self
            .iterate
            .iter()
            .position(|p| !p.is_finite())
            .or_else(|| {
                terms
                    .iter()
                    .position(|t| !t.energy.is_finite() || !t.max_stretch.is_finite())
            })
            .unwrap_or_else(|| {
                // finite but blown up: the most stretched vertex
                (0..terms.len())
                    .max_by(|&a, &b| terms[a].max_stretch.total_cmp(&terms[b].max_stretch))
                    .unwrap_or(0)
            });
        let rest = model.rest_positions[bad];
        Error::Diverged(format!(
            "the simulation diverged in the step from t = {time:.6} s: vertex {bad} (rest position \
             {:.4}, {:.4}, {:.4}) reached {:?} with largest stretch {:.3e}; try a smaller \
             solver.time_step or a softer material",
            rest.x, rest.y, rest.z, self.iterate[bad], terms[bad].max_stretch
        ))
    }
}

/// BDF2's `x₋` for its first step, which has no last step: the start of a motion under the
/// external forces one h back, `x − h v + h² a_ext/2`.
fn first_step_history(model: &Model, g: Vec3, x: Vec3, v: Vec3, j: usize, h: Real) -> Vec3 {
    let accel = g + model.external_forces[j] / model.masses[j];
    x - v * h + accel * (0.5 * h * h)
}

/// The self-contact local step on `y`, then, when its descent moved a vertex, the static
/// obstacle projection at `t1` that records the contacts it ended on (for the residual; the
/// descent already kept every vertex out of the obstacles' clearance). Timed as local.
fn local_step_on(
    contact: &mut SelfContact,
    model: &Model,
    y: &mut [Vec3],
    contacts: &mut [local::ObstacleContact],
    t1: Real,
) {
    contact.local_step(model, y, t1);
    if contact.descent_moved {
        let clock = Instant::now();
        local::project_obstacles(model, y, contacts, t1);
        contact.timings.local += clock.elapsed().as_secs_f64();
    }
}

/// Pass B's `r_j = m_j (ỹ_j − y_j) − h² ∂E/∂y_j` and the block `D_j = m_j I + h² Σ_i (ω_ij B_i + ω_ji B_j)`
/// (Eq. 24–25, 43) from pass A's terms, with `m_j` the step's inertia weight ([`attachment`]).
#[inline]
#[allow(clippy::too_many_arguments)]
fn residual_and_block(
    model: &Model,
    inertia: &[Real],
    terms: &[NeighborTerms],
    blocks: &[Sym3],
    predicted: &[Vec3],
    y: &[Vec3],
    h2: Real,
    j: usize,
) -> (Vec3, Sym3) {
    let (gradient, diagonal) = kernels::gradient_and_diagonal_split(model, terms, blocks, y, j);
    let m = inertia[j];
    (
        (predicted[j] - y[j]) * m - gradient * h2,
        Sym3::from_scale(m) + diagonal * h2,
    )
}

/// `max_i |b_i − a_i|`, NaN-propagating.
fn max_change(a: &[Vec3], b: &[Vec3]) -> Real {
    a.par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| {
            a.iter()
                .zip(b)
                .fold(0.0, |m, (p, q)| max_or_nan(m, (*q - *p).length()))
        })
        .reduce(|| 0.0, max_or_nan)
}

/// The number of free (not kinematic) vertices, at least 1: the mean residual's divisor.
pub(crate) fn free_count(model: &Model) -> Real {
    model.kinematic.iter().filter(|k| !**k).count().max(1) as Real
}

/// `max` that propagates NaN (so a non-finite update is caught in the iteration it appears).
#[inline]
fn max_or_nan(a: Real, b: Real) -> Real {
    if a.is_nan() || b.is_nan() {
        Real::NAN
    } else {
        a.max(b)
    }
}

/// Eq. 32 with the local energy `‖r_i‖_{D⁻¹}` (module docs): `min(1, Δ·r / Δ·HΔ)`.
#[inline]
pub fn step_length_of(delta: Vec3, residual: Vec3, product: Vec3) -> Real {
    step_length_from(delta.dot(residual), delta, product)
}

/// [`step_length_of`] with its numerator `Δ·r` already computed.
#[inline]
fn step_length_from(numerator: Real, delta: Vec3, product: Vec3) -> Real {
    let denominator = delta.dot(product);
    if denominator > 1e-12 * numerator.abs() && denominator > 0.0 {
        (numerator / denominator).clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// Per-vertex elastic terms at positions `y` (energy `W_i`, largest stretch), in parallel.
pub fn vertex_terms_at(model: &Model, y: &[Vec3]) -> Vec<VertexTerms> {
    (0..model.vertex_count())
        .into_par_iter()
        .map(|i| kernels::vertex_terms(model, y, i))
        .collect()
}

/// Total elastic energy `E(y) = Σ_i W_i` [J] (summed in vertex order: thread-count independent).
pub fn elastic_energy(model: &Model, y: &[Vec3]) -> Real {
    vertex_terms_at(model, y).iter().map(|t| t.energy).sum()
}

/// Exact gradient `∂E/∂y` of [`elastic_energy`] (the negated internal force).
pub fn elastic_gradient(model: &Model, y: &[Vec3]) -> Vec<Vec3> {
    elastic_gradient_and_blocks(model, y)
        .into_iter()
        .map(|(g, _)| g)
        .collect()
}

/// [`elastic_gradient`] with each vertex's diagonal block `Σ_i (ω_ij B_i + ω_ji B_j)` (the Newton
/// reference's preconditioner).
pub(crate) fn elastic_gradient_and_blocks(model: &Model, y: &[Vec3]) -> Vec<(Vec3, Mat3)> {
    let terms = vertex_terms_at(model, y);
    (0..model.vertex_count())
        .into_par_iter()
        .map(|j| kernels::gradient_and_diagonal(model, &terms, y, j))
        .collect()
}

/// The incremental potential minimised by one implicit Euler step,
/// `G(y) = Σ ½ m_i ‖y_i − ỹ_i‖² + h² E(y)` over the free vertices' inertia [kg m²], with the
/// inertia weights `m_i` (the masses, or the solver's with its attachments folded in).
pub fn incremental_potential(
    model: &Model,
    masses: &[Real],
    predicted: &[Vec3],
    y: &[Vec3],
    h: Real,
) -> Real {
    let inertia: Real = (0..model.vertex_count())
        .filter(|&i| !model.kinematic[i])
        .map(|i| 0.5 * masses[i] * (y[i] - predicted[i]).length_squared())
        .sum();
    inertia + h * h * elastic_energy(model, y)
}
