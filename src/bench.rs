//! The global-iteration benchmark behind `pericloth bench`: time per vertex of one global
//! iteration (F, SVD, stresses, one Jacobi sweep, step length) on a hanging cloth.

use crate::material::{Material, Stretching};
use crate::math::{Mat3, Real, Vec3};
use crate::mesh::{generators, TriMesh};
use crate::model::{MembraneParams, Model, ModelBuilder, RigidMotion, State};
use crate::solver::{Solver, SolverParams};
use std::time::Instant;

/// The Fig. 7 set-up as a model: an `n × n` cloth of 1 m² in the XY plane, top edge (y = 0.5)
/// pinned, A₃ with `s0`, no bending, gravity × `gravity_scale`; `jitter > 0` gives the irregular
/// triangulation (seed 5). Also returns the mesh.
pub fn hanging_cloth_model(
    n: usize,
    s0: Real,
    gravity_scale: Real,
    jitter: Real,
) -> (Model, TriMesh) {
    let flat = if jitter > 0.0 {
        generators::jittered_grid(1.0, 1.0, n, n, jitter, 5)
    } else {
        generators::rectangle_grid(1.0, 1.0, n, n)
    };
    // rotate the XZ grid into the XY plane: z = −0.5 becomes the top edge y = 0.5
    let r = Mat3::from_axis_angle(Vec3::X, std::f64::consts::FRAC_PI_2);
    let mesh = TriMesh {
        positions: flat.positions.iter().map(|&p| r * p).collect(),
        triangles: flat.triangles,
    };
    let top: Vec<u32> = (0..mesh.vertex_count() as u32)
        .filter(|&v| mesh.positions[v as usize].y > 0.5 - 1e-9)
        .collect();
    let mut b = ModelBuilder::new();
    b.gravity(Vec3::new(0.0, -9.8 * gravity_scale, 0.0));
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0, n: 3 }),
        bending: 0.0,
        thickness: 0.0024,
        density: 0.2,
        ..Default::default()
    };
    // the generated grid always validates, so these cannot fail
    b.add_membrane(&mesh, &params).expect("generated grid");
    b.add_handle(top, RigidMotion::fixed());
    (b.build().expect("generated grid"), mesh)
}

/// One measurement.
#[derive(Clone, Copy, Debug)]
pub struct IterationTiming {
    /// Vertices of the cloth.
    pub vertices: usize,
    /// Worker threads.
    pub threads: usize,
    /// Nanoseconds per vertex and global iteration (fastest repeat).
    pub ns_per_vertex_iteration: Real,
    /// Model + solver + state bytes per vertex.
    pub bytes_per_vertex: Real,
}

/// A hanging cloth (Fig. 7 set-up) of about `vertices` vertices, pinned along its top edge,
/// after `settle_steps` steps so that it is deformed.
pub fn hanging_cloth(vertices: usize, settle_steps: usize) -> (Model, State, SolverParams) {
    let n = (vertices as Real).sqrt().round().max(2.0) as usize;
    let (model, _) = hanging_cloth_model(n, 500.0, 20.0, 0.0);
    let solver_params = SolverParams {
        time_step: 1e-3,
        max_iterations: 10,
        force_tolerance: 0.0,
        tolerance: 0.0,
        ..Default::default()
    };
    let mut state = State::at_rest(&model);
    let mut solver = Solver::new(&model, solver_params, &state);
    for _ in 0..settle_steps {
        if solver.step(&model, &mut state).is_err() {
            break;
        }
    }
    (model, state, solver_params)
}

/// Times `iterations` global iterations on `threads` threads, `repeats` times; the fastest.
pub fn time_global_iteration(
    vertices: usize,
    threads: usize,
    iterations: usize,
    repeats: usize,
) -> Result<IterationTiming, String> {
    let (model, state, params) = hanging_cloth(vertices, 20);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let mut solver = Solver::new(&model, params, &state);
    let best = pool.install(|| {
        let mut best = Real::INFINITY;
        for _ in 0..repeats.max(1) {
            solver.begin_step(&model, &state);
            let start = Instant::now();
            for _ in 0..iterations.max(1) {
                solver.global_iteration(&model);
            }
            best = best.min(start.elapsed().as_secs_f64());
        }
        best
    });
    let n = model.vertex_count();
    let bytes = model.memory_bytes() + solver.memory_bytes() + n * 2 * std::mem::size_of::<Vec3>();
    Ok(IterationTiming {
        vertices: n,
        threads,
        ns_per_vertex_iteration: best * 1e9 / (n * iterations.max(1)) as Real,
        bytes_per_vertex: bytes as Real / n as Real,
    })
}

/// Single-thread time of each part of a global iteration, in ns per vertex (fastest repeat):
/// pass A (per-vertex terms, of which the SVD alone), pass B (gradient, diagonal block, solve)
/// and pass C (system product, step length, update).
#[derive(Clone, Copy, Debug)]
pub struct PassTimings {
    /// Vertices of the cloth.
    pub vertices: usize,
    /// Pass A: `kernels::gather_terms` for every vertex.
    pub terms: Real,
    /// The 3×3 SVD of every vertex's deformation gradient (part of pass A).
    pub svd: Real,
    /// Pass B: gather of the gradient and the diagonal block, `Δ = D⁻¹ r`.
    pub gradient: Real,
    /// Pass C: `(HΔ)_j`, step length and update.
    pub product: Real,
}

