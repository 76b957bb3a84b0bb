//! The hanging cloth of Fig. 7 (1 m², top edge pinned, A₃ stretching, 20 g, no bending):
//! monotone decrease of the incremental potential over the iterations (Eq. 30–32, Fig. 4), the
//! Jacobi preconditioner bounding the Hessian (what rules out Fig. 4's overshoot), and
//! resolution independence of the static elongation against the analytic hanging strip.
//!
//! **Analytic hanging strip.** With the separable A₃ energy there is no Poisson coupling, so with
//! the top edge pinned the continuum solution is one-dimensional: every material line hangs
//! vertically, the horizontal stretch is 1, and the vertical stretch `λ(X)` at reference distance
//! `X` below the top carries the weight of the cloth below it (membrane stress = force per unit
//! width):
//!
//! ```text
//!     s₀ A₃'(λ(X)) = s₀ (λ³ − λ⁻³) / 3 = ρ_A g (L − X),     elongation = ∫₀ᴸ (λ(X) − 1) dX.
//! ```
//!
//! **Reaching equilibrium.** Dynamic relaxation with kinetic damping, as in
//! `tests/analytic_uniaxial.rs`: implicit Euler steps, all velocities zeroed whenever the kinetic
//! energy has passed a maximum. With `vⁿ = 0` a step returns `yⁿ` exactly when `yⁿ` is a static
//! equilibrium, so zeroing velocities cannot bias the result; and the relaxation stops on the
//! equilibrium residual `Σ_i |m_i g − ∂E/∂y_i|` (free vertices, [`elastic_gradient`]) relative to
//! the weight `M g`, which the tests assert, so a stalled iteration cannot pass for equilibrium.
//! Fine grids start from the bilinear interpolation of a coarse equilibrium (nested iteration);
//! that the result does not depend on this initial guess is checked by starting a second time
//! from a guess with 10 % less displacement.

mod common;

use common::{a3_stretch, hanging_cloth};
use pericloth::math::{Real, Vec3};
use pericloth::model::{Model, State};
use pericloth::solver::{elastic_gradient, Solver, SolverParams};
use std::time::Instant;

const GRAVITY_SCALE: Real = 20.0;
/// Areal density of `common::hanging_cloth` [kg/m²].
const DENSITY: Real = 0.2;

// ---------------------------------------------------------------------------------------------
// Incremental potential over the iterations (Eq. 30–32, Fig. 4)
// ---------------------------------------------------------------------------------------------

/// Relative rounding allowed in a decrease of the potential.
const ROUNDING: Real = 1e-12;

#[derive(Debug)]
#[allow(dead_code)] // some fields are only read through Debug
struct Trace {
    /// Iterations (over all steps) in which the potential grew by more than rounding.
    increases: usize,
    /// Steps with at least one such increase.
    steps_with_increase: usize,
    /// Largest relative growth `(G_{k+1} − G_k) / G_k` seen (infinite: G became non-finite).
    max_relative_increase: Real,
    /// The same over finite values only (growth before a blow-up).
    max_finite_relative_increase: Real,
    /// The step that returned an error (the solver's divergence check), if any.
    diverged_at: Option<usize>,
    /// Steps that ended with a lower potential than they started with.
    steps_decreasing: usize,
    steps_done: usize,
}

