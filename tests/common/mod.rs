//! Shared helpers for the physics tests.
#![allow(dead_code)]

use pericloth::material::{Material, NeoHookean, StVenantKirchhoff, Stretching};
use pericloth::math::{Real, Vec3};
use pericloth::mesh::{generators, TriMesh};
use pericloth::model::{Air, MembraneParams, Model, ModelBuilder};

/// Every stretching law with representative membrane moduli [N/m].
pub fn all_materials() -> Vec<Material> {
    vec![
        Material::NeoHookean(NeoHookean {
            s0: 120.0,
            s1: 80.0,
        }),
        Material::Stretching(Stretching { s0: 500.0, n: 3 }),
        Material::Stretching(Stretching { s0: 500.0, n: 4 }),
        Material::Stvk(StVenantKirchhoff {
            s0: 100.0,
            s1: 40.0,
        }),
    ]
}

/// A small irregular flat patch (1 m², 7×7 vertices, jittered).
pub fn irregular_patch() -> TriMesh {
    generators::jittered_grid(1.0, 1.0, 7, 7, 0.3, 11)
}

/// A curved irregular patch (a bump), so that rest normals differ from vertex to vertex.
pub fn curved_patch() -> TriMesh {
    let mut m = irregular_patch();
    for p in &mut m.positions {
        p.y = 0.15 * (2.0 * p.x).cos() * (1.5 * p.z).cos() + 0.05 * p.x;
    }
    m
}

/// A model of one membrane with `material` and bending `kb` (multiple of s₀).
pub fn model_of(mesh: &TriMesh, material: Material, kb: Real) -> Model {
    let mut b = ModelBuilder::new();
    let params = MembraneParams {
        material,
        bending: kb,
        ..Default::default()
    };
    b.add_membrane(mesh, &params).expect("membrane");
    b.build().expect("model")
}

/// A free 7 × 7 cloth of 0.5 m (no handle, no obstacle; s₀ = 500 N/m, 0.2 kg/m²) in `air`
/// under `gravity`.
pub fn free_cloth(air: Air, gravity: Vec3) -> Model {
    let mesh = generators::rectangle_grid(0.5, 0.5, 7, 7);
    let mut b = ModelBuilder::new();
    b.gravity(gravity).air(air);
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0: 500.0, n: 3 }),
        thickness: 0.002,
        density: 0.2,
        ..Default::default()
    };
    b.add_membrane(&mesh, &params).expect("grid");
    b.build().expect("grid")
}

/// A deterministic pseudo-random number in [-1, 1).
pub fn noise(state: &mut u64) -> Real {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
}

/// A smooth large deformation of `x` plus a small random perturbation.
pub fn deform(x: &[Vec3], amplitude: Real, seed: u64) -> Vec<Vec3> {
    let mut s = seed;
    x.iter()
        .map(|p| {
            let smooth = Vec3::new(
                1.2 * p.x + 0.1 * p.z,
                p.y + 0.2 * (3.0 * p.x).sin() + 0.1 * p.z * p.z,
                0.9 * p.z - 0.15 * p.x * p.x,
            );
            smooth + Vec3::new(noise(&mut s), noise(&mut s), noise(&mut s)) * amplitude
        })
        .collect()
}

/// The hanging cloth of Fig. 7 in the XY plane: `n × n` vertices over 1 m², top edge pinned.
pub fn hanging_cloth(n: usize, s0: Real, gravity_scale: Real, jitter: Real) -> (Model, TriMesh) {
    pericloth::bench::hanging_cloth_model(n, s0, gravity_scale, jitter)
}

/// The `pericloth` binary built for these tests.
pub fn pericloth_cli() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_pericloth"))
}

/// A fresh, empty directory `<tmp>/pericloth-<prefix>-<name>-<pid>`.
pub fn temp_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let dir =
        std::env::temp_dir().join(format!("pericloth-{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temporary directory");
    dir
}

