//! The GPU backend against the CPU path (issue #11), on whatever adapter there is: a hardware
//! GPU, or lavapipe's "llvmpipe" in CI (`mesa-vulkan-drivers`). Without an adapter the tests
//! say so and pass, unless `PERICLOTH_REQUIRE_GPU` is set (CI sets it), where they fail.
#![cfg(feature = "gpu")]

mod common;
use common::{noise, temp_dir};
use pericloth::gpu::{AdapterChoice, GpuContext, GpuSolver};
use pericloth::math::{Real, Vec3};
use pericloth::model::{Model, State};
use pericloth::solver::{elastic_energy, Solver, SolverParams};

/// The largest force residual (relative to the weight) that f32 arithmetic leaves at a solved
/// step of these scenes.
const F32_FORCE_FLOOR: Real = 5e-3;

fn context() -> Option<GpuContext> {
    let choice = match std::env::var("PERICLOTH_GPU_ADAPTER") {
        Ok(name) if !name.is_empty() => AdapterChoice::Named(name),
        _ => AdapterChoice::Any,
    };
    match GpuContext::new(&choice) {
        Ok(ctx) => Some(ctx),
        Err(e) if std::env::var_os("PERICLOTH_REQUIRE_GPU").is_none() => {
            eprintln!("skipped: {e}");
            None
        }
        Err(e) => panic!("PERICLOTH_REQUIRE_GPU is set and there is no GPU: {e}"),
    }
}

fn scene(name: &str, sets: &[&str]) -> (Model, State, SolverParams) {
    let mut all = vec!["quality=ci".to_string(), "solver.method=ppd".to_string()];
    all.extend(sets.iter().map(|s| s.to_string()));
    let loaded = pericloth::scene::load(name, &all).unwrap();
    let built = loaded.build().unwrap();
    (built.model, built.state, loaded.scene.solver_params())
}

fn largest_difference(a: &[Vec3], b: &[Vec3]) -> Real {
    a.iter()
        .zip(b)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, Real::max)
}

/// 50 contact-free steps of the hanging cloth with the same method and a fixed iteration count
/// on both backends: positions within 1e-4 m, the elastic energy within 1e-4 of the total
/// energy's scale.
#[test]
fn the_hanging_cloth_steps_as_on_the_cpu() {
    let Some(ctx) = context() else { return };
    let adapter = ctx.adapter();
    // no force tolerance: every step runs its 30 iterations on both backends
    let (model, initial, params) = scene(
        "hanging-cloth",
        &[
            "solver.force_tolerance=0",
            "solver.max_iterations=30",
            "solver.contact.enabled=false",
        ],
    );
    let mut cpu_state = initial.clone();
    let mut cpu = Solver::new(&model, params, &initial);
    let mut gpu_state = initial.clone();
    let mut gpu = GpuSolver::new(ctx, &model, &params, &initial).unwrap();
    let mut cpu_reports = Vec::new();
    for _ in 0..50 {
        cpu_reports.push(cpu.step(&model, &mut cpu_state).unwrap());
    }
    let gpu_reports = gpu.advance(&model, &mut gpu_state, 50).unwrap();
    assert_eq!(gpu_reports.len(), 50);
    assert!((gpu_state.time - cpu_state.time).abs() < 1e-12);
    let moved = largest_difference(&initial.positions, &cpu_state.positions);
    assert!(moved > 1e-3, "the cloth did not move ({moved} m)");
    let dx = largest_difference(&cpu_state.positions, &gpu_state.positions);
    assert!(
        dx < 1e-4,
        "positions differ by {dx} m after 50 steps on {adapter}"
    );
    // the energy's scale: gravity's work on the fall plus the elastic energy
    let weight = |s: &State| -> Real {
        (0..model.vertex_count())
            .map(|i| -model.masses[i] * model.gravity.dot(s.positions[i] - initial.positions[i]))
            .sum()
    };
    let (e_cpu, e_gpu) = (
        elastic_energy(&model, &cpu_state.positions),
        elastic_energy(&model, &gpu_state.positions),
    );
    let scale = weight(&cpu_state).abs() + e_cpu.abs();
    assert!(
        (e_cpu - e_gpu).abs() <= 1e-4 * scale,
        "elastic energy {e_cpu} (CPU) vs {e_gpu} (GPU), scale {scale}"
    );
    for (c, g) in cpu_reports.iter().zip(&gpu_reports) {
        assert_eq!(c.iterations, g.iterations);
        assert_eq!(c.at_cap, g.at_cap);
        // f32's floor: the elastic force of a vertex is a sum of cancelling bond terms, and in
        // single precision they leave ~1.5e-3 of the weight at this cloth (measured on
        // llvmpipe: 1.1e-3–2.8e-3 over these steps, mean 3e-4–5e-4), a fifth of the default
        // force tolerance
        assert!(
            g.force_residual <= c.force_residual + F32_FORCE_FLOOR && g.force_residual > 0.0,
            "force residual {} (CPU) vs {} (GPU)",
            c.force_residual,
            g.force_residual
        );
    }
    let dv = largest_difference(&cpu_state.velocities, &gpu_state.velocities);
    assert!(dv < 0.1, "velocities differ by {dv} m/s");
    eprintln!("{adapter}: |Δx| ≤ {dx:.2e} m, |Δv| ≤ {dv:.2e} m/s after 50 steps");
}

