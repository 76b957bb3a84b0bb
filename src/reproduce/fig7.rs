//! Fig. 7: the stretch sweep. `hanging-cloth` (1 m, pinned along its top edge, 20 g, no
//! bending) for `membrane.material.s0` = 50, 500, 5000 N/m: the last frames side by side, the
//! hanging length (lowest point below the pinned edge) per value, and the static elongation a
//! strip of the same law has under its own weight.

use super::data::Table;
use super::measure::{chain, hanging_length, monotone, Trend};
use super::plot::{LinePlot, Series};
use super::sim::{render_tiles, sheet, Sim};
use super::{Check, Context, Figure, Info, Section};
use crate::error::Result;
use crate::math::{Real, Vec3};
use crate::solver::strain_limit::stretch_range;
use crate::solver::SolverMethod;

/// The experiment.
pub const INFO: Info = Info {
    id: "fig7",
    title: "Fig. 7 — stretching stiffness sweep (hanging cloth)",
    estimate: ("~1 min", "~10 min"),
};

/// s₀ of Table 1 [N/m].
pub const S0: [Real; 3] = [50.0, 500.0, 5000.0];

/// Runs it.
pub fn run(ctx: &Context) -> Result<Section> {
    let (resolution, frames, tile) = ctx.scale.pick(
        (8, 6, (240, 300)),
        (20, 60, (320, 400)),
        (40, 60, (400, 500)),
    );
    ctx.progress.length(((S0.len() + 2 + ACCELERATED.len()) * (frames + 1)) as u64);
    let mut tiles = Vec::new();
    let mut table = Table::new(&[
        "s0_N_per_m",
        "max_iterations",
        "hanging_length_last_m",
        "hanging_length_mean_m",
        "expected_static_m",
        "small_strain_estimate_m",
        "seconds",
    ]);
    let mut history = Table::new(&["s0_N_per_m", "time_s", "hanging_length_m"]);
    let mut curves = Vec::new();
    let (mut last, mut mean, mut expected, mut small) = (vec![], vec![], vec![], vec![]);
    let mut summary = (0, 0.0, 0.0, 0.0);
    let converged_iterations = ctx.scale.pick(60, 300, 500);
    let stiffest = S0[S0.len() - 1];
    let cases: Vec<(Real, Option<usize>, Option<SolverMethod>)> = S0
        .iter()
        .map(|&s| (s, None, None))
        .chain(std::iter::once((stiffest, Some(converged_iterations), None)))
        .chain(ACCELERATED.iter().map(|&m| (stiffest, None, Some(m))))
        .collect();
    let mut converged = None;
    let mut accelerated = Vec::new();
    for &(s0, max_iterations, method) in &cases {
        ctx.progress.message(&format!("s₀ = {s0} N/m"));
        let mut overrides = vec![format!(
            "quality={}",
            if ctx.quick() { "ci" } else { "default" }
        )];
        overrides.push(format!(
            "membrane.mesh.resolution=[{resolution},{resolution}]"
        ));
        overrides.push(format!("membrane.material.s0={s0}"));
        if let Some(n) = max_iterations {
            overrides.push(format!("solver.max_iterations={n}"));
        }
        if let Some(m) = method {
            overrides.push(format!("solver.method={}", m.name()));
        }
        let mut sim = Sim::load("hanging-cloth", &overrides)?;
        let top = top_of_handles(&sim);
        let length_now = |sim: &Sim| {
            top - sim
                .state
                .positions
                .iter()
                .map(|p| p.y)
                .fold(Real::INFINITY, Real::min)
        };
        let clock = std::time::Instant::now();
        // sampled every step: the softest cloth rings faster than the frame rate
        let mut samples = vec![(0.0, length_now(&sim))];
        let (mut steps, mut step_iterations) = (0, 0);
        for _ in 0..frames {
            let r = sim
                .advance_frame(&mut |sim, _| samples.push((sim.state.time, length_now(sim))))?;
            steps += r.steps;
            step_iterations += r.iterations;
            ctx.progress.advance(1);
        }
        let seconds = clock.elapsed().as_secs_f64();
        for (t, l) in &samples {
            history.push(&[s0, *t, *l]);
        }
        let half = &samples[samples.len() / 2..];
        let mean_length = half.iter().map(|s| s.1).sum::<Real>() / half.len() as Real;
        let membrane = sim.model.membranes[0];
        let g = sim.model.gravity.length();
        let rest = top - sim.model.rest_positions.iter().map(|p| p.y).fold(Real::INFINITY, Real::min);
        let law = membrane.material;
        let static_length = hanging_length(rest, membrane.density, g, membrane.clamp.max, |l| {
            law.principal_stress(Vec3::new(l, 1.0, 1.0)).x
        });
        // small strain: P̂ ≈ ∂P̂/∂λ(1) ε, ΔL = ρ g L² / (2 ∂P̂/∂λ(1))
        let modulus = law.principal_stiffness(Vec3::ONE).x;
        let small_strain = rest + membrane.density * g * rest * rest / (2.0 * modulus);
        let final_length = samples.last().map_or(Real::NAN, |s| s.1);
        let iterations = sim.solver.params.max_iterations as Real;
        table.push(&[
            s0,
            iterations,
            final_length,
            mean_length,
            static_length,
            small_strain,
            seconds,
        ]);
        if let Some(m) = method {
            let per_step = step_iterations as Real / steps.max(1) as Real;
            accelerated.push((m, mean_length, small_strain, per_step, seconds));
            ctx.progress.advance(1);
            continue;
        }
        if max_iterations.is_some() {
            converged = Some((mean_length, small_strain, iterations));
            ctx.progress.advance(1);
            continue;
        }
        last.push(final_length);
        mean.push(mean_length);
        expected.push(static_length);
        small.push(small_strain);
        curves.push((s0, samples));
        summary = (sim.model.vertex_count(), sim.state.time, rest, g);
        let snapshot = sim.snapshot(format!("s0 = {s0} N/m"));
        tiles.extend(render_tiles(&sim, &[snapshot], tile));
        ctx.progress.advance(1);
    }
    let (vertices, time, rest, g) = summary;
    let limited = limited_run(ctx, resolution, frames)?;
    let scene_iterations = crate::scene::load("hanging-cloth", &[])?.scene.solver.max_iterations;
    let (csv, csv_rel) = ctx.file("stretch.csv")?;
    table.write(&csv)?;
    let (hcsv, hcsv_rel) = ctx.file("hanging_length_history.csv")?;
    history.write(&hcsv)?;
    let (png, png_rel) = ctx.file("frames.png")?;
    sheet(
        &tiles,
        S0.len(),
        &format!("hanging-cloth at t = {time:.2} s: s0 = 50, 500, 5000 N/m"),
    )
    .write_png(&png)
    .map_err(|e| super::io_error(&png, e))?;
    let mut plot = LinePlot::new(
        "hanging cloth: length below the pinned edge over time",
        "time [s]",
        "hanging length [m]",
    );
    for (k, (s0, samples)) in curves.iter().enumerate() {
        plot = plot.with(Series::line(format!("s₀ = {s0} N/m"), samples.clone()).colour(k));
    }
    for (k, (s0, e)) in S0.iter().zip(&expected).enumerate() {
        plot = plot.with(
            Series::line(
                format!("static strip, s₀ = {s0} N/m"),
                vec![(0.0, *e), (time, *e)],
            )
            .dashed()
            .colour(k),
        );
    }
    let (tpng, tpng_rel) = ctx.file("hanging_length.png")?;
    plot.write(&tpng)?;
    let pts = |v: &[Real]| -> Vec<(Real, Real)> { S0.iter().copied().zip(v.iter().map(|l| l - rest)).collect() };
    let plot = LinePlot::new(
        "hanging cloth: elongation against stretch stiffness",
        "s₀ [N/m]",
        "hanging length − rest length [m]",
    )
    .log_x()
    .log_y()
    .with(Series::line("ours: mean over the second half of the run", pts(&mean)).with_markers())
    .with(Series::line("static strip, A₃ law (nonlinear)", pts(&expected)).dashed())
    .with(Series::line("small-strain estimate ρgL²/(4s₀)", pts(&small)).dashed());
    let (epng, epng_rel) = ctx.file("elongation.png")?;
    plot.write(&epng)?;

    let mut section = Section::new(&INFO);
    section.paper = "Fig. 7 (s₀ = 50, 500, 5000 N/m, k_b = 0, 20 g, Table 1): a larger s₀ gives a \
                     stiffer stretching behaviour — the cloth hangs shorter."
        .into();
    section.setup = format!(
        "`hanging-cloth` {resolution}×{resolution} ({vertices} vertices, 1 m, ρ = 0.2 kg/m², \
         g = {g:.0} m/s²), {frames} frames (t = {time:.2} s) per s₀. Hanging length = pinned edge \
         minus lowest point. Expected: a strip hanging under its own weight, each material \
         point stretched until s₀/3 (λ³ − λ⁻³) carries the weight below it (A₃ has no lateral \
         coupling), integrated over the length (`measure::hanging_length`); small-strain: \
         ΔL = ρgL²/(4s₀). The run starts unstretched and rings about the static shape, so the \
         mean over the second half is compared."
    );
    section.figures.push(Figure {
        image: png_rel,
        caption: "Last frame per s₀ (same camera)".into(),
        data: vec![csv_rel.clone()],
    });
    section.figures.push(Figure {
        image: tpng_rel,
        caption: "Hanging length over time, with the static expectation (dashed)".into(),
        data: vec![hcsv_rel, csv_rel.clone()],
    });
    section.figures.push(Figure {
        image: epng_rel,
        caption: "Elongation against s₀ (log–log), ours and expected".into(),
        data: vec![csv_rel],
    });
    let mut body = String::from(
        "| s₀ [N/m] | hanging length, last frame [m] | mean, 2nd half [m] | static strip [m] | small strain [m] |\n| --- | --- | --- | --- | --- |\n",
    );
    for k in 0..S0.len() {
        body.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            S0[k], last[k], mean[k], expected[k], small[k]
        ));
    }
    section.body = body;
    section.checks.push(Check::new(
        "a larger s₀ hangs shorter (hanging length decreases in s₀)",
        monotone(&mean, Trend::Decreasing) && monotone(&last, Trend::Decreasing),
        format!(
            "mean hanging length for s₀ = 50, 500, 5000: {}; last frame: {}",
            chain(&mean, |v| format!("{v:.4} m")),
            chain(&last, |v| format!("{v:.4} m"))
        ),
    ));
    let rel = |k: usize| ((mean[k] - rest) - (expected[k] - rest)) / (expected[k] - rest);
    let errors: Vec<Real> = (0..S0.len()).map(rel).collect();
    section.checks.push(Check::new(
        "the elongation matches the static strip of the same law within 30 % for every s₀",
        errors.iter().all(|e| e.abs() <= 0.3),
        format!(
            "elongation ours vs expected: {}",
            (0..S0.len())
                .map(|k| format!(
                    "s₀ = {}: {:.1} mm vs {:.1} mm ({:+.0} %)",
                    S0[k],
                    (mean[k] - rest) * 1e3,
                    (expected[k] - rest) * 1e3,
                    errors[k] * 1e2
                ))
                .collect::<Vec<_>>()
                .join("; ")
        ),
    ));
    let k = S0.len() - 1;
    let small_error = ((mean[k] - rest) - (small[k] - rest)) / (small[k] - rest);
    section.checks.push(Check::new(
        "the stiffest cloth (s₀ = 5000) matches the small-strain estimate within 30 %",
        small_error.abs() <= 0.3,
        format!(
            "{:.2} mm vs ρgL²/(4s₀) = {:.2} mm ({:+.0} %) with the scene's {} iterations per step",
            (mean[k] - rest) * 1e3,
            (small[k] - rest) * 1e3,
            small_error * 1e2,
            scene_iterations
        ),
    ));
    if let Some((length, small_strain, iterations)) = converged {
        let e = ((length - rest) - (small_strain - rest)) / (small_strain - rest);
        section.checks.push(Check::new(
            format!(
                "… and with up to {iterations} iterations per step (steps converged to the \
                 scene's tolerance) within 30 %"
            ),
            e.abs() <= 0.3,
            format!(
                "{:.2} mm vs {:.2} mm ({:+.0} %): an unconverged Jacobi step is softer than \
                 the material",
                (length - rest) * 1e3,
                (small_strain - rest) * 1e3,
                e * 1e2
            ),
        ));
    }
    // beyond the paper: the accelerated iterations at the scene's own iteration cap
    for (m, length, small_strain, per_step, seconds) in accelerated {
        let e = ((length - rest) - (small_strain - rest)) / (small_strain - rest);
        section.checks.push(Check::new(
            format!(
                "beyond the paper: with `solver.method = \"{}\"` and the scene's {} iterations \
                 per step, s₀ = 5000 matches the small-strain estimate within 30 %",
                m.name(),
                scene_iterations
            ),
            e.abs() <= 0.3,
            format!(
                "{:.2} mm vs {:.2} mm ({:+.0} %), {per_step:.1} iterations per step, {seconds:.1} s",
                (length - rest) * 1e3,
                (small_strain - rest) * 1e3,
                e * 1e2
            ),
        ));
    }
    // beyond the paper: the softest cloth under a strict strain limit
    let Limited {
        largest,
        mean: limited_mean,
        pulled,
        late_pulled,
        late_unsolved,
        seconds,
    } = limited;
    section.checks.push(Check::new(
        format!(
            "beyond the paper: with `membrane.strain_limit.max = {LIMIT}` the softest cloth \
             (s₀ = 50) stops at its limit — no triangle's stretch above it after any step, the \
             largest within 10 % of the strain of it, and it hangs shorter than unlimited"
        ),
        (1.0 + 0.9 * (LIMIT - 1.0)..=LIMIT * (1.0 + 1e-12)).contains(&largest)
            && limited_mean < mean[0],
        format!(
            "largest triangle stretch over every step {largest:.4}; mean hanging length \
             {limited_mean:.4} m against {:.4} m unlimited; {pulled} pull-backs, {seconds:.1} s",
            mean[0]
        ),
    ));
    section.checks.push(Check::new(
        format!(
            "… and after its release (frame {SETTLE_FRAMES} on) the solve's barrier holds it: \
             every step solved, no pull-back"
        ),
        late_pulled == 0 && late_unsolved == 0,
        format!("{late_pulled} pull-backs and {late_unsolved} unsolved steps after frame {SETTLE_FRAMES}"),
    ));
    Ok(section)
}

