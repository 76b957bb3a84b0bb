//! `solver.method = "newton-pcg"`: projected Newton on the incremental potential
//! `G(y) = Σ ½ m_i ‖y_i − ỹ_i‖² + h² E(y)`, one Newton step per iteration.
//!
//! - Direction: preconditioned conjugate gradients on `(M + h² H) p = r`, `r = −∇G`, with `H`
//!   the Gauss–Newton Hessian of [`super::hessian`] (PSD, so CG needs no truncation), applied
//!   matrix-free by two gathers per CG iteration; the preconditioner (`solver.preconditioner`)
//!   is the paper's 3×3 blocks `D_i = m_i I + h² Σ_j A_ij` (Eq. 43), inverted, or one V-cycle
//!   of [`super::multigrid`] on the system assembled by [`super::assembly`] once per step
//!   (`"auto"`: the blocks until a solve has run 10 iterations). Once assembled, that matrix is
//!   also CG's product for the rest of the step: the elastic Hessian stays the one of the
//!   iterate where it was assembled (lagged within a step, like a chord method), while the
//!   obstacle blocks, self-contact and friction are the iterate's; the step is still judged
//!   by the exact force residual. Each product costs a sixth of the matrix-free one, and
//!   cloth-over-ball's Newton iterations per step stayed 3.34 → 3.36 (lagging it across steps
//!   instead raised them to 4.1). Where an iteration cuts the residual by less than 4×
//!   ([`STALE`]), the lagged matrix has gone stale (an impact, a fold) and the system is
//!   assembled again at that iterate. Under `"cholesky"` the factor is kept across steps
//!   (until a CG runs more than [`REFACTOR_CG`] iterations, and refreshed at each output
//!   frame's first step), so a step whose factor is not due assembles nothing: its CG is
//!   preconditioned by the held factor and its product is the matrix-free one, the iterate's
//!   exact Hessian (the default skirt: 357–425 → 262–267 ms per frame; cloth-over-ball 5.00
//!   → 4.67 Newton iterations per step, 162 → 104 assemblies in 120 steps). With
//!   `solver.multigrid_hold` > 0 the multigrid hierarchy is held the same way, until a CG
//!   preconditioned by it runs more than that many iterations (a falling cloth's steps keep
//!   their CG iterations with an earlier step's hierarchy, and skip the assembly). Forcing term
//!   (Eisenstat–Walker): `‖r − (M + h² H) p‖ ≤ min(½, √(‖r‖/‖r₀‖)) ‖r‖` with `r₀` the step's first residual.
//! - Obstacles: in the potential, as the log barrier of [`super::obstacle_barrier`] (energy,
//!   gradient and a PSD 3×3 Hessian block per vertex, the block also in the preconditioner);
//!   the iterate is not projected, and the obstacle contacts that friction and the residual's
//!   reaction read are the vertices whose barrier acts.
//! - Step: Armijo backtracking on `G`, from a step that keeps every vertex's barrier gap above
//!   a tenth of its value (`obstacle_barrier::bound_step`): each vertex's move
//!   shortened to its own bound, unless that loses more than half the descent `−∇G·x`, then
//!   the whole step shortened to the smallest bound (one vertex pressed against an obstacle
//!   held the whole cloth-pile to t = 0.04–0.3 per iteration: 4 → 1 steps at the cap in
//!   frame 8); the trial's pass A (SVD, stresses, energy, Hessian data, barrier) is what the
//!   next iteration needs, so an accepted full step costs no extra pass.
//! - Stops (in `Solver::step`) when the force residual of [`super::residual`] is below
//!   `solver.force_tolerance`; this iteration measures it first and returns without moving.

use super::assembly::Assembly;
use super::cholesky::SparseCholesky;
use super::hessian::{product_gather, product_terms, ProductTerms};
use super::kernels::{self, NeighborTerms, VertexHessian};
use super::local::ObstacleContact;
use super::method::{dot, Preconditioner};
use super::multigrid::{Graph, Multigrid};
use super::obstacle_barrier::{self, Lag, ObstacleTerm};
use super::residual::relative_residual;
use super::self_contact::{ContactBarrier, PairFriction};
use super::{free_count, max_change, max_or_nan, residual_and_block, Solver, CHUNK};
use crate::math::{Real, Sym3, Vec3};
use crate::model::{Model, State};
use rayon::prelude::*;
use std::time::Instant;

/// Most CG iterations per Newton step.
const MAX_CG: usize = 200;
/// `solver.preconditioner = "auto"`: block-Jacobi CG iterations after which the step switches
/// to multigrid (where the two cost the same on the built-in scenes: 10–15 block-Jacobi
/// iterations per Newton iteration).
const AUTO_SWITCH: usize = 10;
/// CG's relative residual target `‖r − A x‖ ≤ η ‖r‖` far from the tolerance (with the exact
/// Hessian the Newton iteration converges fast enough that a tight solve pays: 0.03 took the
/// fewest CG iterations per step on cloth-over-ball among 0.003–0.03, Eisenstat–Walker's
/// choice 2 and `min(0.5, ‖r‖/‖r₀‖)` or its square root); near it, η = 0.3 × tolerance/residual
/// (no tighter than the last iteration needs: 25 % fewer CG iterations on the dress).
const FORCING: Real = 0.03;
/// An iteration whose force residual is above this fraction of the last one's assembles the
/// step's system again (`solver.preconditioner = "multigrid"` or `"auto"`: module docs).
const STALE: Real = 0.25;
/// `solver.preconditioner = "cholesky"`: CG iterations beyond which the kept factor is
/// factorized again at the next set-up.
const REFACTOR_CG: usize = 4;
/// Most halvings of the Newton step.
const MAX_BACKTRACKS: usize = 20;
/// Armijo's sufficient-decrease constant.
const ARMIJO: Real = 1e-4;

