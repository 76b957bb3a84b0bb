//! The simulation of a live session, driven by [`Input`]s at step boundaries, and its record:
//! with an output directory it writes an ordinary run (`scene.toml`, frames, `animation.pc2`,
//! `stats.jsonl`) plus `inputs.jsonl`, the log that [`replay`] runs again to the same frames.
//!
//! `inputs.jsonl` has one JSON object per line, each with `step`, the time steps taken when it
//! happened: `{"step": k, "input": {…}}` (applied before step k + 1), the same with
//! `"refused": "why"` for an input that was not applied, `{"step": k, "frame": f}` (frame f
//! written after step k) and, at a clean end, `{"step": k, "end": true}`.

use super::protocol::Input;
use crate::error::{Error, Result};
use crate::io::{FrameWriter, StatsLog};
use crate::math::{Real, Vec3};
use crate::model::{Model, State};
use crate::run::{frame_stats, Provenance, StepTotals};
use crate::scene::{self, LoadedScene};
use crate::solver::attachment::Attachment;
use crate::solver::{Solver, StepReport};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// The input log's file name in a live session's output directory.
pub const INPUT_LOG_FILE_NAME: &str = "inputs.jsonl";

/// One line of `inputs.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogLine {
    /// Time steps taken when it happened.
    pub step: u64,
    /// An input applied before the next step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<Input>,
    /// Why `input` was not applied (replay skips it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
    /// A frame written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<usize>,
    /// The session ended cleanly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<bool>,
}

/// What an output directory of a session holds open.
struct Output {
    dir: PathBuf,
    writer: FrameWriter,
    stats: StatsLog,
    log: std::fs::File,
    provenance: Provenance,
    totals: StepTotals,
    frame_started: std::time::Instant,
}

/// A simulation that takes inputs between its steps.
pub struct Session {
    /// The scene as parsed, before presets and overrides (a `set` resolves it again).
    value: toml::Value,
    source: String,
    base_dir: PathBuf,
    overrides: Vec<String>,
    /// The scene with the overrides applied so far.
    pub loaded: LoadedScene,
    /// The model of the current settings.
    pub model: Model,
    /// The t = 0 state (what `reset` returns to; handles move from it).
    pub initial: State,
    /// The current state.
    pub state: State,
    solver: Solver,
    /// The membranes' triangles.
    pub triangles: Vec<[u32; 3]>,
    steps_per_frame: usize,
    steps_in_frame: usize,
    /// Time steps taken since the session started.
    pub steps: u64,
    /// Frames written after frame 0.
    pub frames: usize,
    /// Each page's grab: vertex, target, stiffness.
    grabs: BTreeMap<u64, (usize, Vec3, Real)>,
    /// The last step's report.
    pub last_report: Option<StepReport>,
    output: Option<Output>,
}

impl Session {
    /// Starts `name_or_path` with `overrides` (as `run --set`), writing into `out` when given.
    /// The initial configuration is checked as `run` checks it (warnings go to `warn`).
    pub fn start(
        name_or_path: &str,
        overrides: &[String],
        out: Option<&Path>,
        warn: &mut dyn FnMut(String),
    ) -> Result<Session> {
        let (value, source, base_dir) = scene::load_value(name_or_path)?;
        Self::from_value(value, source, base_dir, overrides, out, warn)
    }

    fn from_value(
        value: toml::Value,
        source: String,
        base_dir: PathBuf,
        overrides: &[String],
        out: Option<&Path>,
        warn: &mut dyn FnMut(String),
    ) -> Result<Session> {
        let loaded = scene::resolve(value.clone(), &source, overrides, base_dir.clone())?;
        let built = loaded.build()?;
        if let scene::InitialCheck::Warning(w) = loaded.check_initial_intersections(&built)? {
            warn(w);
        }
        let solver = Solver::new(&built.model, loaded.scene.solver_params(), &built.state);
        let mut session = Session {
            value,
            source,
            base_dir,
            overrides: overrides.to_vec(),
            steps_per_frame: loaded.scene.steps_per_frame(),
            loaded,
            model: built.model,
            initial: built.state.clone(),
            state: built.state,
            solver,
            triangles: built.triangles,
            steps_in_frame: 0,
            steps: 0,
            frames: 0,
            grabs: BTreeMap::new(),
            last_report: None,
            output: None,
        };
        if let Some(dir) = out {
            session.open_output(dir)?;
        }
        Ok(session)
    }

