//! Runs a scene frame by frame and writes its outputs: the resolved `scene.toml`, one mesh per
//! frame, the `animation.pc2` point cache and `stats.jsonl`. Every file is written atomically;
//! nothing non-finite is ever written (a diverging run stops with an error naming the frame and
//! the vertex). No printing here: progress goes to a callback.

use crate::contact::certify;
use crate::error::{Error, Result};
use crate::io::{write_atomic, FrameStats, FrameWriter, MeshFormat, StatsLog};
use crate::math::{Real, Vec3};
use crate::model::{Model, State};
use crate::scene::{InitialCheck, LoadedScene};
use crate::solver::{vertex_terms_at, Solver, StepReport, StepTimings};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Options of a run beyond the scene itself.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output directory.
    pub out_dir: PathBuf,
    /// Frames to simulate (default: the scene's `output.frames`).
    pub frames: Option<usize>,
    /// Mesh format (default: the scene's `output.format`).
    pub format: Option<MeshFormat>,
    /// Certify every frame: add `intersections` (intersecting non-adjacent triangle pairs of
    /// all membranes, exact test) and `min_distance` (between non-adjacent primitives; `null`
    /// when there is no such pair) to each line of `stats.jsonl`.
    pub certify: bool,
}

/// What a finished (or interrupted) run did.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// Frames written after frame 0.
    pub frames: usize,
    /// True when a stop was requested before the last frame.
    pub interrupted: bool,
    /// Wall-clock seconds of simulation (outputs included).
    pub wall_seconds: Real,
    /// Vertices simulated.
    pub vertices: usize,
    /// Where the outputs are.
    pub out_dir: PathBuf,
    /// Warnings raised before the first step (e.g. allowed initial intersections).
    pub warnings: Vec<String>,
}

/// Simulates `loaded`, writing into `options.out_dir`; `stop` is polled after every frame;
/// `progress` sees each frame's statistics and the total frame count. Warnings (see
/// [`run_scene_with_warnings`]) are collected in [`RunSummary::warnings`].
pub fn run_scene(
    loaded: &LoadedScene,
    options: &RunOptions,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&FrameStats, usize),
) -> Result<RunSummary> {
    let mut warnings = Vec::new();
    let mut summary =
        run_scene_with_warnings(loaded, options, stop, progress, &mut |w| warnings.push(w))?;
    summary.warnings = warnings;
    Ok(summary)
}

/// [`run_scene`], handing each warning to `warn` as soon as it is known (before the first
/// step), so that a caller can show it before a long run.
///
/// The initial configuration is checked first
/// ([`LoadedScene::check_initial_intersections`]): intersecting membranes are an error, or a
/// warning with `solver.contact.initial_intersections = "allow"` or self-contact off. Nothing
/// is written when it fails.
pub fn run_scene_with_warnings(
    loaded: &LoadedScene,
    options: &RunOptions,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&FrameStats, usize),
    warn: &mut dyn FnMut(String),
) -> Result<RunSummary> {
    let started = Instant::now();
    let scene = &loaded.scene;
    let frames = options.frames.unwrap_or(scene.output.frames);
    let format = options.format.unwrap_or(scene.output.format);
    let built = loaded.build()?;
    if let InitialCheck::Warning(w) = loaded.check_initial_intersections(&built)? {
        warn(w);
    }
    let certify_triangles = options.certify.then(|| built.triangles.clone());
    let (model, mut state) = (built.model, built.state);
    let dir = &options.out_dir;
    std::fs::create_dir_all(dir).map_err(|e| output_error(dir, e))?;
    write_atomic(&dir.join("scene.toml"), loaded.resolved.as_bytes())
        .map_err(|e| output_error(&dir.join("scene.toml"), e))?;
    let mut writer = FrameWriter::create(
        dir,
        format,
        built.triangles,
        model.vertex_count(),
        scene.output.frame_rate,
    )?;
    let mut stats_log = StatsLog::create_in(dir)?;
    let mut solver = Solver::new(&model, scene.solver_params(), &state);
    let steps_per_frame = scene.steps_per_frame();

    let mut first = frame_stats(&model, &state, 0, 0.0, 0, 0, 0.0);
    StepTotals::default().write_into(&mut first);
    if let Some(triangles) = &certify_triangles {
        certify_into(&mut first, &state.positions, triangles);
    }
    writer.write_frame(0, &state.positions)?;
    stats_log.push(&first)?;
    progress(&first, frames);

    let mut interrupted = false;
    let mut written = 0;
    for frame in 1..=frames {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let frame_start = Instant::now();
        let mut totals = StepTotals::default();
        let mut residual = 0.0;
        for _ in 0..steps_per_frame {
            let report = solver
                .step(&model, &mut state)
                .map_err(|e| Error::Diverged(format!("frame {frame}: {e}")))?;
            totals.add(&report);
            residual = report.residual;
        }
        let wall_ms = frame_start.elapsed().as_secs_f64() * 1e3;
        let mut stats = frame_stats(
            &model,
            &state,
            frame,
            wall_ms,
            steps_per_frame,
            totals.iterations,
            residual,
        );
        totals.write_into(&mut stats);
        if let Some(triangles) = &certify_triangles {
            certify_into(&mut stats, &state.positions, triangles);
        }
        if let Some((field, value)) = stats.first_non_finite() {
            return Err(Error::Diverged(format!(
                "frame {frame}: {field} became {value}; nothing of this frame was written"
            )));
        }
        writer.write_frame(frame, &state.positions)?;
        stats_log.push(&stats)?;
        written = frame;
        progress(&stats, frames);
    }
    writer.finish()?;
    Ok(RunSummary {
        frames: written,
        interrupted,
        wall_seconds: started.elapsed().as_secs_f64(),
        vertices: model.vertex_count(),
        out_dir: dir.clone(),
        warnings: Vec::new(),
    })
}