/// Buffers of the projected Newton method (allocated on its first use).
#[derive(Default)]
pub struct NewtonScratch {
    /// Pass A at `terms_at`: Hessian data, per-vertex energy `W_i` and the obstacle barrier.
    hessian: Vec<VertexHessian>,
    energy: Vec<Real>,
    obstacle: Vec<ObstacleTerm>,
    /// The friction of the step (`obstacle_barrier::Lag`), and whether it is still to be
    /// taken from the barrier at the step's start.
    lags: Vec<Lag>,
    lag_pending: bool,
    /// The positions the current pass A was evaluated at.
    terms_at: Vec<Vec3>,
    /// Pass B's force residual at `terms_at` (largest, mean), once it has run there: the step's
    /// final residual when the iterate ends there (`Solver::step` skips its own measurement).
    pub(super) residual_at_terms: Option<(Real, Real)>,
    /// The trial point's pass A.
    trial: Vec<Vec3>,
    trial_terms: Vec<NeighborTerms>,
    trial_blocks: Vec<Sym3>,
    trial_hessian: Vec<VertexHessian>,
    trial_energy: Vec<Real>,
    trial_obstacle: Vec<ObstacleTerm>,
    /// Each vertex's step bound against the obstacles (`obstacle_barrier::bound_step`).
    bounds: Vec<Real>,
    /// `r = −∇G`, the preconditioner `D⁻¹`, and the CG vectors.
    gradient: Vec<Vec3>,
    preconditioner: Vec<Sym3>,
    x: Vec<Vec3>,
    cg_residual: Vec<Vec3>,
    z: Vec<Vec3>,
    p: Vec<Vec3>,
    hp: Vec<Vec3>,
    product: Vec<ProductTerms>,
    /// Whether this step's twist modes are clamped (ℍ⁺ projected: [`VertexHessian::project`]),
    /// since CG met a system that is not positive definite.
    projected: bool,
    /// Self-contact's barrier at the iterate (`self_contact::ContactBarrier`), and its forces
    /// (`−∇`) and diagonal Hessian blocks per vertex.
    pub(super) contact: ContactBarrier,
    /// Friction between membranes, lagged at the step's start.
    pub(super) friction: PairFriction,
    contact_force: Vec<Vec3>,
    contact_block: Vec<Sym3>,
    /// `solver.preconditioner = "multigrid"` or `"auto"`: the assembled `M + h² H` (also CG's
    /// product from the iteration that assembles it on) and its hierarchy (built on first use).
    assembly: Option<Assembly>,
    multigrid: Option<Multigrid>,
    /// `solver.preconditioner = "cholesky"`: the factor of the assembled system (built on
    /// first use; `None` inside where faer refused the pattern, then multigrid stands in).
    cholesky: Option<Option<SparseCholesky>>,
    /// What preconditions CG once the step's system is assembled (`set_up_assembled`).
    assembled_by: AssembledPreconditioner,
    /// Whether the next set-up factorizes again: the factor is kept across set-ups and steps
    /// until a CG preconditioned by it runs more than [`REFACTOR_CG`] iterations; a held
    /// multigrid hierarchy likewise until one runs more than `solver.multigrid_hold`. A step
    /// that holds it then sets up at its next iteration, one that set up at its next step.
    factor_due: bool,
    /// Whether a multigrid hierarchy set up in an earlier step is held (`solver.multigrid_hold`
    /// > 0 under `"multigrid"`; set at each iteration from the parameters).
    hold_multigrid: bool,
    /// Whether `assembly` and `multigrid` hold this step's system (set up in this step): then
    /// CG is preconditioned by the cycle and its product is the assembled matrix (module docs);
    /// else the product is matrix-free.
    system_assembled: bool,
    /// The force residual of the step's last iteration.
    last_residual: Option<Real>,
    /// Assemblies of the step's system so far, and the iterations (pass B) since the last.
    assemblies: usize,
    matrix_age: usize,
    /// This step's time in the Newton phases (`StepTimings`' parts of the global step).
    pub(super) phases: NewtonPhases,
}

/// The preconditioner of an assembled system: what `set_up_assembled` set up on it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum AssembledPreconditioner {
    /// The 3×3 blocks (a factorization that met a non-positive pivot).
    #[default]
    Blocks,
    Multigrid,
    Cholesky,
}

/// Seconds of one step in `newton-pcg`'s phases (module docs; `super::StepTimings`).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct NewtonPhases {
    pub assembly: Real,
    pub linear_solve: Real,
    pub preconditioner: Real,
    pub elastic: Real,
}

impl NewtonScratch {
    fn ensure(&mut self, n: usize) {
        if self.gradient.len() == n {
            return;
        }
        *self = NewtonScratch {
            hessian: vec![VertexHessian::default(); n],
            energy: vec![0.0; n],
            obstacle: vec![ObstacleTerm::default(); n],
            lags: vec![Lag::default(); n],
            // a fresh scratch is made at the first iteration of a step, after `begin_step`
            lag_pending: true,
            terms_at: Vec::new(),
            residual_at_terms: None,
            trial: vec![Vec3::ZERO; n],
            trial_terms: vec![NeighborTerms::default(); n],
            trial_blocks: vec![Sym3::ZERO; n],
            trial_hessian: vec![VertexHessian::default(); n],
            trial_energy: vec![0.0; n],
            trial_obstacle: vec![ObstacleTerm::default(); n],
            bounds: vec![1.0; n],
            gradient: vec![Vec3::ZERO; n],
            preconditioner: vec![Sym3::ZERO; n],
            x: vec![Vec3::ZERO; n],
            cg_residual: vec![Vec3::ZERO; n],
            z: vec![Vec3::ZERO; n],
            p: vec![Vec3::ZERO; n],
            hp: vec![Vec3::ZERO; n],
            product: vec![ProductTerms::default(); n],
            projected: false,
            contact: ContactBarrier::default(),
            friction: PairFriction::default(),
            contact_force: vec![Vec3::ZERO; n],
            contact_block: vec![Sym3::ZERO; n],
            assembly: None,
            multigrid: None,
            cholesky: None,
            assembled_by: AssembledPreconditioner::default(),
            factor_due: true,
            hold_multigrid: false,
            system_assembled: false,
            last_residual: None,
            assemblies: 0,
            matrix_age: 0,
            phases: NewtonPhases::default(),
        };
    }

    /// A new step: friction to lag, nothing assembled or projected yet; with `refresh`, the
    /// Cholesky factor kept from earlier steps is factorized afresh at the first set-up.
    pub fn begin_step(&mut self, refresh: bool) {
        self.factor_due |= refresh;
        self.projected = false;
        self.system_assembled = false;
        self.last_residual = None;
        self.assemblies = 0;
        self.matrix_age = 0;
        self.phases = NewtonPhases::default();
        self.lag_pending = true;
        self.terms_at.clear();
        self.residual_at_terms = None;
    }

