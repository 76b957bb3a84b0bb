//! Fig. 12: our method against Wang & Yang 2016 (Jacobi-preconditioned gradient descent with
//! their step length adjustment), each with and without Chebyshev acceleration, and ours with
//! Anderson acceleration, on one time step at frame 20: the relative error
//! `η = (G(yᵏ) − G(y*)) / (G(y⁰) − G(y*))` against iterations and against wall time, with `y*`
//! the Newton reference (`solver::newton`). The methods are `solver::method`; the traces come
//! from `solver::convergence::compare_methods`.
//!
//! Two set-ups. **Hanging** (no contact, so `y*` is the unique Newton solution that every
//! method converges to): the Fig. 7 cloth with the paper's neo-Hookean Lamé parameters, turned
//! 30° about the vertical so that its axes are not the coordinate axes (a diagonal
//! preconditioner depends on the axes; the 3×3 block does not). **Antependium** (the paper's own
//! "example similar to Figure 6": the cloth on the table with books, resting contact).
//!
//! Units: the paper gives s₀ = 4.8e7, s₁ = 1.2e7 as Lamé parameters (Pa). Our membrane moduli
//! are in N/m (energy per area of mid-surface), so we use them times the antependium's
//! thickness ξ = 1.4 mm: s₀ = 6.72e4 N/m, s₁ = 1.68e4 N/m (taken literally in N/m, the cloth is
//! 4,000 times stiffer than the paper's other cloths and no method gets near η = 1e-2 in
//! thousands of iterations).

use super::data::Table;
use super::measure::{faster, timing_check, Timing};
use super::plot::{LinePlot, Series};
use super::{Check, Context, Figure, Info, Section};
use crate::error::Result;
use crate::math::Real;
use crate::solver::convergence::{compare_methods, time_methods, MethodComparison};
use crate::solver::{Solver, SolverMethod};

/// The experiment.
pub const INFO: Info = Info {
    id: "fig12",
    title: "Fig. 12: comparison with Wang & Yang 2016, with and without Chebyshev (and Anderson)",
    estimate: ("~3 min", "20 min"),
};

/// The paper's Lamé parameters [Pa] times ξ = 1.4 mm (module docs) [N/m].
const S0: Real = 4.8e7 * 1.4e-3;
const S1: Real = 1.2e7 * 1.4e-3;
/// The frame whose first step is traced.
const FRAME: usize = 20;
/// The η the claim is about.
const TARGET: Real = 1e-2;
/// Timed repeats of each method's iterations to η ≤ [`TARGET`] (interleaved).
const REPEATS: usize = 5;


const METHODS: [SolverMethod; 5] = [
    SolverMethod::Ppd,
    SolverMethod::PpdChebyshev,
    SolverMethod::PpdAnderson,
    SolverMethod::Descent,
    SolverMethod::DescentChebyshev,
];

fn label(m: SolverMethod) -> &'static str {
    match m {
        SolverMethod::Ppd => "ours",
        SolverMethod::PpdChebyshev => "ours + Chebyshev",
        SolverMethod::PpdAnderson => "ours + Anderson",
        SolverMethod::Descent => "Wang & Yang",
        SolverMethod::DescentChebyshev => "Wang & Yang + Chebyshev",
        SolverMethod::NewtonPcg => "projected Newton",
        SolverMethod::Newton => "Newton (reference)",
    }
}

/// One set-up of the comparison.
struct Setup {
    key: &'static str,
    name: &'static str,
    scene: &'static str,
    overrides: Vec<String>,
}

fn setups(ctx: &Context) -> Vec<Setup> {
    let material =
        format!("membrane.material={{ model = \"neo-hookean\", s0 = {S0:e}, s1 = {S1:e} }}");
    // the hanging cloth is cheap enough for the default mesh in --quick (timings of a
    // 144-vertex cloth are noise); the antependium runs at the experiments' usual size
    let hanging_quality = format!(
        "quality={}",
        ctx.scale.pick("ci", "default", "default")
    );
    let quality = super::sim::quality(ctx);
    vec![
        Setup {
            key: "hanging",
            name: "hanging cloth (no contact)",
            scene: "hanging-cloth",
            overrides: vec![
                hanging_quality,
                material.clone(),
                "solver.time_step=1e-3".into(),
                "membrane.transform={ rotate = [90.0, 30.0, 0.0], translate = [0.0, 1.0, 0.0] }"
                    .into(),
            ],
        },
        Setup {
            key: "antependium",
            name: "antependium on the table (resting contact)",
            scene: "cloth-on-table",
            overrides: vec![quality, material, "solver.time_step=1e-3".into()],
        },
    ]
}

