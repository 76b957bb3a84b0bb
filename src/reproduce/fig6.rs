//! Fig. 6: the bending sweep. The antependium of `cloth-on-table` dropped on the table with
//! books for `membrane.bending` = k_b/s₀ = 0, 0.003, 0.03, 0.3: the last frames side by side,
//! and two numbers per value: the mean dihedral angle between adjacent triangles (how much the
//! cloth folds and wrinkles) and how far the overhang hangs below the table top.
//!
//! The overhang's trend is judged to within its noise: one more run per sweep, k_b = 0 on a
//! second jitter of the mesh, measures how much the mesh alone moves it ([`NOISE_SEED`]).
//!
//! Twice: with the default bending length ℓ_b = 7 mm ([`DEFAULT_BENDING_LENGTH`], Table 1's bond
//! length: the paper's bending energy measures bonds in units of the vertex's longest rest bond,
//! so its k_b acts over the bond length), and, for contrast, with ℓ_b = ξ (the plate-theory
//! convention, rigidity k_b ξ², 25 times softer at ξ = 1.4 mm).

use super::data::Table;
use super::measure::{chain, dihedral_angles, monotone_within, Trend};
use super::plot::{LinePlot, Series};
use super::sim::{render_tiles, sheet, Sim};
use super::{Check, Context, Figure, Info, Section};
use crate::error::Result;
use crate::math::Real;
use crate::model::DEFAULT_BENDING_LENGTH;
use crate::render::sheet::Tile;

/// The experiment.
pub const INFO: Info = Info {
    id: "fig6",
    title: "Fig. 6 — bending stiffness sweep (cloth on a table)",
    estimate: ("~4 min", "~1 h"),
};

/// k_b / s₀ of Table 1.
pub const BENDING: [Real; 4] = [0.0, 0.003, 0.03, 0.3];

/// Smallest relative change of each measure across the sweep for a visible effect.
const VISIBLE: Real = 0.1;

/// The scene's thickness ξ [m] (the contrast sweep's ℓ_b).
const THICKNESS: Real = 0.0014;

/// Relative noise allowed in the fold measure's trend (runs at neighbouring k_b differ by
/// this much from contact and friction events alone).
const FOLD_NOISE: Real = 0.01;

/// The jitter seed of the second mesh that measures the overhang's noise: the scene's cloth
/// (seed 11) and this one at k_b = 0, whose overhangs differ by what a change of the mesh
/// alone does (session 27, seeds 11–15 at the quick size: 137.8–159.7 mm at k_b = 0, and the
/// step to k_b = 0.003 s₀ on the same mesh +1.6, +6.7, −0.9, +0.9, −5.9 mm: inside it).
const NOISE_SEED: u64 = 12;

/// Height of the table top in `cloth-on-table` [m].
const TABLE_TOP: Real = 0.725;

/// Most frames at the end of a run that the overhang is averaged over (0.5 s): at 2 s the drape
/// still holds ~1 mJ of kinetic energy, its corners swinging by millimetres, so one
/// snapshot of the lowest point compares phases of a swing rather than drapes.
const HANG_FRAMES: usize = 30;

/// The lowest point below the table top now [m].
fn hang_below_table(sim: &Sim) -> Real {
    let lowest = sim
        .state
        .positions
        .iter()
        .map(|p| p.y)
        .fold(Real::INFINITY, Real::min);
    TABLE_TOP - lowest
}

/// One sweep's results.
struct Sweep {
    label: String,
    folds: Vec<Real>,
    hangs: Vec<Real>,
    tiles: Vec<Tile>,
    /// The overhang at k_b = 0 on the second mesh ([`NOISE_SEED`]).
    noise_hang: Real,
}

impl Sweep {
    /// The overhang's noise: what another jitter of the same cloth's mesh changes at k_b = 0.
    fn hang_noise(&self) -> Real {
        (self.noise_hang - self.hangs[0]).abs()
    }
}