/// The keys every line of `stats.jsonl` has beyond [`FrameStats`]'s fixed fields.
pub const STEP_STATS_KEYS: [&str; 7] = [
    "obstacle_contacts",
    "contact_pairs",
    "clamped_vertices",
    "global_ms",
    "broad_phase_ms",
    "ccd_ms",
    "local_ms",
];

/// The keys `run --certify` adds to every line of `stats.jsonl`.
pub const CERTIFY_KEYS: [&str; 2] = ["intersections", "min_distance"];

/// The step reports of one frame, summed (or maxed) as `stats.jsonl` records them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTotals {
    /// Global iterations, summed.
    pub iterations: usize,
    /// Obstacle contacts at the end of the frame's last step.
    pub obstacle_contacts: usize,
    /// Self-contact pairs: the largest `StepReport::contact_pairs` of the frame's steps.
    pub contact_pairs: usize,
    /// Vertices clamped by the final CCD pass, summed over the steps.
    pub clamped_vertices: usize,
    /// Time by phase, summed over the steps [s].
    pub timings: StepTimings,
}

impl StepTotals {
    /// Adds one step's report.
    pub fn add(&mut self, report: &StepReport) {
        self.iterations += report.iterations;
        self.obstacle_contacts = report.obstacle_contacts;
        self.contact_pairs = self.contact_pairs.max(report.contact_pairs);
        self.clamped_vertices += report.clamped_vertices;
        self.timings += report.timings;
    }

    /// Writes the [`STEP_STATS_KEYS`] into `stats.extra` (times in ms).
    pub fn write_into(&self, stats: &mut FrameStats) {
        let t = &self.timings;
        let values = [
            Value::from(self.obstacle_contacts),
            Value::from(self.contact_pairs),
            Value::from(self.clamped_vertices),
            Value::from(t.global * 1e3),
            Value::from(t.broad_phase * 1e3),
            Value::from(t.ccd * 1e3),
            Value::from(t.local * 1e3),
        ];
        for (key, value) in STEP_STATS_KEYS.iter().zip(values) {
            stats.extra.insert((*key).into(), value);
        }
    }
}

/// Adds [`CERTIFY_KEYS`] to `stats`: the intersecting non-adjacent triangle pairs and the
/// minimum non-adjacent primitive distance of `positions` (`null` when there is no such pair).
pub fn certify_into(stats: &mut FrameStats, positions: &[Vec3], triangles: &[[u32; 3]]) {
    let pairs = certify::intersecting_pairs(positions, triangles).len();
    let distance = certify::min_distance(positions, triangles);
    stats
        .extra
        .insert("intersections".into(), Value::from(pairs));
    stats.extra.insert(
        "min_distance".into(),
        if distance.is_finite() {
            Value::from(distance)
        } else {
            Value::Null
        },
    );
}

/// The per-frame numbers of `stats.jsonl`.
pub fn frame_stats(
    model: &Model,
    state: &State,
    frame: usize,
    wall_ms: Real,
    steps: usize,
    iterations: usize,
    residual: Real,
) -> FrameStats {
    let terms = vertex_terms_at(model, &state.positions);
    FrameStats {
        frame,
        time: state.time,
        wall_ms,
        steps,
        iterations,
        residual,
        kinetic_energy: state.kinetic_energy(model),
        elastic_energy: terms.iter().map(|t| t.energy).sum(),
        min_height: state
            .positions
            .iter()
            .map(|p| p.y)
            .fold(Real::INFINITY, Real::min),
        max_stretch: terms.iter().map(|t| t.max_stretch).fold(0.0, Real::max),
        extra: Default::default(),
    }
}

fn output_error(path: &Path, e: std::io::Error) -> Error {
    Error::Output(crate::io::IoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