    /// Whether a preconditioner is held from an earlier set-up — a Cholesky factor, or a
    /// multigrid hierarchy where [`Self::hold_multigrid`]; while the step's system is not
    /// assembled, CG is then preconditioned by it with the matrix-free product (module docs).
    fn factor_valid(&self) -> bool {
        match self.assembled_by {
            AssembledPreconditioner::Cholesky => self
                .cholesky
                .as_ref()
                .and_then(Option::as_ref)
                .is_some_and(|c| c.valid),
            AssembledPreconditioner::Multigrid => self.hold_multigrid && self.multigrid.is_some(),
            AssembledPreconditioner::Blocks => false,
        }
    }

    /// Pass B's force residual (largest, mean) if the last pass B ran at `y`.
    pub(super) fn residual_at(&self, y: &[Vec3]) -> Option<(Real, Real)> {
        self.residual_at_terms
            .filter(|_| self.terms_at.as_slice() == y)
    }
}

/// Pass A of the Newton method at `y` into the given buffers.
fn newton_pass_a(
    model: &Model,
    y: &[Vec3],
    terms: &mut [NeighborTerms],
    blocks: &mut [Sym3],
    hessian: &mut [VertexHessian],
    energy: &mut [Real],
) {
    terms
        .par_chunks_mut(CHUNK)
        .zip(blocks.par_chunks_mut(CHUNK))
        .zip(hessian.par_chunks_mut(CHUNK))
        .zip(energy.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(c, (((ts, bs), hs), es))| {
            for (k, (((t, b), h), e)) in ts.iter_mut().zip(bs).zip(hs).zip(es).enumerate() {
                (*t, *b, *e) = kernels::newton_terms(model, y, c * CHUNK + k, h);
            }
        });
}

/// `G(y₁) − G(y₀)` of `G(y) = Σ ½ m ‖y − ỹ‖² + h² Σ (W_i + E_i)` (per-vertex energies and
/// obstacle barriers; the self-contact terms are the caller's), summed per vertex — the inertia
/// as `½ m (y₁ − y₀)·(y₁ + y₀ − 2ỹ)` — and the sum of the per-vertex terms' magnitudes (the
/// scale of its rounding); per fixed chunk, then in chunk order (the same bits on any thread
/// count).
fn potential_change(
    model: &Model,
    (inertia, predicted, h2): (&[Real], &[Vec3], Real),
    (y0, e0, o0): (&[Vec3], &[Real], &[ObstacleTerm]),
    (y1, e1, o1): (&[Vec3], &[Real], &[ObstacleTerm]),
) -> (Real, Real) {
    let partial: Vec<(Real, Real)> = (0..y0.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let (mut sum, mut size) = (0.0, 0.0);
            for i in c * CHUNK..((c + 1) * CHUNK).min(y0.len()) {
                let inertial = if model.kinematic[i] {
                    0.0
                } else {
                    0.5 * inertia[i] * (y1[i] - y0[i]).dot(y1[i] + y0[i] - predicted[i] * 2.0)
                };
                let elastic = h2 * (e1[i] - e0[i]);
                let obstacle = h2 * (o1[i].energy - o0[i].energy);
                sum += inertial + elastic + obstacle;
                size += inertial.abs()
                    + h2 * (e1[i].abs() + e0[i].abs())
                    + h2 * (o1[i].energy.abs() + o0[i].energy.abs());
            }
            (sum, size)
        })
        .collect();
    partial
        .iter()
        .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d))
}

impl Solver {
    /// One projected Newton iteration (module docs); returns `max_i |Δy_i|`, 0 when the
    /// iterate already meets the force tolerance or no step decreased `G`.
    pub(crate) fn newton_pcg_iteration(&mut self, model: &Model, state: &State, t1: Real) -> Real {
        let n = self.iterate.len();
        let h2 = self.params.potential_step().powi(2);
        let mut s = std::mem::take(&mut self.newton);
        s.ensure(n);
        let moved = self.newton_pcg_with(&mut s, model, state, t1, h2);
        self.newton = s;
        moved
    }