/// A small run of cloth-over-ball into `dir` (ci quality, `frames` frames after frame 0).
pub fn simulate_cloth_over_ball(dir: &std::path::Path, frames: usize) {
    let loaded = pericloth::scene::load("cloth-over-ball", &["quality=ci".to_string()]).unwrap();
    let options = pericloth::run::RunOptions {
        out_dir: dir.to_path_buf(),
        frames: Some(frames),
        ..Default::default()
    };
    pericloth::run::run_scene(
        &loaded,
        &options,
        &std::sync::atomic::AtomicBool::new(false),
        &mut |_, _| {},
    )
    .unwrap();
}

/// `A₃'(λ) = (λ³ − λ⁻³)/3`, the principal stress of the A₃ law per unit `s₀` (Eq. 39–40).
pub fn a3_prime(l: Real) -> Real {
    (l.powi(3) - l.powi(-3)) / 3.0
}

/// Root `λ ≥ 1` of `A₃'(λ) = t` for `t ≥ 0` (bisection; `A₃'` is increasing).
pub fn a3_stretch(t: Real) -> Real {
    let (mut lo, mut hi) = (1.0, 10.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if a3_prime(mid) < t {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Debian's headless browser (the viewer tests).
pub const CHROMIUM: &str = "/usr/bin/chromium";

/// Whether Chromium is installed; where it is not, a test skips with a notice, unless
/// `PERICLOTH_REQUIRE_CHROMIUM` is set (CI), where the missing browser fails the test.
pub fn chromium_available() -> bool {
    program_available(
        CHROMIUM,
        "PERICLOTH_REQUIRE_CHROMIUM",
        "apt-get install chromium",
    )
}

/// Whether the program at `path` exists; where it does not, a test skips with a notice naming
/// `install`, unless the environment variable `require` is set, where it fails.
fn program_available(path: &str, require: &str, install: &str) -> bool {
    if std::path::Path::new(path).exists() {
        return true;
    }
    assert!(
        std::env::var_os(require).is_none(),
        "{path} is missing and {require} is set"
    );
    println!("SKIPPED: {path} is not installed ({install})");
    false
}

/// Pixels of a screenshot in the membranes' colours: front orange or back blue (ground and
/// background are grey).
pub fn cloth_pixels(img: &pericloth::render::Image) -> usize {
    let mut cloth = 0;
    for y in 0..img.height() {
        for x in 0..img.width() {
            let c = img.get(x, y);
            let (r, b) = (c[0] as i32, c[2] as i32);
            if (r > 100 && r - b > 50) || (b > 50 && b - r > 30) {
                cloth += 1;
            }
        }
    }
    cloth
}

/// Headless Chromium at 800×600 with software WebGL (SwiftShader), nothing fetched in the
/// background, and its profile in `profile`; in a process group of its own, so that
/// [`kill_browser`] ends its renderer and GPU processes too.
pub fn chromium(profile: &std::path::Path) -> std::process::Command {
    use std::os::unix::process::CommandExt;
    let mut command = std::process::Command::new(CHROMIUM);
    command.process_group(0);
    command
        .args([
            "--headless",
            "--no-sandbox",
            "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=800,600",
        ])
        .arg(format!("--user-data-dir={}", profile.display()));
    command
}

/// Ends a browser started by [`chromium`] and every process of its group.
pub fn kill_browser(child: &mut std::process::Child) {
    let group = format!("-{}", child.id());
    let _ = std::process::Command::new("kill")
        .args(["-KILL", "--", &group])
        .status();
    let _ = child.wait();
}

/// Debian's Blender (`tests/blender.rs`, `tools/blender/import_run.py`).
pub const BLENDER: &str = "/usr/bin/blender";

/// Whether Blender is installed; where it is not, a test skips with a notice, unless
/// `PERICLOTH_REQUIRE_BLENDER` is set (CI), where the missing program fails the test.
pub fn blender_available() -> bool {
    program_available(
        BLENDER,
        "PERICLOTH_REQUIRE_BLENDER",
        "apt-get install --no-install-recommends blender",
    )
}
