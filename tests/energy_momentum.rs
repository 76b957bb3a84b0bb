//! Issue #14 item 4: no energy or momentum from nowhere. Without moving handles or obstacles
//! implicit Euler only loses total energy (kinetic + elastic + gravitational + barrier), up to
//! the tolerance of its solve; and contact between membranes is internal, so membranes that only
//! touch each other keep their total momentum through a collision.

use pericloth::io::FrameStats;
use pericloth::math::{Real, Vec3};
use pericloth::run::{energy_into, frame_stats, ENERGY_KEYS};
use pericloth::scene::{self, LoadedScene};
use pericloth::solver::residual::STANDARD_GRAVITY;
use pericloth::solver::Solver;

/// A rise of the total energy over one frame below this fraction of `M g ℓ` (the membranes'
/// weight times the diagonal of their box at t = 0) is rounding and the solve's tolerance
/// (docs/scenes.md, "Energy").
const ENERGY_TOLERANCE: Real = 1e-4;

fn load(name: &str, sets: &[&str]) -> LoadedScene {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    scene::load(name, &sets).unwrap_or_else(|e| panic!("{name} {sets:?}: {e}"))
}

fn total(stats: &FrameStats) -> Real {
    stats.extra["total_energy"].as_f64().unwrap()
}

/// Runs `frames` 1/60 s frames and returns each frame's total energy, the energy scale `M g ℓ`
/// and the most contact pairs of any step.
fn energies(loaded: &LoadedScene, frames: usize) -> (Vec<Real>, Real, usize) {
    let built = loaded.build().unwrap();
    let (model, mut state) = (built.model, built.state);
    let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
    let steps = (1.0 / (60.0 * solver.params.time_step)).round() as usize;
    let (lo, hi) = state.positions.iter().fold(
        (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    let mass: Real = model.masses.iter().sum();
    let scale = mass * model.gravity.length() * (hi - lo).length();
    let measure = |state: &pericloth::model::State, solver: &Solver| {
        let mut s = frame_stats(&model, state, 0, 0.0, 0, 0, 0.0);
        energy_into(&mut s, &model, state, solver);
        total(&s)
    };
    let mut out = vec![measure(&state, &solver)];
    let mut pairs = 0;
    for _ in 0..frames {
        for _ in 0..steps {
            pairs = pairs.max(solver.step(&model, &mut state).unwrap().contact_pairs);
        }
        out.push(measure(&state, &solver));
    }
    (out, scale, pairs)
}

/// `contact`: the run must have self-contact (the piles).
fn assert_energy_never_rises(name: &str, sets: &[&str], frames: usize, contact: bool) {
    let loaded = load(name, sets);
    let (e, scale, pairs) = energies(&loaded, frames);
    assert!(
        !contact || pairs > 0,
        "{name} {sets:?}: no contact in {frames} frames"
    );
    let (frame, rise) = e
        .windows(2)
        .enumerate()
        .map(|(k, w)| (k + 1, w[1] - w[0]))
        .fold(
            (0, Real::NEG_INFINITY),
            |a, b| if b.1 > a.1 { b } else { a },
        );
    eprintln!(
        "{name} {sets:?}: total energy {:.4} J -> {:.4} J, largest rise over a frame {rise:.2e} J \
         (frame {frame}), tolerance {:.2e} J, {pairs} contact pairs at most",
        e[0],
        e[frames],
        ENERGY_TOLERANCE * scale
    );
    assert!(
        rise <= ENERGY_TOLERANCE * scale,
        "{name} {sets:?}: the total energy rose by {rise:.3e} J over frame {frame} \
         (tolerance {:.3e} J)",
        ENERGY_TOLERANCE * scale
    );
}

/// The pile at ci: the strip stands, buckles, topples and folds onto the ground (the ci mesh
/// first touches itself at frame 60; before `newton-pcg` its energy rose by 0.074 J over frame
/// 38, 4 % of the whole, and at the default size from 1.78 J to 4.63 J).
#[test]
fn the_cloth_pile_never_gains_energy() {
    assert_energy_never_rises("cloth-pile", &["quality=ci"], 80, true);
}

/// Two strips 2 cm apart folding onto each other and the ground.
#[test]
fn a_two_layer_pile_never_gains_energy() {
    assert_energy_never_rises(
        "cloth-pile",
        &["quality=ci", "layers=2", "membrane.layer_gap=0.02"],
        70,
        true,
    );
}

/// The other built-in scenes without moving handles or obstacles (pins stay where they are).
#[test]
fn scenes_without_driven_motion_never_gain_energy() {
    for (name, frames) in [
        ("hanging-cloth", 30),
        ("cloth-on-table", 30),
        ("shooting-shell", 12),
    ] {
        assert_energy_never_rises(name, &["quality=ci"], frames, false);
    }
}

/// `cloth-over-ball` (`newton-pcg`, solved steps). Under the paper's `ppd`, whose steps stop at
/// the cap with the cloth on the ball, its total energy rose by 0.39 J over frame 13 at ci
/// (0.90 J at the start), and at the default size from 0.90 J to 27.9 J by frame 24
/// (docs/scenes.md, "Energy").
#[test]
fn the_cloth_over_the_ball_never_gains_energy() {
    assert_energy_never_rises("cloth-over-ball", &["quality=ci"], 30, false);
}

/// The energy keys are on every line of `stats.jsonl`, and they add up.
#[test]
fn the_energy_keys_add_up() {
    let loaded = load("cloth-pile", &["quality=ci"]);
    let built = loaded.build().unwrap();
    let (model, mut state) = (built.model, built.state);
    let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
    for _ in 0..30 {
        solver.step(&model, &mut state).unwrap();
    }
    let mut s = frame_stats(&model, &state, 0, 0.0, 0, 0, 0.0);
    energy_into(&mut s, &model, &state, &solver);
    let get = |k: &str| s.extra[k].as_f64().unwrap();
    for k in ENERGY_KEYS {
        assert!(get(k).is_finite(), "{k}");
    }
    let g = model.gravity;
    let expected: Real = state
        .positions
        .iter()
        .zip(&model.masses)
        .map(|(p, m)| -m * g.dot(*p))
        .sum();
    assert!((get("gravitational_energy") - expected).abs() <= 1e-12 * expected.abs());
    let sum = s.kinetic_energy + s.elastic_energy + expected + get("barrier_energy");
    assert!((get("total_energy") - sum).abs() <= 1e-12 * sum.abs());
}

/// Two square cloths without gravity or obstacles, the upper one thrown down and sideways
/// onto the lower one at rest: barrier pushes, friction and the CCD act between them only, so
/// the centre of mass keeps its velocity through the collision.
/// Returns the momentum before and after, the bound `Σ_steps h g₀ ρ_max Σ m` that the solve's
/// residual leaves (a step changes the momentum by `h Σ r_i`, `|r_i| ≤ ρ_max m_i g₀`) and the
/// most contact pairs.
fn collision(method: &str) -> (Vec3, Vec3, Real, usize) {
    let text = format!(
        r#"
name = "two-cloths"
gravity_scale = 0.0
[solver]
time_step = 1e-3
max_iterations = 60
method = "{method}"
[output]
frames = 12
[[membrane]]
mesh = {{ generator = "grid", size = [0.3, 0.3], resolution = [10, 10], jitter = 0.25, seed = 3 }}
material = {{ model = "stretching", s0 = 2000.0, n = 3 }}
bending = 0.01
thickness = 0.003
density = 0.2
friction = 0.4
[[membrane]]
mesh = {{ generator = "grid", size = [0.2, 0.2], resolution = [8, 8], jitter = 0.25, seed = 4 }}
transform = {{ translate = [0.02, 0.03, 0.0] }}
velocity = [0.3, -1.5, 0.1]
material = {{ model = "stretching", s0 = 2000.0, n = 3 }}
bending = 0.01
thickness = 0.003
density = 0.4
friction = 0.4
"#
    );
    let value = scene::parse_text(&text, "two-cloths").unwrap();
    let loaded = scene::resolve(value, "two-cloths", &[], std::env::temp_dir()).unwrap();
    let built = loaded.build().unwrap();
    let (model, mut state) = (built.model, built.state);
    let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
    let momentum = |s: &pericloth::model::State| -> Vec3 {
        s.velocities
            .iter()
            .zip(&model.masses)
            .map(|(v, m)| *v * *m)
            .sum()
    };
    let before = momentum(&state);
    let mass: Real = model.masses.iter().sum();
    let (mut pairs, mut bound) = (0, 0.0);
    for _ in 0..60 {
        let report = solver.step(&model, &mut state).unwrap();
        pairs = pairs.max(report.contact_pairs);
        bound += solver.params.time_step * STANDARD_GRAVITY * report.force_residual * mass;
    }
    (before, momentum(&state), bound, pairs)
}

/// Under `newton-pcg` (solved steps, contact in the potential) the drift is 1e-5 of the
/// momentum, inside the residual's bound; under `ppd` (cut-off steps and the paper's local step)
/// the same collision loses 3.9 % of it.
#[test]
fn membranes_that_only_touch_each_other_keep_their_momentum() {
    let (before, after, bound, pairs) = collision("newton-pcg");
    assert!(pairs > 0, "the cloths never touched");
    let drift = (after - before).length();
    eprintln!(
        "newton-pcg: momentum {before:?} -> {after:?}: drift {drift:.2e} N s, the residual's \
         bound {bound:.2e} N s ({:.1e} of the momentum), {pairs} pairs",
        bound / before.length()
    );
    assert!(
        drift < 1e-4 * before.length(),
        "momentum {before:?} -> {after:?} through the collision (relative {:.3e})",
        drift / before.length()
    );
    assert!(
        drift <= bound,
        "momentum {before:?} -> {after:?} through the collision: {drift:.3e} N s beyond the \
         {bound:.3e} N s that the steps' residual allows"
    );
}