/// Runs it.
pub fn run(ctx: &Context) -> Result<Section> {
    // quick: 2 s, where the drape has settled to ~1 mJ of kinetic energy (at 1 s it still
    // held 4–11 mJ, the overhang falling at ~0.2 m/s, and the measures of one snapshot of a
    // moving cloth were not monotone in k_b: session 18)
    let (resolution, frames, tile) = ctx.scale.pick(
        ([12, 9], 6, (240, 150)),
        ([40, 30], 120, (400, 250)),
        ([54, 40], 90, (480, 300)),
    );
    let lengths: [Option<Real>; 2] = [None, Some(THICKNESS)];
    ctx.progress
        .length((lengths.len() * (BENDING.len() + 1) * (frames + 1)) as u64);
    let mut table = Table::new(&[
        "bending_length_m",
        "bending_over_s0",
        "k_b_N_per_m",
        "mean_dihedral_deg",
        "max_dihedral_deg",
        "hang_below_table_m",
        "hang_below_table_mean_m",
        "lowest_point_m",
        "kinetic_energy_J",
        "seconds",
    ]);
    let mut sweeps = Vec::new();
    // the overhang averaged over the run's last frames (HANG_FRAMES)
    let hang_frames = HANG_FRAMES.min(frames.div_ceil(4)).max(1);
    let (mut vertices, mut time, mut thickness) = (0, 0.0, 0.0);
    for length in lengths {
        let mut sweep = Sweep {
            label: match length {
                None => format!(
                    "ℓ_b = {:.0} mm (default: Table 1's bond length)",
                    DEFAULT_BENDING_LENGTH * 1e3
                ),
                Some(l) => format!("ℓ_b = ξ = {:.1} mm (plate convention)", l * 1e3),
            },
            folds: Vec::new(),
            hangs: Vec::new(),
            tiles: Vec::new(),
            noise_hang: Real::NAN,
        };
        // each k_b on the scene's mesh, then k_b = 0 on the second mesh (the overhang's noise)
        let runs = BENDING.iter().map(|&kb| (kb, None)).chain([(0.0, Some(NOISE_SEED))]);
        for (kb, seed) in runs {
            ctx.progress.message(&format!("k_b = {kb} s₀, {}", sweep.label));
            let mut overrides = vec![
                format!("quality={}", if ctx.quick() { "ci" } else { "default" }),
                format!(
                    "membrane.mesh.resolution=[{},{}]",
                    resolution[0], resolution[1]
                ),
                format!("membrane.bending={kb}"),
            ];
            if let Some(l) = length {
                overrides.push(format!("membrane.bending_length={l}"));
            }
            if let Some(seed) = seed {
                overrides.push(format!("membrane.mesh.seed={seed}"));
            }
            let mut sim = Sim::load("cloth-on-table", &overrides)?;
            let clock = std::time::Instant::now();
            sim.run_frames(ctx, frames - hang_frames)?;
            let mut hang_sum = 0.0;
            for _ in 0..hang_frames {
                sim.run_frames(ctx, 1)?;
                hang_sum += hang_below_table(&sim);
            }
            let hang_mean = hang_sum / hang_frames as Real;
            ctx.progress.advance(1);
            if seed.is_some() {
                sweep.noise_hang = hang_mean;
                continue;
            }
            let seconds = clock.elapsed().as_secs_f64();
            let (mean, max) = dihedral_angles(&sim.state.positions, &sim.model.triangles);
            let hang = hang_below_table(&sim);
            let lowest = TABLE_TOP - hang;
            let membrane = sim.model.membranes[0];
            table.push(&[
                membrane.bending_length,
                kb,
                kb * membrane.material.s0(),
                mean.to_degrees(),
                max.to_degrees(),
                hang,
                hang_mean,
                lowest,
                sim.state.kinetic_energy(&sim.model),
                seconds,
            ]);
            sweep.folds.push(mean.to_degrees());
            sweep.hangs.push(hang_mean);
            vertices = sim.model.vertex_count();
            time = sim.state.time;
            thickness = membrane.thickness;
            let caption = match length {
                None => format!(
                    "k_b = {kb} s0, l_b = {:.0} mm",
                    DEFAULT_BENDING_LENGTH * 1e3
                ),
                Some(_) => format!("k_b = {kb} s0, l_b = xi"),
            };
            let snapshot = sim.snapshot(caption);
            sweep.tiles.extend(render_tiles(&sim, &[snapshot], tile));
        }
        sweeps.push(sweep);
    }
    let (csv, csv_rel) = ctx.file("bending.csv")?;
    table.write(&csv)?;
    let tiles: Vec<Tile> = sweeps.iter().flat_map(|s| s.tiles.clone()).collect();
    let (png, png_rel) = ctx.file("frames.png")?;
    sheet(
        &tiles,
        BENDING.len(),
        &format!("cloth-on-table at t = {time:.2} s: k_b = 0, 0.003, 0.03, 0.3 s0"),
    )
    .write_png(&png)
    .map_err(|e| super::io_error(&png, e))?;
    // the measures against k_b (0 drawn at the left end of a linear axis)
    let points = |values: &[Real]| -> Vec<(Real, Real)> {
        BENDING.iter().copied().zip(values.iter().copied()).collect()
    };
    let mut fold_plot = LinePlot::new(
        "cloth-on-table: fold measure against bending stiffness",
        "k_b / s₀",
        "mean dihedral angle between adjacent triangles [°]",
    );
    let mut hang_plot = LinePlot::new(
        "cloth-on-table: overhang against bending stiffness",
        "k_b / s₀",
        "lowest point below the table top, mean of the last frames [m]",
    );
    for s in &sweeps {
        fold_plot = fold_plot.with(Series::line(s.label.clone(), points(&s.folds)).with_markers());
        hang_plot = hang_plot.with(Series::line(s.label.clone(), points(&s.hangs)).with_markers());
    }
    let (fold_png, fold_rel) = ctx.file("dihedral.png")?;
    fold_plot.write(&fold_png)?;
    let (hang_png, hang_rel) = ctx.file("hang.png")?;
    hang_plot.write(&hang_png)?;

    let mut section = Section::new(&INFO);
    section.paper = "Fig. 6 (s₀ = 8000, k_b = 0, 0.003, 0.03, 0.3 × s₀, Table 1): a larger k_b \
                     brings more resistance to folding and buckling — fewer, wider folds; the \
                     stretching and bending parameters act independently."
        .into();
    section.setup = format!(
        "`cloth-on-table` at {}×{} ({vertices} vertices, s₀ = 8000 N/m), {frames} frames \
         (t = {time:.2} s) per value of `membrane.bending`, the folds measured on the last frame and \
         the overhang averaged over the last {hang_frames} frames; once \
         with the default bending length ℓ_b = {:.0} mm, Table 1's bond length (the paper's \
         Eq. 41 measures bonds in units of the longest rest bond, so its k_b acts over that \
         length; rigidity k_b ℓ_b², the same at every resolution: docs/scenes.md, \"Bending\"), \
         and once, for contrast, with `membrane.bending_length` = ξ = {:.1} mm (plate theory's \
         convention). A visible effect: each measure monotone in k_b and changed by at least \
         {:.0} % across the sweep; the overhang to within its noise, measured by one more run \
         per sweep at k_b = 0 on a second jitter of the mesh (seed {NOISE_SEED}).",
        resolution[0],
        resolution[1],
        DEFAULT_BENDING_LENGTH * 1e3,
        thickness * 1e3,
        VISIBLE * 1e2,
    );
    section.figures.push(Figure {
        image: png_rel,
        caption: "Last frame per k_b (same camera); top row ℓ_b = 7 mm (default), bottom row \
                  ℓ_b = ξ"
            .into(),
        data: vec![csv_rel.clone()],
    });
    section.figures.push(Figure {
        image: fold_rel,
        caption: "Mean dihedral angle between adjacent triangles against k_b/s₀".into(),
        data: vec![csv_rel.clone()],
    });
    section.figures.push(Figure {
        image: hang_rel,
        caption: "Lowest point of the cloth below the table top against k_b/s₀".into(),
        data: vec![csv_rel],
    });
    for s in &sweeps {
        let fold_change = relative_change(&s.folds);
        let hang_change = relative_change(&s.hangs);
        section.checks.push(Check::new(
            format!(
                "{}: a stiffer k_b folds less (mean dihedral angle decreases in k_b, to within \
                 {:.0} % noise, and by at least {:.0} % across the sweep)",
                s.label,
                FOLD_NOISE * 1e2,
                VISIBLE * 1e2
            ),
            monotone_within(&s.folds, Trend::Decreasing, FOLD_NOISE) && fold_change >= VISIBLE,
            format!(
                "mean dihedral angle for k_b/s₀ = 0, 0.003, 0.03, 0.3: {} ({:+.0} %)",
                chain(&s.folds, |v| format!("{v:.2}°")),
                -fold_change * 1e2
            ),
        ));
        let scale = s.hangs.iter().fold(0.0 as Real, |m, v| m.max(v.abs()));
        let noise = s.hang_noise();
        section.checks.push(Check::new(
            format!(
                "{}: a stiffer k_b resists draping (the overhang hangs less far down, to within \
                 the noise of the mesh, and by at least {:.0} % across the sweep)",
                s.label,
                VISIBLE * 1e2
            ),
            monotone_within(&s.hangs, Trend::Decreasing, noise / scale)
                && hang_change >= VISIBLE,
            format!(
                "lowest point below the table top, mean of the last {hang_frames} frames: {} \
                 ({:+.0} %); noise: at k_b = 0 the cloth on a second mesh (jitter seed \
                 {NOISE_SEED}) hangs {:.1} mm, {:.1} mm ({:.1} %) from the first",
                chain(&s.hangs, |v| format!("{:.1} mm", v * 1e3)),
                -hang_change * 1e2,
                s.noise_hang * 1e3,
                noise * 1e3,
                noise / scale * 1e2
            ),
        ));
    }
    // why the contrast sweep hardly moves the overhang: the rigidity is k_b ℓ_b², so its
    // stiffest run is the default sweep at a 25× smaller k_b, between two of its runs
    if let [default, contrast] = sweeps.as_slice() {
        section.checks.push(rigidity_bracket(default, contrast));
    }
    Ok(section)
}