/// Runs it.
pub fn run(ctx: &Context) -> Result<Section> {
    let mut section = Section::new(&INFO);
    section.paper = "Fig. 12 compares the semi-implicit successive substitution with Wang & Yang \
        2016 on an example similar to Fig. 6 (neo-Hookean, s₀ = 4.8e7, s₁ = 1.2e7, h = 1 ms) at \
        the 20th frame, `η` against iterations and time, `y*` = 500 iterations. Claims: ours \
        converges fast in the first dozens of iterations and then slows down like Jacobi; ours \
        costs less per iteration; Chebyshev accelerates both. The paper names Anderson \
        acceleration but does not test it."
        .into();
    let iterations = ctx.scale.pick(200, 5000, 20000);
    let newton_iterations = ctx.scale.pick(15, 30, 40);
    section.setup = format!(
        "Each set-up is simulated with our solver (the scene's own settings) to the start of \
         frame {FRAME}; the first step of that frame is then traced with every method for \
         {iterations} iterations from the same state (`Solver::trace_step`: the state is not \
         advanced, and the time spent recording `G` is left out). `y*`: {newton_iterations} \
         iterations of inexact Newton–CG (`solver.method = \"newton\"`); if a method reaches a \
         lower `G`, that is used and the report says so. Material: neo-Hookean s₀ = {S0:.3e} N/m, \
         s₁ = {S1:.3e} N/m (the paper's Pa × ξ = 1.4 mm, module docs of `reproduce::fig12`), \
         h = 1 ms. Wang & Yang's preconditioner is the diagonal of the exact Hessian `M + h² H` at \
         each iterate (`solver::assembly::HessianDiagonal`, the assembled Newton matrix's \
         diagonal), an entry below the mass raised to it; their step α \
         starts at 1 and is multiplied by 0.7 at each failed energy check (every 8 iterations). \
         Chebyshev's ρ is estimated from the plain method's own trace (median ratio of \
         successive moves over its second half). Sizes: the hanging cloth at {}, the \
         antependium at {}; {} threads.",
        ctx.scale.pick("ci", "default", "default"),
        super::sim::quality(ctx),
        ctx.threads
    );
    let mut body = String::new();
    for setup in setups(ctx) {
        ctx.progress.message(&format!("{}: simulating to frame {FRAME}", setup.name));
        let comparison = compare_setup(ctx, &setup, iterations, newton_iterations)?;
        let (figures, text, checks) = write_setup(ctx, &setup, &comparison)?;
        section.figures.extend(figures);
        body.push_str(&text);
        section.checks.extend(checks);
    }
    body.push_str(
        "\n**Reading these numbers.** Wang & Yang precondition with the diagonal of the exact \
         Hessian, evaluated at every iterate as theirs is: here the diagonal of the assembled \
         Newton matrix of `newton-pcg` (exact but for bending's Gauss–Newton form), from the \
         stencils' diagonal blocks of each vertex energy (three responses of the Hessian product \
         per stencil vertex). It is a better preconditioner per iteration than our 3×3 blocks \
         (fewer iterations to η ≤ 1e-2 on both set-ups), and it costs several of our iterations, \
         since a vertex energy couples its whole 1-ring; a formula for the diagonal alone \
         could be cheaper, but not by the factor that separates the per-iteration costs. Before \
         (session 14) the baseline used the diagonal of our own blocks and the two iterations \
         nearly coincided: a 1.04×/0.96× coin flip. On the antependium the \
         fixed-point methods (ours, Wang & Yang, with or without Chebyshev) settle at a \
         different point from Newton's. Our reading (not proven): the cloth lies flat and compressed on the table, where \
         the gradient has no component out of the table's plane, so they stay in that plane, \
         while Newton follows negative curvature and lifts vertices off the table by millimetres \
         (a buckled state with a lower `G`). η measured against that `y*` cannot go below the \
         plateau, whatever the method; Anderson's extrapolation leaves the plane and gets close.\n",
    );
    section.body = body;
    Ok(section)
}

