//! Fig. 5: convergence of one time step against iterations and against wall time for 1, 2, 4
//! and 8 Jacobi sweeps per global iteration (`solver.jacobi_sweeps`), measured with
//! [`Solver::trace_step`] on a deformed hanging cloth, as the relative error
//! `η_k = (G(yᵏ) − G(y*)) / (G(y⁰) − G(y*))` against the reference of [`super::reference`].

use super::data::Table;
use super::measure::{all_shown, chain, faster, monotone, timing_check, Timing, Trend};
use super::plot::{LinePlot, Series};
use super::reference::{reference_potential, relative_error};
use super::sim::Sim;
use super::{Check, Context, Figure, Info, Section};
use crate::error::Result;
use crate::math::Real;
use crate::solver::{Solver, SolverParams};

/// The experiment.
pub const INFO: Info = Info {
    id: "fig5",
    title: "Fig. 5 — Jacobi sweeps per iteration",
    estimate: ("~15 s", "~5 min"),
};

/// The sweep counts compared.
pub const SWEEPS: [usize; 4] = [1, 2, 4, 8];

/// Error levels whose iteration count and time are reported.
const TARGETS: [Real; 2] = [1e-3, 1e-6];

/// One sweep count's trace: η and the cumulative solver time per iteration (fastest repeat),
/// and each repeat's time increments per iteration.
struct Run {
    sweeps: usize,
    error: Vec<Real>,
    seconds: Vec<Real>,
    repeats: Vec<Vec<Real>>,
}

impl Run {
    fn first_below(&self, target: Real) -> Option<usize> {
        self.error.iter().position(|&e| e <= target)
    }
}

