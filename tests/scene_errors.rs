//! Scene mistakes are errors that name the key, the value or the element.

use pericloth::scene;

fn err(name: &str, sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match scene::load(name, &sets).and_then(|s| s.build().map(|_| ())) {
        Ok(()) => panic!("{name} {sets:?} should fail"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn misspelt_key_is_named() {
    let e = err("hanging-cloth", &["solver.time_stpe=1e-3"]);
    assert!(e.contains("time_stpe"), "{e}");
}

#[test]
fn unknown_scene_lists_the_builtins() {
    let e = err("no-such-scene", &[]);
    assert!(
        e.contains("no-such-scene") && e.contains("cloth-over-ball"),
        "{e}"
    );
}

#[test]
fn unknown_quality_lists_the_presets() {
    let e = err("cloth-over-ball", &["quality=ultra"]);
    assert!(e.contains("ultra") && e.contains("paper"), "{e}");
}

#[test]
fn bad_solver_value_names_the_key() {
    let e = err("cloth-over-ball", &["solver.time_step=-1"]);
    assert!(e.contains("solver.time_step"), "{e}");
}

#[test]
fn bad_material_parameter_is_named() {
    let e = err("cloth-over-ball", &["membrane.material.s0=-5"]);
    assert!(e.contains("s0"), "{e}");
}

#[test]
fn unknown_handle_group_lists_the_groups() {
    let e = err("hanging-cloth", &["membrane.0.handle.0.group=top"]);
    assert!(e.contains("`top`") && e.contains("edge-z-min"), "{e}");
}

#[test]
fn obstacle_missing_a_key_is_named() {
    let e = err("cloth-over-ball", &["obstacle.0.shape=capsule"]);
    assert!(e.contains("obstacle.0") && e.contains("`a`"), "{e}");
}

#[test]
fn missing_mesh_file_names_the_file() {
    let e = err(
        "cloth-over-ball",
        &["membrane.0.mesh={ generator = \"file\", path = \"/nonexistent/cloth.obj\" }"],
    );
    assert!(e.contains("/nonexistent/cloth.obj"), "{e}");
}

#[test]
fn override_of_a_missing_list_entry_is_named() {
    let e = err("cloth-over-ball", &["membrane.3.bending=1"]);
    assert!(
        e.contains("membrane.3.bending") && e.contains("out of range"),
        "{e}"
    );
}

/// A scene file of two unit quads crossing at right angles (membrane 0 flat in XZ, membrane 1
/// upright in XY through its middle), with `policy` as `solver.contact.initial_intersections`.
fn crossing_quads(name: &str, policy: &str, contact: bool) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "pericloth-scene-errors-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("crossing.toml");
    let text = format!(
        r#"
name = "crossing-quads"
gravity_scale = 0.0
[solver.contact]
enabled = {contact}
initial_intersections = "{policy}"
[output]
frames = 1
[[membrane]]
mesh = {{ generator = "grid", size = [1.0, 1.0], resolution = [2, 2] }}
[[membrane]]
mesh = {{ generator = "grid", size = [1.0, 1.0], resolution = [2, 2] }}
transform = {{ rotate = [90.0, 0.0, 0.0], translate = [0.05, 0.0, 0.03] }}
"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn run_file(path: &std::path::Path) -> pericloth::Result<pericloth::run::RunSummary> {
    let loaded = scene::load(path.to_str().unwrap(), &[])?;
    let options = pericloth::run::RunOptions {
        out_dir: path.parent().unwrap().join("out"),
        ..Default::default()
    };
    pericloth::run::run_scene(
        &loaded,
        &options,
        &std::sync::atomic::AtomicBool::new(false),
        &mut |_, _| {},
    )
}

#[test]
fn intersecting_input_is_an_error_naming_the_pair_and_the_scene() {
    let path = crossing_quads("error", "error", true);
    let e = run_file(&path).unwrap_err().to_string();
    assert!(
        e.contains("crossing.toml")
            && e.contains("intersect")
            && e.contains("membrane 0 triangle")
            && e.contains("membrane 1 triangle")
            && e.contains("initial_intersections"),
        "{e}"
    );
    // nothing was written
    assert!(!path
        .parent()
        .unwrap()
        .join("out")
        .join("stats.jsonl")
        .exists());
    // the same with the default policy (no key at all)
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("initial_intersections = \"error\"", "")).unwrap();
    let e = run_file(&path).unwrap_err().to_string();
    assert!(e.contains("membrane 0 triangle"), "{e}");
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn intersecting_input_runs_with_a_warning_when_allowed_or_contact_is_off() {
    for (name, policy, contact) in [("allow", "allow", true), ("off", "error", false)] {
        let path = crossing_quads(name, policy, contact);
        let summary = run_file(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(summary.frames, 1);
        assert_eq!(summary.warnings.len(), 1, "{name}: {:?}", summary.warnings);
        let w = &summary.warnings[0];
        assert!(
            w.contains("membrane 0 triangle") && w.contains("membrane 1 triangle"),
            "{w}"
        );
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }
}

#[test]
fn the_cli_prints_the_warning_on_stderr_and_fails_on_error() {
    let path = crossing_quads("cli", "allow", true);
    let out = path.parent().unwrap().join("cli-out");
    let run = |file: &std::path::Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pericloth"))
            .args(["run", file.to_str().unwrap(), "--quiet", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run(&path);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning:") && stderr.contains("intersect"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("\"allow\"", "\"error\"")).unwrap();
    let o = run(&path);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("error:") && stderr.contains("membrane 1 triangle"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// `[air]` values that make no sense are named; an unknown key in it too.
#[test]
fn bad_air_is_named() {
    let e = err("cloth-over-ball", &["quality=ci", "air.drag=-0.1"]);
    assert!(e.contains("air.drag") && e.contains("-0.1"), "{e}");
    let e = err("cloth-over-ball", &["quality=ci", "air.wind=[1, 0, nan]"]);
    assert!(e.contains("air.wind"), "{e}");
    let e = err("cloth-over-ball", &["quality=ci", "air.drgg=1"]);
    assert!(e.contains("drgg"), "{e}");
}

/// A time step written to 8 digits of a whole divisor of the frame is that divisor: 1/120 s
/// at 60 fps is 2 steps, whether written 0.0083333333 or to every digit (a longer one is
/// shortened to it); one shorter by more than a millionth is not.
#[test]
fn a_time_step_written_to_eight_digits_is_the_divisor_meant() {
    let steps = |h: &str| {
        let sets = [
            format!("solver.time_step={h}"),
            "output.frame_rate=60".to_string(),
        ];
        let loaded = scene::load("hanging-cloth", &sets).expect("scene");
        (
            loaded.scene.steps_per_frame(),
            loaded.scene.solver_params().time_step,
        )
    };
    for h in ["0.0083333333", "0.008333333333333333", "0.00833334"] {
        let (n, h1) = steps(h);
        assert_eq!(n, 2, "time_step {h}");
        assert!((h1 - 1.0 / 120.0).abs() < 1e-15, "time_step {h}: {h1}");
    }
    assert_eq!(steps("0.0083333").0, 3);
    assert_eq!(steps("0.001").0, 17);
}