fn compare_setup(
    ctx: &Context,
    setup: &Setup,
    iterations: usize,
    newton_iterations: usize,
) -> Result<Compared> {
    let loaded = crate::scene::load(setup.scene, &setup.overrides)?;
    let built = loaded.build()?;
    let (model, mut state) = (built.model, built.state);
    let initial = state.clone();
    let params = loaded.scene.solver_params();
    let mut solver = Solver::new(&model, params, &initial);
    let steps = loaded.scene.steps_per_frame() * (FRAME - 1);
    ctx.progress.length(steps as u64 + METHODS.len() as u64 + 1);
    for _ in 0..steps {
        solver.step(&model, &mut state)?;
        ctx.progress.advance(1);
    }
    ctx.progress
        .message(&format!("{}: tracing {} methods", setup.name, METHODS.len()));
    let c = compare_methods(
        &model,
        &initial,
        &state,
        params,
        &METHODS,
        iterations,
        newton_iterations,
    )?;
    ctx.progress.advance(METHODS.len() as u64 + 1);
    // the wall times, again: each method's iterations to η ≤ TARGET, REPEATS times, interleaved
    ctx.progress
        .message(&format!("{}: timing {} methods × {REPEATS}", setup.name, METHODS.len()));
    let runs: Vec<(SolverMethod, Real, usize, bool)> = c
        .traces
        .iter()
        .map(|(m, t)| {
            let rho = c
                .chebyshev_rho
                .iter()
                .find(|(cm, _)| cm == m)
                .map_or(params.chebyshev_rho, |(_, r)| *r);
            let e = t.relative_error(c.reference_potential);
            match e.iter().position(|&v| v <= TARGET) {
                Some(k) => (*m, rho, k, true),
                None => (*m, rho, e.len() - 1, false),
            }
        })
        .collect();
    let plan: Vec<(SolverMethod, Real, usize)> =
        runs.iter().map(|&(m, rho, k, _)| (m, rho, k)).collect();
    let samples = time_methods(&model, &initial, &state, params, &plan, REPEATS)?;
    let timings = runs
        .iter()
        .zip(samples)
        .map(|(&(m, _, k, reached), samples)| (m, Timing::new(samples, k, reached)))
        .collect();
    Ok((c, model.vertex_count(), timings))
}

type SetupOutput = (Vec<Figure>, String, Vec<Check>);
/// A set-up's comparison, its vertex count and the repeated timings of each method.
type Compared = (MethodComparison, usize, Vec<(SolverMethod, Timing)>);

