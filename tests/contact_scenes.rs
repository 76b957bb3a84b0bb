//! The self-contact scenes (issue #3): each loads, builds intersection-free and takes a step at
//! ci quality; `run --certify` writes the certificate on every line of `stats.jsonl`; and, once
//! the solver has self-contact, no frame of the multi-layer and impact scenes intersects.

mod common;
use common::{pericloth_cli, temp_dir};
use pericloth::io::{read_stats, FrameStats};
use pericloth::run::{run_scene, RunOptions, CERTIFY_KEYS, STEP_STATS_KEYS};
use pericloth::scene::{self, InitialCheck};
use pericloth::solver::Solver;
use std::sync::atomic::AtomicBool;

/// The scenes of issue #3 and the overrides they are checked with.
const CONTACT_SCENES: &[(&str, &[&str])] = &[
    ("cloth-over-ball", &[]),
    ("cloth-over-ball", &["layers=3"]),
    ("cloth-over-ball", &["layers=6"]),
    ("cloth-on-table", &[]),
    ("shooting-shell", &[]),
    ("cloth-pile", &[]),
    ("twisting-cylinder", &[]),
    ("skirt", &[]),
    ("dress", &[]),
];

fn load(name: &str, sets: &[&str]) -> scene::LoadedScene {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    scene::load(name, &sets).unwrap_or_else(|e| panic!("{name} {sets:?}: {e}"))
}

#[test]
fn every_contact_scene_builds_intersection_free_and_steps_at_ci() {
    for &(name, extra) in CONTACT_SCENES {
        let mut sets = vec!["quality=ci"];
        sets.extend_from_slice(extra);
        let loaded = load(name, &sets);
        assert!(
            loaded.scene.solver.contact.enabled,
            "{name}: self-contact is on by default"
        );
        let built = loaded.build().unwrap();
        assert_eq!(
            loaded.check_initial_intersections(&built).unwrap(),
            InitialCheck::Clean,
            "{name} {extra:?}"
        );
        let vertices = built.model.vertex_count();
        let layers = loaded.scene.layers.unwrap_or(1);
        assert!(
            vertices <= 600 * layers,
            "{name} {extra:?}: {vertices} vertices is too many for ci"
        );
        assert!(loaded.scene.output.frames <= 8, "{name}: ci has few frames");
        let (model, mut state) = (built.model, built.state);
        let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
        solver.step(&model, &mut state).unwrap();
        assert!(state.positions.iter().all(|p| p.is_finite()), "{name}");
    }
}

#[test]
fn stacked_layers_start_apart_beyond_a_few_thicknesses() {
    for layers in [3, 6] {
        let loaded = load("cloth-over-ball", &[&format!("layers={layers}")]);
        let m = &loaded.scene.membranes[0];
        assert!(
            m.layer_gap > 4.0 * m.thickness && m.layer_gap < 0.05,
            "gap {} for ξ {}",
            m.layer_gap,
            m.thickness
        );
        let built = loaded.build().unwrap();
        assert_eq!(built.membranes.len(), layers);
        assert_eq!(built.membranes[layers - 1].layer, layers - 1);
    }
}

#[test]
fn presets_have_the_sizes_they_promise() {
    let count = |name: &str, sets: &[&str]| load(name, sets).build().unwrap().model.vertex_count();
    assert_eq!(count("cloth-over-ball", &["quality=drop2500"]), 2500);
    let drop = load("cloth-over-ball", &["quality=drop2500"]);
    match &drop.scene.membranes[0].mesh {
        scene::MeshSource::Grid { size, .. } => assert_eq!(*size, [1.0, 1.0]),
        other => panic!("{other:?}"),
    }
    assert!(drop.scene.solver.contact.enabled);
    let bench = load("cloth-over-ball", &["quality=bench10k"]);
    match &bench.scene.membranes[0].mesh {
        scene::MeshSource::Grid { resolution, .. } => assert_eq!(*resolution, [100, 100]),
        other => panic!("{other:?}"),
    }
    // the shell is Spot except at ci, where an icosphere stands in
    let shell = load("shooting-shell", &[]);
    assert!(matches!(
        &shell.scene.membranes[0].mesh,
        scene::MeshSource::File { path } if path == "builtin:spot"
    ));
    assert_eq!(shell.scene.membranes[0].velocity.z, -15.0);
    let ci = load("shooting-shell", &["quality=ci"]);
    assert!(matches!(
        ci.scene.membranes[0].mesh,
        scene::MeshSource::Sphere { .. }
    ));
    for name in ["cloth-on-table", "shooting-shell", "cloth-pile"] {
        for quality in scene::QUALITIES {
            load(name, &[&format!("quality={quality}")]);
        }
    }
}

