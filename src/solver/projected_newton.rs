//! `solver.method = "newton-pcg"`: projected Newton on the incremental potential
//! `G(y) = Σ ½ m_i ‖y_i − ỹ_i‖² + h² E(y)`, one Newton step per iteration.
//!
//! - Direction: preconditioned conjugate gradients on `(M + h² H) p = r`, `r = −∇G`, with `H`
//!   the Gauss–Newton Hessian of [`super::hessian`] (PSD, so CG needs no truncation), applied
//!   matrix-free by two gathers per CG iteration; the preconditioner is the paper's 3×3 blocks
//!   `D_i = m_i I + h² Σ_j A_ij` (Eq. 43), inverted. Forcing term (Eisenstat–Walker):
//!   `‖r − (M + h² H) p‖ ≤ min(½, √(‖r‖/‖r₀‖)) ‖r‖` with `r₀` the step's first residual.
//! - Obstacles: an active set from the last swept projection — a vertex on an obstacle that
//!   `r` pushes into moves in its tangent plane only.
//! - Step: Armijo backtracking on `G` along the path projected out of the obstacles
//!   (`project_obstacles_swept`); the trial's pass A (SVD, stresses, energy, Hessian data) is
//!   what the next iteration needs, so an accepted full step costs no extra pass.
//! - Stops (in `Solver::step`) when the force residual of [`super::residual`] is below
//!   `solver.force_tolerance`; this iteration measures it first and returns without moving.

use super::hessian::{product_gather, product_terms};
use super::kernels::{self, NeighborTerms, VertexHessian};
use super::local::{self, ObstacleContact};
use super::method::dot;
use super::residual::relative_residual;
use super::{max_change, max_or_nan, residual_and_block, Solver, CHUNK};
use crate::math::{Real, Sym3, Vec3};
use crate::model::{Model, State};
use rayon::prelude::*;

/// Most CG iterations per Newton step.
const MAX_CG: usize = 200;
/// Most halvings of the Newton step.
const MAX_BACKTRACKS: usize = 20;
/// Armijo's sufficient-decrease constant.
const ARMIJO: Real = 1e-4;

/// Buffers of the projected Newton method (allocated on its first use).
#[derive(Default)]
pub struct NewtonScratch {
    /// Pass A at `terms_at`: Hessian data and per-vertex energy `W_i`.
    hessian: Vec<VertexHessian>,
    energy: Vec<Real>,
    /// The positions the current pass A was evaluated at.
    terms_at: Vec<Vec3>,
    /// The trial point's pass A.
    trial: Vec<Vec3>,
    trial_terms: Vec<NeighborTerms>,
    trial_blocks: Vec<Sym3>,
    trial_hessian: Vec<VertexHessian>,
    trial_energy: Vec<Real>,
    trial_contacts: Vec<ObstacleContact>,
    /// `r = −∇G` (active-set projected), the preconditioner `D⁻¹`, and the CG vectors.
    gradient: Vec<Vec3>,
    preconditioner: Vec<Sym3>,
    x: Vec<Vec3>,
    cg_residual: Vec<Vec3>,
    z: Vec<Vec3>,
    p: Vec<Vec3>,
    hp: Vec<Vec3>,
    product: Vec<NeighborTerms>,
    /// The active set: the contact normal a vertex may not move along (zero: free).
    constrained: Vec<Vec3>,
    /// `‖r₀‖` of the step (the forcing term's scale; 0 until its first iteration).
    initial_norm: Real,
}

impl NewtonScratch {
    fn ensure(&mut self, n: usize) {
        if self.gradient.len() == n {
            return;
        }
        *self = NewtonScratch {
            hessian: vec![VertexHessian::default(); n],
            energy: vec![0.0; n],
            terms_at: Vec::new(),
            trial: vec![Vec3::ZERO; n],
            trial_terms: vec![NeighborTerms::default(); n],
            trial_blocks: vec![Sym3::ZERO; n],
            trial_hessian: vec![VertexHessian::default(); n],
            trial_energy: vec![0.0; n],
            trial_contacts: vec![ObstacleContact::default(); n],
            gradient: vec![Vec3::ZERO; n],
            preconditioner: vec![Sym3::ZERO; n],
            x: vec![Vec3::ZERO; n],
            cg_residual: vec![Vec3::ZERO; n],
            z: vec![Vec3::ZERO; n],
            p: vec![Vec3::ZERO; n],
            hp: vec![Vec3::ZERO; n],
            product: vec![NeighborTerms::default(); n],
            constrained: vec![Vec3::ZERO; n],
            initial_norm: 0.0,
        };
    }