/// Runs it.
pub fn run(ctx: &Context) -> Result<Section> {
    let (resolution, frames, iterations, repeats) =
        ctx.scale
            .pick((10, 2, 40, 1), (40, 10, 200, 5), (120, 10, 500, 5));
    let reference_iterations = 4 * iterations;
    let mut overrides = vec![
        "quality=ci".to_string(),
        format!("membrane.mesh.resolution=[{resolution},{resolution}]"),
        // the paper's iteration (the scene's own method is newton-pcg, which has no sweeps)
        "solver.method=ppd".to_string(),
    ];
    if !ctx.quick() {
        overrides[0] = "quality=default".into();
    }
    ctx.progress
        .length((frames + SWEEPS.len() * repeats + 4) as u64);
    let mut sim = Sim::load("hanging-cloth", &overrides)?;
    let initial = sim.state.clone();
    ctx.progress.message("settling the cloth");
    sim.run_frames(ctx, frames)?;
    ctx.progress.message("reference solution");
    let reference = reference_potential(
        &sim.model,
        &initial,
        &sim.state,
        sim.solver.params,
        reference_iterations,
    )?;
    ctx.progress.advance(4);
    // interleaved: round r traces every sweep count once, so machine load falls on all alike
    let mut increments: Vec<Vec<Vec<Real>>> = vec![Vec::new(); SWEEPS.len()];
    let mut potentials: Vec<Vec<Real>> = vec![Vec::new(); SWEEPS.len()];
    for round in 0..repeats {
        for (s, &sweeps) in SWEEPS.iter().enumerate() {
            ctx.progress
                .message(&format!("{sweeps} sweeps, run {} of {repeats}", round + 1));
            let params = SolverParams {
                jacobi_sweeps: sweeps,
                ..sim.solver.params
            };
            let mut solver = Solver::new(&sim.model, params, &initial);
            let trace = solver.trace_step(&sim.model, &sim.state, iterations)?;
            increments[s].push(
                std::iter::once(0.0)
                    .chain(trace.seconds.windows(2).map(|w| w[1] - w[0]))
                    .collect(),
            );
            potentials[s] = trace.potential;
            ctx.progress.advance(1);
        }
    }
    // an iterate below the reference would give η < 0: measure against the lowest G of all
    let g_star = potentials
        .iter()
        .flatten()
        .copied()
        .fold(reference.potential, Real::min);
    let mut runs = Vec::new();
    for ((&sweeps, potential), repeats) in SWEEPS.iter().zip(&potentials).zip(increments) {
        // the curve: per iteration the fastest of the repeats (scheduling noise only adds time)
        let fastest: Vec<Real> = (0..repeats[0].len())
            .map(|k| repeats.iter().map(|r| r[k]).fold(Real::INFINITY, Real::min))
            .collect();
        let seconds: Vec<Real> = fastest
            .iter()
            .scan(0.0, |t, d| {
                *t += d;
                Some(*t)
            })
            .collect();
        runs.push(Run {
            sweeps,
            error: relative_error(potential, g_star),
            seconds,
            repeats,
        });
    }

    let mut table = Table::new(&["sweeps", "iteration", "seconds", "relative_error"]);
    for r in &runs {
        for k in 0..r.error.len() {
            table.push(&[r.sweeps as Real, k as Real, r.seconds[k], r.error[k]]);
        }
    }
    let (csv, csv_rel) = ctx.file("convergence.csv")?;
    table.write(&csv)?;
    let (json, json_rel) = ctx.file("reference.json")?;
    super::data::write_json(
        &json,
        &serde_json::json!({
            "reference": reference,
            "g_star": g_star,
            "vertices": sim.model.vertex_count(),
            "time": sim.state.time,
        }),
    )?;
    let title = format!(
        "hanging cloth, {} vertices, one step at t = {:.3} s",
        sim.model.vertex_count(),
        sim.state.time
    );
    let floor = 1e-14;
    let mut by_iteration = LinePlot::new(&title, "iteration k", "relative error η").log_y();
    let mut by_time = LinePlot::new(&title, "solver wall time [ms]", "relative error η").log_y();
    for r in &runs {
        let label = format!(
            "{} sweep{}",
            r.sweeps,
            if r.sweeps == 1 { "" } else { "s" }
        );
        let keep = |e: Real| e > floor;
        by_iteration = by_iteration.with(Series::line(
            label.clone(),
            r.error
                .iter()
                .enumerate()
                .filter(|(_, &e)| keep(e))
                .map(|(k, &e)| (k as Real, e))
                .collect(),
        ));
        by_time = by_time.with(Series::line(
            label,
            r.error
                .iter()
                .zip(&r.seconds)
                .filter(|(&e, _)| keep(e))
                .map(|(&e, &s)| (s * 1e3, e))
                .collect(),
        ));
    }
    let (png, png_rel) = ctx.file("error_vs_iteration.png")?;
    by_iteration.write(&png)?;
    let (png2, png2_rel) = ctx.file("error_vs_time.png")?;
    by_time.write(&png2)?;

    let mut section = Section::new(&INFO);
    section.paper = "Fig. 5(a): more Jacobi iterations per global iteration (solving Eq. 24 more \
                     accurately) converge faster per iteration; Fig. 5(b): but each iteration \
                     costs more, and the paper keeps one sweep as the practical choice."
        .into();
    section.setup = format!(
        "`hanging-cloth` {resolution}×{resolution} ({} vertices) after {frames} frames \
         (t = {:.3} s); the next step traced for {iterations} iterations per sweep count with \
         `Solver::trace_step`, {repeats} runs of each interleaved (the curves: per iteration the \
         fastest run; ms / iteration: each run's median iteration, the median over the runs; \
         the timing claims are decided from the runs' spreads, undecided where they overlap). Reference G(y*): \
         {} ({} iterations), lowered to the lowest G any trace reached.",
        sim.model.vertex_count(),
        sim.state.time,
        reference.method,
        reference_iterations
    );
    section.figures.push(Figure {
        image: png_rel,
        caption: "Relative error η against iterations, log scale".into(),
        data: vec![csv_rel.clone(), json_rel.clone()],
    });
    section.figures.push(Figure {
        image: png2_rel,
        caption: "Relative error η against solver wall time, log scale".into(),
        data: vec![csv_rel, json_rel],
    });

    // the table of iterations and times to each target
    let mut body = String::from("| sweeps | ms / iteration |");
    for t in TARGETS {
        body.push_str(&format!(" iterations to η ≤ {t:.0e} | ms to η ≤ {t:.0e} |"));
    }
    body.push_str("\n| --- | --- |");
    for _ in TARGETS {
        body.push_str(" --- | --- |");
    }
    body.push('\n');
    // per repeat the median iteration's time (robust to the odd slow iteration); the table
    // shows the median over the repeats
    let per_iteration_timing: Vec<Timing> = runs
        .iter()
        .map(|r| {
            let samples = r
                .repeats
                .iter()
                .map(|inc| {
                    let mut d: Vec<Real> = inc[1..].to_vec();
                    d.sort_by(Real::total_cmp);
                    d.get(d.len() / 2).copied().unwrap_or(0.0)
                })
                .collect();
            Timing::new(samples, 1, true)
        })
        .collect();
    let per_iteration: Vec<Real> = per_iteration_timing.iter().map(Timing::median).collect();
    for (r, ms) in runs.iter().zip(&per_iteration) {
        body.push_str(&format!("| {} | {:.3} |", r.sweeps, ms * 1e3));
        for t in TARGETS {
            match r.first_below(t) {
                Some(k) => body.push_str(&format!(" {k} | {:.2} |", r.seconds[k] * 1e3)),
                None => body.push_str(" — | — |"),
            }
        }
        body.push('\n');
    }
    section.body = body;

    // checks
    let target = TARGETS[0];
    let iters: Vec<Real> = runs
        .iter()
        .map(|r| r.first_below(target).map_or(Real::INFINITY, |k| k as Real))
        .collect();
    section.checks.push(Check::new(
        "more sweeps converge in fewer iterations",
        monotone(&iters, Trend::Decreasing),
        format!(
            "iterations to η ≤ {target:.0e} for {:?} sweeps: {}",
            SWEEPS,
            chain(&iters, |v| format!("{v}"))
        ),
    ));
    // timing claims: decided only where the repeats' spreads do not overlap
    section.checks.push(timing_check(
        "an iteration costs more with more sweeps".into(),
        all_shown(
            &per_iteration_timing
                .windows(2)
                .map(|w| faster(&w[0], &w[1]))
                .collect::<Vec<_>>(),
        ),
        format!(
            "ms per iteration: {}",
            per_iteration_timing
                .iter()
                .map(|t| t.text_fine())
                .collect::<Vec<_>>()
                .join(" < ")
        ),
        repeats,
    ));
    let to_target: Vec<Option<Timing>> = runs
        .iter()
        .map(|r| {
            r.first_below(target).map(|k| {
                let samples = r.repeats.iter().map(|inc| inc[..=k].iter().sum()).collect();
                Timing::new(samples, k, true)
            })
        })
        .collect();
    let times: Vec<Real> = to_target
        .iter()
        .map(|t| t.as_ref().map_or(Real::INFINITY, Timing::median))
        .collect();
    let fastest = times
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, _)| SWEEPS[k])
        .unwrap_or(0);
    let one_sweep = match &to_target[0] {
        None => Some(false),
        Some(one) => all_shown(
            &to_target[1..]
                .iter()
                .map(|t| t.as_ref().map_or(Some(true), |t| faster(one, t)))
                .collect::<Vec<_>>(),
        ),
    };
    section.checks.push(timing_check(
        "one sweep is the cheapest in wall time (the paper's practical choice)".into(),
        one_sweep,
        format!(
            "ms to η ≤ {target:.0e}: {}; fastest median: {fastest} sweep(s)",
            to_target
                .iter()
                .map(|t| t.as_ref().map_or("not reached".into(), |t| t.text_with(2)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        repeats,
    ));
    Ok(section)
}
