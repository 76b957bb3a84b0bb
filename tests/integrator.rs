//! The time integrators of `newton-pcg` (`solver.integrator`): implicit Euler (the paper's)
//! and BDF2. A free fall is integrated exactly by BDF2 and lags by `g t h / 2` under implicit
//! Euler; on an elastic motion BDF2's error falls with h² and implicit Euler's with h.

mod common;

use pericloth::bench::hanging_cloth_model;
use pericloth::math::{Real, Vec3};
use pericloth::model::{Air, Model, State};
use pericloth::solver::{Integrator, Solver, SolverMethod, SolverParams};

/// A free 7 × 7 cloth (no handle, no obstacle) under gravity, in a vacuum.
fn free_cloth() -> Model {
    common::free_cloth(Air::default(), Vec3::new(0.0, -9.81, 0.0))
}

fn params(integrator: Integrator, time_step: Real, force_tolerance: Real) -> SolverParams {
    SolverParams {
        time_step,
        integrator,
        max_iterations: 400,
        force_tolerance,
        method: SolverMethod::NewtonPcg,
        ..Default::default()
    }
}

/// Positions after `steps` steps from rest (every step solved).
fn simulate(model: &Model, params: SolverParams, steps: usize) -> Vec<Vec3> {
    let mut state = State::at_rest(model);
    let mut solver = Solver::new(model, params, &state);
    for step in 0..steps {
        let report = solver.step(model, &mut state).expect("step");
        assert!(
            !report.at_cap,
            "step {step} at the cap: residual {:e}",
            report.force_residual
        );
    }
    state.positions
}

#[test]
fn bdf2_integrates_a_free_fall_exactly_and_implicit_euler_lags_by_g_t_h_over_2() {
    let model = free_cloth();
    let (h, steps) = (1e-3, 200);
    let t = h * steps as Real;
    let exact = 0.5 * 9.81 * t * t;
    let fall = |integrator| {
        let y = simulate(&model, params(integrator, h, 1e-2), steps);
        let drops: Vec<Real> = y
            .iter()
            .zip(&model.rest_positions)
            .map(|(p, x)| x.y - p.y)
            .collect();
        // a rigid translation: every vertex falls the same
        let spread = drops
            .iter()
            .fold(0.0, |a: Real, d| a.max((d - drops[0]).abs()));
        assert!(spread < 1e-9, "{integrator:?}: spread {spread:e} m");
        drops[0]
    };
    let bdf2 = fall(Integrator::Bdf2);
    assert!(
        (bdf2 - exact).abs() < 1e-9,
        "BDF2 fell {bdf2} m, exactly {exact} m"
    );
    // implicit Euler: y_n = g h² n (n + 1)/2, a lag of g t h/2
    let euler = fall(Integrator::ImplicitEuler);
    let lag = 0.5 * 9.81 * t * h;
    assert!(
        ((euler - exact) - lag).abs() < 1e-3 * lag,
        "implicit Euler fell {euler} m: {:e} m beyond the exact fall, expected {lag:e}",
        euler - exact
    );
}

#[test]
fn bdf2_converges_at_second_order_and_implicit_euler_at_first() {
    // a hanging cloth released from its flat rest shape: it stretches and swings under its
    // weight; the error at t = 0.06 s against a run at h = 1/8 ms
    let (model, _) = hanging_cloth_model(7, 50.0, 1.0, 0.0);
    let end = 0.06;
    let run = |integrator, h: Real| {
        let steps = (end / h).round() as usize;
        simulate(&model, params(integrator, h, 1e-5), steps)
    };
    let reference = run(Integrator::Bdf2, 1.25e-4);
    let error = |y: &[Vec3]| {
        y.iter()
            .zip(&reference)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, Real::max)
    };
    for (integrator, low, high) in [
        (Integrator::ImplicitEuler, 0.8, 1.3),
        (Integrator::Bdf2, 1.7, 2.5),
    ] {
        let coarse = error(&run(integrator, 4e-3));
        let fine = error(&run(integrator, 2e-3));
        let order = (coarse / fine).log2();
        eprintln!("{integrator:?}: {coarse:e} m at 4 ms, {fine:e} m at 2 ms: order {order:.2}");
        assert!(
            order > low && order < high,
            "{integrator:?}: errors {coarse:e} m at h = 4 ms, {fine:e} m at 2 ms: order {order:.2}"
        );
    }
}

#[test]
fn bdf2_is_refused_outside_newton_pcg() {
    let p = SolverParams {
        integrator: Integrator::Bdf2,
        method: SolverMethod::Ppd,
        ..Default::default()
    };
    let message = p.validate().unwrap_err();
    assert!(
        message.contains("solver.integrator") && message.contains("newton-pcg"),
        "{message}"
    );
    assert!(params(Integrator::Bdf2, 1e-3, 1e-2).validate().is_ok());
}