    /// A new step: the forcing term's scale is the step's first residual.
    pub fn begin_step(&mut self) {
        self.initial_norm = 0.0;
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

/// `G(y) = Σ ½ m ‖y − ỹ‖² + h² Σ W_i` from per-vertex energies, summed per fixed chunk and
/// then in chunk order (the same bits on any thread count).
fn potential(model: &Model, predicted: &[Vec3], y: &[Vec3], energy: &[Real], h2: Real) -> Real {
    let partial: Vec<Real> = energy
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(c, es)| {
            es.iter()
                .enumerate()
                .map(|(k, e)| {
                    let i = c * CHUNK + k;
                    let inertia = if model.kinematic[i] {
                        0.0
                    } else {
                        0.5 * model.masses[i] * (y[i] - predicted[i]).length_squared()
                    };
                    inertia + h2 * e
                })
                .sum::<Real>()
        })
        .collect();
    partial.iter().sum()
}

impl Solver {
    /// One projected Newton iteration (module docs); returns `max_i |Δy_i|`, 0 when the
    /// iterate already meets the force tolerance or no step decreased `G`.
    pub(crate) fn newton_pcg_iteration(&mut self, model: &Model, state: &State, t1: Real) -> Real {
        let n = self.iterate.len();
        let h2 = self.params.time_step.powi(2);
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
        // pass A at the iterate, unless the accepted trial of the last iteration is it
        if s.terms_at.as_slice() != self.iterate.as_slice() {
            newton_pass_a(
                model,
                &self.iterate,
                &mut self.neighbor_terms,
                &mut self.blocks,
                &mut s.hessian,
                &mut s.energy,
            );
            s.terms_at.clone_from(&self.iterate);
        }
        // pass B: r = −∇G, the active set, the preconditioner and the force residual
        let (y, predicted) = (&self.iterate, &self.predicted);
        let (terms, blocks, contacts) = (&self.neighbor_terms, &self.blocks, &self.contacts);
        let worst = s
            .gradient
            .par_chunks_mut(CHUNK)
            .zip(s.preconditioner.par_chunks_mut(CHUNK))
            .zip(s.constrained.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, ((gs, ps), ns))| {
                let mut worst: Real = 0.0;
                for (k, ((g, p), nrm)) in gs.iter_mut().zip(ps).zip(ns).enumerate() {
                    let j = c * CHUNK + k;
                    if model.kinematic[j] {
                        (*g, *p, *nrm) = (Vec3::ZERO, Sym3::ZERO, Vec3::ZERO);
                        continue;
                    }
                    let (r, block) = residual_and_block(model, terms, blocks, predicted, y, h2, j);
                    worst = max_or_nan(worst, relative_residual(model, &contacts[j], r, h2, j));
                    let contact = &contacts[j];
                    *nrm = if contact.obstacle != 0 && r.dot(contact.normal) < 0.0 {
                        contact.normal
                    } else {
                        Vec3::ZERO
                    };
                    *g = r - *nrm * nrm.dot(r);
                    *p = block.inverse();
                }
                worst
            })
            .reduce(|| 0.0, max_or_nan);
        self.iteration_force_residual = worst;
        if !worst.is_finite() {
            return Real::NAN;
        }
        if worst <= self.params.force_tolerance {
            return 0.0;
        }

