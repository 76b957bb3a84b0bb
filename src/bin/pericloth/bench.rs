//! `pericloth bench`: prints the global-iteration timings and their 2-thread speed-up, or
//! (`--scene`) a scene's time per simulated frame by phase.

use pericloth::bench::{bench_scene, time_global_iteration, SceneBench};
use pericloth::scene;

pub fn run(
    vertices: &[usize],
    threads: &[usize],
    iterations: usize,
    repeats: usize,
) -> Result<(), String> {
    println!("global iteration (F, SVD, stresses, 1 Jacobi sweep, step length) on a hanging cloth");
    println!(
        "{:>9} {:>8} {:>14} {:>10} {:>12}",
        "vertices", "threads", "ns/vert-iter", "speed-up", "bytes/vert"
    );
    for &v in vertices {
        let mut single = None;
        for &t in threads {
            let r = time_global_iteration(v, t, iterations, repeats)?;
            if t == 1 {
                single = Some(r.ns_per_vertex_iteration);
            }
            let speedup = single
                .map(|s| s / r.ns_per_vertex_iteration)
                .unwrap_or(f64::NAN);
            println!(
                "{:>9} {:>8} {:>14.1} {:>10.2} {:>12.0}",
                r.vertices, t, r.ns_per_vertex_iteration, speedup, r.bytes_per_vertex
            );
        }
    }
    Ok(())
}

/// `bench --scene`: one measurement per thread count (all cores when none is given).
pub fn run_scene(
    name: &str,
    set: &[String],
    frames: usize,
    threads: Option<&[usize]>,
    json: bool,
) -> Result<(), String> {
    let loaded = scene::load(name, set).map_err(|e| e.to_string())?;
    let counts: Vec<usize> = match threads {
        Some(t) => t.to_vec(),
        None => vec![std::thread::available_parallelism().map_or(1, |n| n.get())],
    };
    if counts.contains(&0) {
        return Err("--threads must be ≥ 1".into());
    }
    let mut results = Vec::new();
    for &t in &counts {
        let pool = super::pool(Some(t))?;
        let r = pool
            .install(|| bench_scene(&loaded, frames))
            .map_err(|e| e.to_string())?;
        if json {
            println!("{}", serde_json::to_string(&r).map_err(|e| e.to_string())?);
        } else {
            if results.is_empty() {
                print_header(&r);
            }
            print_row(&r);
        }
        results.push(r);
    }
    Ok(())
}

fn print_header(r: &SceneBench) {
    println!(
        "{} ({}): {} vertices, {} triangles, {} frames = {} steps of {:.2e} s, self-contact {}",
        r.scene,
        r.quality.as_deref().unwrap_or("no preset"),
        r.vertices,
        r.triangles,
        r.frames,
        r.steps,
        r.time_step,
        if r.contact { "on" } else { "off" }
    );
    println!("backend: {}", r.backend);
    println!("ms per simulated frame (1/60 s):");
    println!(
        "{:>7} {:>9} {:>8} {:>9} {:>8} {:>8} {:>8} {:>9} {:>8} {:>11} {:>9} {:>10} {:>8} {:>7} {:>9} {:>10} {:>9} {:>8} {:>8} {:>8} {:>7}",
        "threads",
        "total",
        "global",
        "broad",
        "ccd",
        "local",
        "other",
        "iter/step",
        "cg/iter",
        "pairs mean",
        "pairs max",
        "candidates",
        "clamped",
        "at cap",
        "unsolved",
        "worst res",
        "assembly",
        "cg",
        "precond",
        "pass A",
        "split"
    );
}

fn print_row(r: &SceneBench) {
    println!(
        "{:>7} {:>9.1} {:>8.1} {:>9.1} {:>8.1} {:>8.1} {:>8.1} {:>9.2} {:>8.1} {:>11.1} {:>9} {:>10.0} {:>8} {:>6.1}% {:>8.1}% {:>10.2e} {:>9.1} {:>8.1} {:>8.1} {:>8.1} {:>6.1}%",
        r.threads,
        r.ms_per_frame,
        r.global_ms,
        r.broad_phase_ms,
        r.ccd_ms,
        r.local_ms,
        r.other_ms,
        r.iterations_per_step,
        r.linear_per_iteration,
        r.contact_pairs_mean,
        r.contact_pairs_max,
        r.candidate_pairs_mean,
        r.clamped_vertices,
        r.steps_at_cap * 100.0,
        r.steps_unsolved * 100.0,
        r.force_residual_max,
        r.assembly_ms,
        r.linear_solve_ms,
        r.preconditioner_ms,
        r.elastic_ms,
        r.steps_split * 100.0
    );
}