    fn open_output(&mut self, dir: &Path) -> Result<()> {
        let scene = &self.loaded.scene;
        std::fs::create_dir_all(dir).map_err(|e| output_error(dir, e))?;
        let provenance = Provenance::current(scene);
        let text = format!("{}{}", self.loaded.resolved, provenance.toml_table());
        crate::io::write_atomic(&dir.join("scene.toml"), text.as_bytes())
            .map_err(|e| output_error(&dir.join("scene.toml"), e))?;
        let n = self.model.vertex_count();
        let mut writer = FrameWriter::create(
            dir,
            scene.output.format,
            self.triangles.clone(),
            n,
            scene.output.frame_rate,
        )?;
        let mut stats = StatsLog::create_in(dir)?;
        let log_path = dir.join(INPUT_LOG_FILE_NAME);
        let log = std::fs::File::create(&log_path).map_err(|e| output_error(&log_path, e))?;
        let mut first = frame_stats(&self.model, &self.state, 0, 0.0, 0, 0, 0.0);
        StepTotals::default().write_into(&mut first);
        provenance.write_into(&mut first);
        writer.write_frame(0, &self.state.positions)?;
        stats.push(&first)?;
        self.output = Some(Output {
            dir: dir.to_path_buf(),
            writer,
            stats,
            log,
            provenance,
            totals: StepTotals::default(),
            frame_started: std::time::Instant::now(),
        });
        Ok(())
    }

    /// The simulated time [s].
    pub fn time(&self) -> Real {
        self.state.time
    }

    /// The scene's time step [s].
    pub fn time_step(&self) -> Real {
        self.solver.params.time_step
    }

    /// Time steps per output frame.
    pub fn steps_per_frame(&self) -> usize {
        self.steps_per_frame
    }

    /// Vertices pulled by pages.
    pub fn grab_count(&self) -> usize {
        self.grabs.len()
    }

    /// The current value of a scene key (for the page's controls), if it is a number.
    pub fn value_of(&self, key: &str) -> Option<f64> {
        let table: toml::Value = toml::from_str(&self.loaded.resolved).ok()?;
        let mut v = &table;
        for part in key.split('.') {
            v = match v {
                toml::Value::Array(a) => a.first()?.get(part)?,
                other => other.get(part)?,
            };
        }
        if let toml::Value::Array(a) = v {
            v = a.first()?;
        }
        v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
    }

    /// Applies `input` before the next step and records it in the log; the error (nothing
    /// changed; logged as refused) says why it was not applied.
    pub fn apply(&mut self, input: &Input) -> std::result::Result<(), String> {
        let outcome = self.apply_unlogged(input);
        if outcome == Ok(false) {
            return Ok(()); // nothing happened: nothing to record
        }
        let refused = outcome.as_ref().err().cloned();
        self.record(LogLine {
            step: self.steps,
            input: Some(input.clone()),
            refused,
            frame: None,
            end: None,
        })
        .map_err(|e| e.to_string())?;
        outcome.map(|_| ())
    }

    /// [`Session::apply`] without the log: whether anything happened.
    fn apply_unlogged(&mut self, input: &Input) -> std::result::Result<bool, String> {
        match input {
            Input::Play | Input::Pause | Input::Step => {}
            Input::Reset => {
                let params = self.solver.params;
                self.state = self.initial.clone();
                self.solver = Solver::new(&self.model, params, &self.initial);
                self.grabs.clear();
                self.steps_in_frame = 0;
                self.last_report = None;
            }
            Input::Set { key, value } => self.set(key, *value)?,
            Input::Grab {
                client,
                vertex,
                target,
                stiffness,
            } => {
                let mut grabs = self.grabs.clone();
                grabs.insert(*client, (*vertex, Vec3::from_array(*target), *stiffness));
                self.attach(grabs)?;
            }
            Input::Drag { client, target } => {
                let mut grabs = self.grabs.clone();
                match grabs.get_mut(client) {
                    Some(g) => g.1 = Vec3::from_array(*target),
                    None => return Err("drag without a grab".into()),
                }
                self.attach(grabs)?;
            }
            Input::Release { client } => {
                let mut grabs = self.grabs.clone();
                if grabs.remove(client).is_none() {
                    return Ok(false); // nothing held
                }
                self.attach(grabs)?;
            }
        }
        Ok(true)
    }