fn col(c: [f32; 4]) -> Vec3 {
    Vec3::new(c[0] as Real, c[1] as Real, c[2] as Real)
}

fn mat(m: &[[f32; 4]; 3]) -> pericloth::math::Mat3 {
    pericloth::math::Mat3::from_cols(col(m[0]), col(m[1]), col(m[2]))
}

/// Pass A (deformation gradient, SVD, split stresses, bending and hourglass terms), pass B
/// (the gathered residual and block, `Δ = D⁻¹ r`) and the energy (`W_i`, the potential's
/// terms) against their CPU twins at random states, for every law, to f32 accuracy.
#[test]
fn pass_a_and_pass_b_match_their_cpu_twins() {
    use pericloth::math::Sym3;
    use pericloth::solver::kernels;
    let Some(ctx) = context() else { return };
    let laws = [
        "membrane.material={ model = \"stretching\", s0 = 500.0, n = 3 }",
        "membrane.material={ model = \"stretching\", s0 = 300.0, n = 5 }",
        "membrane.material={ model = \"neo-hookean\", s0 = 1200.0, s1 = 800.0 }",
        "membrane.material={ model = \"stvk\", s0 = 1000.0, s1 = 400.0 }",
    ];
    let mut ctx = Some(ctx);
    for (k, law) in laws.iter().enumerate() {
        let (model, initial, params) = scene(
            "hanging-cloth",
            &[law, "membrane.bending=0.01", "solver.contact.enabled=false"],
        );
        let mut gpu = GpuSolver::new(ctx.take().unwrap(), &model, &params, &initial).unwrap();
        let mut seed = 11 + k as u64;
        // a crumpled, stretched and compressed state (stretches ~0.6–1.5) and a predictor off it
        let y: Vec<Vec3> = initial
            .positions
            .iter()
            .map(|p| {
                let q = *p * (1.0 + 0.3 * noise(&mut seed));
                q + Vec3::new(noise(&mut seed), noise(&mut seed), noise(&mut seed)) * 0.01
            })
            .collect();
        let predicted: Vec<Vec3> = y
            .iter()
            .map(|p| *p + Vec3::new(noise(&mut seed), noise(&mut seed), noise(&mut seed)) * 1e-3)
            .collect();
        let probe = gpu.probe(&y, &predicted).unwrap();
        let (terms, delta) = (&probe.terms, &probe.delta);
        let cpu: Vec<(kernels::NeighborTerms, Sym3)> = (0..model.vertex_count())
            .map(|i| kernels::gather_terms(&model, &y, i))
            .collect();
        // each quantity within 1e-4 of its largest magnitude over the mesh
        let check = |name: &str, pairs: Vec<(Real, Real)>| {
            let scale = pairs.iter().map(|(c, _)| c.abs()).fold(0.0, Real::max);
            let worst = pairs
                .iter()
                .map(|(c, g)| (c - g).abs())
                .fold(0.0, Real::max);
            assert!(scale > 0.0, "{law}: {name} is zero");
            assert!(
                worst <= 1e-4 * scale,
                "{law}: {name} differs by {worst:e}, its scale {scale:e}"
            );
        };
        let entries = |a: pericloth::math::Mat3, b: pericloth::math::Mat3| -> Vec<(Real, Real)> {
            a.to_cols_array()
                .into_iter()
                .zip(b.to_cols_array())
                .collect()
        };
        let vec = |a: Vec3, b: Vec3| vec![(a.x, b.x), (a.y, b.y), (a.z, b.z)];
        let mut bond_matrix = Vec::new();
        let mut residual_block = Vec::new();
        let mut block = Vec::new();
        let mut normal = Vec::new();
        let mut own = Vec::new();
        for ((c, b), g) in cpu.iter().zip(terms) {
            bond_matrix.extend(entries(c.bond_matrix, mat(&g.bond_matrix)));
            residual_block.extend(entries(c.residual_block.to_mat3(), mat(&g.residual_block)));
            block.extend(entries(b.to_mat3(), mat(&g.block)));
            normal.extend(vec(c.normal_gradient, col(g.normal_gradient)));
            own.extend(vec(c.self_gradient, col(g.self_gradient)));
        }
        check("E_i (bond_matrix)", bond_matrix);
        check("C_i (residual_block)", residual_block);
        check("B_i (block)", block);
        check("∂W/∂N", normal);
        check("∂W_i/∂y_i", own);
        // pass B: Δ = D⁻¹ r and Δ·r
        let h2 = params.time_step * params.time_step;
        let neighbors: Vec<_> = cpu.iter().map(|(t, _)| *t).collect();
        let blocks: Vec<Sym3> = cpu.iter().map(|(_, b)| *b).collect();
        let mut steps = Vec::new();
        let mut numerators = Vec::new();
        for j in 0..model.vertex_count() {
            let (d, numerator) = if model.kinematic[j] {
                (Vec3::ZERO, 0.0)
            } else {
                let (gradient, diagonal) =
                    kernels::gradient_and_diagonal_split(&model, &neighbors, &blocks, &y, j);
                let m = model.masses[j];
                let r = (predicted[j] - y[j]) * m - gradient * h2;
                let d = (Sym3::from_scale(m) + diagonal * h2).inverse() * r;
                (d, d.dot(r))
            };
            steps.extend(vec(d, col(delta[j])));
            numerators.push((numerator, delta[j][3] as Real));
        }
        check("Δ = D⁻¹ r", steps);
        check("Δ·r", numerators);
        // the incremental potential's per-vertex terms (ppd-chebyshev's energy check)
        let potential: Vec<(Real, Real)> = (0..model.vertex_count())
            .map(|i| {
                let w = kernels::vertex_terms(&model, &y, i).energy;
                let inertia = if model.kinematic[i] {
                    0.0
                } else {
                    0.5 * model.masses[i] * (y[i] - predicted[i]).length_squared()
                };
                (inertia + h2 * w, probe.potential[i] as Real)
            })
            .collect();
        check("½ m ‖y − ỹ‖² + h² W_i", potential);
        ctx = Some(context().unwrap());
    }
}