/// Runs `steps` steps of the hanging cloth from rest and inspects the incremental potential
/// recorded after every iteration (and before the first, at the prediction).
fn trace(
    n: usize,
    s0: Real,
    jitter: Real,
    h: Real,
    iterations: usize,
    steps: usize,
    step_length: bool,
) -> Trace {
    let (model, _) = hanging_cloth(n, s0, GRAVITY_SCALE, jitter);
    let mut state = State::at_rest(&model);
    let params = SolverParams {
        time_step: h,
        max_iterations: iterations,
        // stop before the iterates reach the rounding floor, where G is flat up to noise
        force_tolerance: 0.0,
        tolerance: 1e-9,
        jacobi_sweeps: 1,
        step_length,
        ..Default::default()
    };
    let mut solver = Solver::new(&model, params, &state);
    let mut t = Trace {
        increases: 0,
        steps_with_increase: 0,
        max_relative_increase: 0.0,
        max_finite_relative_increase: 0.0,
        diverged_at: None,
        steps_decreasing: 0,
        steps_done: 0,
    };
    for step in 0..steps {
        solver.potential_trace = Some(Vec::new());
        let result = solver.step(&model, &mut state);
        let g = solver.potential_trace.take().unwrap_or_default();
        let mut increased = false;
        for w in g.windows(2) {
            if w[1] > w[0] * (1.0 + ROUNDING) || !w[1].is_finite() {
                t.increases += 1;
                increased = true;
                let rel = if w[1].is_finite() {
                    let rel = (w[1] - w[0]) / w[0];
                    t.max_finite_relative_increase = t.max_finite_relative_increase.max(rel);
                    rel
                } else {
                    Real::INFINITY
                };
                t.max_relative_increase = t.max_relative_increase.max(rel);
            }
        }
        t.steps_with_increase += increased as usize;
        if result.is_err() {
            t.diverged_at = Some(step);
            break;
        }
        if g.last() < g.first() {
            t.steps_decreasing += 1;
        }
        t.steps_done += 1;
    }
    t
}

/// With the step length on, the incremental potential `G(y) = Σ ½ m‖y − ỹ‖² + h² E(y)` decreases
/// in every iteration of every step (up to relative rounding 1e-12), on regular grids from soft
/// to stiff and large steps and on jittered meshes up to the generator's largest jitter.
/// (With the paper's secant-only preconditioner, as in commit b108d02, jitter 0.3 at h = 1e-3
/// and jitter 0.1 or 0.3 at h = 1e-2 grew in tens of iterations and diverged, step length or
/// not.) The solver's tolerance is 1e-9 m here so that no step iterates on at the rounding
/// floor, where G is flat up to noise.
#[test]
fn incremental_potential_decreases_with_step_length() {
    // (n, s0, jitter, h, iterations, steps)
    let configs = [
        (20, 500.0, 0.0, 1e-2, 50, 10),
        (20, 5000.0, 0.0, 1e-2, 50, 10),
        (20, 5000.0, 0.0, 5e-3, 50, 10),
        (30, 5000.0, 0.0, 1e-2, 50, 10),
        (20, 500.0, 0.0, 1e-3, 50, 10),
        (20, 500.0, 0.1, 1e-3, 50, 10),
        (20, 500.0, 0.3, 1e-3, 50, 10),
        (20, 5000.0, 0.3, 1e-2, 50, 10),
        (20, 500.0, 0.49, 1e-2, 50, 10),
    ];
    for (n, s0, jitter, h, iterations, steps) in configs {
        let t = trace(n, s0, jitter, h, iterations, steps, true);
        eprintln!("step length on, n {n} s0 {s0} jitter {jitter} h {h}: {t:?}");
        assert_eq!(
            t.diverged_at, None,
            "n {n} s0 {s0} jitter {jitter} h {h}: diverged with the step length on"
        );
        assert_eq!(
            t.increases, 0,
            "n {n} s0 {s0} jitter {jitter} h {h}: the potential grew in {} iterations (largest \
             relative growth {:e})",
            t.increases, t.max_relative_increase
        );
        assert_eq!(
            t.steps_decreasing, steps,
            "n {n} s0 {s0} jitter {jitter} h {h}"
        );
    }
}

