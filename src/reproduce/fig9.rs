//! Fig. 9: `twisting-cylinder`, a tube whose end rings turn in opposite directions at 1 rad/s
//! until it folds onto itself, for the two thicknesses of Table 1 (ξ = 3.2 and 1.6 mm): frames
//! side by side, the intersection certificate of every frame (exact triangle–triangle tests),
//! and the radius of the twisted neck.

use super::data::Table;
use super::measure::neck_radius;
use super::plot::{LinePlot, Series};
use super::sim::{render_tiles, sheet, Sim, Snapshot};
use super::{Check, Context, Figure, Info, Section};
use crate::error::Result;
use crate::math::Real;
use crate::render::sheet::pick_evenly;

/// The experiment.
pub const INFO: Info = Info {
    id: "fig9",
    title: "Fig. 9 — twisting cylinder (thickness, massive self-contact)",
    // quick: 270 s on 2 threads (session 30; 298 s in session 18; in session 14 the tube
    // jammed late in the run, more than 20 min)
    estimate: ("~5 min", "hours"),
};

/// ξ of Table 1 [m].
pub const THICKNESS: [Real; 2] = [0.0032, 0.0016];

/// Frames at 30 fps to the paper's phase difference of 2.39π rad (the ends turn at ±1 rad/s).
const PAPER_FRAMES: usize = 113;