/// With the scene's force tolerance the GPU stops each step where the CPU does (to f32's
/// rounding near the tolerance: the iteration counts agree within 10 % over the run), every
/// step solved, and the iterations after a stop change nothing (zero-sized dispatches).
#[test]
fn the_gpu_stops_a_step_at_the_force_tolerance() {
    let Some(ctx) = context() else { return };
    let (model, initial, params) = scene("hanging-cloth", &["solver.contact.enabled=false"]);
    let mut cpu_state = initial.clone();
    let mut cpu = Solver::new(&model, params, &initial);
    let mut gpu_state = initial.clone();
    let mut gpu = GpuSolver::new(ctx, &model, &params, &initial).unwrap();
    let steps = 40;
    let cpu_reports: Vec<_> = (0..steps)
        .map(|_| cpu.step(&model, &mut cpu_state).unwrap())
        .collect();
    let gpu_reports = gpu.advance(&model, &mut gpu_state, steps).unwrap();
    let total = |r: &[pericloth::solver::StepReport]| r.iter().map(|r| r.iterations).sum::<usize>();
    let (ci, gi) = (total(&cpu_reports), total(&gpu_reports));
    assert!(
        (ci as Real - gi as Real).abs() <= 0.1 * ci as Real,
        "{gi} GPU iterations against {ci} on the CPU"
    );
    assert!(
        gi < steps * params.max_iterations,
        "every step ran to the cap"
    );
    for (k, g) in gpu_reports.iter().enumerate() {
        assert!(!g.at_cap, "step {k} at the cap: {g:?}");
        assert!(
            g.force_residual <= params.force_tolerance,
            "step {k}: {g:?}"
        );
    }
    let dx = largest_difference(&cpu_state.positions, &gpu_state.positions);
    assert!(dx < 1e-3, "positions differ by {dx} m");
    eprintln!("{gi} GPU iterations, {ci} CPU; |Δx| ≤ {dx:.2e} m after {steps} steps");
}

