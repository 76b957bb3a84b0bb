//! Runs a scene frame by frame and writes its outputs: the resolved `scene.toml` (with a
//! `[provenance]` table), one mesh per frame, the `animation.pc2` point cache, `stats.jsonl` and
//! `checkpoint.bin` ([`checkpoint`]), from which [`load_resume`] + [`RunOptions::resume`]
//! continue a stopped run. Every file is written atomically; nothing non-finite is ever written
//! (a diverging run stops with an error naming the frame and the vertex). No printing here:
//! progress goes to a callback.

pub mod check;
pub mod checkpoint;
pub mod simulation;

use crate::contact::certify;
use crate::error::{Error, Result};
use crate::gpu::Stepper;
use crate::io::{write_atomic, FrameStats, FrameWriter, MeshFormat, StatsLog};
use crate::math::{Real, Vec3};
use crate::model::{Model, State};
use crate::scene::{InitialCheck, LoadedScene, Scene};
use crate::solver::{vertex_terms_at, Solver, StepReport, StepTimings};
use checkpoint::Checkpoint;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// The pericloth version (`Cargo.toml`).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// The git commit the program was built from (`build.rs`; `unknown` without git).
pub const GIT_COMMIT: &str = env!("PERICLOTH_GIT_COMMIT");

/// How a run was made: recorded as the `[provenance]` table of its `scene.toml` and on every
/// line of `stats.jsonl` ([`PROVENANCE_STATS_KEYS`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Provenance {
    /// pericloth's version.
    pub version: String,
    /// The git commit it was built from.
    pub commit: String,
    /// `solver.method`.
    pub method: String,
    /// `solver.integrator`.
    pub integrator: String,
    /// Worker threads of the pool the run uses.
    pub threads: usize,
    /// Where the simulation runs: `cpu`, or `gpu: ` and the adapter.
    pub backend: String,
}

/// The provenance keys of every `stats.jsonl` line.
pub const PROVENANCE_STATS_KEYS: [&str; 6] = [
    "pericloth_version",
    "git_commit",
    "solver_method",
    "solver_integrator",
    "threads",
    "backend",
];

impl Provenance {
    /// This program running `scene` on the current rayon pool.
    pub fn current(scene: &Scene) -> Self {
        Provenance {
            version: VERSION.into(),
            commit: GIT_COMMIT.into(),
            method: scene.solver.method.name().into(),
            integrator: scene.solver.integrator.name().into(),
            threads: rayon::current_num_threads(),
            backend: "cpu".into(),
        }
    }

    /// `[provenance]` as TOML, to append to a resolved scene (which has no such key: loading
    /// drops it, [`crate::scene::PROVENANCE_KEY`]).
    pub fn toml_table(&self) -> String {
        let mut outer = toml::Table::new();
        outer.insert(
            crate::scene::PROVENANCE_KEY.into(),
            toml::Value::try_from(self).unwrap_or_else(|_| toml::Value::Table(Default::default())),
        );
        format!(
            "\n# How this run was made (ignored when the scene is loaded)\n{}",
            toml::to_string(&outer).unwrap_or_default()
        )
    }

    /// Adds the [`PROVENANCE_STATS_KEYS`] to `stats.extra`.
    pub fn write_into(&self, stats: &mut FrameStats) {
        let values = [
            Value::from(self.version.as_str()),
            Value::from(self.commit.as_str()),
            Value::from(self.method.as_str()),
            Value::from(self.integrator.as_str()),
            Value::from(self.threads),
            Value::from(self.backend.as_str()),
        ];
        for (key, value) in PROVENANCE_STATS_KEYS.iter().zip(values) {
            stats.extra.insert((*key).into(), value);
        }
    }
}

/// A rayon pool of `threads` workers (default: one per core) to run a simulation inside
/// (`ThreadPool::install`: a step's parallel loops must start on a worker of the pool, see
/// ARCHITECTURE.md, "Parallelism"). `Some(0)` is refused.
pub fn thread_pool(threads: Option<usize>) -> std::result::Result<rayon::ThreadPool, String> {
    if threads == Some(0) {
        return Err("the thread count must be ≥ 1".into());
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| match threads {
            Some(n) => format!("cannot start {n} threads: {e}"),
            None => format!("cannot start the worker threads: {e}"),
        })
}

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
    /// Continue the run in `out_dir` from this checkpoint ([`load_resume`]) instead of
    /// starting one: `frames` is then the total to reach (default: the checkpoint's), `format`
    /// must be the run's (default), `certify` adds to the run's.
    pub resume: Option<Arc<Checkpoint>>,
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
    /// The checkpoint's frame when the run was resumed.
    pub resumed_from: Option<usize>,
}