    fn newton_pcg_with(
        &mut self,
        s: &mut NewtonScratch,
        model: &Model,
        state: &State,
        t1: Real,
        h2: Real,
    ) -> Real {
        let frames = obstacle_barrier::frames(model, state.time, t1);
        let h = self.params.time_step;
        // friction lagged once per step, from the barrier's normal forces at its start (a
        // function of the state, so a resumed run needs nothing more)
        if s.lag_pending {
            s.lag_pending = false;
            let start = &state.positions;
            s.lags.fill(Lag::default());
            obstacle_barrier::terms(model, &frames, start, &s.lags, h, &mut s.trial_obstacle);
            s.lags
                .par_iter_mut()
                .zip(s.trial_obstacle.par_iter())
                .enumerate()
                .for_each(|(j, (l, o))| *l = obstacle_barrier::lag(&frames, o, start[j]));
            // strain limit: the start's triangles inside their bounds (pulled back towards
            // the step's start, as the guarantee does), so that the line search keeps them
            // there; the extrapolated start of a cloth held at its limit overshoots it
            if let Some(limiter) = self.strain_limiter.as_ref() {
                limiter.limit(start, &mut self.iterate, &model.kinematic);
            }
            // self-contact: friction lagged at the step's start, and the Newton start swept
            // from it (certified)
            if let Some(contact) = self.self_contact.as_mut() {
                contact.newton_barrier(model, start, &mut s.contact);
                s.friction.lag(model, &s.contact);
                contact.newton_start(model, &mut self.iterate);
            }
        }
        // pass A at the iterate, unless the accepted trial of the last iteration is it
        if s.terms_at.as_slice() != self.iterate.as_slice() {
            obstacle_barrier::terms(model, &frames, &self.iterate, &s.lags, h, &mut s.obstacle);
            let clock = Instant::now();
            newton_pass_a(
                model,
                &self.iterate,
                &mut self.neighbor_terms,
                &mut self.blocks,
                &mut s.hessian,
                &mut s.energy,
            );
            s.phases.elastic += clock.elapsed().as_secs_f64();
            if s.projected {
                project(&mut s.hessian);
            }
            s.terms_at.clone_from(&self.iterate);
            s.residual_at_terms = None;
            record_contacts(&mut self.contacts, &s.obstacle);
        }
        // self-contact's barrier and friction at the iterate (zero without self-contact)
        let mut friction_energy = 0.0;
        if self.self_contact.is_some() || self.strain_barrier.is_some() {
            s.contact_force.fill(Vec3::ZERO);
            s.contact_block.fill(Sym3::ZERO);
        }
        if let Some(contact) = self.self_contact.as_mut() {
            contact.newton_barrier(model, &self.iterate, &mut s.contact);
            s.contact.add_forces(model, &mut s.contact_force);
            s.contact.add_blocks(model, &mut s.contact_block);
            friction_energy = s.friction.evaluate(&self.iterate, &state.positions, h);
            s.friction.add_forces(model, &mut s.contact_force);
            s.friction.add_blocks(model, &mut s.contact_block);
        }
        // the strain limit's barrier on the triangles (strain_barrier), in the same buffers
        let mut strain_energy = 0.0;
        if let Some(limit) = self.strain_barrier.as_mut() {
            limit.evaluate(&self.iterate);
            limit.add_forces(model, h2, &mut s.contact_force);
            limit.add_blocks(model, h2, &mut s.contact_block);
            strain_energy = h2 * limit.energy;
        }
        // pass B: r = −∇G, the preconditioner and the force residual (the barriers' push
        // included, so no reaction is left free)
        let (y, predicted, inertia) = (&self.iterate, &self.predicted, &self.inertia);
        let (contact_force, contact_block) = (&s.contact_force, &s.contact_block);
        let (terms, blocks, obstacle) = (&self.neighbor_terms, &self.blocks, &s.obstacle);
        let free = Default::default();
        // (largest, sum) per fixed chunk, summed in chunk order: the same bits on any thread count
        let partial: Vec<(Real, Real)> = s
            .gradient
            .par_chunks_mut(CHUNK)
            .zip(s.preconditioner.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (gs, ps))| {
                let (mut worst, mut sum): (Real, Real) = (0.0, 0.0);
                for (k, (g, p)) in gs.iter_mut().zip(ps).enumerate() {
                    let j = c * CHUNK + k;
                    if model.kinematic[j] {
                        (*g, *p) = (Vec3::ZERO, Sym3::ZERO);
                        continue;
                    }
                    let (r, block) =
                        residual_and_block(model, inertia, terms, blocks, predicted, y, h2, j);
                    let o = &obstacle[j];
                    *g = r - o.gradient * h2 + contact_force[j];
                    let rho = relative_residual(model, &free, *g, h2, j);
                    (worst, sum) = (max_or_nan(worst, rho), sum + rho);
                    *p = (block + o.hessian * h2 + contact_block[j]).inverse();
                }
                (worst, sum)
            })
            .collect();
        let (worst, sum) = partial
            .iter()
            .fold((0.0, 0.0), |(w, t), (pw, ps)| (max_or_nan(w, *pw), t + ps));
        s.residual_at_terms = Some((worst, sum / free_count(model)));
        self.iteration_force_residual = worst;
        if !worst.is_finite() {
            return Real::NAN;
        }
        if worst <= self.params.force_tolerance {
            return 0.0;
        }
        // the step's assembled (lagged) system gone stale: an iteration that cut the residual
        // by less than 1/STALE (a Newton step to the forcing term cuts it ~30×) assembles again
        // here (a landing's or a fold's steps: 0.8 → 0.1 % of the cloth-pile's steps at the
        // cap over 120 frames, 3.0 → 0 % of the dress's over 20)
        // (only a matrix assembled before the last step's start is blamed: a fresh one's slow
        // step is the nonlinearity's, and assembling at every iterate then took 40 iterations
        // where keeping it took 8, a squashed cloth at h = 1/30 s)
        // (age 1: the last step started where the matrix was assembled)
        s.matrix_age += 1;
        let stale = s.matrix_age >= 2;
        if s.system_assembled && stale && s.last_residual.is_some_and(|l| worst > STALE * l) {
            self.set_up_assembled(s, model, h2);
        }
        s.last_residual = Some(worst);