        // PCG on (M + h² H) x = r, in the active set's subspace
        let r_norm = dot(&s.gradient, &s.gradient).sqrt();
        if s.initial_norm == 0.0 {
            s.initial_norm = r_norm;
        }
        let forcing = (r_norm / s.initial_norm).sqrt().min(0.5);
        s.x.fill(Vec3::ZERO);
        s.cg_residual.copy_from_slice(&s.gradient);
        apply_preconditioner(s);
        s.p.copy_from_slice(&s.z);
        let mut rz = dot(&s.cg_residual, &s.z);
        for _ in 0..MAX_CG {
            self.apply_newton_system(s, model, h2);
            let curvature = dot(&s.p, &s.hp);
            if curvature.is_nan() || curvature <= 0.0 {
                break;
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
            if dot(&s.cg_residual, &s.cg_residual).sqrt() <= forcing * r_norm {
                break;
            }
            apply_preconditioner(s);
            let rz_next = dot(&s.cg_residual, &s.z);
            let beta = rz_next / rz;
            rz = rz_next;
            s.p.par_iter_mut()
                .zip(s.z.par_iter())
                .for_each(|(p, z)| *p = *z + *p * beta);
        }
        if s.x.iter().all(|d| *d == Vec3::ZERO) {
            s.x.copy_from_slice(&s.z); // no CG step taken: the preconditioned residual
        }
        // a free vertex resting on an obstacle does not step into it (the projection would
        // clip that part of the step and stall the iteration)
        let contacts = &self.contacts;
        s.x.par_iter_mut().enumerate().for_each(|(j, x)| {
            let c = &contacts[j];
            if c.obstacle != 0 {
                *x -= c.normal * x.dot(c.normal).min(0.0);
            }
        });

        // Armijo backtracking along the path projected out of the obstacles
        let g0 = potential(model, predicted, &self.iterate, &s.energy, h2);
        let slope = dot(&s.gradient, &s.x); // −∇G·x > 0
        if slope.is_nan() || slope <= 0.0 {
            return 0.0;
        }
        // near the solution the decrease the step promises is below the rounding of G (whose
        // energy terms cancel near rest: ~1e-11 of G seen): the energy cannot judge the step,
        // so the full step is taken
        let blind = slope <= 1e-9 * g0.abs();
        let mut t = 1.0;
        for _ in 0..MAX_BACKTRACKS {
            s.trial
                .par_iter_mut()
                .zip(self.iterate.par_iter().zip(s.x.par_iter()))
                .for_each(|(q, (y, d))| *q = *y + *d * t);
            s.trial_contacts.copy_from_slice(&self.contacts);
            local::project_obstacles_swept(
                model,
                &state.positions,
                &mut s.trial,
                &mut s.trial_contacts,
                state.time,
                t1,
            );
            newton_pass_a(
                model,
                &s.trial,
                &mut s.trial_terms,
                &mut s.trial_blocks,
                &mut s.trial_hessian,
                &mut s.trial_energy,
            );
            let g = potential(model, predicted, &s.trial, &s.trial_energy, h2);
            if blind || g <= g0 - ARMIJO * t * slope {
                let moved = max_change(&self.iterate, &s.trial);
                self.iterate.copy_from_slice(&s.trial);
                std::mem::swap(&mut self.contacts, &mut s.trial_contacts);
                std::mem::swap(&mut self.neighbor_terms, &mut s.trial_terms);
                std::mem::swap(&mut self.blocks, &mut s.trial_blocks);
                std::mem::swap(&mut s.hessian, &mut s.trial_hessian);
                std::mem::swap(&mut s.energy, &mut s.trial_energy);
                s.terms_at.copy_from_slice(&self.iterate);
                return moved;
            }
            t *= 0.5;
        }
        0.0
    }

    /// `hp = (M + h² H) p` in the active set's subspace (kinematic rows zero).
    fn apply_newton_system(&self, s: &mut NewtonScratch, model: &Model, h2: Real) {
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
        let (product, constrained) = (&s.product, &s.constrained);
        s.hp.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
            for (k, hp) in out.iter_mut().enumerate() {
                let j = c * CHUNK + k;
                if model.kinematic[j] {
                    *hp = Vec3::ZERO;
                    continue;
                }
                let v = p[j] * model.masses[j] + product_gather(model, y, product, p, j) * h2;
                let nrm = constrained[j];
                *hp = v - nrm * nrm.dot(v);
            }
        });
    }
}

/// `z = D⁻¹ r` in the active set's subspace.
fn apply_preconditioner(s: &mut NewtonScratch) {
    let (r, dinv, constrained) = (&s.cg_residual, &s.preconditioner, &s.constrained);
    s.z.par_iter_mut().enumerate().for_each(|(j, z)| {
        let v = dinv[j] * r[j];
        let nrm = constrained[j];
        *z = v - nrm * nrm.dot(v);
    });
}
