//! Fig. 4: the overshooting problem and the per-vertex step length (Eq. 30–32).
//!
//! Two parts. (1) The 1-D picture of Fig. 4 made concrete: one vertex on an A₃ bond (Eq. 38–40)
//! solving its implicit Euler step by the semi-implicit substitution of Eq. 24 with the paper's
//! split (the secant `P̂⁺/λ` as the implicit part), with and without the step length of Eq. 32
//! (the local energy our solver uses, `‖r‖_{D⁻¹}`), and with our preconditioner (the secant
//! raised to the tangent `∂P̂/∂λ`, see ARCHITECTURE.md). (2) One time step of a scene with
//! `solver.step_length = true / false`, from a rough start (the iterate perturbed vertex by
//! vertex, which excites the high-frequency error modes that Jacobi overshoots on): the
//! incremental potential `G(yᵏ)` and `max |Δy|` per iteration.

use super::data::Table;
use super::plot::{Legend, LinePlot, Series};
use super::reference::reference_potential;
use super::sim::Sim;
use super::{Check, Context, Figure, Info, Section};
use crate::error::Result;
use crate::material::{Material, Stretching};
use crate::math::{Real, Vec3};
use crate::solver::convergence::ConvergenceTrace;
use crate::solver::Solver;

/// The experiment.
pub const INFO: Info = Info {
    id: "fig4",
    title: "Fig. 4 — overshooting and the per-vertex step length",
    estimate: ("~5 s", "~1 min"),
};

/// The 1-D problem: mass `m` on a bond of rest length 1 with A₃ (`s₀`), fixed at the origin,
/// predicted at `x̃`, time step `h` (only `h² s₀ / m` matters).
#[derive(Clone, Copy, Debug)]
struct Spring {
    mass: Real,
    h2_s0: Real,
    predicted: Real,
}

/// How the 1-D step is solved.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Scheme {
    /// Eq. 24 with the secant `P̂⁺/λ`, α = 1.
    Secant,
    /// Eq. 24 with the secant and the step length of Eq. 32.
    SecantStepLength,
    /// Our preconditioner: the secant raised to the tangent, α = 1.
    Tangent,
}

impl Spring {
    fn law(&self) -> Material {
        Material::Stretching(Stretching {
            s0: self.h2_s0,
            n: 3,
        })
    }

    /// `r(x) = m (x̃ − x) − h² P̂(x)` and its slope `−H(x)`.
    fn residual(&self, x: Real) -> (Real, Real, Real) {
        let s = Vec3::new(x, 1.0, 1.0);
        let law = self.law();
        let split = law.split_stress(s);
        let r = self.mass * (self.predicted - x) - (split.plus.x + split.minus.x);
        let tangent = law.principal_stiffness(s).x;
        let secant = split.plus.x / x;
        (r, self.mass + tangent, self.mass + secant)
    }

