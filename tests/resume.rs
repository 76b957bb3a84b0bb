//! Checkpoint and resume (issue #10, item 7): a run stopped after k frames and resumed with
//! `run --resume DIR` writes frames k+1..N bit for bit as an uninterrupted run does; stats lines
//! and point cache samples beyond the checkpoint are dropped; every run records its provenance;
//! a missing, damaged or mismatched checkpoint is an error naming the file.

mod common;
use common::{pericloth_cli, temp_dir};
use pericloth::io::read_pc2;
use serde_json::Value;
use std::path::Path;

fn cli(args: &[&str], dir: Option<&Path>) -> std::process::Output {
    let mut cmd = pericloth_cli();
    cmd.args(args).arg("--quiet");
    if let Some(d) = dir {
        cmd.arg("--out").arg(d);
    }
    cmd.output().unwrap()
}

fn ok(o: &std::process::Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn stats(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("stats.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Every key of a stats line that does not measure wall time or describe the process.
fn physics(line: &Value) -> Vec<(String, Value)> {
    line.as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| !k.ends_with("_ms") && *k != "threads")
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect()
}

fn compare_runs(scene: &[&str], stop: usize, total: usize, name: &str, contact: bool) {
    let root = temp_dir("resume", name);
    let (full, part) = (root.join("full"), root.join("part"));
    let n = total.to_string();
    let k = stop.to_string();
    let mut args = vec!["run"];
    args.extend_from_slice(scene);
    ok(&cli(
        &[&args[..], &["--frames", &n, "--threads", "2"]].concat(),
        Some(&full),
    ));
    ok(&cli(
        &[&args[..], &["--frames", &k, "--threads", "1"]].concat(),
        Some(&part),
    ));
    // a kill after the stop left a frame the checkpoint does not cover: resume drops it
    std::fs::write(part.join(format!("frame_{:05}.ply", stop + 1)), b"partial").unwrap();
    let dir = part.to_string_lossy().to_string();
    ok(&cli(
        &["run", "--resume", &dir, "--frames", &n, "--threads", "2"],
        None,
    ));
    for f in 0..=total {
        let name = format!("frame_{f:05}.ply");
        let (a, b) = (
            std::fs::read(full.join(&name)).unwrap(),
            std::fs::read(part.join(&name)).unwrap(),
        );
        assert!(
            a == b,
            "{name} differs between the uninterrupted and the resumed run"
        );
    }
    assert!(!part.join(format!("frame_{:05}.ply", total + 1)).exists());
    let (a, b) = (
        read_pc2(&full.join("animation.pc2")).unwrap(),
        read_pc2(&part.join("animation.pc2")).unwrap(),
    );
    assert_eq!(a.samples.len(), total + 1);
    assert_eq!(a.samples, b.samples, "point caches differ");
    let (sa, sb) = (stats(&full), stats(&part));
    assert_eq!(sb.len(), total + 1);
    for (f, (x, y)) in sa.iter().zip(&sb).enumerate() {
        assert_eq!(physics(x), physics(y), "stats of frame {f} differ");
    }
    // contact happened after the stop, so self-contact's state was carried over
    assert!(
        !contact
            || sb[stop + 1..]
                .iter()
                .any(|l| l["contact_pairs"].as_u64() > Some(0)),
        "no self-contact after frame {stop}: the test proves less than it should"
    );
    // provenance on every line, with the threads of the process that wrote it
    assert_eq!(sb[stop]["threads"], 1);
    assert_eq!(sb[stop + 1]["threads"], 2);
    for l in &sb {
        assert_eq!(l["backend"], "cpu");
        assert_eq!(l["pericloth_version"], env!("CARGO_PKG_VERSION"));
        assert!(l["git_commit"].is_string() && l["solver_method"].is_string());
    }
}

/// Two layers over the ball at ci, with `extra` settings (self-contact from frame 8, obstacle
/// contact), stopped at frame 9 of 13 and resumed.
fn compare_two_layer_runs(extra: &[&str], name: &str) {
    let mut scene = vec![
        "cloth-over-ball",
        "--set",
        "quality=ci",
        "--set",
        "layers=2",
    ];
    for set in extra {
        scene.extend(["--set", set]);
    }
    compare_runs(&scene, 9, 13, name, true);
}

#[test]
fn resumed_contact_run_matches_an_uninterrupted_one_bit_for_bit() {
    compare_two_layer_runs(&[], "layers");
}

#[test]
fn resumed_bdf2_run_matches_an_uninterrupted_one_bit_for_bit() {
    // BDF2 reads the last step's start and its correction (checkpointed); the cloth lands on
    // the ball in frame 8
    compare_runs(
        &[
            "cloth-over-ball",
            "--set",
            "quality=ci",
            "--set",
            "solver.integrator=bdf2",
        ],
        9,
        13,
        "bdf2",
        false,
    );
}

#[test]
fn resumed_cholesky_run_matches_an_uninterrupted_one_bit_for_bit() {
    // the Cholesky factor is kept across steps and refreshed at each frame's first step, where
    // the resumed run starts
    compare_two_layer_runs(&["solver.preconditioner=cholesky"], "cholesky");
}

#[test]
fn resumed_held_multigrid_run_matches_an_uninterrupted_one_bit_for_bit() {
    // a held multigrid hierarchy is set up again at each frame's first step, as the factor is
    compare_two_layer_runs(
        &["solver.preconditioner=multigrid", "solver.multigrid_hold=8"],
        "held-multigrid",
    );
}

#[test]
fn resumed_twisting_cylinder_matches_bit_for_bit() {
    // (its ci frames have no self-contact pairs yet; the handles' motion and the step's
    // broad phase still carry over)
    compare_runs(
        &["twisting-cylinder", "--set", "quality=ci"],
        3,
        7,
        "twist",
        false,
    );
}

#[test]
fn provenance_is_recorded_and_the_scene_file_still_runs() {
    let root = temp_dir("resume", "provenance");
    ok(&cli(
        &[
            "run",
            "cloth-over-ball",
            "--set",
            "quality=ci",
            "--frames",
            "1",
        ],
        Some(&root.join("a")),
    ));
    let text = std::fs::read_to_string(root.join("a/scene.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let p = table["provenance"].as_table().unwrap();
    for key in ["version", "commit", "method", "threads", "backend"] {
        assert!(p.contains_key(key), "[provenance] lacks {key}: {text}");
    }
    assert_eq!(p["backend"].as_str(), Some("cpu"));
    let scene = root.join("a/scene.toml").to_string_lossy().to_string();
    ok(&cli(
        &["run", &scene, "--frames", "1"],
        Some(&root.join("b")),
    ));
    let a = std::fs::read(root.join("a/frame_00001.ply")).unwrap();
    let b = std::fs::read(root.join("b/frame_00001.ply")).unwrap();
    assert_eq!(a, b);
}

#[test]
fn resume_errors_name_the_file_and_never_panic() {
    let root = temp_dir("resume", "errors");
    let missing = root.join("nothing-here");
    let o = cli(&["run", "--resume", &missing.to_string_lossy()], None);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("checkpoint.bin") && e.contains("no checkpoint"),
        "{e}"
    );

    let dir = root.join("run");
    ok(&cli(
        &[
            "run",
            "twisting-cylinder",
            "--set",
            "quality=ci",
            "--frames",
            "2",
        ],
        Some(&dir),
    ));
    let d = dir.to_string_lossy().to_string();
    let ck = dir.join("checkpoint.bin");
    let good = std::fs::read(&ck).unwrap();

    // a damaged checkpoint
    let mut bad = good.clone();
    let mid = bad.len() / 2;
    bad[mid] ^= 1;
    std::fs::write(&ck, &bad).unwrap();
    let o = cli(&["run", "--resume", &d, "--frames", "3"], None);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("checkpoint.bin") && e.contains("corrupt"),
        "{e}"
    );
    std::fs::write(&ck, &good[..good.len() - 3]).unwrap();
    let o = cli(&["run", "--resume", &d, "--frames", "3"], None);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("checkpoint.bin"), "{e}");
    assert!(!e.contains("panick"), "{e}");
    std::fs::write(&ck, &good).unwrap();

    // a changed scene
    let scene = dir.join("scene.toml");
    let text = std::fs::read_to_string(&scene).unwrap();
    let changed = text.replacen("time_step = ", "time_step = 0.5e-3 #", 1);
    assert_ne!(changed, text);
    std::fs::write(&scene, &changed).unwrap();
    let o = cli(&["run", "--resume", &d, "--frames", "3"], None);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("scene hash"), "{e}");
    std::fs::write(&scene, &text).unwrap();

    // another format, or fewer frames than the checkpoint
    let o = cli(&["run", "--resume", &d, "--format", "obj"], None);
    assert!(!o.status.success());
    let o = cli(&["run", "--resume", &d, "--frames", "1"], None);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("nothing to resume"),
        "{e}"
    );
    // at the checkpoint already: nothing changes; then it goes on
    ok(&cli(&["run", "--resume", &d], None));
    assert_eq!(std::fs::read(&ck).unwrap(), good);
    ok(&cli(&["run", "--resume", &d, "--frames", "3"], None));
    assert_eq!(stats(&dir).len(), 4);
}
