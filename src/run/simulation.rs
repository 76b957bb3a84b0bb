//! A simulation driven step by step by a program (the Python package, `python/`): the model,
//! state and solver of a scene, with positions and handle targets that can be set between
//! steps. [`Simulation::run`] writes the run directory [`run_scene`](super::run_scene) writes.

use super::{checkpoint, run_scene, RunOptions, RunSummary};
use crate::error::{Error, Result};
use crate::io::FrameStats;
use crate::math::{Real, Vec3};
use crate::model::{Model, State};
use crate::scene::{BuiltMembrane, InitialCheck, LoadedScene};
use crate::solver::{Solver, StepReport};
use std::sync::atomic::{AtomicBool, Ordering};

/// A scene's model, state and solver, advanced one step at a time.
pub struct Simulation {
    loaded: LoadedScene,
    model: Model,
    state: State,
    solver: Solver,
    triangles: Vec<[u32; 3]>,
    membranes: Vec<BuiltMembrane>,
    steps: usize,
    /// Nothing stepped or set since the scene's start (what [`Simulation::run`] needs).
    pristine: bool,
    last_report: Option<StepReport>,
    warnings: Vec<String>,
}

impl Simulation {
    /// Builds `loaded` and checks its initial meshes as `pericloth run` does (an intersection
    /// is an error, or a warning in [`Simulation::warnings`] where the scene allows it).
    pub fn new(loaded: LoadedScene) -> Result<Self> {
        let built = loaded.build()?;
        let mut warnings = Vec::new();
        if let InitialCheck::Warning(w) = loaded.check_initial_intersections(&built)? {
            warnings.push(w);
        }
        let solver = Solver::new(&built.model, loaded.scene.solver_params(), &built.state);
        Ok(Simulation {
            loaded,
            model: built.model,
            state: built.state,
            solver,
            triangles: built.triangles,
            membranes: built.membranes,
            steps: 0,
            pristine: true,
            last_report: None,
            warnings,
        })
    }

    /// The scene it runs.
    pub fn scene(&self) -> &LoadedScene {
        &self.loaded
    }

    /// The static model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Positions, velocities and time now.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The membranes' triangles (global vertex indices).
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Each membrane of the model (a layer of a `[[membrane]]` entry): its vertices and
    /// triangles.
    pub fn membranes(&self) -> &[BuiltMembrane] {
        &self.membranes
    }

    /// Time steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Time steps per output frame (`1 / (h × frame_rate)`).
    pub fn steps_per_frame(&self) -> usize {
        self.loaded.scene.steps_per_frame()
    }

    /// The report of the last step (None before the first).
    pub fn last_report(&self) -> Option<&StepReport> {
        self.last_report.as_ref()
    }

    /// Warnings raised by the initial check or by [`Simulation::set_positions`].
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The force tolerance a step's residual is judged by (`solver.force_tolerance`).
    pub fn force_tolerance(&self) -> Real {
        self.solver.params.force_tolerance
    }

    /// Advances one time step.
    pub fn step(&mut self) -> Result<&StepReport> {
        self.pristine = false;
        let report = self
            .solver
            .step(&self.model, &mut self.state)
            .map_err(|e| Error::Diverged(format!("step {}: {e}", self.steps + 1)))?;
        self.steps += 1;
        Ok(self.last_report.insert(report))
    }

    /// Advances `frames` output frames (each [`Simulation::steps_per_frame`] steps), polling
    /// `stop` before every step; returns the frames completed (fewer when stopped).
    pub fn advance(&mut self, frames: usize, stop: &AtomicBool) -> Result<usize> {
        for frame in 0..frames {
            for _ in 0..self.steps_per_frame() {
                if stop.load(Ordering::Relaxed) {
                    return Ok(frame);
                }
                self.step()?;
            }
        }
        Ok(frames)
    }

    /// The statistics `stats.jsonl` has for the current state (energies, stretch, height).
    pub fn frame_stats(&self) -> FrameStats {
        let residual = self.last_report.as_ref().map_or(0.0, |r| r.residual);
        let mut stats = super::frame_stats(&self.model, &self.state, 0, 0.0, 0, 0, residual);
        super::energy_into(&mut stats, &self.model, &self.state, &self.solver);
        stats
    }