/// The strict strain limit of the limited run [stretch].
const LIMIT: Real = 1.1;

/// Frames of the limited run's release (its first swing) before its steps are judged.
const SETTLE_FRAMES: usize = 5;

/// What the limited run measured.
struct Limited {
    /// The largest triangle stretch after any step.
    largest: Real,
    /// The mean hanging length over the second half [m].
    mean: Real,
    /// Vertex pull-backs in all.
    pulled: usize,
    /// Pull-backs and unsolved steps after the first [`SETTLE_FRAMES`] frames.
    late_pulled: usize,
    late_unsolved: usize,
    /// Wall time [s].
    seconds: Real,
}

/// `hanging-cloth` at s₀ = 50 with `strain_limit.max = LIMIT` ([`Limited`]).
fn limited_run(
    ctx: &Context,
    resolution: usize,
    frames: usize,
) -> Result<Limited> {
    ctx.progress.message(&format!("s₀ = 50 N/m, strain_limit.max = {LIMIT}"));
    let overrides = vec![
        format!("quality={}", if ctx.quick() { "ci" } else { "default" }),
        format!("membrane.mesh.resolution=[{resolution},{resolution}]"),
        "membrane.material.s0=50".to_string(),
        format!("membrane.strain_limit.max={LIMIT}"),
    ];
    let mut sim = Sim::load("hanging-cloth", &overrides)?;
    let top = top_of_handles(&sim);
    let clock = std::time::Instant::now();
    let (mut largest, mut lengths, mut pulled) = (0.0 as Real, Vec::new(), 0);
    let mut late = (0, 0);
    for _ in 0..frames {
        sim.advance_frame(&mut |sim, report| {
            pulled += report.strain_limited;
            largest = largest.max(stretch_range(&sim.model, &sim.state.positions).1);
            if sim.frame >= SETTLE_FRAMES {
                late.0 += report.strain_limited;
                late.1 += (report.force_residual > sim.solver.params.force_tolerance) as usize;
            }
            let now = &sim.state.positions;
            lengths.push(top - now.iter().map(|p| p.y).fold(Real::INFINITY, Real::min));
        })?;
        ctx.progress.advance(1);
    }
    ctx.progress.advance(1);
    let half = &lengths[lengths.len() / 2..];
    let mean = half.iter().sum::<Real>() / half.len().max(1) as Real;
    Ok(Limited {
        largest,
        mean,
        pulled,
        late_pulled: late.0,
        late_unsolved: late.1,
        seconds: clock.elapsed().as_secs_f64(),
    })
}

/// Accelerated methods run on the stiffest cloth at the scene's own settings.
const ACCELERATED: [SolverMethod; 2] = [SolverMethod::PpdChebyshev, SolverMethod::PpdAnderson];

/// The height of the pinned vertices (the top edge).
fn top_of_handles(sim: &Sim) -> Real {
    sim.model
        .handles
        .iter()
        .flat_map(|h| h.vertices.iter())
        .map(|&v| sim.model.rest_positions[v as usize].y)
        .fold(Real::NEG_INFINITY, Real::max)
}
