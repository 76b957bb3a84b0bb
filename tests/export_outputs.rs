//! `pericloth export`: the `.glb` parses back with the `gltf` crate and holds every frame, the
//! HTML viewer is self-contained and shows the cloth in headless Chromium, the `.pc2` and OBJ
//! exports hold the selected frames, and bad input gives a clear error.
//! (The `.pc2` writer/reader round trip itself is tested in `io_outputs.rs`.)

mod common;
use common::{
    chromium, chromium_available, cloth_pixels, kill_browser, pericloth_cli,
    simulate_cloth_over_ball, temp_dir,
};

use pericloth::render::Image;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

fn frame_positions(dir: &Path, k: usize) -> Vec<[f32; 3]> {
    pericloth::mesh::load(&dir.join(format!("frame_{k:05}.ply")))
        .unwrap()
        .positions
        .iter()
        .map(|p| p.as_vec3().to_array())
        .collect()
}

fn export(dir: &Path, args: &[&str]) -> String {
    let out = pericloth_cli()
        .arg("export")
        .arg(dir)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn glb_parses_back_with_every_frame() {
    let dir = temp_dir("export", "glb");
    simulate_cloth_over_ball(&dir, 4);
    let stdout = export(&dir, &["--glb"]);
    assert!(stdout.contains("animation.glb"), "{stdout}");
    let bytes = std::fs::read(dir.join("animation.glb")).unwrap();
    let gltf = gltf::Gltf::from_slice(&bytes).expect("a valid glTF");
    let blob = gltf.blob.as_deref().expect("a BIN chunk");
    let frames: Vec<Vec<[f32; 3]>> = (0..=4).map(|k| frame_positions(&dir, k)).collect();
    let mesh = gltf.meshes().next().unwrap();
    let prim = mesh.primitives().next().unwrap();
    let reader = prim.reader(|_| Some(blob));
    let base: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    assert_eq!(base.len(), frames[0].len(), "vertex count");
    assert_eq!(base, frames[0]);
    let triangles = reader.read_indices().unwrap().into_u32().count() / 3;
    let ply = pericloth::mesh::load(&dir.join("frame_00000.ply")).unwrap();
    assert_eq!(triangles, ply.triangles.len());
    // morph target k - 1 carries frame k
    let targets: Vec<Vec<[f32; 3]>> = reader
        .read_morph_targets()
        .map(|(p, n, _)| {
            assert!(n.is_some(), "targets carry normals");
            p.unwrap().collect()
        })
        .collect();
    assert_eq!(targets.len(), 4);
    for (k, t) in targets.iter().enumerate() {
        assert_eq!(t.len(), base.len());
        for (i, d) in t.iter().enumerate() {
            for c in 0..3 {
                let got = base[i][c] + d[c];
                let want = frames[k + 1][i][c];
                assert!(
                    (got - want).abs() < 1e-6,
                    "frame {} vertex {i}: {got} vs {want}",
                    k + 1
                );
            }
        }
    }
    // the weights animation: one key per frame, only the frame's own target at weight 1
    let anim = gltf.animations().next().expect("an animation");
    let channel = anim
        .channels()
        .find(|c| c.target().property() == gltf::animation::Property::MorphTargetWeights)
        .expect("a weights channel");
    let r = channel.reader(|_| Some(blob));
    let times: Vec<f32> = r.read_inputs().unwrap().collect();
    assert_eq!(times.len(), 5);
    assert!(times.windows(2).all(|w| w[1] > w[0]));
    let weights: Vec<f32> = match r.read_outputs().unwrap() {
        gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => w.into_f32().collect(),
        _ => panic!("not weights"),
    };
    assert_eq!(weights.len(), 5 * 4);
    for k in 0..5 {
        for t in 0..4 {
            let expected = if k >= 1 && t == k - 1 { 1.0 } else { 0.0 };
            assert_eq!(weights[k * 4 + t], expected);
        }
    }
    // the ball and the ground are there too
    assert_eq!(gltf.meshes().count(), 3);
    assert_eq!(gltf.nodes().count(), 3);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn pc2_and_obj_exports_hold_the_selected_frames() {
    let dir = temp_dir("export", "pc2");
    simulate_cloth_over_ball(&dir, 4);
    export(&dir, &["--pc2", "--obj", "--frames", "1..", "--step", "2"]);
    let pc2 = pericloth::io::read_pc2(&dir.join("export.pc2")).unwrap();
    assert_eq!(pc2.samples.len(), 2);
    assert_eq!((pc2.start_frame, pc2.sample_rate), (1.0, 2.0));
    assert_eq!(pc2.samples[0], frame_positions(&dir, 1));
    assert_eq!(pc2.samples[1], frame_positions(&dir, 3));
    for k in [1, 3] {
        let obj =
            pericloth::mesh::load(&dir.join("obj").join(format!("frame_{k:05}.obj"))).unwrap();
        let ply = pericloth::mesh::load(&dir.join(format!("frame_{k:05}.ply"))).unwrap();
        // OBJ keeps the shortest decimal of each f32: equal as f32
        let f32s = |m: &pericloth::mesh::TriMesh| -> Vec<[f32; 3]> {
            m.positions.iter().map(|p| p.as_vec3().to_array()).collect()
        };
        assert!(f32s(&obj) == f32s(&ply), "frame {k}: OBJ positions differ");
        assert!(
            obj.triangles == ply.triangles,
            "frame {k}: OBJ triangles differ"
        );
    }
    assert!(!dir.join("obj").join("frame_00002.obj").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn html_viewer_is_one_file_that_loads_nothing() {
    let dir = temp_dir("export", "html");
    simulate_cloth_over_ball(&dir, 2);
    // `export --html DIR/view.html`: the run directory is the page's directory
    let out = pericloth_cli()
        .args(["export", "--html"])
        .arg(dir.join("view.html"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(dir.join("view.html")).unwrap();
    assert!(html.contains("webgl2") && html.contains("pericloth-data"));
    for remote in ["http://", "https://", "src=\"", "<link", "import "] {
        assert!(!html.contains(remote), "the page references {remote}");
    }
    assert!(
        !dir.join("animation.glb").exists(),
        "only what was asked for"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn html_viewer_shows_the_cloth_in_headless_chromium() {
    if !chromium_available() {
        return;
    }
    let dir = temp_dir("export", "chromium");
    simulate_cloth_over_ball(&dir, 3);
    export(&dir, &["--html"]);
    let shot = dir.join("shot.png");
    let profile = dir.join("profile");
    let url = format!("file://{}#frame=2", dir.join("view.html").display());
    let mut child = chromium(&profile)
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .stdout(Stdio::null())
        // a file, not a pipe: a full pipe would stall the browser
        .stderr(std::fs::File::create(dir.join("chromium.log")).unwrap())
        .spawn()
        .unwrap();
    // a hung browser fails the test instead of hanging it
    let deadline = Instant::now() + Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            kill_browser(&mut child);
            panic!("chromium did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        shot.exists(),
        "no screenshot: {}",
        std::fs::read_to_string(dir.join("chromium.log")).unwrap_or_default()
    );
    let img = Image::decode_png(&std::fs::read(&shot).unwrap()).unwrap();
    assert_eq!((img.width(), img.height()), (800, 600));
    let cloth = cloth_pixels(&img);
    let mut distinct = std::collections::HashSet::new();
    for y in 0..img.height() {
        for x in 0..img.width() {
            distinct.insert(img.get(x, y));
        }
    }
    assert!(
        distinct.len() > 50,
        "a nearly uniform screenshot ({} colours)",
        distinct.len()
    );
    assert!(
        cloth > 800 * 600 / 50,
        "only {cloth} cloth-coloured pixels in the screenshot"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = temp_dir("export", "errors");
    simulate_cloth_over_ball(&dir, 1);
    let run = |args: &[&str]| {
        let out = pericloth_cli().arg("export").args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!err.contains("panicked"), "{err}");
        err
    };
    let d = dir.to_string_lossy().into_owned();
    assert!(run(&[]).contains("give the output directory"));
    assert!(run(&["/no/such/dir"]).contains("no such directory"));
    let stray = format!("{d}/nothing/view.html");
    assert!(run(&["--html", &stray]).contains("no scene.toml"));
    assert!(run(&[&d, "--frames", "7..9"]).contains("selects no frame"));
    let own = format!("{d}/animation.pc2");
    assert!(run(&[&d, "--pc2", &own]).contains("the run's own point cache"));
    std::fs::remove_dir_all(&dir).ok();
}
