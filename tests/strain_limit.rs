//! Issue #14 item 7: strict strain limits. With `strain_limit = { min, max }` no triangle's
//! principal stretch, measured on the written frames against the rest mesh, leaves the bounds
//! (`material::strain_limit`, `solver::strain_limit`).

use pericloth::contact::certify;
use pericloth::math::Real;
use pericloth::scene;
use pericloth::solver::strain_limit::stretch_range;
use pericloth::solver::{Solver, StepReport};

/// Runs `frames` frames of `name` with `sets`; per frame: its steps' reports and the stretch
/// range (and the intersecting triangle pairs when `certify`).
fn run(
    name: &str,
    sets: &[&str],
    frames: usize,
    certify: bool,
) -> Vec<(Vec<StepReport>, (Real, Real), usize)> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let loaded = scene::load(name, &sets).unwrap_or_else(|e| panic!("{name} {sets:?}: {e}"));
    let built = loaded.build().unwrap();
    let (model, mut state) = (built.model, built.state);
    let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
    let steps = loaded.scene.steps_per_frame();
    (0..frames)
        .map(|_| {
            let reports: Vec<StepReport> = (0..steps)
                .map(|_| solver.step(&model, &mut state).unwrap())
                .collect();
            let crossings = if certify {
                certify::intersecting_pairs(&state.positions, &model.triangles).len()
            } else {
                0
            };
            (reports, stretch_range(&model, &state.positions), crossings)
        })
        .collect()
}

/// Fig. 7's softest cloth (s₀ = 50 N/m under 20 g), which hangs far past 1.1 unlimited, stops at
/// `max = 1.1`: no triangle beyond it in any frame, the largest within 10 % of the strain of it,
/// and every step solved without the pull-back, the first swing's included.
#[test]
fn a_heavy_hanging_cloth_stops_at_its_strain_limit() {
    let base = ["quality=ci", "membrane.material.s0=50"];
    let free = run("hanging-cloth", &base, 20, false);
    let unlimited = free.last().unwrap().1 .1;
    assert!(
        unlimited > 1.3,
        "unlimited, the cloth stretches to {unlimited}"
    );

    let limited = run(
        "hanging-cloth",
        &[base[0], base[1], "membrane.strain_limit.max=1.1"],
        60,
        false,
    );
    for (frame, (reports, (_, hi), _)) in limited.iter().enumerate() {
        assert!(
            *hi <= 1.1 * (1.0 + 1e-12),
            "frame {}: stretch {hi}",
            frame + 1
        );
        let pulled: usize = reports.iter().map(|r| r.strain_limited).sum();
        let unsolved = reports.iter().filter(|r| r.force_residual > 0.01).count();
        assert!(
            pulled == 0 && unsolved == 0,
            "frame {}: {pulled} pull-backs, {unsolved} unsolved steps",
            frame + 1
        );
    }
    let last = limited.last().unwrap().1 .1;
    eprintln!("unlimited: largest stretch {unlimited:.4}; limited to 1.1: {last:.5}");
    assert!(
        last > 1.09,
        "the limited cloth stops short of its limit: {last}"
    );
}

/// A pile of limp strips dropped on the ground with self-contact, limited to `[0.9, 1.05]`:
/// inside the bounds and free of intersections in every frame, through the impact, held by
/// the solve's barrier alone (no pull-back of the safety net), which the impact reaches.
#[test]
fn strain_limits_hold_in_every_frame_of_a_pile_with_contact() {
    let (min, max) = (0.9, 1.05);
    let frames = run(
        "cloth-pile",
        &[
            "quality=ci",
            "membrane.strain_limit.min=0.9",
            "membrane.strain_limit.max=1.05",
        ],
        64,
        true,
    );
    let (mut pulled, mut lowest, mut highest): (usize, Real, Real) = (0, Real::INFINITY, 0.0);
    for (frame, (reports, (lo, hi), crossings)) in frames.iter().enumerate() {
        assert!(
            *lo >= min * (1.0 - 1e-12) && *hi <= max * (1.0 + 1e-12),
            "frame {}: stretches [{lo}, {hi}]",
            frame + 1
        );
        assert_eq!(*crossings, 0, "frame {}: intersecting triangles", frame + 1);
        pulled += reports.iter().map(|r| r.strain_limited).sum::<usize>();
        (lowest, highest) = (lowest.min(*lo), highest.max(*hi));
    }
    eprintln!("stretches over 64 frames: [{lowest:.4}, {highest:.4}], {pulled} pull-backs");
    assert_eq!(pulled, 0, "the safety net had to act");
    // the barrier acted: a stretch came within its reach (a quarter of the strain) of a bound
    assert!(
        highest > max - 0.25 * (max - 1.0) || lowest < min + 0.25 * (1.0 - min),
        "the pile never came near its limits: [{lowest}, {highest}]"
    );
}

/// Once the pile lies on the ground (frames 80–100) its steps are solved: the barrier on the
/// triangles' stretches holds the limit inside the solve (until session 18 a barrier on the
/// vertices' deformation gradients let the iterates leave it, every late step hit the cap and
/// the pull-back froze the pile where it landed).
#[test]
fn a_limited_pile_keeps_moving_with_solved_steps_after_its_impact() {
    let frames = run(
        "cloth-pile",
        &["quality=ci", "membrane.strain_limit.max=1.05"],
        100,
        false,
    );
    let late: Vec<&StepReport> = frames[80..].iter().flat_map(|f| f.0.iter()).collect();
    let at_cap = late.iter().filter(|r| r.at_cap).count();
    assert!(
        at_cap == 0,
        "{at_cap} of {} late steps at the cap",
        late.len()
    );
}

#[test]
fn a_strain_limit_is_refused_where_it_cannot_hold() {
    for (sets, expect) in [
        (
            vec!["membrane.strain_limit.max=1.1", "solver.method=\"ppd\""],
            "membrane.0.strain_limit needs solver.method = \"newton-pcg\"",
        ),
        (
            vec!["membrane.strain_limit.max=0.95"],
            "membrane.0.strain_limit.max must be > 1, got 0.95",
        ),
        (
            vec!["membrane.strain_limit.min=1.2"],
            "membrane.0.strain_limit.min must satisfy 0 < min < 1, got 1.2",
        ),
        (
            vec!["membrane.strain_limit.max=5"],
            "must lie inside membrane.0.clamp",
        ),
    ] {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let error = match scene::load("hanging-cloth", &sets) {
            Ok(_) => panic!("{sets:?} accepted"),
            Err(e) => e.to_string(),
        };
        assert!(error.contains(expect), "{sets:?}: {error}");
    }
}