/// Times the kernels of one global iteration one by one on one thread (a profile of
/// [`time_global_iteration`] without a profiler; the passes run in plain loops).
pub fn time_passes(vertices: usize, repeats: usize) -> PassTimings {
    use crate::math::{svd::svd3, Sym3};
    use crate::solver::{kernels, step_length_of};
    let (model, state, params) = hanging_cloth(vertices, 20);
    let n = model.vertex_count();
    let y = state.positions.clone();
    let h2 = params.time_step * params.time_step;
    let time = |f: &mut dyn FnMut()| {
        let mut best = Real::INFINITY;
        for _ in 0..repeats.max(1) {
            let start = Instant::now();
            f();
            best = best.min(start.elapsed().as_secs_f64());
        }
        best * 1e9 / n as Real
    };
    let mut neighbor = vec![kernels::NeighborTerms::default(); n];
    let mut blocks = vec![Sym3::ZERO; n];
    let terms = time(&mut || {
        for i in 0..n {
            (neighbor[i], blocks[i]) = kernels::gather_terms(&model, &y, i);
        }
    });
    let f: Vec<Mat3> = (0..n)
        .map(|i| {
            kernels::vertex_terms(&model, &y, i)
                .inverse_deformation
                .inverse()
        })
        .collect();
    let mut sigma_sum = 0.0;
    let svd = time(&mut || {
        for fi in &f {
            sigma_sum += std::hint::black_box(svd3(fi)).sigma.x;
        }
    });
    std::hint::black_box(sigma_sum);
    let mut residual = vec![Vec3::ZERO; n];
    let mut delta = vec![Vec3::ZERO; n];
    let gradient = time(&mut || {
        for j in 0..n {
            let (g, d) = kernels::gradient_and_diagonal_split(&model, &neighbor, &blocks, &y, j);
            let m = model.masses[j];
            residual[j] = (state.positions[j] - y[j]) * m - g * h2;
            delta[j] = (Sym3::from_scale(m) + d * h2).inverse() * residual[j];
        }
    });
    let mut y1 = y.clone();
    let product = time(&mut || {
        for j in 0..n {
            let p = kernels::system_product_split(&model, &model.masses, &blocks, &delta, h2, j);
            y1[j] = y[j] + delta[j] * step_length_of(delta[j], residual[j], p);
        }
    });
    std::hint::black_box(&y1);
    PassTimings {
        vertices: n,
        terms,
        svd,
        gradient,
        product,
    }
}

/// What [`bench_scene`] measured: wall time per simulated frame of 1/60 s, by phase.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SceneBench {
    /// The scene's name.
    pub scene: String,
    /// The quality preset applied, if any.
    pub quality: Option<String>,
    /// Vertices simulated.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Output frames simulated (of the scene's own frame rate).
    pub frames: usize,
    /// Time steps taken.
    pub steps: usize,
    /// The time step [s].
    pub time_step: Real,
    /// Simulated time [s].
    pub simulated_seconds: Real,
    /// Worker threads of the pool the solver ran on.
    pub threads: usize,
    /// Where the steps ran: `cpu`, or `gpu: ` and the adapter.
    pub backend: String,
    /// Self-contact on.
    pub contact: bool,
    /// Wall time per 1/60 s of simulated time [ms]: all of `Solver::step`.
    pub ms_per_frame: Real,
    /// Of which the global step [ms per 1/60 s].
    pub global_ms: Real,
    /// Of which the contact broad phase [ms per 1/60 s].
    pub broad_phase_ms: Real,
    /// Of which continuous collision detection [ms per 1/60 s].
    pub ccd_ms: Real,
    /// Of which the barrier local step and friction [ms per 1/60 s].
    pub local_ms: Real,
    /// The rest of the step (prediction, obstacle projection, velocities) [ms per 1/60 s].
    pub other_ms: Real,
    /// Of `global_ms`, `newton-pcg`'s assembly and multigrid set-up [ms per 1/60 s].
    pub assembly_ms: Real,
    /// Of `global_ms`, `newton-pcg`'s CG solves [ms per 1/60 s].
    pub linear_solve_ms: Real,
    /// Of `linear_solve_ms`, the preconditioner [ms per 1/60 s].
    pub preconditioner_ms: Real,
    /// Of `global_ms`, `newton-pcg`'s pass A at iterates and trials [ms per 1/60 s].
    pub elastic_ms: Real,
    /// Global iterations per step (mean).
    pub iterations_per_step: Real,
    /// CG iterations per global iteration (mean; 0 for methods without a linear solve).
    pub linear_per_iteration: Real,
    /// Self-contact pairs of the last local step, mean over the steps.
    pub contact_pairs_mean: Real,
    /// The same, the largest over the steps.
    pub contact_pairs_max: usize,
    /// Broad-phase candidate pairs at the end of a step, mean over the steps.
    pub candidate_pairs_mean: Real,
    /// Vertices clamped by the final CCD pass, summed over all steps.
    pub clamped_vertices: usize,
    /// Fraction of steps whose iterations stopped at `max_iterations`.
    pub steps_at_cap: Real,
    /// The largest relative force residual of any step's result (`solver::residual`).
    pub force_residual_max: Real,
    /// Fraction of steps whose result is above `solver.force_tolerance`.
    pub steps_unsolved: Real,
    /// Halvings per step (`solver.split_unsolved`), mean over the steps.
    pub steps_split: Real,
}