    fn attach(
        &mut self,
        grabs: BTreeMap<u64, (usize, Vec3, Real)>,
    ) -> std::result::Result<(), String> {
        let springs = grabs
            .values()
            .map(|&(vertex, target, stiffness)| Attachment {
                vertex,
                target,
                stiffness,
            })
            .collect();
        self.solver.set_attachments(&self.model, springs)?;
        self.grabs = grabs;
        Ok(())
    }

    /// `key = value` as `--set` would apply it, for the next steps: the scene is resolved and
    /// built again and the solver carries its state over (positions, velocities, the certified
    /// contact state and the solver's history stay).
    fn set(&mut self, key: &str, value: f64) -> std::result::Result<(), String> {
        let mut overrides = self.overrides.clone();
        overrides.push(format!("{key}={value}"));
        let loaded = scene::resolve(
            self.value.clone(),
            &self.source,
            &overrides,
            self.base_dir.clone(),
        )
        .map_err(|e| e.to_string())?;
        let built = loaded.build().map_err(|e| e.to_string())?;
        if built.model.vertex_count() != self.model.vertex_count()
            || loaded.scene.steps_per_frame() != self.steps_per_frame
        {
            return Err(format!("{key} = {value} changes the mesh or the time step"));
        }
        let mut solver = Solver::new(&built.model, loaded.scene.solver_params(), &self.initial);
        solver.restore_persistent_state(self.solver.persistent_state())?;
        solver.set_attachments(&built.model, self.solver.attachments().to_vec())?;
        self.model = built.model;
        self.solver = solver;
        self.loaded = loaded;
        self.overrides = overrides;
        Ok(())
    }

    /// One time step; at the end of an output frame the frame is written.
    pub fn step(&mut self) -> Result<StepReport> {
        let report = self
            .solver
            .step(&self.model, &mut self.state)
            .map_err(|e| Error::Diverged(format!("step {}: {e}", self.steps + 1)))?;
        self.steps += 1;
        self.steps_in_frame += 1;
        self.last_report = Some(report);
        let force_tolerance = self.solver.params.force_tolerance;
        if let Some(out) = self.output.as_mut() {
            out.totals.add(&report, force_tolerance);
        }
        if self.steps_in_frame == self.steps_per_frame {
            self.steps_in_frame = 0;
            self.frames += 1;
            self.write_frame()?;
        }
        Ok(report)
    }

    fn write_frame(&mut self) -> Result<()> {
        let (frame, steps) = (self.frames, self.steps_per_frame);
        let Some(out) = self.output.as_mut() else {
            return Ok(());
        };
        let wall_ms = out.frame_started.elapsed().as_secs_f64() * 1e3;
        out.frame_started = std::time::Instant::now();
        let residual = self.last_report.map_or(0.0, |r| r.residual);
        let mut stats = frame_stats(
            &self.model,
            &self.state,
            frame,
            wall_ms,
            steps,
            out.totals.iterations,
            residual,
        );
        out.totals.write_into(&mut stats);
        out.provenance.write_into(&mut stats);
        out.totals = StepTotals::default();
        if let Some((field, value)) = stats.first_non_finite() {
            return Err(Error::Diverged(format!(
                "frame {frame}: {field} became {value}; nothing of this frame was written"
            )));
        }
        out.writer.write_frame(frame, &self.state.positions)?;
        out.stats.push(&stats)?;
        self.record(LogLine {
            step: self.steps,
            input: None,
            refused: None,
            frame: Some(frame),
            end: None,
        })
    }