fn run_ci(name: &str, extra: &[&str], frames: usize, certify: bool) -> Vec<FrameStats> {
    let dir = temp_dir("contact-scenes", &format!("{name}-{}", extra.join("-")));
    let mut sets = vec!["quality=ci"];
    sets.extend_from_slice(extra);
    let loaded = load(name, &sets);
    let options = RunOptions {
        out_dir: dir.clone(),
        frames: Some(frames),
        certify,
        ..Default::default()
    };
    run_scene(&loaded, &options, &AtomicBool::new(false), &mut |_, _| {})
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let stats = read_stats(&dir.join("stats.jsonl")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    stats
}

#[test]
fn certify_writes_the_certificate_on_every_line_and_step_counters_always() {
    let stats = run_ci("cloth-over-ball", &["layers=2"], 2, true);
    assert_eq!(stats.len(), 3);
    for s in &stats {
        for key in CERTIFY_KEYS.iter().chain(&STEP_STATS_KEYS) {
            assert!(s.extra.contains_key(*key), "frame {}: no {key}", s.frame);
        }
        assert_eq!(s.extra["intersections"], 0, "frame {}", s.frame);
        let d = s.extra["min_distance"].as_f64().unwrap();
        assert!(d > 0.0 && d <= 0.0101, "frame {}: {d}", s.frame);
    }
    let plain = run_ci("cloth-over-ball", &[], 1, false);
    for s in &plain {
        for key in STEP_STATS_KEYS {
            assert!(s.extra.contains_key(key), "frame {}: no {key}", s.frame);
        }
        for key in CERTIFY_KEYS {
            assert!(!s.extra.contains_key(key), "frame {}: {key}", s.frame);
        }
    }
}

#[test]
fn cli_certify_flag_and_scene_benchmark() {
    let dir = temp_dir("contact-scenes", "cli");
    let o = pericloth_cli()
        .args(["run", "cloth-pile", "--set", "quality=ci", "--frames", "1"])
        .args(["--quiet", "--certify", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(dir.join("stats.jsonl")).unwrap();
    assert_eq!(text.lines().count(), 2);
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(
            v["intersections"].is_u64() && v["min_distance"].is_f64(),
            "{line}"
        );
        assert!(
            v["contact_pairs"].is_u64() && v["ccd_ms"].is_f64(),
            "{line}"
        );
    }
    let o = pericloth_cli()
        .args(["bench", "--scene", "cloth-over-ball", "--quality", "ci"])
        .args(["--frames", "1", "--threads", "1", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["threads"], 1);
    assert_eq!(v["vertices"], 256);
    let parts: f64 = [
        "global_ms",
        "broad_phase_ms",
        "ccd_ms",
        "local_ms",
        "other_ms",
    ]
    .iter()
    .map(|k| v[*k].as_f64().unwrap())
    .sum();
    let total = v["ms_per_frame"].as_f64().unwrap();
    assert!(
        total > 0.0 && (parts - total).abs() <= 1e-6 * total.max(1.0),
        "{v}"
    );
    assert!(v["iterations_per_step"].as_f64().unwrap() >= 1.0);
    // newton-pcg's parts of the global step (multigrid at cloth-over-ball), within the global
    // step and the CG solves; a free-falling frame needs no CG (its extrapolated start solves
    // each step), so the linear solve's parts are timed where CG ran
    let ms = |k: &str| v[k].as_f64().unwrap();
    let newton = ms("assembly_ms") + ms("linear_solve_ms") + ms("elastic_ms");
    assert!(ms("elastic_ms") > 0.0, "{v}");
    if ms("linear_per_iteration") > 0.0 {
        assert!(
            ms("assembly_ms") > 0.0 && ms("preconditioner_ms") > 0.0,
            "{v}"
        );
    }
    assert!(
        newton <= ms("global_ms") && ms("preconditioner_ms") <= ms("linear_solve_ms"),
        "{v}"
    );
    let o = pericloth_cli().args(["bench", "--json"]).output().unwrap();
    assert!(!o.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `name` at ci for `frames` frames with `--certify`: no frame may intersect.
fn assert_no_frame_intersects(name: &str, extra: &[&str], frames: usize) {
    for s in run_ci(name, extra, frames, true) {
        assert_eq!(
            s.extra["intersections"], 0,
            "{name} {extra:?}: frame {} intersects",
            s.frame
        );
    }
}

/// Three layers land on the ball and on each other (they cross in frame 9 without
/// self-contact): no frame intersects, and (issue #14 item 2) under the scene's `newton-pcg`
/// the layers keep at least half their thickness ξ = 1.5 mm apart in every frame — its barrier
/// is singular at ξ/2; under `ppd` the stack was pressed to the clamp's floor ξ/20 = 75 µm. At
/// ci the mesh spacing (7.5 cm) is beyond twice the barrier's reach, so every pair has the
/// full ξ. And every step is solved: the layers are identical meshes, every edge over a
/// parallel one, and before the edge–edge mollifier (`solver::self_contact::newton`) 39 of
/// the 408 steps stopped at the cap, Newton cycling between two iterates.
#[test]
fn three_layers_over_the_ball_never_intersect_and_keep_half_their_thickness() {
    let stats = run_ci("cloth-over-ball", &["layers=3"], 24, true);
    let contact = stats
        .iter()
        .any(|s| s.extra["contact_pairs"].as_u64() > Some(0));
    assert!(contact, "the layers never came within the barrier's reach");
    for s in &stats {
        assert_eq!(s.extra["intersections"], 0, "frame {} intersects", s.frame);
        let d = s.extra["min_distance"].as_f64().unwrap();
        assert!(d >= 0.5 * 0.0015, "frame {}: closest pair {d} m", s.frame);
        let capped = s.extra["steps_at_cap"].as_u64().unwrap();
        assert_eq!(capped, 0, "frame {}: {capped} steps at the cap", s.frame);
    }
}

#[test]
fn the_shot_shell_never_intersects_the_cloth() {
    // the impact is in frame 1; without self-contact the shell is through the cloth by then
    assert_no_frame_intersects("shooting-shell", &[], 4);
}

/// Issue #10 item 5: six layers piled on the ball. The barrier between layers pushes the bottom
/// layer down; the local step keeps it out of the obstacles' clearance, so at every step every
/// vertex stays within 10 % of its clearance `ξ` from the ball and the ground (before, the
/// bottom layer ended 2.6 mm inside the ball at 24 × 24 per layer).
#[test]
fn a_six_layer_pile_keeps_its_clearance_from_the_ball() {
    let loaded = load("cloth-over-ball", &["quality=ci", "layers=6"]);
    let built = loaded.build().unwrap();
    let (model, mut state) = (built.model, built.state);
    let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
    let mut worst = pericloth::math::Real::INFINITY;
    let mut touching = 0;
    for _ in 0..400 {
        solver.step(&model, &mut state).unwrap();
        for (i, &p) in state.positions.iter().enumerate() {
            let xi = model.membrane(i).thickness;
            for o in &model.obstacles {
                let (d, _) = o.distance_at(p, state.time);
                worst = worst.min(d / xi);
                if d < 1.5 * xi {
                    touching += 1;
                }
            }
        }
    }
    assert!(touching > 0, "the pile never reached an obstacle");
    assert!(
        worst >= 0.9,
        "a vertex came to {worst:.3} ξ from an obstacle (clearance ξ)"
    );
}

/// Issue #14 item 3, no sticking: the s₀ = 8000 shell of Fig. 10 hits the cloth and bounces
/// back; once its velocity points away from the cloth the two separate beyond the barrier's
/// reach (before, under `ppd`, it stayed caught 0.3 mm from the cloth).
#[test]
fn the_shot_shell_bounces_off_the_cloth_and_separates() {
    use pericloth::reproduce::measure::{centre_of_mass, membrane_gap, membrane_vertices};
    let loaded = load(
        "shooting-shell",
        &["quality=ci", "membrane.material.s0=8000"],
    );
    let built = loaded.build().unwrap();
    let (model, mut state) = (built.model, built.state);
    let mut solver = Solver::new(&model, loaded.scene.solver_params(), &state);
    let steps = (1.0 / (60.0 * solver.params.time_step)).round() as usize;
    let shell = membrane_vertices(&model, 0);
    // the barrier's reach between shell and cloth: ξ + d̂ with d̂ = 4ξ (docs/scenes.md)
    let reach = 5.0 * model.membranes[0].thickness;
    let mut closest = f64::INFINITY;
    for _ in 0..12 {
        for _ in 0..steps {
            solver.step(&model, &mut state).unwrap();
        }
        if let Some(g) = membrane_gap(&model, &state.positions, 0, 1, 0.1) {
            closest = closest.min(g);
        }
    }
    let (_, v) = centre_of_mass(&model, &state.positions, &state.velocities, shell);
    let gap = membrane_gap(&model, &state.positions, 0, 1, 0.1);
    assert!(
        closest < reach,
        "the shell never reached the cloth ({closest} m)"
    );
    assert!(
        v.z > 0.0,
        "the shell does not move back from the cloth: v = {v:?}"
    );
    assert!(
        gap.is_none_or(|g| g > reach),
        "the shell stays caught at {gap:?} m from the cloth (reach {reach} m), moving at {v:?}"
    );
}