/// The contrast sweep is the default sweep at the same rigidity `k_b ℓ_b²`: its stiffest run
/// (k_b = 0.3 s₀ at ℓ_b = ξ, the rigidity of `k_b (ξ/ℓ_b)²` at the default ℓ_b) folds and hangs
/// between the default sweep's two runs that bracket that k_b, the overhang to within the
/// mesh's noise and the folds to within [`FOLD_NOISE`].
fn rigidity_bracket(default: &Sweep, contrast: &Sweep) -> Check {
    let stiffest = BENDING[BENDING.len() - 1];
    let equivalent = stiffest * (THICKNESS / DEFAULT_BENDING_LENGTH).powi(2);
    let claim = format!(
        "{0}: the sweep is the default one at the same rigidity k_b ℓ_b² — its stiffest run \
         (k_b = {stiffest} s₀, the rigidity of k_b = {equivalent:.4} s₀ at ℓ_b = {1:.0} mm) \
         folds and hangs between the default sweep's runs that bracket that k_b (the overhang \
         to within the noise of the mesh, the folds to within {2:.0} %), so its overhang \
         moving by less than {3:.0} % is the convention's softness, not a missing effect",
        contrast.label,
        DEFAULT_BENDING_LENGTH * 1e3,
        FOLD_NOISE * 1e2,
        VISIBLE * 1e2
    );
    let Some(upper) = BENDING.iter().position(|&kb| kb >= equivalent).filter(|&i| i > 0) else {
        return Check::undecided(claim, "no two runs of the default sweep bracket that k_b");
    };
    let lower = upper - 1;
    let last = |values: &[Real]| values.last().copied().unwrap_or(Real::NAN);
    let within = |value: Real, a: Real, b: Real, slack: Real| {
        value >= a.min(b) - slack && value <= a.max(b) + slack
    };
    let (fold, hang) = (last(&contrast.folds), last(&contrast.hangs));
    let (fold_a, fold_b) = (default.folds[lower], default.folds[upper]);
    let (hang_a, hang_b) = (default.hangs[lower], default.hangs[upper]);
    let hang_noise = default.hang_noise();
    let fold_noise = FOLD_NOISE * fold_a.abs().max(fold_b.abs());
    let shown = within(fold, fold_a, fold_b, fold_noise) && within(hang, hang_a, hang_b, hang_noise);
    Check::new(
        claim,
        shown,
        format!(
            "k_b = {stiffest} s₀ at ℓ_b = ξ: {fold:.2}°, {:.1} mm; the default sweep at k_b = {} \
             and {} s₀: {fold_a:.2}° and {fold_b:.2}°, {:.1} mm and {:.1} mm (noise of the \
             overhang {:.1} mm)",
            hang * 1e3,
            BENDING[lower],
            BENDING[upper],
            hang_a * 1e3,
            hang_b * 1e3,
            hang_noise * 1e3
        ),
    )
}

/// How far the last value fell below the first, as a fraction of the first (negative: it rose).
fn relative_change(values: &[Real]) -> Real {
    match (values.first(), values.last()) {
        (Some(&a), Some(&b)) if a.abs() > 0.0 => (a - b) / a.abs(),
        _ => Real::NAN,
    }
}