    fn record(&mut self, line: LogLine) -> Result<()> {
        let Some(out) = self.output.as_mut() else {
            return Ok(());
        };
        let path = out.dir.join(INPUT_LOG_FILE_NAME);
        let text = serde_json::to_string(&line).map_err(|e| Error::Scene(e.to_string()))?;
        writeln!(out.log, "{text}")
            .and_then(|_| out.log.flush())
            .map_err(|e| output_error(&path, e))
    }

    /// Ends the session: the log's end line, the point cache closed.
    pub fn finish(mut self) -> Result<()> {
        self.record(LogLine {
            step: self.steps,
            input: None,
            refused: None,
            frame: None,
            end: Some(true),
        })?;
        if let Some(out) = self.output.take() {
            out.writer.finish()?;
        }
        Ok(())
    }
}

fn output_error(path: &Path, e: std::io::Error) -> Error {
    Error::Output(crate::io::IoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// What [`replay`] did.
#[derive(Clone, Debug)]
pub struct ReplaySummary {
    /// Time steps taken.
    pub steps: u64,
    /// Frames written after frame 0.
    pub frames: usize,
    /// Inputs applied.
    pub inputs: usize,
    /// True when `stop` ended it early.
    pub interrupted: bool,
}

/// Reads `dir`'s `inputs.jsonl`; errors name the file and the line.
pub fn read_log(dir: &Path) -> Result<Vec<LogLine>> {
    let path = dir.join(INPUT_LOG_FILE_NAME);
    let bad = |message: String| {
        Error::Output(crate::io::IoError::Read {
            path: path.clone(),
            message,
        })
    };
    let file = std::fs::File::open(&path).map_err(|e| {
        bad(format!(
            "{e} (is this the output directory of `pericloth live --out`?)"
        ))
    })?;
    let mut lines = Vec::new();
    let mut last = 0;
    for (k, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| bad(format!("line {}: {e}", k + 1)))?;
        if line.trim().is_empty() {
            continue;
        }
        let parsed: LogLine =
            serde_json::from_str(&line).map_err(|e| bad(format!("line {}: {e}", k + 1)))?;
        if parsed.step < last {
            return Err(bad(format!(
                "line {}: step {} comes after step {last}",
                k + 1,
                parsed.step
            )));
        }
        last = parsed.step;
        lines.push(parsed);
    }
    Ok(lines)
}

/// Runs the session recorded in `dir` (its `scene.toml` and `inputs.jsonl`) again, writing
/// into `out`: each input is applied before the same step as in the session, so the frames are
/// the session's, bit for bit (inputs the session refused are skipped).
pub fn replay(dir: &Path, out: &Path, stop: &AtomicBool) -> Result<ReplaySummary> {
    let log = read_log(dir)?;
    let (value, source) = crate::run::read_run_scene(dir)?;
    if std::path::absolute(dir).ok() == std::path::absolute(out).ok() {
        return Err(Error::Scene(format!(
            "--out {} is the recorded session itself: replay into another directory",
            out.display()
        )));
    }
    let mut session = Session::from_value(
        value,
        source,
        dir.to_path_buf(),
        &[],
        Some(out),
        &mut |_| {},
    )?;
    let total = log.last().map_or(0, |l| l.step);
    let mut inputs = log
        .iter()
        .filter(|l| l.refused.is_none())
        .filter_map(|l| Some((l.step, l.input.as_ref()?)))
        .peekable();
    let mut summary = ReplaySummary {
        steps: 0,
        frames: 0,
        inputs: 0,
        interrupted: false,
    };
    loop {
        while let Some((_, input)) = inputs.next_if(|(s, _)| *s == session.steps) {
            summary.inputs += session.apply(input).is_ok() as usize;
        }
        if session.steps >= total {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            summary.interrupted = true;
            break;
        }
        session.step()?;
    }
    summary.steps = session.steps;
    summary.frames = session.frames;
    session.finish()?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session() -> Session {
        Session::start("hanging-cloth", &["quality=ci".into()], None, &mut |_| {}).unwrap()
    }

    #[test]
    fn inputs_change_the_simulation_or_are_refused_with_the_reason() {
        let mut s = session();
        let free = s.model.kinematic.iter().position(|&k| !k).unwrap();
        let pinned = s.model.kinematic.iter().position(|&k| k).unwrap();
        let s0 = s.value_of("membrane.material.s0").unwrap();
        s.apply(&Input::Set {
            key: "membrane.material.s0".into(),
            value: 2.0 * s0,
        })
        .unwrap();
        assert_eq!(s.value_of("membrane.material.s0"), Some(2.0 * s0));
        // refused as `--set` refuses it, and nothing changes
        let e = s
            .apply(&Input::Set {
                key: "membrane.material.s0".into(),
                value: -1.0,
            })
            .unwrap_err();
        assert!(e.contains("s0"), "{e}");
        assert_eq!(s.value_of("membrane.material.s0"), Some(2.0 * s0));
        let grab = |vertex| Input::Grab {
            client: 1,
            vertex,
            target: [0.0, 0.0, 0.0],
            stiffness: 10.0,
        };
        assert!(s.apply(&grab(pinned)).unwrap_err().contains("handle"));
        assert!(s
            .apply(&Input::Drag {
                client: 1,
                target: [0.0; 3]
            })
            .unwrap_err()
            .contains("without a grab"));
        s.apply(&grab(free)).unwrap();
        assert_eq!(s.grab_count(), 1);
        for _ in 0..3 {
            s.step().unwrap();
        }
        assert!(s.state != s.initial);
        s.apply(&Input::Reset).unwrap();
        assert_eq!(s.state, s.initial);
        assert_eq!(s.grab_count(), 0);
    }

    /// A recorded session (a set, a grab, drags, a release, a reset) replays to the same
    /// frames, bit for bit.
    #[test]
    fn a_recorded_session_replays_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("pericloth-session-{}", std::process::id()));
        let (recorded, replayed) = (dir.join("recorded"), dir.join("replayed"));
        std::fs::remove_dir_all(&dir).ok();
        let mut s = Session::start(
            "hanging-cloth",
            &["quality=ci".into()],
            Some(&recorded),
            &mut |_| {},
        )
        .unwrap();
        let free = s.model.kinematic.iter().position(|&k| !k).unwrap();
        let p = s.state.positions[free];
        let per_frame = s.steps_per_frame();
        let script = [
            (
                1,
                Input::Set {
                    key: "membrane.bending".into(),
                    value: 0.05,
                },
            ),
            (
                per_frame,
                Input::Grab {
                    client: 3,
                    vertex: free,
                    target: [p.x + 0.01, p.y, p.z],
                    stiffness: 50.0,
                },
            ),
            (
                per_frame + 2,
                Input::Drag {
                    client: 3,
                    target: [p.x + 0.02, p.y + 0.01, p.z + 0.1 / 3.0],
                },
            ),
            (2 * per_frame + 1, Input::Release { client: 3 }),
            (3 * per_frame, Input::Reset),
        ];
        for k in 0..4 * per_frame + 3 {
            for (_, input) in script.iter().filter(|(at, _)| *at == k) {
                s.apply(input).unwrap();
            }
            if k == 2 {
                let bad = Input::Set {
                    key: "membrane.bending".into(),
                    value: -1.0,
                };
                assert!(s.apply(&bad).is_err());
            }
            s.step().unwrap();
        }
        s.finish().unwrap();
        let stop = AtomicBool::new(false);
        let summary = replay(&recorded, &replayed, &stop).unwrap();
        assert_eq!(
            summary.inputs,
            script.len(),
            "the refused input was replayed"
        );
        let log = read_log(&recorded).unwrap();
        assert_eq!(log.iter().filter(|l| l.refused.is_some()).count(), 1);
        assert_eq!(summary.frames, 4);
        for f in 0..=4 {
            let name = format!("frame_{f:05}.ply");
            let (a, b) = (recorded.join(&name), replayed.join(&name));
            assert!(
                std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
                "{name} differs"
            );
        }
        assert!(replay(&recorded, &recorded, &stop).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