/// Opens the run in `dir` for resuming: its checkpoint ([`checkpoint::read`]) and its
/// `scene.toml`, loaded with the scene's original base directory. Errors name the file and
/// what is wrong: no or a damaged checkpoint, no `scene.toml`, a scene changed since the
/// checkpoint was written (its hash differs).
pub fn load_resume(dir: &Path) -> Result<(LoadedScene, Checkpoint)> {
    let ck = checkpoint::read(dir)?;
    let (value, source) = read_run_scene(dir)?;
    let loaded = crate::scene::resolve(value, &source, &[], ck.base_dir.clone())?;
    check_scene_hash(&loaded, &ck, dir)?;
    Ok((loaded, ck))
}

/// The parsed `scene.toml` of the run in `dir` (resolved, so presets and overrides are in
/// it) and its path for messages.
pub fn read_run_scene(dir: &Path) -> Result<(toml::Value, String)> {
    let path = dir.join("scene.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        Error::Scene(format!(
            "{}: cannot read the run's scene: {e}",
            path.display()
        ))
    })?;
    let value = toml::Value::Table(
        text.parse::<toml::Table>()
            .map_err(|e| Error::Scene(format!("{}: {e}", path.display())))?,
    );
    Ok((value, path.display().to_string()))
}

fn check_scene_hash(loaded: &LoadedScene, ck: &Checkpoint, dir: &Path) -> Result<()> {
    let hash = checkpoint::scene_hash(&loaded.resolved);
    if hash != ck.scene_hash {
        return Err(Error::Scene(format!(
            "{}: the scene is not the one {} was written for (scene hash {hash:016x}, the \
             checkpoint's {:016x}): a run resumes only with the scene it started with",
            loaded.label(),
            dir.join(checkpoint::CHECKPOINT_FILE_NAME).display(),
            ck.scene_hash
        )));
    }
    Ok(())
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
    let dir = &options.out_dir;
    let resume = options.resume.as_deref();
    if let Some(ck) = resume {
        check_scene_hash(loaded, ck, dir)?;
        if let Some(f) = options.format.filter(|&f| f != ck.format) {
            return Err(Error::Scene(format!(
                "--format {f:?} differs from the run's {:?}: a resumed run keeps its format",
                ck.format
            )));
        }
        if ck.version != VERSION || ck.commit != GIT_COMMIT {
            warn(format!(
                "{} was written by pericloth {} (commit {}), this is {VERSION} (commit \
                 {GIT_COMMIT}): the resumed frames may differ from an uninterrupted run",
                dir.join(checkpoint::CHECKPOINT_FILE_NAME).display(),
                ck.version,
                ck.commit
            ));
        }
    }
    let frames = options
        .frames
        .unwrap_or(resume.map_or(scene.output.frames, |ck| ck.target_frames));
    let format = resume.map_or(options.format.unwrap_or(scene.output.format), |ck| {
        ck.format
    });
    let certify = options.certify || resume.is_some_and(|ck| ck.certify);
    let built = loaded.build()?;
    if resume.is_none() {
        if let InitialCheck::Warning(w) = loaded.check_initial_intersections(&built)? {
            warn(w);
        }
    }
    let certify_triangles = certify.then(|| built.triangles.clone());
    let (model, mut state) = (built.model, built.state);
    let mut stepper = Stepper::new(&model, scene.solver_params(), &state, None)
        .map_err(|e| Error::Scene(format!("solver.backend: {e}")))?;
    if let Some(note) = stepper.note.take() {
        warn(note);
    }
    let mut provenance = Provenance::current(scene);
    provenance.backend = stepper.backend();
    let steps_per_frame = scene.steps_per_frame();
    let n = model.vertex_count();
    let mut summary = RunSummary {
        frames: 0,
        interrupted: false,
        wall_seconds: 0.0,
        vertices: n,
        out_dir: dir.clone(),
        warnings: Vec::new(),
        resumed_from: resume.map(|ck| ck.frame),
    };
    let checkpoint_of = |frame: usize, state: &State, solver: &Solver| Checkpoint {
        scene_hash: checkpoint::scene_hash(&loaded.resolved),
        frame,
        target_frames: frames,
        format,
        certify,
        base_dir: std::path::absolute(&loaded.base_dir).unwrap_or(loaded.base_dir.clone()),
        version: VERSION.into(),
        commit: GIT_COMMIT.into(),
        time: state.time,
        positions: state.positions.clone(),
        velocities: state.velocities.clone(),
        solver: solver.persistent_state(),
    };

    let (mut writer, mut stats_log, first_frame) = match resume {
        Some(ck) => {
            let ck_path = dir.join(checkpoint::CHECKPOINT_FILE_NAME);
            let bad = |message: String| {
                Error::Output(crate::io::IoError::Read {
                    path: ck_path.clone(),
                    message,
                })
            };
            if ck.positions.len() != n {
                return Err(bad(format!(
                    "holds {} vertices, the scene has {n}",
                    ck.positions.len()
                )));
            }
            if frames < ck.frame {
                return Err(Error::Scene(format!(
                    "--frames {frames} is before the checkpoint's frame {}: nothing to resume",
                    ck.frame
                )));
            }
            stepper
                .solver
                .restore_persistent_state(ck.solver.clone())
                .map_err(bad)?;
            state.positions.clone_from(&ck.positions);
            state.velocities.clone_from(&ck.velocities);
            state.time = ck.time;
            stepper.set_state(&state);
            summary.frames = ck.frame;
            if frames == ck.frame {
                summary.wall_seconds = started.elapsed().as_secs_f64();
                return Ok(summary); // already there: nothing is touched
            }
            let writer = FrameWriter::resume(
                dir,
                format,
                built.triangles,
                n,
                scene.output.frame_rate,
                ck.frame,
            )?;
            let stats_log = StatsLog::resume(&dir.join(crate::io::STATS_FILE_NAME), ck.frame)?;
            (writer, stats_log, ck.frame + 1)
        }
        None => {
            std::fs::create_dir_all(dir).map_err(|e| output_error(dir, e))?;
            let scene_text = format!("{}{}", loaded.resolved, provenance.toml_table());
            write_atomic(&dir.join("scene.toml"), scene_text.as_bytes())
                .map_err(|e| output_error(&dir.join("scene.toml"), e))?;
            let mut writer =
                FrameWriter::create(dir, format, built.triangles, n, scene.output.frame_rate)?;
            let mut stats_log = StatsLog::create_in(dir)?;
            let mut first = frame_stats(&model, &state, 0, 0.0, 0, 0, 0.0);
            energy_into(&mut first, &model, &state, &stepper.solver);
            StepTotals::default().write_into(&mut first);
            if let Some(triangles) = &certify_triangles {
                certify_into(&mut first, &state.positions, triangles);
            }
            provenance.write_into(&mut first);
            writer.write_frame(0, &state.positions)?;
            stats_log.push(&first)?;
            checkpoint::write(dir, &checkpoint_of(0, &state, &stepper.solver))?;
            progress(&first, frames);
            (writer, stats_log, 1)
        }
    };

    for frame in first_frame..=frames {
        if stop.load(Ordering::Relaxed) {
            summary.interrupted = true;
            break;
        }
        let frame_start = Instant::now();
        let mut totals = StepTotals::default();
        let mut residual = 0.0;
        let reports = stepper
            .advance(&model, &mut state, steps_per_frame)
            .map_err(|e| Error::Diverged(format!("frame {frame}: {e}")))?;
        for report in &reports {
            totals.add(report, stepper.solver.params.force_tolerance);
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
        energy_into(&mut stats, &model, &state, &stepper.solver);
        totals.write_into(&mut stats);
        if let Some(triangles) = &certify_triangles {
            certify_into(&mut stats, &state.positions, triangles);
        }
        provenance.write_into(&mut stats);
        if let Some((field, value)) = stats.first_non_finite() {
            return Err(Error::Diverged(format!(
                "frame {frame}: {field} became {value}; nothing of this frame was written"
            )));
        }
        writer.write_frame(frame, &state.positions)?;
        stats_log.push(&stats)?;
        // last: a checkpoint at frame k means every output of frame k is on disk
        checkpoint::write(dir, &checkpoint_of(frame, &state, &stepper.solver))?;
        summary.frames = frame;
        progress(&stats, frames);
    }
    writer.finish()?;
    summary.wall_seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// The keys every line of `stats.jsonl` has beyond [`FrameStats`]'s fixed fields.
pub const STEP_STATS_KEYS: [&str; 16] = [
    "linear_iterations",
    "force_residual",
    "force_residual_mean",
    "steps_at_cap",
    "steps_unsolved",
    "steps_split",
    "obstacle_contacts",
    "contact_pairs",
    "candidate_pairs",
    "clamped_vertices",
    "strain_limited",
    "strain_unresolved",
    "global_ms",
    "broad_phase_ms",
    "ccd_ms",
    "local_ms",
];

/// The keys `run --certify` adds to every line of `stats.jsonl`.
pub const CERTIFY_KEYS: [&str; 2] = ["intersections", "min_distance"];

/// The energy keys of every line of `stats.jsonl` beyond `kinetic_energy` and
/// `elastic_energy` ([`energy_into`]).
pub const ENERGY_KEYS: [&str; 3] = ["gravitational_energy", "barrier_energy", "total_energy"];

/// Adds [`ENERGY_KEYS`] to `stats` (whose kinetic and elastic energies are `state`'s): the
/// potential of gravity and the loads ([`State::gravitational_energy`]), the contact barriers' energy under `solver`'s method
/// ([`Solver::barrier_energy`]) and the total of the four. Without moving handles or
/// obstacles implicit Euler only loses total energy, up to the force tolerance
/// (docs/scenes.md, "Energy").
pub fn energy_into(stats: &mut FrameStats, model: &Model, state: &State, solver: &Solver) {
    let gravitational = state.gravitational_energy(model);
    let barrier = solver.barrier_energy(model, state);
    let total = stats.kinetic_energy + stats.elastic_energy + gravitational + barrier;
    for (key, value) in ENERGY_KEYS.iter().zip([gravitational, barrier, total]) {
        stats.extra.insert((*key).into(), Value::from(value));
    }
}

/// The step reports of one frame, summed (or maxed) as `stats.jsonl` records them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTotals {
    /// Global iterations, summed.
    pub iterations: usize,
    /// CG iterations of the steps' linear solves, summed.
    pub linear_iterations: usize,
    /// The largest relative force residual of the frame's steps (`solver::residual`).
    pub force_residual: Real,
    /// The mean over the frame's steps of each step's mean relative force residual.
    pub force_residual_mean: Real,
    /// Steps whose iterations stopped at `solver.max_iterations`.
    pub steps_at_cap: usize,
    /// Steps whose result is above `solver.force_tolerance`.
    pub steps_unsolved: usize,
    /// Halvings of the frame's steps, summed (`solver.split_unsolved`).
    pub steps_split: usize,
    /// Steps added.
    pub steps: usize,
    /// Obstacle contacts at the end of the frame's last step.
    pub obstacle_contacts: usize,
    /// Self-contact pairs: the largest `StepReport::contact_pairs` of the frame's steps.
    pub contact_pairs: usize,
    /// Broad-phase candidate pairs: the largest `StepReport::candidate_pairs` of the frame.
    pub candidate_pairs: usize,
    /// Vertices clamped by the final CCD pass, summed over the steps.
    pub clamped_vertices: usize,
    /// Strain-limit pull-backs, summed over the steps (`solver::strain_limit`).
    pub strain_limited: usize,
    /// Triangles that only kinematic vertices kept outside their strain limit (the frame's
    /// largest count).
    pub strain_unresolved: usize,
    /// Time by phase, summed over the steps [s].
    pub timings: StepTimings,
}

impl StepTotals {
    /// Adds one step's report, solved when its force residual is within `force_tolerance`.
    pub fn add(&mut self, report: &StepReport, force_tolerance: Real) {
        self.iterations += report.iterations;
        self.linear_iterations += report.linear_iterations;
        self.force_residual = self.force_residual.max(report.force_residual);
        self.force_residual_mean += report.mean_force_residual;
        self.steps_at_cap += report.at_cap as usize;
        self.steps_unsolved += (report.force_residual > force_tolerance) as usize;
        self.steps_split += report.splits;
        self.steps += 1;
        self.obstacle_contacts = report.obstacle_contacts;
        self.contact_pairs = self.contact_pairs.max(report.contact_pairs);
        self.candidate_pairs = self.candidate_pairs.max(report.candidate_pairs);
        self.clamped_vertices += report.clamped_vertices;
        self.strain_limited += report.strain_limited;
        self.strain_unresolved = self.strain_unresolved.max(report.strain_unresolved);
        self.timings += report.timings;
    }

    /// Writes the [`STEP_STATS_KEYS`] into `stats.extra` (times in ms).
    pub fn write_into(&self, stats: &mut FrameStats) {
        let t = &self.timings;
        let values = [
            Value::from(self.linear_iterations),
            Value::from(self.force_residual),
            Value::from(self.force_residual_mean / self.steps.max(1) as Real),
            Value::from(self.steps_at_cap),
            Value::from(self.steps_unsolved),
            Value::from(self.steps_split),
            Value::from(self.obstacle_contacts),
            Value::from(self.contact_pairs),
            Value::from(self.candidate_pairs),
            Value::from(self.clamped_vertices),
            Value::from(self.strain_limited),
            Value::from(self.strain_unresolved),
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