        // PCG on (M + h² H) x = r
        // multigrid: the system assembled and the hierarchy set up once per step (at its first
        // iteration, or under "auto" where block Jacobi's CG runs long) and kept for the step's
        // later iterations, as their preconditioner and their CG's product (module docs);
        // cholesky: the same where the factor is due, else the factor kept from an earlier
        // step with the matrix-free product, nothing assembled
        let preconditioner = self.params.preconditioner;
        s.hold_multigrid =
            preconditioner == Preconditioner::Multigrid && self.params.multigrid_hold > 0;
        if matches!(
            preconditioner,
            Preconditioner::Multigrid | Preconditioner::Cholesky
        ) && !s.system_assembled
        {
            // (a held factor or hierarchy: nothing to set up)
            if s.factor_due || !s.factor_valid() {
                self.set_up_assembled(s, model, h2);
            }
        }
        // CG to the forcing term, no tighter than the tolerance needs (near it, a third of the
        // way there), in the force residual's own measure — the largest per-vertex residual
        // relative to its weight — since a 2-norm target let CG stop with the worst vertex
        // unresolved and Newton stall on it (three layers on the ball at ci); a system that is
        // not positive definite (the twist modes' negative stiffness outweighing the mass) is
        // solved again with ℍ projected, for the rest of the step
        let eta = (0.3 * self.params.force_tolerance / worst).clamp(FORCING, 0.5);
        let (clock, assembly_before) = (Instant::now(), s.phases.assembly);
        // the exact contact Hessian first where it is on; a CG that meets a non-positive
        // curvature with it solves again with the Gauss–Newton one (this iteration only)
        s.contact.exact_product = s.contact.has_exact();
        while !self.conjugate_gradient(s, model, h2, eta * worst)
            && (s.contact.exact_product || !s.projected)
        {
            if s.contact.exact_product {
                s.contact.exact_product = false;
                continue;
            }
            s.projected = true;
            project(&mut s.hessian);
            if s.system_assembled {
                self.set_up_assembled(s, model, h2);
            }
        }
        // (a set-up inside counts as assembly, not twice)
        s.phases.linear_solve +=
            clock.elapsed().as_secs_f64() - (s.phases.assembly - assembly_before);
        if s.x.iter().all(|d| *d == Vec3::ZERO) {
            s.x.copy_from_slice(&s.z); // no CG step taken: the preconditioned residual
        }
        // Armijo backtracking from the largest step that keeps the barrier gaps, on the change
        // of G summed per vertex (G itself cancels to ~1e-11 near rest, more than a converging
        // step changes it)
        let (predicted, inertia) = (&self.predicted, &self.inertia);
        let g0_contact = s.contact.energy + friction_energy + strain_energy;
        let slope = dot(&s.gradient, &s.x); // −∇G·x > 0
        if slope.is_nan() || slope <= 0.0 {
            return 0.0;
        }
        let (mut t, slope) = obstacle_barrier::bound_step(
            model,
            &frames,
            (&self.iterate, &s.gradient, slope),
            &mut s.x,
            &mut s.bounds,
        );
        for _ in 0..MAX_BACKTRACKS {
            s.trial
                .par_iter_mut()
                .zip(self.iterate.par_iter().zip(s.x.par_iter()))
                .for_each(|(q, (y, d))| *q = *y + *d * t);
            // strain limit: only a trial that keeps the triangles inside their bounds
            let strain_energy = match self.strain_barrier.as_ref() {
                None => 0.0,
                Some(limit) => match limit.trial_energy(&s.trial) {
                    Some(energy) => h2 * energy,
                    None => {
                        t *= 0.5;
                        continue;
                    }
                },
            };
            // self-contact: only a trial the CCD clears, with its barrier energy
            let contact_energy = match self.self_contact.as_mut() {
                None => 0.0,
                Some(contact) => match contact.newton_trial(model, &s.trial) {
                    Some(energy) => energy,
                    None => {
                        t *= 0.5;
                        continue;
                    }
                },
            };
            obstacle_barrier::terms(model, &frames, &s.trial, &s.lags, h, &mut s.trial_obstacle);
            let clock = Instant::now();
            newton_pass_a(
                model,
                &s.trial,
                &mut s.trial_terms,
                &mut s.trial_blocks,
                &mut s.trial_hessian,
                &mut s.trial_energy,
            );
            s.phases.elastic += clock.elapsed().as_secs_f64();
            let (change, size) = potential_change(
                model,
                (inertia, predicted, h2),
                (&self.iterate, &s.energy, &s.obstacle),
                (&s.trial, &s.trial_energy, &s.trial_obstacle),
            );
            let contact =
                contact_energy + s.friction.energy(&s.trial, &state.positions, h) + strain_energy;
            let change = change + (contact - g0_contact);
            // below the rounding of the summed change the energy cannot judge the step: it is
            // taken where it does not raise G beyond that rounding
            let rounding = 1e-12 * (size + contact.abs() + g0_contact.abs());
            let blind = ARMIJO * t * slope <= rounding;
            if change <= -ARMIJO * t * slope || (blind && change <= rounding) {
                if let Some(contact) = self.self_contact.as_mut() {
                    contact.newton_accept(&s.trial);
                }
                let moved = max_change(&self.iterate, &s.trial);
                self.iterate.copy_from_slice(&s.trial);
                std::mem::swap(&mut s.obstacle, &mut s.trial_obstacle);
                record_contacts(&mut self.contacts, &s.obstacle);
                std::mem::swap(&mut self.neighbor_terms, &mut s.trial_terms);
                std::mem::swap(&mut self.blocks, &mut s.trial_blocks);
                std::mem::swap(&mut s.hessian, &mut s.trial_hessian);
                if s.projected {
                    project(&mut s.hessian);
                }
                std::mem::swap(&mut s.energy, &mut s.trial_energy);
                s.terms_at.copy_from_slice(&self.iterate);
                s.residual_at_terms = None;
                return moved;
            }
            t *= 0.5;
        }
        0.0
    }

    /// Preconditioned CG on `(M + h² H) x = r` from `x = 0` until the largest relative residual of
    /// `r − A x` is within `target`;
    /// false where it met a direction of non-positive curvature or a preconditioner that is
    /// not positive (`x` then holds the iterate reached, a descent direction).
    fn conjugate_gradient(
        &mut self,
        s: &mut NewtonScratch,
        model: &Model,
        h2: Real,
        target: Real,
    ) -> bool {
        let preconditioner = self.params.preconditioner;
        s.x.fill(Vec3::ZERO);
        s.cg_residual.copy_from_slice(&s.gradient);
        apply_preconditioner(s);
        s.p.copy_from_slice(&s.z);
        let mut rz = dot(&s.cg_residual, &s.z);
        for k in 0..MAX_CG {
            if preconditioner == Preconditioner::Auto && k == AUTO_SWITCH && !s.system_assembled {
                // block Jacobi runs long: multigrid for the rest of the step, CG restarted
                // from its iterate with the new preconditioner
                self.set_up_assembled(s, model, h2);
                apply_preconditioner(s);
                s.p.copy_from_slice(&s.z);
                rz = dot(&s.cg_residual, &s.z);
            }
            if rz.is_nan() || rz <= 0.0 {
                return false;
            }
            self.linear_iterations += 1;
            self.apply_newton_system(s, model, h2);
            let curvature = dot(&s.p, &s.hp);
            if curvature.is_nan() || curvature <= 0.0 {
                return false;
            }
            let a = rz / curvature;
            let NewtonScratch {
                x,
                cg_residual,
                p,
                hp,
                ..
            } = s;
            x.par_iter_mut()
                .zip(cg_residual.par_iter_mut())
                .zip(p.par_iter().zip(hp.par_iter()))
                .for_each(|((x, r), (p, hp))| {
                    *x += *p * a;
                    *r -= *hp * a;
                });
            if largest_relative(model, &s.cg_residual, h2) <= target {
                let hold = match s.assembled_by {
                    AssembledPreconditioner::Multigrid => self.params.multigrid_hold,
                    _ => REFACTOR_CG,
                };
                if k + 1 > hold {
                    s.factor_due = true;
                }
                return true;
            }
            apply_preconditioner(s);
            let rz_next = dot(&s.cg_residual, &s.z);
            let beta = rz_next / rz;
            rz = rz_next;
            s.p.par_iter_mut()
                .zip(s.z.par_iter())
                .for_each(|(p, z)| *p = *z + *p * beta);
        }
        s.factor_due = true;
        true
    }

    /// Assembles `M + h² H` at the iterate and sets up the preconditioner on it — the multigrid
    /// cycle, or the sparse Cholesky factor under `"cholesky"` — with the iterate's diagonal
    /// blocks of the obstacles and self-contact (which the product takes afresh at every
    /// iterate), for the rest of the step.
    fn set_up_assembled(&self, s: &mut NewtonScratch, model: &Model, h2: Real) {
        let clock = Instant::now();
        let (inertia, y, neighbors) = (&self.inertia, &self.iterate, &self.neighbor_terms);
        let assembly = s.assembly.get_or_insert_with(|| Assembly::new(model));
        assembly.assemble(model, inertia, y, &s.hessian, neighbors, h2);
        let (obstacle, contact) = (&s.obstacle, &s.contact_block);
        let extra = |j: usize| {
            if model.kinematic[j] {
                contact[j]
            } else {
                contact[j] + obstacle[j].hessian * h2
            }
        };
        let cholesky = (self.params.preconditioner == Preconditioner::Cholesky)
            .then(|| {
                s.cholesky
                    .get_or_insert_with(|| SparseCholesky::new(&assembly.matrix))
                    .as_mut()
            })
            .flatten();
        s.assembled_by = match cholesky {
            // a factorization that meets a non-positive pivot leaves the step to the blocks
            Some(c) => {
                if s.factor_due || !c.valid {
                    c.factorize(&assembly.matrix, extra);
                }
                match c.valid {
                    true => AssembledPreconditioner::Cholesky,
                    false => AssembledPreconditioner::Blocks,
                }
            }
            None => {
                let multigrid = s.multigrid.get_or_insert_with(|| {
                    Multigrid::new(&assembly.matrix, &Graph::of_bonds(model), &model.kinematic)
                });
                multigrid.setup(&assembly.matrix, extra);
                AssembledPreconditioner::Multigrid
            }
        };
        s.factor_due = false;
        s.system_assembled = true;
        s.assemblies += 1;
        s.matrix_age = 0;
        s.phases.assembly += clock.elapsed().as_secs_f64();
    }

    /// `hp = (M + h² (H + H_obstacles)) p` (kinematic rows zero); where the step's system is
    /// assembled, `H` is the elastic Hessian where it was assembled (module docs), the
    /// obstacle blocks are the iterate's.
    fn apply_newton_system(&self, s: &mut NewtonScratch, model: &Model, h2: Real) {
        if let Some(assembly) = s.assembly.as_ref().filter(|_| s.system_assembled) {
            let (obstacle, p) = (&s.obstacle, &s.p);
            s.hp.par_iter_mut()
                .enumerate()
                .with_min_len(64)
                .for_each(|(j, hp)| {
                    *hp = assembly.matrix.row_product(p, j);
                    if !model.kinematic[j] {
                        *hp += obstacle[j].hessian * p[j] * h2;
                    }
                });
            self.add_pair_products(s, model, h2);
            return;
        }
        let y = &self.iterate;
        let (hessian, terms, p) = (&s.hessian, &self.neighbor_terms, &s.p);
        s.product
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, out)| {
                for (k, t) in out.iter_mut().enumerate() {
                    *t = product_terms(model, y, hessian, terms, p, c * CHUNK + k);
                }
            });
        let (product, obstacle, inertia) = (&s.product, &s.obstacle, &self.inertia);
        s.hp.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
            for (k, hp) in out.iter_mut().enumerate() {
                let j = c * CHUNK + k;
                if model.kinematic[j] {
                    *hp = Vec3::ZERO;
                    continue;
                }
                *hp = p[j] * inertia[j]
                    + (product_gather(model, y, terms, product, p, j) + obstacle[j].hessian * p[j])
                        * h2;
            }
        });
        self.add_pair_products(s, model, h2);
    }

    /// Adds the products of the terms over pairs and triangles (self-contact's barrier and
    /// friction, the strain limit's barrier) to `hp`, on either product path.
    fn add_pair_products(&self, s: &mut NewtonScratch, model: &Model, h2: Real) {
        s.contact.add_product(model, &s.p, &mut s.hp);
        s.friction.add_product(model, &s.p, &mut s.hp);
        if let Some(limit) = self.strain_barrier.as_ref() {
            limit.add_product(model, h2, &s.p, &mut s.hp);
        }
    }
}

