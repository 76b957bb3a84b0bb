//! Convergence of one time step, iteration by iteration: the data of Fig. 5 and Fig. 12.
//!
//! [`Solver::trace_step`] runs the iterations of one step from a given state exactly as
//! [`Solver::step`] does (whatever `solver.method` is), without stopping at the tolerance, and
//! records after each iteration the incremental potential `G(yᵏ)` (the objective that the
//! implicit Euler step minimises) and the solver's cumulative wall time, with the time spent
//! evaluating `G` for the record left out. The state is not advanced.
//!
//! The error metric of Fig. 12 is [`relative_error`],
//! `η_k = (G(yᵏ) − G(y*)) / (G(y⁰) − G(y*))`, with `y*` the reference solution of the same
//! step: 1 at iteration 0 and 0 at the solution.

use super::{incremental_potential, Solver, SolverMethod, SolverParams};
use crate::error::Result;
use crate::math::{Real, Vec3};
use crate::model::{Model, State};
use std::time::Instant;

/// What [`Solver::trace_step`] recorded; index k is after iteration k (0: the initial iterate).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ConvergenceTrace {
    /// `G(yᵏ)` [kg m²].
    pub potential: Vec<Real>,
    /// Cumulative solver wall time [s] (0 at iteration 0; the records' own cost left out).
    pub seconds: Vec<Real>,
    /// `max_i |y_iᵏ − y_iᵏ⁻¹|` [m] (0 at iteration 0).
    pub moved: Vec<Real>,
    /// The last iterate.
    pub positions: Vec<Vec3>,
    /// Energy-check and safeguard rollbacks (descent, Chebyshev, Anderson; [`super::method`]).
    pub rollbacks: usize,
    /// Wang & Yang's step length α at the end (descent methods).
    pub descent_step: Real,
}

impl ConvergenceTrace {
    /// `η_k` against the reference potential `G(y*)` (module docs).
    pub fn relative_error(&self, reference: Real) -> Vec<Real> {
        relative_error(&self.potential, reference)
    }

    /// The first recorded wall time at which `η ≤ target`, if reached.
    pub fn time_to(&self, reference: Real, target: Real) -> Option<Real> {
        self.relative_error(reference)
            .iter()
            .position(|&e| e <= target)
            .map(|k| self.seconds[k])
    }
}

/// `η_k = (G_k − G*) / (G_0 − G*)` (Fig. 12).
pub fn relative_error(potential: &[Real], reference: Real) -> Vec<Real> {
    let Some(&first) = potential.first() else {
        return Vec::new();
    };
    let scale = first - reference;
    potential.iter().map(|g| (g - reference) / scale).collect()
}

impl Solver {
    /// Runs `iterations` iterations of the step from `state` (module docs). Fails if the
    /// iterate becomes non-finite.
    pub fn trace_step(
        &mut self,
        model: &Model,
        state: &State,
        iterations: usize,
    ) -> Result<ConvergenceTrace> {
        let h = self.params.potential_step();
        self.begin_step(model, state);
        let mut trace = ConvergenceTrace {
            potential: vec![incremental_potential(
                model,
                &self.inertia,
                &self.predicted,
                &self.iterate,
                h,
            )],
            seconds: vec![0.0],
            moved: vec![0.0],
            positions: Vec::new(),
            rollbacks: 0,
            descent_step: 0.0,
        };
        let mut elapsed = 0.0;
        let mut last_local_step = 0;
        for k in 0..iterations {
            let clock = Instant::now();
            let moved = self.iteration(model, state, k, &mut last_local_step);
            elapsed += clock.elapsed().as_secs_f64();
            if !moved.is_finite() {
                return Err(self.divergence(model, state.time));
            }
            trace.moved.push(moved);
            trace.seconds.push(elapsed);
            let g = incremental_potential(model, &self.inertia, &self.predicted, &self.iterate, h);
            trace.potential.push(g);
        }
        trace.positions = self.iterate.clone();
        trace.rollbacks = self.rollbacks();
        trace.descent_step = self.descent_step_length();
        Ok(trace)
    }

    /// `ỹ` of the current step (after [`Solver::begin_step`]).
    pub fn predicted(&self) -> &[Vec3] {
        &self.predicted
    }
}

/// The spectral radius ρ of a linearly converging iteration, estimated from its trace: the
/// median of `moved_{k+1} / moved_k` over the second half of the iterations (Wang 2015 estimates
/// ρ the same way, from the plain iteration's error ratios), clamped to [0.5, 0.999].
pub fn estimate_spectral_radius(trace: &ConvergenceTrace) -> Real {
    let moved = &trace.moved[1..];
    let half = moved.len() / 2;
    let mut ratios: Vec<Real> = moved[half..]
        .windows(2)
        .filter(|w| w[0] > 0.0 && w[1] > 0.0)
        .map(|w| w[1] / w[0])
        .collect();
    if ratios.is_empty() {
        return 0.9;
    }
    ratios.sort_by(Real::total_cmp);
    ratios[ratios.len() / 2].clamp(0.5, 0.999)
}