/// Runs it.
pub fn run(ctx: &Context) -> Result<Section> {
    let (resolution, frames, shown, tile) = ctx.scale.pick(
        ([12, 8], 4, 3, (240, 180)),
        ([32, 20], PAPER_FRAMES, 4, (320, 240)),
        ([64, 40], PAPER_FRAMES, 4, (400, 300)),
    );
    ctx.progress.length((THICKNESS.len() * frames) as u64);
    let mut stats = Table::new(&[
        "thickness_m",
        "frame",
        "time_s",
        "phase_rad",
        "intersections",
        "contact_pairs_max",
        "neck_radius_m",
        "iterations",
        "wall_ms",
    ]);
    let mut tiles = Vec::new();
    let mut worst = Vec::new();
    let mut pairs = Vec::new();
    let mut neck_curves = Vec::new();
    let mut summary = (0, 0.0);
    for &xi in &THICKNESS {
        ctx.progress.message(&format!("ξ = {} mm", xi * 1e3));
        let overrides = vec![
            format!("quality={}", if ctx.quick() { "ci" } else { "default" }),
            format!(
                "membrane.mesh.resolution=[{},{}]",
                resolution[0], resolution[1]
            ),
            format!("membrane.thickness={xi}"),
        ];
        let mut sim = Sim::load("twisting-cylinder", &overrides)?;
        let show = pick_evenly(frames + 1, shown);
        let mut snapshots: Vec<Snapshot> = Vec::new();
        let mut max_intersections = sim.intersections();
        let mut max_pairs = 0;
        let mut curve = Vec::new();
        if show.contains(&0) {
            snapshots.push(sim.snapshot(caption(xi, &sim)));
        }
        for frame in 1..=frames {
            let r = sim.advance_frame(&mut |_, _| {})?;
            let intersections = sim.intersections();
            max_intersections = max_intersections.max(intersections);
            max_pairs = max_pairs.max(r.contact_pairs_max);
            let (neck, _) = neck_radius(&sim.state.positions, 20);
            let phase = 2.0 * sim.state.time; // the ends turn at ±1 rad/s
            stats.push(&[
                xi,
                frame as Real,
                sim.state.time,
                phase,
                intersections as Real,
                r.contact_pairs_max as Real,
                neck,
                r.iterations as Real,
                r.seconds * 1e3,
            ]);
            curve.push((phase, neck));
            if show.contains(&frame) {
                snapshots.push(sim.snapshot(caption(xi, &sim)));
            }
            ctx.progress.advance(1);
        }
        worst.push(max_intersections);
        pairs.push(max_pairs);
        neck_curves.push((xi, curve));
        summary = (sim.model.vertex_count(), sim.state.time);
        tiles.extend(render_tiles(&sim, &snapshots, tile));
    }
    let (vertices, time) = summary;
    let (csv, csv_rel) = ctx.file("frames.csv")?;
    stats.write(&csv)?;
    let (png, png_rel) = ctx.file("frames.png")?;
    sheet(
        &tiles,
        shown,
        "twisting-cylinder: rows xi = 3.2 mm and 1.6 mm, ends turning at -1 and +1 rad/s",
    )
    .write_png(&png)
    .map_err(|e| super::io_error(&png, e))?;
    let mut plot = LinePlot::new(
        "twisting cylinder: radius of the neck",
        "phase difference of the end rings [rad]",
        "smallest mean radius over the height [m]",
    );
    for (xi, curve) in &neck_curves {
        plot = plot.with(Series::line(format!("ξ = {} mm", xi * 1e3), curve.clone()));
    }
    let (npng, npng_rel) = ctx.file("neck.png")?;
    plot.write(&npng)?;

    let mut section = Section::new(&INFO);
    section.paper = "Fig. 9 (0.32M vertices, s₀ = 1200, k_b = 0.1 s₀, ξ = 3.2 and 1.6 mm, \
                     phase difference 2.39π rad): the twisted tube folds onto itself under \
                     massive self-contact without intersecting; the thickness ξ sets how thick \
                     the central twisted cylinder stays."
        .into();
    section.setup = format!(
        "`twisting-cylinder` at {}×{} ({vertices} vertices) for {frames} frames (t = {time:.2} s, \
         phase difference {:.2} rad = {:.2}π) per ξ; every frame certified with the exact \
         triangle–triangle test over all non-adjacent pairs (`contact::certify`).",
        resolution[0],
        resolution[1],
        2.0 * time,
        2.0 * time / std::f64::consts::PI
    );
    section.figures.push(Figure {
        image: png_rel,
        caption: "Frames per thickness (same camera)".into(),
        data: vec![csv_rel.clone()],
    });
    section.figures.push(Figure {
        image: npng_rel,
        caption: "Neck radius (smallest slab-mean distance from the axis) against the phase"
            .into(),
        data: vec![csv_rel],
    });
    section.checks.push(Check::new(
        "no frame has an intersecting triangle pair (both thicknesses)",
        worst.iter().all(|&w| w == 0),
        format!(
            "most intersecting pairs in a frame: {} (ξ = 3.2, 1.6 mm), with up to {} contact pairs",
            worst
                .iter()
                .map(|w| w.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            pairs
                .iter()
                .map(|w| w.to_string())
                .collect::<Vec<_>>()
                .join(" and ")
        ),
    ));
    let contact = pairs.iter().all(|&p| p > 0);
    section.checks.push(if contact {
        neck_check(&neck_curves[0].1, &neck_curves[1].1)
    } else {
        Check::undecided(
            NECK_CLAIM,
            format!(
                "the tube did not fold onto itself in {time:.2} s (no contact pairs): run longer"
            ),
        )
    });
    Ok(section)
}

const NECK_CLAIM: &str = "a thicker membrane keeps a thicker twisted neck";

/// The neck claim, decided over the last fifth of the run, frame by frame at the same phase
/// (`thick`, `thin`: (phase, neck radius) per frame of ξ = 3.2 and 1.6 mm): the neck's radius
/// moves by millimetres from frame to frame as folds form and slip, as much as the thickness
/// changes it, so one frame decides nothing (at the quick size the last frame's sign flipped 8
/// times over the last 30 frames). Shown when the thicker neck is the thicker in every frame of
/// the window, not shown when in none, undecided otherwise.
fn neck_check(thick: &[(Real, Real)], thin: &[(Real, Real)]) -> Check {
    let n = thick.len().min(thin.len());
    let window = (n / 5).max(1);
    let differences: Vec<Real> = (n - window..n).map(|f| thick[f].1 - thin[f].1).collect();
    let thicker = differences.iter().filter(|&&d| d > 0.0).count();
    let mean = |c: &[(Real, Real)]| c[n - window..n].iter().map(|p| p.1).sum::<Real>() / window as Real;
    let (lo, hi) = differences
        .iter()
        .fold((Real::INFINITY, Real::NEG_INFINITY), |(a, b), &d| (a.min(d), b.max(d)));
    let evidence = format!(
        "over the last {window} frames (phase {:.2}–{:.2} rad) the neck of ξ = 3.2 mm is the \
         thicker in {thicker} of {window}: mean radius {:.1} mm against {:.1} mm, per-frame \
         difference {:+.1} to {:+.1} mm; at the last frame {:.1} mm against {:.1} mm",
        thick[n - window].0,
        thick[n - 1].0,
        mean(thick) * 1e3,
        mean(thin) * 1e3,
        lo * 1e3,
        hi * 1e3,
        thick[n - 1].1 * 1e3,
        thin[n - 1].1 * 1e3,
    );
    if thicker == window {
        Check::new(NECK_CLAIM, true, evidence)
    } else if thicker == 0 {
        Check::new(NECK_CLAIM, false, evidence)
    } else {
        Check::undecided(NECK_CLAIM, evidence)
    }
}

fn caption(xi: Real, sim: &Sim) -> String {
    format!(
        "xi = {:.1} mm, {:.2} rad",
        xi * 1e3,
        2.0 * sim.state.time
    )
}