/// Runs the built scene `loaded` for `frames` output frames (no output written; the model is
/// built and the initial meshes checked for intersections first, as `run` does) on the
/// current rayon pool and times it with [`crate::solver::StepReport::timings`].
///
/// Times are per 1/60 s of simulated time, whatever the scene's frame rate.
pub fn bench_scene(
    loaded: &crate::scene::LoadedScene,
    frames: usize,
) -> crate::error::Result<SceneBench> {
    use crate::solver::StepTimings;
    let scene = &loaded.scene;
    let built = loaded.build()?;
    loaded.check_initial_intersections(&built)?;
    let (model, mut state) = (built.model, built.state);
    let params = scene.solver_params();
    let mut stepper = crate::gpu::Stepper::new(&model, params, &state, None)
        .map_err(|e| crate::error::Error::Scene(format!("solver.backend: {e}")))?;
    if let Some(note) = stepper.note.take() {
        eprintln!("note: {note}");
    }
    let steps_per_frame = scene.steps_per_frame();
    let steps = frames.max(1) * steps_per_frame;
    let mut timings = StepTimings::default();
    let mut linear = 0;
    let (mut iterations, mut pairs_sum, mut pairs_max, mut clamped) = (0, 0, 0, 0);
    let mut candidates = 0;
    let (mut at_cap, mut unsolved, mut worst) = (0usize, 0usize, 0.0 as Real);
    let mut splits = 0;
    let started = Instant::now();
    // frame by frame, as `run` steps (the GPU reads back once per frame)
    for frame in 0..frames.max(1) {
        let reports = stepper
            .advance(&model, &mut state, steps_per_frame)
            .map_err(|e| {
                crate::error::Error::Diverged(format!("{}: frame {}: {e}", scene.name, frame + 1))
            })?;
        for report in reports {
            timings += report.timings;
            iterations += report.iterations;
            linear += report.linear_iterations;
            pairs_sum += report.contact_pairs;
            pairs_max = pairs_max.max(report.contact_pairs);
            candidates += report.candidate_pairs;
            clamped += report.clamped_vertices;
            at_cap += report.at_cap as usize;
            splits += report.splits;
            unsolved += (report.force_residual > params.force_tolerance) as usize;
            worst = worst.max(report.force_residual);
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let simulated = steps as Real * params.time_step;
    // ms per 1/60 s of simulated time
    let per_frame = |seconds: Real| seconds * 1e3 / (simulated * 60.0);
    let phases = timings.global + timings.broad_phase + timings.ccd + timings.local;
    Ok(SceneBench {
        scene: scene.name.clone(),
        quality: scene.quality.clone(),
        vertices: model.vertex_count(),
        triangles: built.triangles.len(),
        frames: frames.max(1),
        steps,
        time_step: params.time_step,
        simulated_seconds: simulated,
        threads: rayon::current_num_threads(),
        backend: stepper.backend(),
        contact: params.contact.enabled,
        ms_per_frame: per_frame(wall),
        global_ms: per_frame(timings.global),
        broad_phase_ms: per_frame(timings.broad_phase),
        ccd_ms: per_frame(timings.ccd),
        local_ms: per_frame(timings.local),
        other_ms: per_frame((wall - phases).max(0.0)),
        assembly_ms: per_frame(timings.assembly),
        linear_solve_ms: per_frame(timings.linear_solve),
        preconditioner_ms: per_frame(timings.preconditioner),
        elastic_ms: per_frame(timings.elastic),
        iterations_per_step: iterations as Real / steps as Real,
        linear_per_iteration: linear as Real / iterations.max(1) as Real,
        contact_pairs_mean: pairs_sum as Real / steps as Real,
        contact_pairs_max: pairs_max,
        candidate_pairs_mean: candidates as Real / steps as Real,
        clamped_vertices: clamped,
        steps_at_cap: at_cap as Real / steps as Real,
        force_residual_max: worst,
        steps_unsolved: unsolved as Real / steps as Real,
        steps_split: splits as Real / steps as Real,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn benchmark_cloth_needs_under_a_kibibyte_per_vertex() {
        // the memory target, counted as `time_global_iteration` counts it
        let (model, state, params) = hanging_cloth(3600, 0);
        let solver = Solver::new(&model, params, &state);
        let n = model.vertex_count();
        let bytes =
            model.memory_bytes() + solver.memory_bytes() + n * 2 * std::mem::size_of::<Vec3>();
        let per_vertex = bytes as Real / n as Real;
        assert!(per_vertex <= 1024.0, "{per_vertex} B/vertex");
    }
}