/// Fig. 4 is the overshoot of plain (step-length-free) substitution when the Jacobi diagonal
/// under-estimates the stiffness. With the paper's secant block `c U diag(P̂⁺/λ) Uᵀ` (commit
/// b108d02) the configurations below, without the step length, grew the potential in 20–30
/// iterations and diverged in step 3 or 4, while the step length kept them monotone. The
/// preconditioner is now raised to the material tangent (commit 872d90f), which bounds the
/// Hessian (see [`jacobi_diagonal_bounds_the_hessian`]), and plain substitution no longer
/// overshoots at all: the step length then has nothing to correct (measured: identical iteration
/// counts with and without it). This test asserts that — it fails if the preconditioner goes
/// back to under-estimating the stiffness. Fig. 4's contrast itself cannot be shown with the
/// current solver: in larger steps (h ≥ 3e-2 at s0 = 5000, 20×20, ≤ 50 iterations) both variants
/// diverge alike, from unconverged steps rather than from overshoot.
#[test]
fn plain_substitution_does_not_overshoot_with_the_tangent_bounded_preconditioner() {
    // (n, s0, jitter, h)
    let configs = [
        (20, 500.0, 0.0, 1e-2),
        (20, 5000.0, 0.0, 1e-2),
        (20, 5000.0, 0.0, 5e-3),
        (30, 5000.0, 0.0, 1e-2),
        (20, 500.0, 0.3, 1e-3),
        (20, 5000.0, 0.3, 1e-2),
    ];
    for (n, s0, jitter, h) in configs {
        let off = trace(n, s0, jitter, h, 50, 10, false);
        eprintln!("step length off, n {n} s0 {s0} jitter {jitter} h {h}: {off:?}");
        assert_eq!(
            off.diverged_at, None,
            "n {n} s0 {s0} jitter {jitter} h {h}: {off:?}"
        );
        assert_eq!(
            off.increases, 0,
            "n {n} s0 {s0} jitter {jitter} h {h}: {off:?}"
        );
    }
}

