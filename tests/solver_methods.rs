//! The baselines of issue #4 solve the same implicit Euler step as our method: on a small
//! hanging cloth every method converges to the Newton reference `y*`, and the error metric of
//! Fig. 12, `η = (G(yᵏ) − G*) / (G(y⁰) − G*)`, is 1 at iteration 0 and falls.

use pericloth::bench::hanging_cloth_model;
use pericloth::math::{Real, Vec3};
use pericloth::model::{Model, State};
use pericloth::solver::{Solver, SolverMethod, SolverParams};

/// A 9 × 9 hanging cloth after 5 steps (deformed and moving), and its solver settings.
fn setup(s0: Real) -> (Model, State, SolverParams) {
    let (model, _) = hanging_cloth_model(9, s0, 20.0, 0.0);
    let params = SolverParams {
        time_step: 1e-3,
        max_iterations: 60,
        force_tolerance: 0.0,
        tolerance: 0.0,
        ..Default::default()
    };
    let mut state = State::at_rest(&model);
    let mut solver = Solver::new(&model, params, &state);
    for _ in 0..5 {
        solver.step(&model, &mut state).expect("settling steps");
    }
    (model, state, params)
}

fn trace(
    model: &Model,
    state: &State,
    params: SolverParams,
    method: SolverMethod,
    iterations: usize,
) -> pericloth::solver::convergence::ConvergenceTrace {
    let params = SolverParams { method, ..params };
    let mut solver = Solver::new(model, params, &State::at_rest(model));
    solver
        .trace_step(model, state, iterations)
        .unwrap_or_else(|e| panic!("{method}: {e}"))
}

fn max_distance(a: &[Vec3], b: &[Vec3]) -> Real {
    a.iter()
        .zip(b)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, Real::max)
}

#[test]
fn every_method_converges_to_the_newton_reference() {
    let (model, state, params) = setup(500.0);
    let reference = trace(&model, &state, params, SolverMethod::Newton, 20);
    let g_star = *reference.potential.last().unwrap();
    let y_star = &reference.positions;
    // Newton has converged: its last steps change nothing
    let n = reference.potential.len();
    let settled = (reference.potential[n - 2] - g_star).abs();
    assert!(
        settled <= 1e-13 * g_star.abs().max(1e-30) + 1e-18,
        "Newton not converged: {:?}",
        &reference.potential[n - 4..]
    );
    let initial_gap = reference.potential[0] - g_star;
    assert!(initial_gap > 0.0);
    for method in SolverMethod::ALL {
        if method == SolverMethod::Newton {
            continue;
        }
        let t = trace(&model, &state, params, method, 3000);
        let eta = t.relative_error(g_star);
        assert!((eta[0] - 1.0).abs() < 1e-12, "{method}: η₀ = {}", eta[0]);
        let last = *eta.last().unwrap();
        let distance = max_distance(&t.positions, y_star);
        assert!(
            last < 1e-8 && last > -1e-9,
            "{method}: η after 3000 iterations = {last:e}"
        );
        assert!(
            distance < 1e-6,
            "{method}: |y − y*|∞ = {distance:e} m (η = {last:e})"
        );
    }
}

#[test]
fn the_error_metric_starts_at_one_and_decreases() {
    let (model, state, params) = setup(5000.0);
    let reference = trace(&model, &state, params, SolverMethod::Newton, 25);
    let g_star = *reference.potential.last().unwrap();
    for method in [
        SolverMethod::Ppd,
        SolverMethod::Descent,
        SolverMethod::Newton,
    ] {
        let t = trace(&model, &state, params, method, 200);
        let eta = t.relative_error(g_star);
        assert_eq!(eta[0], 1.0, "{method}");
        // ours and Newton decrease G in every iteration; the descent baseline may rise between
        // its energy checks, but each check leaves it below the previous one
        let stride = if method.descent() { 8 } else { 1 };
        // (above the rounding of G, which is summed in f64)
        let checked: Vec<Real> = eta
            .iter()
            .step_by(stride)
            .copied()
            .take_while(|&e| e > 1e-9)
            .collect();
        for (k, w) in checked.windows(2).enumerate() {
            assert!(
                w[1] <= w[0],
                "{method}: η rose from {:e} to {:e} at record {k}",
                w[0],
                w[1]
            );
        }
        assert!(
            *eta.last().unwrap() < 0.05,
            "{method}: η = {:e}",
            eta.last().unwrap()
        );
        assert!(t.seconds.windows(2).all(|w| w[1] >= w[0]));
    }
}

#[test]
fn accelerations_reach_a_tolerance_in_fewer_iterations() {
    let (model, state, params) = setup(5000.0);
    let reference = trace(&model, &state, params, SolverMethod::Newton, 25);
    let g_star = *reference.potential.last().unwrap();
    let iterations_to = |method| {
        let t = trace(&model, &state, params, method, 2000);
        t.relative_error(g_star)
            .iter()
            .position(|&e| e <= 1e-6)
            .unwrap_or(usize::MAX)
    };
    let plain = iterations_to(SolverMethod::Ppd);
    let anderson = iterations_to(SolverMethod::PpdAnderson);
    let descent = iterations_to(SolverMethod::Descent);
    let descent_chebyshev = iterations_to(SolverMethod::DescentChebyshev);
    eprintln!("iterations to η ≤ 1e-6: ppd {plain}, anderson {anderson}, descent {descent}, descent-chebyshev {descent_chebyshev}");
    assert!(plain < usize::MAX);
    assert!(anderson < plain, "Anderson {anderson} vs plain {plain}");
    assert!(
        descent_chebyshev < descent,
        "Chebyshev {descent_chebyshev} vs {descent}"
    );
}

#[test]
fn methods_are_selected_by_name_in_scene_files() {
    let scene = pericloth::scene::load(
        "hanging-cloth",
        &[
            "quality=ci".to_string(),
            "solver.method=descent-chebyshev".to_string(),
        ],
    )
    .expect("scene loads");
    assert_eq!(scene.scene.solver.method, SolverMethod::DescentChebyshev);
    let err = pericloth::scene::load("hanging-cloth", &["solver.method=jacobi".to_string()])
        .map(|_| ())
        .expect_err("unknown method is an error")
        .to_string();
    assert!(err.contains("jacobi"), "{err}");
}