/// The obstacle contacts of an iterate: where a barrier acts.
fn record_contacts(contacts: &mut [ObstacleContact], obstacle: &[ObstacleTerm]) {
    contacts
        .par_iter_mut()
        .zip(obstacle.par_iter())
        .for_each(|(c, o)| *c = o.contact);
}

/// Adds the obstacles' barrier and lagged friction at `y` to the step residuals `r` (`−ĥ²`
/// times their gradient), as the last iteration saw them (its terms where `y` is its iterate).
pub(super) fn add_obstacle_forces(
    s: &NewtonScratch,
    model: &Model,
    state: &State,
    t1: Real,
    (h, h2): (Real, Real),
    y: &[Vec3],
    r: &mut [Vec3],
) {
    let frames = obstacle_barrier::frames(model, state.time, t1);
    if frames.is_empty() {
        return;
    }
    let (none, current) = (Lag::default(), s.terms_at.as_slice() == y);
    r.par_iter_mut().enumerate().for_each(|(j, r)| {
        let gradient = if current {
            s.obstacle[j].gradient
        } else {
            let lag = s.lags.get(j).unwrap_or(&none);
            obstacle_barrier::vertex_term(model, &frames, y[j], j, lag, h).gradient
        };
        *r -= gradient * h2;
    });
}

/// ℍ⁺ projected to PSD at every vertex ([`VertexHessian::project`]).
fn project(hessian: &mut [VertexHessian]) {
    hessian.par_iter_mut().for_each(VertexHessian::project);
}

/// The largest per-vertex residual relative to the vertex's weight (the force residual's
/// measure of [`super::residual`], without obstacle allowances): a maximum, the same on any
/// thread count.
fn largest_relative(model: &Model, r: &[Vec3], h2: Real) -> Real {
    let free = Default::default();
    r.par_iter()
        .enumerate()
        .map(|(j, r)| relative_residual(model, &free, *r, h2, j))
        .reduce(|| 0.0, max_or_nan)
}

