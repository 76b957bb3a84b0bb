//! Opening a run in Blender (`tools/blender/import_run.py`, docs/scenes.md "Opening a run in
//! Blender"): Blender's Mesh Cache modifier plays `animation.pc2` on the mesh of
//! `frame_00000.ply` so that Blender frame k evaluates, before the object's Y-up → Z-up
//! rotation, to exactly the f32 positions of `frame_0000k.ply`. Skipped with a notice where
//! `/usr/bin/blender` is missing, unless `PERICLOTH_REQUIRE_BLENDER` is set.

mod common;
use common::{blender_available, pericloth_cli, temp_dir, BLENDER};

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;

/// The last frame of the test run (frames 0..=LAST).
const LAST: usize = 5;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/blender/import_run.py")
}

/// `blender -b --factory-startup --python tools/blender/import_run.py -- ARGS`; Blender's own
/// warnings (audio, GPU, …) are ignored: only the exit code and the files written count.
fn blender_import(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(BLENDER)
        .args([
            "-b",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
        ])
        .arg(script())
        .arg("--")
        .args(args)
        .output()
        .expect("blender starts")
}

fn output_text(out: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn ply_frame(run: &Path, k: usize) -> Vec<f32> {
    pericloth::mesh::ply::read_ply(&run.join(format!("frame_{k:05}.ply")))
        .unwrap()
        .positions
        .iter()
        .flat_map(|p| p.as_vec3().to_array())
        .collect()
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn blender_plays_the_point_cache_as_the_ply_frames() {
    if !blender_available() {
        return;
    }
    let start = Instant::now();
    let dir = temp_dir("blender", "import");
    let run = dir.join("run");
    let out = pericloth_cli()
        .args(["run", "hanging-cloth", "--set", "quality=ci", "--frames"])
        .arg(LAST.to_string())
        .args(["--threads", "2", "--quiet", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", output_text(&out));
    let simulated = start.elapsed();

    let json = dir.join("result.json");
    let blend = dir.join("run.blend");
    let checked = [0, 1, LAST];
    let frames_arg = checked.map(|k| k.to_string()).join(",");
    let out = blender_import(&[
        run.as_os_str(),
        "--save".as_ref(),
        blend.as_os_str(),
        "--check-frames".as_ref(),
        frames_arg.as_ref(),
        "--check-out".as_ref(),
        json.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "blender failed: {}",
        output_text(&out)
    );
    assert!(
        blend.exists(),
        "no {}: {}",
        blend.display(),
        output_text(&out)
    );
    let result: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("the check's JSON")).unwrap();

    // The scene: frames 0..=LAST at the run's 30 frames per second.
    assert_eq!(result["scene_frame_start"], 0, "{result}");
    assert_eq!(result["scene_frame_end"], LAST as u64);
    assert_eq!(result["fps"], 30);
    assert_eq!(result["fps_base"].as_f64(), Some(1.0));
    // The cache: PC2, no axis conversion (Blender's +Y forward, +Z up).
    let modifiers = result["modifiers"].as_array().unwrap();
    assert_eq!(modifiers.len(), 1, "{result}");
    assert_eq!(modifiers[0]["cache_format"], "PC2");
    assert_eq!(modifiers[0]["forward_axis"], "POS_Y");
    assert_eq!(modifiers[0]["up_axis"], "POS_Z");
    // The object: +90° about X, so that scene (x, y, z) is Blender (x, −z, y).
    let want_matrix = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for (i, row) in want_matrix.iter().enumerate() {
        for (j, want) in row.iter().enumerate() {
            let got = result["matrix_world"][i][j].as_f64().unwrap();
            assert!((got - want).abs() < 1e-6, "matrix_world[{i}][{j}] = {got}");
        }
    }

    // The frames: different from each other (a static mesh or a frame off by one fails) and
    // equal, bit for bit, to the PLY files.
    let ply: Vec<Vec<f32>> = (0..=LAST).map(|k| ply_frame(&run, k)).collect();
    let n = ply[0].len() / 3;
    assert_eq!(n, 144, "hanging-cloth at ci quality");
    for k in 1..=LAST {
        assert!(
            max_difference(&ply[k], &ply[k - 1]) > 1e-4,
            "frames {} and {k} do not differ",
            k - 1
        );
    }
    assert!(max_difference(&ply[0], &ply[LAST]) > 1e-3);
    let mut worst = 0.0f32;
    for k in checked {
        let got: Vec<f32> = result["frames"][k.to_string()]
            .as_array()
            .unwrap_or_else(|| panic!("no frame {k} in the JSON"))
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(got.len(), 3 * n, "frame {k}: vertex count");
        let diff = max_difference(&got, &ply[k]);
        worst = worst.max(diff);
        let mismatch = got
            .iter()
            .zip(&ply[k])
            .position(|(a, b)| a.to_bits() != b.to_bits());
        assert!(
            mismatch.is_none(),
            "Blender frame {k} differs from frame_{k:05}.ply (max {diff:e} m), first at \
             vertex {} coordinate {}",
            mismatch.unwrap() / 3,
            mismatch.unwrap() % 3
        );
    }
    println!(
        "blender {}: frames {checked:?} of {n} vertices equal the PLY frames (max difference \
         {worst:e} m); simulate {:.1} s, blender {:.1} s",
        result["blender_version"],
        simulated.as_secs_f64(),
        (start.elapsed() - simulated).as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn blender_import_of_a_missing_run_fails() {
    if !blender_available() {
        return;
    }
    let dir = temp_dir("blender", "missing");
    let out = blender_import(&[dir.join("no-such-run").as_os_str()]);
    assert!(!out.status.success(), "{}", output_text(&out));
    assert!(
        output_text(&out).contains("no frame_00000.ply"),
        "{}",
        output_text(&out)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