/// The block-Jacobi update `Δ = D⁻¹ r` (Eq. 24–25) converges near a solution, and cannot
/// overshoot in the sense of Fig. 4, only if every eigenvalue of `D⁻¹ ∂²E/∂y²` is below 2 (with
/// the mass added to both, `(M + h²D)⁻¹(M + h²∂²E)` then is too). The largest one is estimated
/// by power iteration, with Hessian–vector products from central differences of the exact
/// gradient [`elastic_gradient`] and `D` from [`kernels::gradient_and_diagonal`], at a 5 %
/// vertical stretch of the hanging cloth, a 20 % vertical compression, and a large smooth
/// deformation with noise.
/// Measured: 0.71 (regular grid), 0.96 (jitter 0.3), 1.49 (jitter 0.49) at the stretch; with the
/// paper's secant block (b108d02) it was 2.09, 2.28 (jitter 0.1) and 2.79 (jitter 0.3).
#[test]
fn jacobi_diagonal_bounds_the_hessian() {
    use pericloth::math::Mat3;
    use pericloth::solver::{kernels, vertex_terms_at};
    for jitter in [0.0, 0.3, 0.49] {
        let (model, _) = hanging_cloth(20, 500.0, GRAVITY_SCALE, jitter);
        let n = model.vertex_count();
        let stretched: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| Vec3::new(p.x, 0.5 + (p.y - 0.5) * 1.05, p.z))
            .collect();
        let compressed: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| Vec3::new(p.x, 0.5 + (p.y - 0.5) * 0.8, p.z))
            .collect();
        let deformed = common::deform(&model.rest_positions, 0.005, 21);
        for (name, y) in [
            ("stretched", stretched),
            ("compressed", compressed),
            ("deformed", deformed),
        ] {
            let terms = vertex_terms_at(&model, &y);
            let free = |j: usize| !model.kinematic[j];
            let d: Vec<Mat3> = (0..n)
                .map(|j| {
                    if free(j) {
                        kernels::gradient_and_diagonal(&model, &terms, &y, j).1
                    } else {
                        Mat3::ZERO
                    }
                })
                .collect();
            let d_inv: Vec<Mat3> = d
                .iter()
                .map(|m| if *m == Mat3::ZERO { *m } else { m.inverse() })
                .collect();
            let hessian_times = |v: &[Vec3]| -> Vec<Vec3> {
                let eps = 1e-7;
                let shifted = |sign: Real| -> Vec<Vec3> {
                    y.iter()
                        .zip(v)
                        .map(|(a, b)| *a + *b * (sign * eps))
                        .collect()
                };
                let (gp, gm) = (
                    elastic_gradient(&model, &shifted(1.0)),
                    elastic_gradient(&model, &shifted(-1.0)),
                );
                (0..n)
                    .map(|j| {
                        if free(j) {
                            (gp[j] - gm[j]) / (2.0 * eps)
                        } else {
                            Vec3::ZERO
                        }
                    })
                    .collect()
            };
            let mut seed = 7u64;
            let mut v: Vec<Vec3> = (0..n)
                .map(|j| {
                    let r = Vec3::new(
                        common::noise(&mut seed),
                        common::noise(&mut seed),
                        common::noise(&mut seed),
                    );
                    if free(j) {
                        r
                    } else {
                        Vec3::ZERO
                    }
                })
                .collect();
            // largest Rayleigh quotient vᵀHv / vᵀDv over the power iterates (a lower bound of
            // the largest eigenvalue, converging to it)
            let mut largest: Real = 0.0;
            for _ in 0..200 {
                let hv = hessian_times(&v);
                let vhv: Real = v.iter().zip(&hv).map(|(a, b)| a.dot(*b)).sum();
                let vdv: Real = (0..n).map(|j| v[j].dot(d[j] * v[j])).sum();
                largest = largest.max(vhv / vdv);
                let w: Vec<Vec3> = (0..n).map(|j| d_inv[j] * hv[j]).collect();
                let norm = w.iter().map(|x| x.length_squared()).sum::<Real>().sqrt();
                v = w.iter().map(|x| *x / norm).collect();
            }
            eprintln!("jitter {jitter}, {name}: largest eigenvalue of D⁻¹∂²E ≈ {largest:.3}");
            assert!(
                largest < 2.0,
                "jitter {jitter}, {name}: D⁻¹∂²E has an eigenvalue ≈ {largest:.3} ≥ 2: the Jacobi \
                 update overshoots (Fig. 4)"
            );
            assert!(
                largest > 0.1,
                "jitter {jitter}, {name}: estimate {largest} implausibly small"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Static elongation: resolution independence and the analytic hanging strip
// ---------------------------------------------------------------------------------------------

/// `∫₀ᴸ (λ(X) − 1) dX` with `s₀ A₃'(λ) = ρ_A g (L − X)`, L = 1 m (midpoint rule, smooth
/// integrand: error ~1e-9 relative).
fn analytic_elongation(s0: Real) -> Real {
    let rho_g = DENSITY * 9.8 * GRAVITY_SCALE;
    let k = 4000;
    (0..k)
        .map(|q| {
            let x = (q as Real + 0.5) / k as Real;
            a3_stretch(rho_g * (1.0 - x) / s0) - 1.0
        })
        .sum::<Real>()
        / k as Real
}

/// Drop of the bottom edge's mean height below its rest height (y = −0.5).
fn elongation(model: &Model, y: &[Vec3]) -> Real {
    let bottom: Vec<usize> = (0..model.vertex_count())
        .filter(|&i| model.rest_positions[i].y < -0.5 + 1e-9)
        .collect();
    -0.5 - bottom.iter().map(|&i| y[i].y).sum::<Real>() / bottom.len() as Real
}

/// `Σ_i |m_i g − ∂E/∂y_i|` over the free vertices, relative to the weight `M |g|`.
fn relative_residual(model: &Model, y: &[Vec3]) -> Real {
    let g = elastic_gradient(model, y);
    let unbalanced: Real = (0..model.vertex_count())
        .filter(|&i| !model.kinematic[i])
        .map(|i| (model.gravity * model.masses[i] - g[i]).length())
        .sum();
    unbalanced / (model.total_mass() * model.gravity.length())
}

#[derive(Debug)]
#[allow(dead_code)] // some fields are only read through Debug
struct Relaxed {
    steps: usize,
    iterations: usize,
    residual: Real,
    elongation: Real,
    seconds: f64,
}

/// Equilibrium residual the relaxation must reach (relative to the weight). Measured: the
/// elongation then agrees with its fully converged value to ~1e-4 relative.
const RESIDUAL_TOLERANCE: Real = 1e-4;

/// Dynamic relaxation with kinetic damping from `state` (module docs).
fn relax(model: &Model, state: &mut State, h: Real, max_steps: usize) -> Relaxed {
    let start = Instant::now();
    let params = SolverParams {
        time_step: h,
        max_iterations: 300,
        force_tolerance: 0.0,
        tolerance: 1e-10,
        jacobi_sweeps: 1,
        step_length: true,
        ..Default::default()
    };
    let mut solver = Solver::new(model, params, &State::at_rest(model));
    let (mut previous_ke, mut iterations, mut steps) = (0.0, 0, 0);
    let mut residual = relative_residual(model, &state.positions);
    while residual >= RESIDUAL_TOLERANCE && steps < max_steps {
        let report = solver.step(model, state).expect("step");
        iterations += report.iterations;
        steps += 1;
        let ke = state.kinetic_energy(model);
        if ke < previous_ke {
            state.velocities.iter_mut().for_each(|v| *v = Vec3::ZERO);
            previous_ke = 0.0;
        } else {
            previous_ke = ke;
        }
        residual = relative_residual(model, &state.positions);
    }
    state.velocities.iter_mut().for_each(|v| *v = Vec3::ZERO);
    Relaxed {
        steps,
        iterations,
        residual,
        elongation: elongation(model, &state.positions),
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// Grid coordinates `(i, j)` of a rest position of the `n × n` hanging cloth (x across, j down
/// from the top edge y = 0.5).
fn grid_coordinates(p: Vec3, n: usize) -> (Real, Real) {
    let s = (n - 1) as Real;
    ((p.x + 0.5) * s, (0.5 - p.y) * s)
}

/// Bilinear interpolation of the coarse cloth's displacement at the fine cloth's rest positions,
/// scaled by `scale`.
fn interpolate(coarse: &Model, y: &[Vec3], n: usize, fine: &Model, scale: Real) -> Vec<Vec3> {
    let mut u = vec![Vec3::NAN; n * n];
    for (k, p) in coarse.rest_positions.iter().enumerate() {
        let (a, b) = grid_coordinates(*p, n);
        u[b.round() as usize * n + a.round() as usize] = y[k] - *p;
    }
    assert!(
        u.iter().all(|v| v.is_finite()),
        "coarse mesh is not the n × n grid"
    );
    fine.rest_positions
        .iter()
        .map(|&p| {
            let (a, b) = grid_coordinates(p, n);
            let i = (a.floor() as usize).min(n - 2);
            let j = (b.floor() as usize).min(n - 2);
            let (s, t) = (a - i as Real, b - j as Real);
            let at = |i: usize, j: usize| u[j * n + i];
            let d = at(i, j) * ((1.0 - s) * (1.0 - t))
                + at(i + 1, j) * (s * (1.0 - t))
                + at(i, j + 1) * ((1.0 - s) * t)
                + at(i + 1, j + 1) * (s * t);
            p + d * scale
        })
        .collect()
}

#[derive(Debug)]
struct Study {
    coarse: Relaxed,
    fine: Relaxed,
    fine_other_guess: Relaxed,
    analytic: Real,
}

/// Relaxes the `nc × nc` cloth from rest, then the `nf × nf` cloth from the interpolated coarse
/// equilibrium and again from that guess with 10 % less displacement.
fn study(s0: Real, nc: usize, nf: usize, max_steps: usize) -> Study {
    let (cm, _) = hanging_cloth(nc, s0, GRAVITY_SCALE, 0.0);
    let mut cs = State::at_rest(&cm);
    let coarse = relax(&cm, &mut cs, 1e-3, max_steps);
    eprintln!("s0 {s0}: {nc}×{nc} from rest: {coarse:?}");
    let (fm, _) = hanging_cloth(nf, s0, GRAVITY_SCALE, 0.0);
    let run_fine = |scale: Real| {
        let mut fs = State::at_rest(&fm);
        fs.positions = interpolate(&cm, &cs.positions, nc, &fm, scale);
        let r = relax(&fm, &mut fs, 5e-4, max_steps);
        eprintln!("s0 {s0}: {nf}×{nf} from {scale} × interpolated {nc}×{nc}: {r:?}");
        r
    };
    let fine = run_fine(1.0);
    let fine_other_guess = run_fine(0.9);
    let analytic = analytic_elongation(s0);
    eprintln!(
        "s0 {s0}: elongation {nc}×{nc} {:.6} m, {nf}×{nf} {:.6} m (other guess {:.6} m), \
         analytic {analytic:.6} m",
        coarse.elongation, fine.elongation, fine_other_guess.elongation
    );
    Study {
        coarse,
        fine,
        fine_other_guess,
        analytic,
    }
}

fn check(s: &Study, nc: usize, nf: usize) {
    for (name, r) in [
        ("coarse", &s.coarse),
        ("fine", &s.fine),
        ("fine, other guess", &s.fine_other_guess),
    ] {
        assert!(
            r.residual < RESIDUAL_TOLERANCE,
            "{name}: equilibrium not reached: {r:?}"
        );
    }
    // the fine answer does not depend on the initial guess (beyond the residual tolerance)
    let guess = (s.fine.elongation - s.fine_other_guess.elongation).abs() / s.fine.elongation;
    assert!(
        guess < 2e-3,
        "{nf}×{nf}: elongation depends on the initial guess: {} vs {}",
        s.fine.elongation,
        s.fine_other_guess.elongation
    );
    // resolution independence (issue: < 5 %)
    let change = (s.fine.elongation - s.coarse.elongation).abs() / s.coarse.elongation;
    assert!(
        change < 0.05,
        "elongation changes by {:.2} % from {nc}×{nc} to {nf}×{nf}",
        100.0 * change
    );
    // and both match the analytic hanging strip (measured: within 0.05 %)
    for (n, e) in [(nc, s.coarse.elongation), (nf, s.fine.elongation)] {
        let err = (e - s.analytic).abs() / s.analytic;
        assert!(
            err < 0.01,
            "{n}×{n}: elongation {e} m vs analytic {} m ({:.2} %)",
            s.analytic,
            100.0 * err
        );
    }
}

/// Resolution independence, cheap version: 20×20 vs 60×60 at s₀ = 50 N/m (Table 1's softest,
/// strongly nonlinear: top stretch 1.33, elongation 0.202 m), and both against the analytic
/// hanging strip. Measured: 0.202170 m (20×20), 0.202111 m (60×60; 0.202109 m from the other
/// guess), analytic 0.202107 m; 2895 + 6553 + 7559 iterations, ≈ 30–40 s on 2 shared cores.
#[test]
fn elongation_is_resolution_independent_20_vs_60() {
    let s = study(50.0, 20, 60, 3000);
    check(&s, 20, 60);
}

/// The same at the paper's resolution, 40×40 vs 120×120 (14.4K vertices).
/// Too slow for CI: measured 349 s in the test profile on 2 shared cores (40×40 from rest: 6262
/// iterations, 23 s; 120×120: 12012 iterations, 167 s, from the interpolated guess, and 17375
/// iterations, 159 s, from the other guess; ~10–14 ms per iteration at 120×120; with the
/// earlier secant preconditioner it took 183 s and half the iterations). Elongation 0.202119 m
/// (40×40), 0.202122 m (120×120; 0.202102 m from the other guess), analytic 0.202107 m. Run with
/// `cargo test --test hanging_cloth -- --ignored elongation_is_resolution_independent_40_vs_120`.
#[test]
#[ignore = "slow (minutes): the paper-resolution 120×120 grid"]
fn elongation_is_resolution_independent_40_vs_120() {
    let s = study(50.0, 40, 120, 3000);
    check(&s, 40, 120);
}

/// The stiffer cloth of Fig. 7 (s₀ = 500 N/m, elongation ≈ 2 cm) against the analytic strip.
#[test]
fn stiffer_cloth_elongation_matches_the_analytic_strip() {
    let s0 = 500.0;
    let (model, _) = hanging_cloth(20, s0, GRAVITY_SCALE, 0.0);
    let mut state = State::at_rest(&model);
    let r = relax(&model, &mut state, 1e-3, 3000);
    let analytic = analytic_elongation(s0);
    eprintln!("s0 {s0}: 20×20: {r:?}, analytic {analytic:.6} m");
    assert!(r.residual < RESIDUAL_TOLERANCE, "{r:?}");
    let err = (r.elongation - analytic).abs() / analytic;
    assert!(
        err < 0.01,
        "elongation {} m vs analytic {analytic} m ({:.2} %)",
        r.elongation,
        100.0 * err
    );
}