/// `z = B r`: the Cholesky solve, one multigrid cycle, or `D⁻¹ r`.
fn apply_preconditioner(s: &mut NewtonScratch) {
    let clock = Instant::now();
    let by = match s.system_assembled || s.factor_valid() {
        true => s.assembled_by,
        false => AssembledPreconditioner::Blocks,
    };
    let cholesky = s.cholesky.as_mut().and_then(Option::as_mut);
    if let (AssembledPreconditioner::Cholesky, Some(cholesky)) = (by, cholesky) {
        cholesky.solve(&s.cg_residual, &mut s.z);
    } else if let (AssembledPreconditioner::Multigrid, Some(multigrid), Some(assembly)) =
        (by, s.multigrid.as_mut(), s.assembly.as_ref())
    {
        multigrid.apply(&assembly.matrix, &s.cg_residual, &mut s.z);
    } else {
        let (r, dinv) = (&s.cg_residual, &s.preconditioner);
        s.z.par_iter_mut()
            .enumerate()
            .for_each(|(j, z)| *z = dinv[j] * r[j]);
    }
    s.phases.preconditioner += clock.elapsed().as_secs_f64();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::{SolverParams, StepReport};

    /// Built-in `scene` at its ci preset under `newton-pcg`, with `sets`.
    fn newton_scene(scene: &str, sets: &[&str]) -> (Model, State, SolverParams) {
        let mut all = vec![
            "quality=ci".to_string(),
            "solver.method=newton-pcg".to_string(),
        ];
        all.extend(sets.iter().map(|s| s.to_string()));
        let loaded = crate::scene::load(scene, &all).unwrap();
        let built = loaded.build().unwrap();
        (built.model, built.state, loaded.scene.solver_params())
    }

    /// One step of the ci hanging cloth with its free vertices squashed towards their centre
    /// by `factor`, under `newton-pcg` with `sets`.
    fn squashed_cloth_step(factor: Real, sets: &[&str]) -> (Solver, StepReport) {
        let (model, mut state, params) = newton_scene("hanging-cloth", sets);
        let centre = model.rest_positions.iter().sum::<Vec3>() / model.vertex_count() as Real;
        for (j, p) in state.positions.iter_mut().enumerate() {
            if !model.kinematic[j] {
                *p = centre + (*p - centre) * factor;
            }
        }
        let mut solver = Solver::new(&model, params, &state);
        let report = solver.step(&model, &mut state).unwrap();
        (solver, report)
    }

    /// A cloth squashed to half its size with a 1 s step, where the mass term no longer
    /// outweighs the twist modes' negative stiffness: CG meets it, and the step goes on with ℍ
    /// projected and is still solved (slowly: ~180 Newton iterations).
    #[test]
    fn a_system_that_is_not_positive_definite_is_solved_projected() {
        let (solver, report) =
            squashed_cloth_step(0.5, &["solver.time_step=1.0", "solver.max_iterations=400"]);
        assert!(
            solver.newton.projected,
            "the system stayed positive definite"
        );
        assert!(
            report.force_residual <= solver.params.force_tolerance,
            "{report:?}"
        );
    }

    /// The squashed cloth's long step (`time_step = 1` s, one step per 1/30 s frame) with a
    /// cap of 30 Newton iterations ends unsolved as one step; split
    /// (`solver.split_unsolved`), its halves are solved, and the solver keeps its h.
    #[test]
    fn an_unsolved_step_is_solved_in_halves() {
        let sets = ["solver.time_step=1.0", "solver.max_iterations=30"];
        let (unsplit, whole) =
            squashed_cloth_step(0.5, &[&sets[..], &["solver.split_unsolved=0"]].concat());
        assert!(whole.at_cap && whole.splits == 0, "{whole:?}");
        let (solver, split) =
            squashed_cloth_step(0.5, &[&sets[..], &["solver.split_unsolved=4"]].concat());
        let tolerance = solver.params.force_tolerance;
        assert!(whole.force_residual > tolerance, "{whole:?}");
        assert!(split.force_residual <= tolerance, "{split:?}");
        assert!(split.splits >= 1 && split.at_cap, "{split:?}");
        assert_eq!(solver.params.time_step, unsplit.params.time_step);
    }

    /// One step of two ci layers over the ball, the upper one thrown down at `speed` [m/s]
    /// onto the lower, under `newton-pcg` with `sets`: the report and the end state.
    fn thrown_layer_step(speed: Real, sets: &[&str]) -> (StepReport, State) {
        let (model, mut state, params) =
            newton_scene("cloth-over-ball", &[&["layers=2"], sets].concat());
        let split = model.membrane_offsets[1] as usize;
        let upper = if state.positions[split].y > state.positions[0].y {
            split..model.vertex_count()
        } else {
            0..split
        };
        for j in upper {
            state.velocities[j] = Vec3::new(0.0, -speed, 0.0);
        }
        let mut solver = Solver::new(&model, params, &state);
        let report = solver.step(&model, &mut state).unwrap();
        (report, state)
    }

    /// An unsolved step whose halves end further from solved keeps its whole step's end: a
    /// layer thrown at 4 m/s onto another 1 cm below (beyond it within the step) must be
    /// stopped in the step, by twice the force in a half step; with a cap of 3 Newton
    /// iterations the whole step ends at ~4e2 weights and its halves further (before, the
    /// halves' end was taken: the twisted tube of Fig. 9 at 32 × 20 then gained 24 J over
    /// frames 54–58). Its quarters (one more level) and the halves of a 2 m/s throw end
    /// closer than their whole step and are taken.
    #[test]
    fn a_split_keeps_the_whole_step_where_its_halves_end_further_from_solved() {
        let cap = "solver.max_iterations=3";
        let (whole, whole_end) = thrown_layer_step(4.0, &[cap, "solver.split_unsolved=0"]);
        let (split, split_end) = thrown_layer_step(4.0, &[cap, "solver.split_unsolved=1"]);
        assert!(whole.force_residual > 1e2, "{whole:?}");
        assert!(split.splits >= 1 && split.at_cap, "{split:?}");
        assert_eq!(split.force_residual, whole.force_residual, "{split:?}");
        assert_eq!(split_end.positions, whole_end.positions);
        assert_eq!(split_end.velocities, whole_end.velocities);
        assert!(split.iterations > whole.iterations, "{split:?}");
        // a level deeper the quarters end closer than the whole: they are taken
        let (deeper, _) = thrown_layer_step(4.0, &[cap, "solver.split_unsolved=2"]);
        assert!(deeper.force_residual < whole.force_residual, "{deeper:?}");
        let (whole, _) = thrown_layer_step(2.0, &[cap, "solver.split_unsolved=0"]);
        let (split, _) = thrown_layer_step(2.0, &[cap, "solver.split_unsolved=2"]);
        assert!(
            split.force_residual < whole.force_residual,
            "{split:?} {whole:?}"
        );
    }

    /// A cloth squashed to 0.8 of its size springs back within one 1/60 s step, far from where
    /// the multigrid's system was assembled: where the lagged matrix slows the iteration it is
    /// assembled again, and the step is solved in 9 Newton iterations (with the first
    /// iterate's matrix kept for the step, and again after projecting ℍ, it took 32).
    #[test]
    fn a_stale_assembled_system_is_assembled_again() {
        let (solver, report) = squashed_cloth_step(
            0.8,
            &[
                "solver.preconditioner=multigrid",
                "solver.time_step=0.0166",
                "solver.max_iterations=40",
            ],
        );
        assert!(
            report.force_residual <= solver.params.force_tolerance,
            "{report:?}"
        );
        assert!(solver.newton.assemblies >= 3, "{report:?}");
        assert!(report.iterations <= 12, "{report:?}");
    }

    /// 80 steps of the ci cloth landing on the ball (obstacle barrier, friction) under
    /// `preconditioner`, each solved; `each` sees the solver and the report after every step.
    fn land_on_ball(preconditioner: &str, each: impl FnMut(&Solver, &StepReport)) {
        let set = format!("solver.preconditioner={preconditioner}");
        land_on_ball_with(
            &[&set, "membrane.transform.translate=[0.0, 0.255, 0.0]"],
            each,
        );
    }

    /// [`land_on_ball`] with the settings `sets`: 80 steps, each solved.
    fn land_on_ball_with(sets: &[&str], mut each: impl FnMut(&Solver, &StepReport)) {
        let (model, mut state, params) = newton_scene("cloth-over-ball", sets);
        let tolerance = params.force_tolerance;
        let mut solver = Solver::new(&model, params, &state);
        for _ in 0..80 {
            let report = solver.step(&model, &mut state).unwrap();
            assert!(report.force_residual <= tolerance, "{report:?}");
            each(&solver, &report);
        }
    }

    /// Under `"cholesky"` a cloth landing on the ball solves every step, with the factor kept
    /// across steps and CG near its one iteration per Newton iteration (1.58 per Newton
    /// iteration at ci, the measuring one counted, with the held factor's matrix-free product;
    /// 1.03 when every step assembled); the same steps under multigrid take more (6.51).
    #[test]
    fn the_cholesky_factor_solves_the_newton_systems_in_few_cg_iterations() {
        let run = |preconditioner: &str| {
            let (mut newton, mut cg, mut factored) = (0, 0, false);
            land_on_ball(preconditioner, |solver, report| {
                (newton, cg) = (newton + report.iterations, cg + report.linear_iterations);
                let factor = solver.newton.cholesky.as_ref().and_then(Option::as_ref);
                factored = factor.is_some_and(|c| c.valid);
            });
            (cg as Real / newton as Real, factored)
        };
        let (cholesky, factored) = run("cholesky");
        let (multigrid, _) = run("multigrid");
        assert!(factored, "no factor ({cholesky} CG per Newton)");
        assert!(
            cholesky <= 2.0,
            "{cholesky} CG iterations per Newton iteration"
        );
        assert!(
            cholesky < multigrid,
            "{cholesky} against multigrid's {multigrid}"
        );
    }

    /// Under `"cholesky"` a step whose factor is not due holds the factor of an earlier step
    /// and assembles nothing (CG's product is then the matrix-free one), and such steps are
    /// solved like the others (54 of the 80 steps hold it, 20 assemblies in all).
    #[test]
    fn a_held_factor_assembles_nothing_and_the_step_is_solved() {
        let (mut held, mut assemblies) = (0, 0);
        land_on_ball("cholesky", |solver, report| {
            let s = &solver.newton;
            if s.factor_valid() && !s.system_assembled {
                assert_eq!(s.assemblies, 0, "{report:?}");
                held += 1;
            }
            assemblies += s.assemblies;
        });
        assert!(held >= 40, "{held} of 80 steps held the factor");
        assert!(assemblies < 40, "{assemblies} assemblies in 80 steps");
    }

    /// With `solver.multigrid_hold`, the steps of a cloth landing on the ball (24 × 24 at 1 ms)
    /// hold an earlier step's hierarchy and assemble nothing, and are solved with about the CG
    /// iterations of a hierarchy set up at every step (61 of 80 steps held, 9 assemblies
    /// against 60, 2.47 CG iterations per Newton iteration against 2.14).
    #[test]
    fn a_held_multigrid_hierarchy_assembles_nothing_and_keeps_the_cg_iterations() {
        let run = |hold: &str| {
            let sets = [
                "solver.preconditioner=multigrid",
                "solver.time_step=1e-3",
                "membrane.mesh.resolution=[24, 24]",
                "membrane.transform.translate=[0.0, 0.26, 0.0]",
                hold,
            ];
            let (mut held, mut assemblies, mut newton, mut cg) = (0, 0, 0, 0);
            land_on_ball_with(&sets, |solver, report| {
                let s = &solver.newton;
                if s.factor_valid() && !s.system_assembled {
                    assert_eq!(s.assemblies, 0, "{report:?}");
                    held += 1;
                }
                assemblies += s.assemblies;
                (newton, cg) = (newton + report.iterations, cg + report.linear_iterations);
            });
            (held, assemblies, cg as Real / newton as Real)
        };
        let (held, assemblies, cg_held) = run("solver.multigrid_hold=8");
        let (none, every, cg_every) = run("solver.multigrid_hold=0");
        assert_eq!(none, 0);
        assert!(held >= 40, "{held} of 80 steps held the hierarchy");
        assert!(
            2 * assemblies < every,
            "{assemblies} assemblies in 80 steps, {every} without holding"
        );
        assert!(
            cg_held <= 1.25 * cg_every,
            "CG per Newton iteration {cg_held} held against {cg_every}"
        );
    }

    /// The step's reported force residual, taken from its last pass B where the iterate ended
    /// there, is what a fresh measurement at the step's end gives (cloth landing on the ball:
    /// obstacle barrier, friction and self-contact).
    #[test]
    fn the_last_pass_b_is_the_measured_step_residual() {
        let (model, mut state, params) = newton_scene(
            "cloth-over-ball",
            &["membrane.transform.translate=[0.0, 0.255, 0.0]"],
        );
        let mut solver = Solver::new(&model, params, &state);
        let mut reused = 0;
        for _ in 0..40 {
            let before = state.clone();
            let report = solver.step(&model, &mut state).unwrap();
            reused += solver.newton.residual_at(&solver.iterate).is_some() as usize;
            let (worst, mean) = solver.measure_force_residual(&model, &before);
            let close = |a: Real, b: Real| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()) + 1e-12;
            assert!(
                close(report.force_residual, worst),
                "{} vs {worst}",
                report.force_residual
            );
            assert!(
                close(report.mean_force_residual, mean),
                "{} vs {mean}",
                report.mean_force_residual
            );
        }
        assert!(reused > 30, "pass B reused in {reused} of 40 steps");
        assert!(
            solver.contacts.iter().any(|c| c.obstacle != 0),
            "no obstacle contact"
        );
    }
}