/// Fig. 12's experiment on one step: every method of `methods` traced for `iterations`
/// iterations from `state`, and the reference `G*`.
#[derive(Clone, Debug)]
pub struct MethodComparison {
    /// `G(y*)`: the lowest potential reached by the Newton reference or any method.
    pub reference_potential: Real,
    /// What reached it (`newton`, or a method's name if one went lower).
    pub reference_source: String,
    /// The Newton reference's own trace.
    pub reference: ConvergenceTrace,
    /// ρ used by the Chebyshev methods (estimated from the plain `ppd` and `descent` traces).
    pub chebyshev_rho: Vec<(SolverMethod, Real)>,
    /// One trace per method.
    pub traces: Vec<(SolverMethod, ConvergenceTrace)>,
}

impl MethodComparison {
    /// The trace of `method`, if it was run.
    pub fn trace(&self, method: SolverMethod) -> Option<&ConvergenceTrace> {
        self.traces
            .iter()
            .find(|(m, _)| *m == method)
            .map(|(_, t)| t)
    }
}

/// The wall time [s] of each run `(method, ρ, iterations)` from `state` (as
/// [`compare_methods`] runs it), measured `repeats` times and interleaved — round r runs every
/// method once — so that a change of machine load falls on all of them alike. Returns the
/// samples of each run in order.
pub fn time_methods(
    model: &Model,
    initial: &State,
    state: &State,
    params: SolverParams,
    runs: &[(SolverMethod, Real, usize)],
    repeats: usize,
) -> Result<Vec<Vec<Real>>> {
    let mut samples = vec![Vec::with_capacity(repeats); runs.len()];
    for _ in 0..repeats {
        for (&(method, rho, iterations), out) in runs.iter().zip(&mut samples) {
            let trace = trace_method(model, initial, state, params, method, rho, iterations)?;
            out.push(trace.seconds.last().copied().unwrap_or(0.0));
        }
    }
    Ok(samples)
}

/// `iterations` iterations of `method` (Chebyshev's `rho`) on the step from `state`, with no
/// tolerance to stop them, by a fresh solver.
fn trace_method(
    model: &Model,
    initial: &State,
    state: &State,
    params: SolverParams,
    method: SolverMethod,
    rho: Real,
    iterations: usize,
) -> Result<ConvergenceTrace> {
    let params = SolverParams {
        method,
        chebyshev_rho: rho,
        force_tolerance: 0.0,
        tolerance: 0.0,
        ..params
    };
    Solver::new(model, params, initial).trace_step(model, state, iterations)
}

/// Runs the comparison (see [`MethodComparison`]): `solver` is the one that brought the
/// simulation to `state` (its handles' initial positions are reused), `reference_iterations`
/// Newton iterations give `y*`. The Chebyshev methods use ρ estimated from their plain
/// counterpart's trace ([`estimate_spectral_radius`]) unless the plain one is not in `methods`.
pub fn compare_methods(
    model: &Model,
    initial: &State,
    state: &State,
    params: SolverParams,
    methods: &[SolverMethod],
    iterations: usize,
    reference_iterations: usize,
) -> Result<MethodComparison> {
    let run = |method: SolverMethod, rho: Real, iterations: usize| {
        trace_method(model, initial, state, params, method, rho, iterations)
    };
    let reference = run(
        SolverMethod::Newton,
        params.chebyshev_rho,
        reference_iterations,
    )?;
    let mut traces: Vec<(SolverMethod, ConvergenceTrace)> = Vec::new();
    let mut chebyshev_rho = Vec::new();
    // plain methods first, so that their traces give ρ
    let mut ordered: Vec<SolverMethod> =
        methods.iter().copied().filter(|m| !m.chebyshev()).collect();
    ordered.extend(methods.iter().copied().filter(|m| m.chebyshev()));
    for method in ordered {
        let mut rho = params.chebyshev_rho;
        if method.chebyshev() {
            let plain = if method.descent() {
                SolverMethod::Descent
            } else {
                SolverMethod::Ppd
            };
            if let Some((_, t)) = traces.iter().find(|(m, _)| *m == plain) {
                rho = estimate_spectral_radius(t);
            }
            chebyshev_rho.push((method, rho));
        }
        traces.push((method, run(method, rho, iterations)?));
    }
    traces.sort_by_key(|(m, _)| SolverMethod::ALL.iter().position(|a| a == m));
    let mut reference_potential = *reference.potential.last().unwrap_or(&0.0);
    let mut reference_source = SolverMethod::Newton.name().to_string();
    for (m, t) in &traces {
        let lowest = t.potential.iter().copied().fold(Real::INFINITY, Real::min);
        if lowest < reference_potential {
            reference_potential = lowest;
            reference_source = m.name().to_string();
        }
    }
    Ok(MethodComparison {
        reference_potential,
        reference_source,
        reference,
        chebyshev_rho,
        traces,
    })
}