    /// Replaces every position (velocities are kept). The positions must be finite and as many
    /// as the vertices; the membranes are checked for intersections as at the start (an error,
    /// or a warning where the scene allows it), and the solver forgets its certified contact
    /// configuration, which no longer holds. Kinematic vertices go back to their prescribed
    /// positions at the next step.
    pub fn set_positions(&mut self, positions: Vec<Vec3>) -> Result<()> {
        check_values(&positions, self.model.vertex_count(), "position")?;
        if let InitialCheck::Warning(w) = self.loaded.check_intersections(
            &self.membranes,
            &self.triangles,
            &positions,
            "the positions set",
        )? {
            self.warnings.push(w);
        }
        self.state.positions = positions;
        self.solver.forget_history(&self.model);
        self.pristine = false;
        Ok(())
    }

    /// Replaces every velocity (finite, one per vertex).
    pub fn set_velocities(&mut self, velocities: Vec<Vec3>) -> Result<()> {
        check_values(&velocities, self.model.vertex_count(), "velocity")?;
        self.state.velocities = velocities;
        self.pristine = false;
        Ok(())
    }

    /// The vertices of handle `h` (in the order of [`Simulation::set_handle_target`]).
    pub fn handle_vertices(&self, h: usize) -> Result<&[u32]> {
        Ok(&self.handle(h)?.vertices)
    }

    /// Handles of the model (pins and scripted handles, in scene order).
    pub fn handle_count(&self) -> usize {
        self.model.handles.len()
    }

    /// Sets where the vertices of handle `h` are from the next step on, replacing its scripted
    /// motion: the next step moves them there from where they are, along the same swept,
    /// CCD-certified path as a scripted handle (so a large jump in one step is clamped
    /// cloth, not tunnelling). `targets` has one finite position per handle vertex.
    pub fn set_handle_target(&mut self, h: usize, targets: Vec<Vec3>) -> Result<()> {
        let count = self.handle(h)?.vertices.len();
        check_values(&targets, count, &format!("handle {h} target"))?;
        self.model.handles[h].targets = Some(targets);
        self.pristine = false;
        Ok(())
    }

    /// Gives handle `h` its scripted motion back (from the next step on, at the time then: a
    /// handle that was moved elsewhere returns to its scripted position within that step).
    pub fn clear_handle_target(&mut self, h: usize) -> Result<()> {
        self.handle(h)?;
        self.model.handles[h].targets = None;
        Ok(())
    }

    fn handle(&self, h: usize) -> Result<&crate::model::Handle> {
        self.model.handles.get(h).ok_or_else(|| {
            Error::Scene(format!(
                "handle {h} does not exist: the scene has {} handle{}",
                self.model.handles.len(),
                if self.model.handles.len() == 1 {
                    ""
                } else {
                    "s"
                }
            ))
        })
    }

    /// Writes the scene's run into `options.out_dir` exactly as `pericloth run` does
    /// ([`run_scene`]), then continues from its last written frame (the checkpoint's state), so
    /// that [`Simulation::state`] is that frame's. Only from the scene's start: a simulation
    /// that has stepped or had something set is refused (a run starts at t = 0).
    pub fn run(
        &mut self,
        options: &RunOptions,
        stop: &AtomicBool,
        progress: &mut dyn FnMut(&FrameStats, usize),
    ) -> Result<RunSummary> {
        if !self.pristine {
            return Err(Error::Scene(format!(
                "{}: run() writes a run from the scene's start, as `pericloth run` does, but \
                 this simulation has already taken {} steps or had positions, velocities or \
                 handle targets set (t = {} s): make a new Simulation for a run",
                self.loaded.label(),
                self.steps,
                self.state.time
            )));
        }
        if options.resume.is_some() {
            return Err(Error::Scene(
                "a Simulation's run() does not resume runs (use `pericloth run --resume`)".into(),
            ));
        }
        let summary = run_scene(&self.loaded, options, stop, progress)?;
        let ck = checkpoint::read(&options.out_dir)?;
        self.solver
            .restore_persistent_state(ck.solver)
            .map_err(Error::Scene)?;
        self.state.positions = ck.positions;
        self.state.velocities = ck.velocities;
        self.state.time = ck.time;
        self.steps = ck.frame * self.steps_per_frame();
        self.pristine = false;
        Ok(summary)
    }
}