fn write_setup(
    ctx: &Context,
    setup: &Setup,
    (c, vertices, timings): &Compared,
) -> Result<SetupOutput> {
    let g_star = c.reference_potential;
    // data: one row per iteration, η and seconds per method
    let mut columns = vec!["iteration".to_string()];
    for m in METHODS {
        columns.push(format!("eta_{}", m.name()));
        columns.push(format!("seconds_{}", m.name()));
    }
    columns.push("eta_newton".into());
    columns.push("seconds_newton".into());
    let column_refs: Vec<&str> = columns.iter().map(String::as_str).collect();
    let mut table = Table::new(&column_refs);
    let etas: Vec<(SolverMethod, Vec<Real>, &[Real])> = c
        .traces
        .iter()
        .map(|(m, t)| (*m, t.relative_error(g_star), t.seconds.as_slice()))
        .collect();
    let newton_eta = c.reference.relative_error(g_star);
    let rows = etas.iter().map(|(_, e, _)| e.len()).max().unwrap_or(0);
    for k in 0..rows {
        let mut row = vec![k as Real];
        for (_, e, s) in &etas {
            row.push(e.get(k).copied().unwrap_or(Real::NAN));
            row.push(s.get(k).copied().unwrap_or(Real::NAN));
        }
        row.push(newton_eta.get(k).copied().unwrap_or(Real::NAN));
        row.push(c.reference.seconds.get(k).copied().unwrap_or(Real::NAN));
        table.push(&row);
    }
    let (csv_path, csv_rel) = ctx.file(&format!("{}.csv", setup.key))?;
    table.write(&csv_path)?;

    // plots
    let mut by_iteration = LinePlot::new(
        &format!("Fig. 12, {}: error against iterations", setup.name),
        "iteration k",
        "relative error η (1)",
    )
    .log_y();
    let mut by_time = LinePlot::new(
        &format!("Fig. 12, {}: error against wall time", setup.name),
        "wall time (ms)",
        "relative error η (1)",
    )
    .log_y();
    for (m, e, s) in &etas {
        let series = |pts: Vec<(f64, f64)>| {
            let s = Series::line(label(*m), pts);
            if m.descent() {
                s.dashed()
            } else {
                s
            }
        };
        by_iteration = by_iteration.with(series(
            e.iter().enumerate().map(|(k, &v)| (k as f64, v)).collect(),
        ));
        by_time = by_time.with(series(
            e.iter().zip(s.iter()).map(|(&v, &t)| (t * 1e3, v)).collect(),
        ));
    }
    by_iteration = by_iteration.with(
        Series::line(
            label(SolverMethod::Newton),
            newton_eta
                .iter()
                .enumerate()
                .map(|(k, &v)| (k as f64, v))
                .collect(),
        )
        .with_markers(),
    );
    let (iter_png, iter_rel) = ctx.file(&format!("{}-iterations.png", setup.key))?;
    by_iteration.write(&iter_png)?;
    let (time_png, time_rel) = ctx.file(&format!("{}-time.png", setup.key))?;
    by_time.write(&time_png)?;
    let figures = vec![
        Figure {
            image: iter_rel,
            caption: format!("{}: η against iterations (log scale).", setup.name),
            data: vec![csv_rel.clone()],
        },
        Figure {
            image: time_rel,
            caption: format!("{}: η against wall time (log scale).", setup.name),
            data: vec![csv_rel],
        },
    ];

    // the table of the report
    let mut text = format!(
        "\n### {} ({vertices} vertices)\n\n`G(y*)` = {g_star:.9e} kg m² from {}. Newton: η = \
         {:.1e} after {} iterations. Chebyshev ρ: {}.\n\n| method | η after 20 | η after 100 | η \
         at the end | iterations to η ≤ 1e-2 | ms to η ≤ 1e-2 | ms to η ≤ 1e-4 | ms per iteration \
         | rollbacks |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        setup.name,
        c.reference_source,
        newton_eta.last().copied().unwrap_or(Real::NAN),
        newton_eta.len().saturating_sub(1),
        c.chebyshev_rho
            .iter()
            .map(|(m, r)| format!("{} {r:.4}", m.name()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let fmt_ms = |t: Option<Real>| t.map_or("not reached".to_string(), |t| format!("{:.1}", t * 1e3));
    for (m, t) in &c.traces {
        let e = t.relative_error(g_star);
        let k_target = e.iter().position(|&v| v <= TARGET);
        let per_iteration = t.seconds.last().copied().unwrap_or(0.0) / (e.len() - 1).max(1) as Real;
        text.push_str(&format!(
            "| {} | {:.2e} | {:.2e} | {:.2e} | {} | {} | {} | {:.3} | {} |\n",
            label(*m),
            e.get(20).copied().unwrap_or(Real::NAN),
            e.get(100).copied().unwrap_or(Real::NAN),
            e.last().copied().unwrap_or(Real::NAN),
            k_target.map_or("not reached".into(), |k| k.to_string()),
            fmt_ms(t.time_to(g_star, TARGET)),
            fmt_ms(t.time_to(g_star, 1e-4)),
            per_iteration * 1e3,
            t.rollbacks,
        ));
    }

    // the claims, decided on the repeated timings
    let timing = |m: SolverMethod| timings.iter().find(|(tm, _)| *tm == m).map(|(_, t)| t);
    let time = |m: SolverMethod| timing(m).filter(|t| t.reached);
    text.push_str(&format!(
        "\nWall times to η ≤ 1e-2 (median [min–max] of {REPEATS} interleaved runs of each \
         method's iterations to it; the timing claims below are decided from these, undecided \
         where the spreads overlap): {}.\n",
        timings
            .iter()
            .map(|(m, t)| if t.reached {
                format!("{} {} ({} iterations)", label(*m), t.text(), t.iterations)
            } else {
                format!("{} not reached ({} iterations: {})", label(*m), t.iterations, t.text())
            })
            .collect::<Vec<_>>()
            .join("; ")
    ));
    let mut checks = Vec::new();
    let who = setup.key;
    let claim = format!(
        "{who}: ours reaches η = 1e-2 in less wall time than Wang & Yang without Chebyshev"
    );
    checks.push(match (time(SolverMethod::Ppd), time(SolverMethod::Descent)) {
        (Some(ours), Some(theirs)) => timing_check(
            claim,
            faster(ours, theirs),
            format!(
                "{} against {}: Wang & Yang / ours = {:.2} (medians)",
                ours.text(),
                theirs.text(),
                theirs.median() / ours.median()
            ),
            REPEATS,
        ),
        (Some(ours), None) => Check::new(
            claim,
            true,
            format!("ours in {}; Wang & Yang did not reach it", ours.text()),
        ),
        (None, _) => Check::undecided(
            claim,
            format!("ours did not reach η = 1e-2 in {} iterations", c.traces[0].1.potential.len() - 1),
        ),
    });
    if let (Some(a), Some(b)) = (timing(SolverMethod::Ppd), timing(SolverMethod::Descent)) {
        let (a, b) = (a.per_iteration(), b.per_iteration());
        checks.push(timing_check(
            format!("{who}: ours costs less per iteration than Wang & Yang"),
            faster(&a, &b),
            format!("{} against {} per iteration", a.text_fine(), b.text_fine()),
            REPEATS,
        ));
    }
    for (plain, accelerated) in [
        (SolverMethod::Ppd, SolverMethod::PpdChebyshev),
        (SolverMethod::Descent, SolverMethod::DescentChebyshev),
    ] {
        let claim = format!("{who}: Chebyshev accelerates {}", label(plain));
        checks.push(match (time(plain), time(accelerated)) {
            (Some(p), Some(a)) => timing_check(
                claim,
                faster(a, p),
                format!(
                    "η = 1e-2 in {} with, {} without ({:.2}×, medians)",
                    a.text(),
                    p.text(),
                    p.median() / a.median()
                ),
                REPEATS,
            ),
            (None, Some(a)) => Check::new(
                claim,
                true,
                format!("η = 1e-2 in {} with; not reached without", a.text()),
            ),
            (_, None) => {
                let end = |m| c.trace(m).map(|t| *t.relative_error(g_star).last().unwrap_or(&Real::NAN));
                match (end(plain), end(accelerated)) {
                    (Some(p), Some(a)) => Check::new(
                        claim,
                        a <= 0.5 * p,
                        format!(
                            "η = 1e-2 not reached with Chebyshev; final η {a:.2e} with, {p:.2e} \
                             without (shown only if at least halved)"
                        ),
                    ),
                    _ => Check::undecided(claim, "no trace"),
                }
            }
        });
    }
    // where the plain iteration ends against y*
    if let Some(t) = c.trace(SolverMethod::Ppd) {
        let (far, vertex) = t
            .positions
            .iter()
            .zip(&c.reference.positions)
            .enumerate()
            .map(|(i, (a, b))| ((*a - *b).length(), i))
            .fold((0.0, 0), |m, x| if x.0 > m.0 { x } else { m });
        text.push_str(&format!(
            "
After {} iterations ours is at most {:.3} mm from `y*` (vertex {vertex}).",
            t.potential.len() - 1,
            far * 1e3
        ));
        let same = c
            .trace(SolverMethod::Descent)
            .map(|d| {
                d.positions
                    .iter()
                    .zip(&t.positions)
                    .map(|(a, b)| (*a - *b).length())
                    .fold(0.0, Real::max)
            })
            .unwrap_or(Real::NAN);
        text.push_str(&format!(
            " Ours and Wang & Yang end {:.2e} mm apart.\n",
            same * 1e3
        ));
    }
    if let (Some(a), Some(p)) = (time(SolverMethod::PpdAnderson), time(SolverMethod::Ppd)) {
        text.push_str(&format!(
            "\nAnderson (not tested in the paper) reaches η = 1e-2 {:.1}× sooner than ours alone \
             (medians).\n",
            p.median() / a.median()
        ));
    }
    Ok((figures, text, checks))
}