    /// The iterates `x⁰ = x̃, x¹, …` (stops early if they leave (0, 100)).
    fn solve(&self, scheme: Scheme, iterations: usize) -> Vec<Real> {
        let mut x = self.predicted;
        let mut xs = vec![x];
        for _ in 0..iterations {
            let (r, hessian, secant) = self.residual(x);
            let d = match scheme {
                Scheme::Tangent => r / secant.max(hessian),
                _ => r / secant,
            };
            // Eq. 32 with E = ‖r‖_{D⁻¹}: α = min(1, Δ·r / Δ·HΔ) (solver::step_length_of)
            let alpha = if scheme == Scheme::SecantStepLength && d != 0.0 {
                ((d * r) / (d * hessian * d)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            x += alpha * d;
            xs.push(x);
            if !(x > 0.0 && x < 100.0) {
                break;
            }
        }
        xs
    }

    /// The solution, by bisection on r (r decreases in x).
    fn root(&self) -> Real {
        let (mut lo, mut hi) = (1e-3, 100.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if self.residual(mid).0 > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}

/// Sign changes of `xᵏ − x*` over the iterates after the first.
fn sign_changes(xs: &[Real], root: Real) -> usize {
    xs.windows(2)
        .skip(1)
        .filter(|w| (w[0] - root) * (w[1] - root) < 0.0)
        .count()
}

/// Runs it.
pub fn run(ctx: &Context) -> Result<Section> {
    let mut section = Section::new(&INFO);
    section.paper = "Fig. 4 (an illustration): as xᵏ approaches the solution, the slope of the \
                     linearised semi-implicit equation can exceed the function's, so plain \
                     substitution overshoots and oscillates around x*; Eq. 30–32 fix it with a \
                     per-vertex step length α_i ≤ 1 from a first-order model of a non-negative \
                     local energy."
        .into();
    let iterations_1d = 14;
    ctx.progress.length(3);

    // (1) one dimension
    let springs = [
        (
            "h²s₀/m = 0.5",
            Spring {
                mass: 1.0,
                h2_s0: 0.5,
                predicted: 1.5,
            },
        ),
        (
            "h²s₀/m = 1",
            Spring {
                mass: 1.0,
                h2_s0: 1.0,
                predicted: 1.2,
            },
        ),
    ];
    let mut table = Table::new(&["case", "scheme", "iteration", "x", "error"]);
    let mut plot = LinePlot::new(
        "1-D: one vertex on an A₃ bond, one implicit Euler step",
        "iteration k",
        "|x − x*| at iteration k (stretch)",
    )
    .log_y()
    .legend_at(Legend::LowerRight);
    let mut one_d = Vec::new();
    for (name, spring) in &springs {
        let root = spring.root();
        for (scheme, label) in [
            (Scheme::Secant, "Eq. 24, secant P⁺/λ, α = 1"),
            (Scheme::SecantStepLength, "Eq. 24 + step length (Eq. 32)"),
            (Scheme::Tangent, "our tangent-raised D, α = 1"),
        ] {
            let xs = spring.solve(scheme, iterations_1d);
            for (k, x) in xs.iter().enumerate() {
                table.push_cells(vec![
                    name.to_string(),
                    format!("{scheme:?}"),
                    k.to_string(),
                    super::data::number(*x),
                    super::data::number((x - root).abs()),
                ]);
            }
            // converged iterates (error at rounding level) are left out of the log plot
            let series = Series::line(
                format!("{label}, {name}"),
                xs.iter()
                    .enumerate()
                    .map(|(k, x)| (k as Real, (x - root).abs()))
                    .take_while(|(_, e)| *e > 1e-14)
                    .collect(),
            )
            .with_markers();
            plot = plot.with(if scheme == Scheme::Tangent {
                series.dashed()
            } else {
                series
            });
            one_d.push((*name, scheme, root, xs));
        }
    }
    let (csv, csv_rel) = ctx.file("one_d.csv")?;
    table.write(&csv)?;
    let (png, png_rel) = ctx.file("one_d.png")?;
    plot.write(&png)?;
    section.figures.push(Figure {
        image: png_rel,
        caption: "1-D: error of the iterates of one implicit Euler step (x⁰ = x̃), log scale"
            .into(),
        data: vec![csv_rel.clone()],
    });
    // the iterates themselves for the first case, as Fig. 4 draws them
    let (name, spring) = &springs[0];
    let root = spring.root();
    let mut iterates = LinePlot::new(
        &format!("1-D, {name}: the iterates oscillate about x* without the step length"),
        "iteration k",
        "x at iteration k (stretch of the bond)",
    );
    for (scheme, label) in [
        (Scheme::Secant, "Eq. 24, secant P⁺/λ, α = 1"),
        (Scheme::SecantStepLength, "Eq. 24 + step length (Eq. 32)"),
    ] {
        let xs = spring.solve(scheme, iterations_1d);
        iterates = iterates.with(
            Series::line(
                label,
                xs.iter().enumerate().map(|(k, &x)| (k as Real, x)).collect(),
            )
            .with_markers(),
        );
    }
    iterates = iterates.with(
        Series::line(
            format!("x* = {root:.4}"),
            vec![(0.0, root), (iterations_1d as Real, root)],
        )
        .dashed(),
    );
    let (png, png_rel) = ctx.file("one_d_iterates.png")?;
    iterates.write(&png)?;
    section.figures.push(Figure {
        image: png_rel,
        caption: format!("1-D, {name}: iterates xᵏ with and without the step length"),
        data: vec![csv_rel.clone()],
    });
    ctx.progress.advance(1);

    // (2) one step of a scene, step length on and off
    let (resolution, s0, settle_steps, noise, iterations) = ctx.scale.pick(
        (10, 5000.0, 5, 1e-3, 60),
        (20, 5000.0, 20, 1e-3, 200),
        (40, 5000.0, 40, 1e-3, 500),
    );
    let overrides = vec![
        "quality=ci".to_string(),
        format!("membrane.mesh.resolution=[{resolution},{resolution}]"),
        format!("membrane.material.s0={s0}"),
        // the paper's iteration (the scene's own method is newton-pcg, which has no step length)
        "solver.method=ppd".to_string(),
    ];
    let mut sim = Sim::load("hanging-cloth", &overrides)?;
    let initial = sim.state.clone();
    for _ in 0..settle_steps {
        sim.step()?;
    }
    perturb(&mut sim, noise);
    let mut traces: Vec<(bool, ConvergenceTrace)> = Vec::new();
    for step_length in [true, false] {
        let params = crate::solver::SolverParams {
            step_length,
            ..sim.solver.params
        };
        let mut solver = Solver::new(&sim.model, params, &initial);
        traces.push((
            step_length,
            solver.trace_step(&sim.model, &sim.state, iterations)?,
        ));
        ctx.progress.advance(1);
    }
    // G* from the reference solve, lowered to the lowest G either trace reached
    let reference = reference_potential(
        &sim.model,
        &initial,
        &sim.state,
        sim.solver.params,
        4 * iterations,
    )?;
    let g_min = traces
        .iter()
        .flat_map(|(_, t)| t.potential.iter().copied())
        .fold(reference.potential, Real::min);
    let g0 = traces[0].1.potential[0];
    let mut table = Table::new(&[
        "iteration",
        "G_step_length",
        "G_plain",
        "moved_step_length",
        "moved_plain",
    ]);
    let (a, b) = (&traces[0].1, &traces[1].1);
    for k in 0..a.potential.len().min(b.potential.len()) {
        table.push(&[
            k as Real,
            a.potential[k],
            b.potential[k],
            a.moved[k],
            b.moved[k],
        ]);
    }
    let (csv, csv_rel) = ctx.file("scene_step.csv")?;
    table.write(&csv)?;
    let label = |on: bool| {
        if on {
            "step length on"
        } else {
            "step length off (plain Jacobi)"
        }
    };
    let mut g_plot = LinePlot::new(
        &format!(
            "hanging cloth {}×{}, s₀ = {s0} N/m: one step from a perturbed iterate",
            resolution, resolution
        ),
        "iteration k",
        "G − G*  [kg m²]",
    )
    .log_y();
    let mut m_plot = LinePlot::new(
        "the same step: largest vertex move per iteration",
        "iteration k",
        "max |yᵏ − yᵏ⁻¹|  [m]",
    )
    .log_y();
    for (on, t) in &traces {
        g_plot = g_plot.with(Series::line(
            label(*on),
            t.potential
                .iter()
                .enumerate()
                .map(|(k, g)| (k as Real, g - g_min))
                .collect(),
        ));
        m_plot = m_plot.with(Series::line(
            label(*on),
            t.moved
                .iter()
                .enumerate()
                .skip(1)
                .map(|(k, m)| (k as Real, *m))
                .collect(),
        ));
    }
    let (png, png_rel) = ctx.file("scene_potential.png")?;
    g_plot.write(&png)?;
    section.figures.push(Figure {
        image: png_rel,
        caption: "Scene: incremental potential above the reference G(y*), per iteration".into(),
        data: vec![csv_rel.clone()],
    });
    let (png, png_rel) = ctx.file("scene_moves.png")?;
    m_plot.write(&png)?;
    section.figures.push(Figure {
        image: png_rel,
        caption: "Scene: largest vertex move per iteration".into(),
        data: vec![csv_rel],
    });
    ctx.progress.advance(1);

    section.setup = format!(
        "(1) 1-D: a unit mass on an A₃ bond of rest length 1, x⁰ = x̃ = 1.5 (h²s₀/m = 0.5) and \
         1.2 (h²s₀/m = 1), {iterations_1d} iterations of `x ← x + α D⁻¹ r` with D = m + h²P̂⁺/λ \
         (Eq. 24's split) or our tangent-raised D, α from Eq. 32 with our local energy \
         ‖r‖_D⁻¹ (which in 1-D makes the step exact to first order). (2) `hanging-cloth` \
         {resolution}×{resolution}, s₀ = {s0} N/m, after {settle_steps} steps, every free \
         vertex moved by up to {noise} m (uniform noise, fixed seed), then one step traced for \
         {iterations} iterations (`Solver::trace_step`) with `solver.step_length` on and off."
    );

    // checks: 1-D
    let find = |name: &str, scheme: Scheme| {
        one_d
            .iter()
            .find(|(n, s, _, _)| *n == name && *s == scheme)
            .map(|(_, _, root, xs)| (*root, xs.clone()))
    };
    let mut overshoots = Vec::new();
    let mut fixed = Vec::new();
    for (name, _) in &springs {
        if let Some((root, xs)) = find(name, Scheme::Secant) {
            let changes = sign_changes(&xs, root);
            let last = (xs[xs.len() - 1] - root).abs();
            overshoots.push((name.to_string(), changes, last, xs.len() - 1));
        }
        if let Some((root, xs)) = find(name, Scheme::SecantStepLength) {
            let changes = sign_changes(&xs, root);
            let k = xs.iter().position(|x| (x - root).abs() < 1e-10);
            fixed.push((name.to_string(), changes, k));
        }
    }
    section.checks.push(Check::new(
        "1-D: plain semi-implicit substitution (Eq. 24) overshoots and oscillates around x*",
        overshoots.iter().all(|(_, c, _, n)| *c >= n / 2),
        overshoots
            .iter()
            .map(|(n, c, last, k)| {
                format!("{n}: xᵏ − x* changes sign {c} times in {k} iterations, |xᵏ − x*| = {last:.2e} at the end")
            })
            .collect::<Vec<_>>()
            .join("; "),
    ));
    section.checks.push(Check::new(
        "1-D: the step length (Eq. 30–32) removes the overshoot",
        fixed.iter().all(|(_, c, k)| *c <= 1 && k.is_some()),
        fixed
            .iter()
            .map(|(n, c, k)| {
                format!(
                    "{n}: {c} sign changes, |xᵏ − x*| < 1e-10 {}",
                    match k {
                        Some(k) => format!("from k = {k}"),
                        None => "never".into(),
                    }
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
    ));
    // checks: scene
    let tolerance = 1e-9 * (g0 - g_min).abs();
    let increases = |t: &ConvergenceTrace| {
        t.potential
            .windows(2)
            .filter(|w| w[1] > w[0] + tolerance)
            .count()
    };
    let first_below = |t: &ConvergenceTrace, target: Real| {
        t.relative_error(g_min).iter().position(|&e| e <= target)
    };
    let (on, off) = (&traces[0].1, &traces[1].1);
    let target = 1e-3;
    let k_on = first_below(on, target);
    let k_off = first_below(off, target);
    let last_error = |t: &ConvergenceTrace| t.relative_error(g_min).last().copied().unwrap_or(1.0);
    let (e_on, e_off) = (last_error(on), last_error(off));
    let fmt_k = |k: Option<usize>| k.map_or("not reached".into(), |k| format!("k = {k}"));
    section.checks.push(Check::new(
        "scene: with the step length, G(yᵏ) decreases over the iterations",
        increases(on) == 0,
        format!(
            "G rose by more than 1e-9 (G⁰ − G*) in {} of {} iterations",
            increases(on),
            on.potential.len() - 1
        ),
    ));
    let overshoot = increases(off) > 0
        || e_off > 10.0 * e_on.max(1e-14)
        || match (k_on, k_off) {
            (Some(a), Some(b)) => b as Real > 1.5 * a as Real,
            (Some(_), None) => true,
            _ => false,
        };
    section.checks.push(Check::new(
        "scene: without the step length, plain Jacobi overshoots (G rises, or converges more slowly)",
        overshoot,
        format!(
            "step length off: G rose in {} iterations, η ≤ {target:.0e} at {}, η = {e_off:.1e} \
             at the end; on: {}, η = {e_on:.1e}. Largest move at the last iteration: {} (off) \
             vs {} (on)",
            increases(off),
            fmt_k(k_off),
            fmt_k(k_on),
            format_args!("{:.1e} m", off.moved.last().copied().unwrap_or(0.0)),
            format_args!("{:.1e} m", on.moved.last().copied().unwrap_or(0.0)),
        ),
    ));
    section.body = format!(
        "With our preconditioner (the secant block raised to the material's tangent, \
         ARCHITECTURE.md) the Jacobi update is not too long to begin with, so the step length \
         has little to correct on the scene; the 1-D case with the paper's secant split shows \
         the overshoot Fig. 4 describes. Iterations to η = (G − G*)/(G⁰ − G*) ≤ {target:.0e}: \
         {} with the step length, {} without. G* = {}.",
        fmt_k(k_on),
        fmt_k(k_off),
        reference.method
    );
    Ok(section)
}

/// Moves every free vertex by a deterministic pseudo-random offset of up to `amplitude` per
/// coordinate (a rough start for the iteration).
fn perturb(sim: &mut Sim, amplitude: Real) {
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
    };
    for (i, p) in sim.state.positions.iter_mut().enumerate() {
        if sim.model.kinematic[i] {
            continue;
        }
        *p += Vec3::new(next(), next(), next()) * amplitude;
    }
}