/// Checks that `values` holds `count` finite vectors, naming the first that is not.
fn check_values(values: &[Vec3], count: usize, what: &str) -> Result<()> {
    if values.len() != count {
        return Err(Error::Scene(format!(
            "{what}s: expected {count}, got {}",
            values.len()
        )));
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::Scene(format!(
            "{what} {i} is not finite: {:?}",
            v.to_array()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene;

    fn simulation(name: &str) -> Simulation {
        Simulation::new(scene::load(name, &["quality=ci".into()]).unwrap()).unwrap()
    }

    #[test]
    fn steps_match_the_run_and_run_continues_from_its_last_frame() {
        let mut stepped = simulation("hanging-cloth");
        let stop = AtomicBool::new(false);
        assert_eq!(stepped.advance(2, &stop).unwrap(), 2);
        let dir = std::env::temp_dir().join(format!("pericloth-sim-{}", std::process::id()));
        let mut ran = simulation("hanging-cloth");
        let options = RunOptions {
            out_dir: dir.clone(),
            frames: Some(2),
            ..Default::default()
        };
        ran.run(&options, &stop, &mut |_, _| {}).unwrap();
        assert_eq!(ran.state(), stepped.state());
        // and both go on alike
        ran.step().unwrap();
        stepped.step().unwrap();
        assert_eq!(ran.state(), stepped.state());
        // a second run is refused: the simulation is no longer at the start
        let err = ran.run(&options, &stop, &mut |_, _| {}).unwrap_err();
        assert!(err.to_string().contains("make a new Simulation"), "{err}");
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn bad_positions_and_targets_are_refused_naming_the_value() {
        let mut sim = simulation("hanging-cloth");
        let n = sim.model().vertex_count();
        let err = sim.set_positions(vec![Vec3::ZERO; n - 1]).unwrap_err();
        assert!(err.to_string().contains(&format!("expected {n}")), "{err}");
        let mut p = sim.state().positions.clone();
        p[5].y = f64::NAN;
        let err = sim.set_positions(p).unwrap_err();
        assert!(
            err.to_string().contains("position 5 is not finite"),
            "{err}"
        );
        let err = sim.set_handle_target(99, vec![]).unwrap_err();
        assert!(
            err.to_string().contains("handle 99 does not exist"),
            "{err}"
        );
    }

    #[test]
    fn positions_that_intersect_are_refused_as_at_the_start() {
        let loaded =
            scene::load("cloth-over-ball", &["quality=ci".into(), "layers=2".into()]).unwrap();
        let mut sim = Simulation::new(loaded).unwrap();
        let layers = sim.membranes().to_vec();
        let mut p = sim.state().positions.clone();
        let (below, above) = (layers[0].vertices.clone(), layers[1].vertices.clone());
        // the upper layer tilted through the lower one: the planes cross along x = 0
        for (a, b) in above.zip(below) {
            p[a] = p[b] + Vec3::new(0.0, 0.05 * p[b].x, 0.0);
        }
        let before = sim.state().clone();
        let err = sim.set_positions(p).unwrap_err().to_string();
        assert!(err.contains("the positions set intersect"), "{err}");
        assert!(err.contains("membrane 0 layer 0 triangle"), "{err}");
        assert_eq!(sim.state(), &before, "a refused set changes nothing");
    }

    #[test]
    fn a_handle_target_moves_its_vertices_there_in_one_step() {
        let mut sim = simulation("hanging-cloth");
        assert!(sim.handle_count() > 0);
        let vertices: Vec<usize> = sim
            .handle_vertices(0)
            .unwrap()
            .iter()
            .map(|&v| v as usize)
            .collect();
        let shift = Vec3::new(0.0, 0.0, 0.002);
        let pinned: Vec<Vec3> = vertices.iter().map(|&v| sim.state().positions[v]).collect();
        let targets: Vec<Vec3> = vertices
            .iter()
            .map(|&v| sim.state().positions[v] + shift)
            .collect();
        sim.set_handle_target(0, targets.clone()).unwrap();
        sim.step().unwrap();
        for (&v, t) in vertices.iter().zip(&targets) {
            assert_eq!(sim.state().positions[v], *t);
        }
        // and they stay there
        sim.step().unwrap();
        assert_eq!(sim.state().positions[vertices[0]], targets[0]);
        // until the scripted motion (a pin: where they started) takes over again
        sim.clear_handle_target(0).unwrap();
        sim.step().unwrap();
        for (&v, p) in vertices.iter().zip(&pinned) {
            assert_eq!(sim.state().positions[v], *p);
        }
    }
}