/// `run` with `solver.backend = "gpu"`: every output written, the backend recorded with its
/// adapter, the frames within 1e-4 m of the CPU run's; a run stopped after frame 2 and resumed
/// from its checkpoint ends bit for bit where the uninterrupted one does.
#[test]
fn a_gpu_run_writes_its_outputs_and_resumes() {
    use pericloth::io::read_stats;
    use pericloth::run::{load_resume, run_scene, RunOptions};
    use std::sync::atomic::AtomicBool;
    let Some(ctx) = context() else { return };
    // `run` opens its own adapter: the one found here (lavapipe in CI)
    std::env::set_var("PERICLOTH_GPU_ADAPTER", &ctx.info.name);
    drop(ctx);
    let base = temp_dir("gpu", "run");
    let run = |backend: &str, dir: &std::path::Path, frames: Option<usize>| {
        let sets: Vec<String> = [
            "quality=ci",
            "solver.method=ppd",
            "solver.contact.enabled=false",
            &format!("solver.backend={backend}"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let loaded = pericloth::scene::load("hanging-cloth", &sets).unwrap();
        let options = RunOptions {
            out_dir: dir.to_path_buf(),
            frames,
            ..Default::default()
        };
        run_scene(&loaded, &options, &AtomicBool::new(false), &mut |_, _| {}).unwrap()
    };
    let (gpu_dir, cpu_dir, resumed_dir) =
        (base.join("gpu"), base.join("cpu"), base.join("resumed"));
    let summary = run("gpu", &gpu_dir, None);
    run("cpu", &cpu_dir, None);
    let text = std::fs::read_to_string(gpu_dir.join("stats.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let backend = last["backend"].as_str().unwrap();
    assert!(backend.starts_with("gpu: "), "{backend}");
    assert_eq!(last["steps_unsolved"].as_u64(), Some(0), "{last}");
    let (gpu_stats, cpu_stats) = (
        read_stats(&gpu_dir.join("stats.jsonl")).unwrap(),
        read_stats(&cpu_dir.join("stats.jsonl")).unwrap(),
    );
    assert_eq!(gpu_stats.len(), summary.frames + 1);
    let frame = |dir: &std::path::Path, f: usize| {
        pericloth::mesh::ply::read_ply(&dir.join(format!("frame_{f:05}.ply")))
            .unwrap()
            .positions
    };
    let f = summary.frames;
    let dx = largest_difference(&frame(&gpu_dir, f), &frame(&cpu_dir, f));
    assert!(dx < 1e-4, "frame {f}: GPU and CPU differ by {dx} m");
    assert!((gpu_stats[f].time - cpu_stats[f].time).abs() < 1e-12);
    // stopped after frame 2, resumed to the end
    run("gpu", &resumed_dir, Some(2));
    let (loaded, checkpoint) = load_resume(&resumed_dir).unwrap();
    let options = RunOptions {
        out_dir: resumed_dir.clone(),
        frames: Some(f),
        resume: Some(std::sync::Arc::new(checkpoint)),
        ..Default::default()
    };
    run_scene(&loaded, &options, &AtomicBool::new(false), &mut |_, _| {}).unwrap();
    assert_eq!(
        frame(&resumed_dir, f),
        frame(&gpu_dir, f),
        "resumed ≠ uninterrupted"
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// Scripted handles (the twisting cylinder's rings turn and pull, their targets uploaded per
/// step) and bending: 30 steps of fixed iteration count on both backends, positions within
/// 1e-4 m.
#[test]
fn moving_handles_step_as_on_the_cpu() {
    let Some(ctx) = context() else { return };
    let (model, initial, params) = scene(
        "twisting-cylinder",
        &[
            "solver.force_tolerance=0",
            "solver.max_iterations=20",
            "solver.contact.enabled=false",
        ],
    );
    assert!(model.bending_coefficient.iter().any(|b| *b > 0.0));
    let mut cpu_state = initial.clone();
    let mut cpu = Solver::new(&model, params, &initial);
    let mut gpu_state = initial.clone();
    let mut gpu = GpuSolver::new(ctx, &model, &params, &initial).unwrap();
    for _ in 0..30 {
        cpu.step(&model, &mut cpu_state).unwrap();
    }
    gpu.advance(&model, &mut gpu_state, 30).unwrap();
    let moved = largest_difference(&initial.positions, &cpu_state.positions);
    assert!(moved > 1e-3, "the cylinder did not move ({moved} m)");
    let dx = largest_difference(&cpu_state.positions, &gpu_state.positions);
    assert!(dx < 1e-4, "positions differ by {dx} m after 30 steps");
    eprintln!("twisting cylinder: moved {moved:.3e} m, |Δx| ≤ {dx:.2e} m after 30 steps");
}

/// `ppd-chebyshev` on both backends, 50 steps of 24 iterations of a stiff cloth (s₀ = 5000)
/// with an aggressive ρ = 0.995 from the first iteration: the energy checks roll back in the
/// same steps on both, and the positions agree within 1e-4 m (8e-8 m measured on llvmpipe).
#[test]
fn chebyshev_steps_as_on_the_cpu() {
    let Some(ctx) = context() else { return };
    let (model, initial, params) = scene(
        "hanging-cloth",
        &[
            "solver.method=ppd-chebyshev",
            "solver.force_tolerance=0",
            "solver.max_iterations=24",
            "membrane.material.s0=5000",
            "solver.chebyshev_delay=0",
            "solver.chebyshev_rho=0.995",
            "solver.contact.enabled=false",
        ],
    );
    let mut cpu_state = initial.clone();
    let mut cpu = Solver::new(&model, params, &initial);
    let mut gpu_state = initial.clone();
    let mut gpu = GpuSolver::new(ctx, &model, &params, &initial).unwrap();
    let mut cpu_rollbacks = Vec::new();
    for _ in 0..50 {
        cpu.step(&model, &mut cpu_state).unwrap();
        cpu_rollbacks.push(cpu.rollbacks());
    }
    gpu.advance(&model, &mut gpu_state, 50).unwrap();
    let rollbacks: usize = cpu_rollbacks.iter().sum();
    let gpu_rollbacks: usize = gpu.rollbacks().iter().sum();
    // the energy checks decide alike: the same rollbacks in the same steps
    assert_eq!(
        cpu_rollbacks,
        gpu.rollbacks(),
        "rollbacks per step, CPU and GPU"
    );
    assert!(
        rollbacks > 0,
        "no rollback: the check's rejection is not exercised"
    );
    let dx = largest_difference(&cpu_state.positions, &gpu_state.positions);
    // the plain iteration's result, to show that the acceleration acted
    let (mut plain_state, mut plain) = (initial.clone(), {
        let mut p = params;
        p.method = pericloth::solver::SolverMethod::Ppd;
        Solver::new(&model, p, &initial)
    });
    for _ in 0..50 {
        plain.step(&model, &mut plain_state).unwrap();
    }
    let accelerated = largest_difference(&plain_state.positions, &cpu_state.positions);
    eprintln!(
        "ppd-chebyshev: |Δx| ≤ {dx:.2e} m (GPU vs CPU), {accelerated:.2e} m from plain ppd, \
         {rollbacks} CPU rollbacks, {gpu_rollbacks} GPU"
    );
    assert!(
        accelerated > 1e-5,
        "Chebyshev changed nothing ({accelerated} m)"
    );
    assert!(dx < 1e-4, "positions differ by {dx} m after 50 steps");
}
