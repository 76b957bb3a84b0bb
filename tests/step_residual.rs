//! The force residual of a step (`solver::residual`, issue #10): per vertex
//! `|m (y − ỹ)/h² + ∇E|` with the contact terms, relative to the weight at 9.81 m/s². It is
//! tiny where the step is solved tightly and large at the predictor; `force_tolerance` stops the
//! iterations and `stats.jsonl` records it.

use pericloth::bench::hanging_cloth_model;
use pericloth::model::State;
use pericloth::solver::{Solver, SolverMethod, SolverParams};

#[test]
fn residual_is_tiny_at_a_tightly_solved_step_and_large_at_the_predictor() {
    let (model, _) = hanging_cloth_model(9, 500.0, 20.0, 0.0);
    let tolerance = 1e-2;
    let params = SolverParams {
        time_step: 1e-3,
        max_iterations: 200,
        force_tolerance: tolerance / 1e4,
        method: SolverMethod::NewtonPcg,
        ..Default::default()
    };
    let mut state = State::at_rest(&model);
    let mut solver = Solver::new(&model, params, &state);
    for step in 0..5 {
        let report = solver.step(&model, &mut state).expect("step");
        assert!(!report.at_cap, "step {step} at the cap");
        assert!(
            report.force_residual < tolerance / 1000.0,
            "step {step}: residual {:e}",
            report.force_residual
        );
        assert!(report.mean_force_residual <= report.force_residual);
    }
    let (worst, mean) = solver.predictor_force_residual(&model, &state);
    assert!(worst > 100.0 * tolerance, "predictor residual {worst:e}");
    assert!(mean > 0.0 && mean <= worst);
}

#[test]
fn force_tolerance_stops_the_paper_iteration_and_the_cap_is_reported() {
    let (model, _) = hanging_cloth_model(9, 500.0, 20.0, 0.0);
    let run = |force_tolerance, max_iterations| {
        let params = SolverParams {
            time_step: 1e-3,
            max_iterations,
            force_tolerance,
            method: SolverMethod::Ppd,
            ..Default::default()
        };
        let mut state = State::at_rest(&model);
        let mut solver = Solver::new(&model, params, &state);
        (0..5)
            .map(|_| solver.step(&model, &mut state).expect("step"))
            .collect::<Vec<_>>()
    };
    // loose: every step stops before the cap, solved
    for r in run(1e-1, 500) {
        assert!(!r.at_cap && r.iterations < 500);
        assert!(r.force_residual <= 1e-1, "{:e}", r.force_residual);
    }
    // two iterations cannot solve a step of this stiff cloth: at the cap, and above tolerance
    let capped = run(1e-6, 2);
    assert!(capped.iter().all(|r| r.at_cap && r.iterations == 2));
    assert!(capped.iter().any(|r| r.force_residual > 1e-6));
}

#[test]
fn newton_pcg_solves_a_stiff_hanging_cloth_in_few_iterations() {
    let (model, _) = hanging_cloth_model(17, 5000.0, 1.0, 0.1);
    let per_method = |method| {
        let params = SolverParams {
            time_step: 1e-3,
            max_iterations: 400,
            force_tolerance: 1e-3,
            method,
            ..Default::default()
        };
        let mut state = State::at_rest(&model);
        let mut solver = Solver::new(&model, params, &state);
        let mut iterations = 0;
        for _ in 0..10 {
            let r = solver.step(&model, &mut state).expect("step");
            if method == SolverMethod::NewtonPcg {
                assert!(!r.at_cap, "{method}: a step at the cap");
                assert!(r.force_residual <= 1e-3, "{:e}", r.force_residual);
                // each Newton step (all but the iteration that finds the tolerance met) runs
                // at least one CG iteration
                assert!(r.linear_iterations >= r.iterations - 1, "{r:?}");
            } else {
                assert_eq!(r.linear_iterations, 0, "{method}: no linear solve");
            }
            iterations += r.iterations;
        }
        iterations
    };
    let (newton, ppd) = (
        per_method(SolverMethod::NewtonPcg),
        per_method(SolverMethod::Ppd),
    );
    assert!(
        newton * 4 < ppd,
        "newton-pcg {newton} iterations, ppd {ppd}"
    );
}

/// Issue #10: on the `ci` preset of every built-in scene the scene's method reaches
/// `force_tolerance` within `max_iterations` in every step (both as in `default`). Under
/// `newton-pcg`, whose potential has the obstacles' and the self-contact's barriers, every step
/// ends solved: its final residual, after friction and the final CCD pass, is within the
/// tolerance too. Under `ppd` only the steps without self-contact (no pair within reach, no
/// vertex clamped) are asserted solved: the paper's local step is not part of the global
/// step's equations, so the barrier's push stays unbalanced.
#[test]
fn every_ci_preset_reaches_the_tolerance_with_no_step_at_the_cap() {
    for name in pericloth::scene::builtin::names() {
        ci_preset_reaches_the_tolerance(name, &[]);
    }
}

/// The same under `newton-pcg` with the multigrid preconditioner on every step (the scenes
/// that use `newton-pcg`; `auto` switches to it only where block Jacobi's CG runs long).
#[test]
fn newton_ci_presets_reach_the_tolerance_under_multigrid() {
    use pericloth::solver::SolverMethod;
    for name in pericloth::scene::builtin::names() {
        let scene = pericloth::scene::load(name, &[]).unwrap().scene;
        if scene.solver.method == SolverMethod::NewtonPcg {
            ci_preset_reaches_the_tolerance(name, &["solver.preconditioner=multigrid"]);
        }
    }
}

/// Runs `name` at ci quality with `sets` and asserts the test's claims above.
fn ci_preset_reaches_the_tolerance(name: &str, sets: &[&str]) {
    use pericloth::io::read_stats;
    use pericloth::run::{run_scene, RunOptions};
    use pericloth::scene;
    use std::sync::atomic::AtomicBool;
    let count = |s: &pericloth::io::FrameStats, key: &str| s.extra[key].as_u64().unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let default = scene::load(name, &sets).unwrap().scene.solver;
    let with_ci: Vec<String> = std::iter::once("quality=ci".to_string())
        .chain(sets.iter().cloned())
        .collect();
    let loaded = scene::load(name, &with_ci).unwrap();
    let solver = loaded.scene.solver;
    let in_potential = solver.method.has_obstacle_barrier();
    assert_eq!(
        (solver.max_iterations, solver.force_tolerance),
        (default.max_iterations, default.force_tolerance),
        "{name}: ci changes the cap or the tolerance"
    );
    let dir = std::env::temp_dir().join(format!(
        "pericloth-step-residual-{name}-{}-{}",
        sets.len(),
        std::process::id()
    ));
    let options = RunOptions {
        out_dir: dir.clone(),
        ..Default::default()
    };
    run_scene(&loaded, &options, &AtomicBool::new(false), &mut |_, _| {})
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let stats = read_stats(&dir.join("stats.jsonl")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(stats.len() > 1, "{name}");
    for s in &stats[1..] {
        assert_eq!(
            count(s, "steps_at_cap"),
            0,
            "{name} {sets:?}: frame {}: steps at the cap",
            s.frame
        );
        let without_contact = count(s, "contact_pairs") == 0 && count(s, "clamped_vertices") == 0;
        if in_potential || without_contact {
            assert_eq!(
                count(s, "steps_unsolved"),
                0,
                "{name} {sets:?}: frame {}: unsolved without self-contact (residual {})",
                s.frame,
                s.extra["force_residual"]
            );
        }
    }
}
