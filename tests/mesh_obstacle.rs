//! Mesh obstacles (tracker issue #3): the signed distance grid of a closed mesh (sign,
//! interpolation error, gradient), swept contact against thin and small obstacles, a cloth
//! dropped on a mesh obstacle, and the errors for bad mesh input.

use pericloth::material::{Material, Stretching};
use pericloth::math::{Real, Vec3};
use pericloth::mesh::{self, generators, TriMesh};
use pericloth::model::sdf::{exact_distance, winding_number};
use pericloth::model::{
    MembraneParams, ModelBuilder, Obstacle, RigidMotion, Shape, SignedDistanceGrid, State,
};
use pericloth::solver::{Solver, SolverParams};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn spot() -> TriMesh {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/meshes/spot.obj");
    mesh::load(&path).expect("spot.obj")
}

fn noise(state: &mut u64) -> Real {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
}

fn random_in(lo: Vec3, hi: Vec3, s: &mut u64) -> Vec3 {
    let u = Vec3::new(noise(s), noise(s), noise(s)) * 0.5 + Vec3::splat(0.5);
    lo + (hi - lo) * u
}

/// Signed exact distance: brute-force unsigned distance, sign from the generalised winding
/// number.
fn exact_signed(mesh: &TriMesh, p: Vec3) -> Real {
    let d = exact_distance(mesh, p);
    if winding_number(mesh, p).abs() > 0.5 {
        -d
    } else {
        d
    }
}

/// Max |interpolated − exact| over random points within `band` cells of spot's surface.
fn max_error_near_surface(mesh: &TriMesh, g: &SignedDistanceGrid, band: Real) -> Real {
    let (lo, hi) = mesh.bounding_box();
    let h = g.cell_size();
    let mut s = 99u64;
    let mut worst: Real = 0.0;
    let mut count = 0;
    while count < 300 {
        let p = random_in(lo, hi, &mut s);
        let exact = exact_signed(mesh, p);
        if exact.abs() > band * h {
            continue;
        }
        count += 1;
        let (d, _) = g.signed_distance(p);
        worst = worst.max((d - exact).abs());
    }
    worst
}

#[test]
fn spot_grid_has_the_right_sign_and_distance() {
    let mesh = spot();
    let (lo, hi) = mesh.bounding_box();
    let t = Instant::now();
    let g64 = SignedDistanceGrid::build(&mesh, 64, 0.0, "spot.obj").unwrap();
    let t64 = t.elapsed();
    let t = Instant::now();
    let g128 = SignedDistanceGrid::build(&mesh, 128, 0.0, "spot.obj").unwrap();
    let t128 = t.elapsed();
    eprintln!(
        "spot SDF build: 64³ {:?} ({:?} nodes), 128³ {:?} ({:?} nodes)",
        t64,
        g64.dims(),
        t128,
        g128.dims()
    );
    // sign at random points of the box, against the generalised winding number
    let mut s = 5u64;
    let mut inside = 0;
    for _ in 0..400 {
        let p = random_in(lo, hi, &mut s);
        let w = winding_number(&mesh, p);
        let exact = exact_distance(&mesh, p);
        if exact < 0.5 * g64.cell_size() {
            continue; // the sign of a value this close to zero is not meaningful
        }
        let (d, _) = g64.signed_distance(p);
        let expect_inside = w.abs() > 0.5;
        inside += expect_inside as usize;
        assert_eq!(d < 0.0, expect_inside, "{p}: d {d}, winding {w}");
    }
    assert!(inside > 20, "too few inside samples ({inside})");
    // the stored node signs too, at every 5th node
    let [nx, ny, nz] = g64.dims();
    for k in (0..nz).step_by(5) {
        for j in (0..ny).step_by(5) {
            for i in (0..nx).step_by(5) {
                let p = g64.node_position(i, j, k);
                let v = g64.node_value(i, j, k);
                if v.abs() > 0.5 * g64.cell_size() {
                    assert_eq!(v < 0.0, winding_number(&mesh, p).abs() > 0.5, "node {p}");
                }
            }
        }
    }
    // interpolation error near the surface: within a cell diagonal, smaller on the finer grid
    let e64 = max_error_near_surface(&mesh, &g64, 3.0);
    let e128 = max_error_near_surface(&mesh, &g128, 3.0);
    eprintln!(
        "max |interpolated − exact| within 3 cells of the surface: 64³ {e64:.2e} (cell {:.2e}), \
         128³ {e128:.2e} (cell {:.2e})",
        g64.cell_size(),
        g128.cell_size()
    );
    assert!(e64 < 3f64.sqrt() * g64.cell_size());
    assert!(e128 < 3f64.sqrt() * g128.cell_size());
    assert!(e128 < e64);
}

#[test]
fn sphere_mesh_sign_and_gradient() {
    let mesh = generators::sphere_shell(0.5, 3);
    let g = SignedDistanceGrid::build(&mesh, 48, 0.05, "sphere").unwrap();
    let h = g.cell_size();
    let mut s = 17u64;
    let mut checked = 0;
    for _ in 0..300 {
        let dir = Vec3::new(noise(&mut s), noise(&mut s), noise(&mut s)).normalize();
        let r = 0.5 + 0.3 * noise(&mut s);
        let p = dir * r;
        let (d, n) = g.signed_distance(p);
        if (r - 0.5).abs() > 2.0 * h {
            assert_eq!(d < 0.0, r < 0.5, "{p}: {d}");
        }
        // finite differences of the interpolant, away from cell faces (its kinks)
        let (origin, corner) = g.bounds();
        let local = (p - origin) / h;
        let frac = local - local.floor();
        let in_grid = p.cmpgt(origin).all() && p.cmplt(corner).all();
        if !in_grid || frac.min_element() < 0.01 || frac.max_element() > 0.99 || r < 0.15 {
            continue;
        }
        let e = 1e-5 * h;
        let f = |q: Vec3| g.signed_distance(q).0;
        let fd = Vec3::new(
            f(p + Vec3::X * e) - f(p - Vec3::X * e),
            f(p + Vec3::Y * e) - f(p - Vec3::Y * e),
            f(p + Vec3::Z * e) - f(p - Vec3::Z * e),
        ) / (2.0 * e);
        assert!(
            (fd.normalize() - n).length() < 1e-4,
            "{p}: n {n} vs fd {fd}"
        );
        assert!((fd.length() - 1.0).abs() < 0.1, "{p}: |∇d| {}", fd.length());
        // and close to the true normal of the sphere
        assert!(n.dot(dir) > 0.98, "{p}: n {n}");
        checked += 1;
    }
    assert!(checked > 100);
}

fn obstacle(shape: Shape) -> Obstacle {
    Obstacle {
        shape,
        thickness: 0.0,
        friction: 0.0,
        motion: RigidMotion::fixed(),
    }
}

#[test]
fn swept_contact_finds_thin_and_small_obstacles_in_one_step() {
    let xi = 0.001;
    let thin = obstacle(Shape::Box {
        center: Vec3::ZERO,
        half_extents: Vec3::new(0.5, 0.002, 0.5),
    });
    let small = obstacle(Shape::Sphere {
        center: Vec3::ZERO,
        radius: 0.01,
    });
    let ball = obstacle(Shape::mesh(
        SignedDistanceGrid::build(&generators::sphere_shell(0.02, 3), 24, 0.01, "ball").unwrap(),
    ));
    // 10 m/s over a 1/60 s step, through the middle of each
    let (a, b) = (Vec3::new(0.0, 0.08, 0.0), Vec3::new(0.0, -0.09, 0.0));
    for (name, o) in [
        ("thin box", &thin),
        ("small sphere", &small),
        ("mesh ball", &ball),
    ] {
        // the end point is outside: a static projection there sees nothing
        assert!(o.distance_at(b, 1.0 / 60.0).0 - xi > 0.0, "{name}");
        let s = o
            .first_contact(xi, a, b, 0.0, 1.0 / 60.0)
            .unwrap_or_else(|| panic!("{name}: tunnelled"));
        let hit = a + (b - a) * s;
        let gap = o.distance_at(hit, s / 60.0).0 - xi;
        assert!(
            (-1e-9..=0.1 * xi + 1e-6).contains(&gap),
            "{name}: gap {gap} at s {s}"
        );
        assert!(
            hit.y > 0.0,
            "{name}: the contact is on the side it came from"
        );
    }
    // a path that passes beside the small sphere finds nothing
    let off = Vec3::new(0.05, 0.0, 0.0);
    assert!(small
        .first_contact(xi, a + off, b + off, 0.0, 1.0 / 60.0)
        .is_none());
    // a moving obstacle: the thin box rises through a resting vertex within one step
    let rising = Obstacle {
        motion: RigidMotion {
            velocity: Vec3::new(0.0, 12.0, 0.0),
            ..Default::default()
        },
        ..thin.clone()
    };
    let p = Vec3::new(0.1, 0.1, 0.0);
    assert!(rising.distance_at(p, 1.0 / 60.0).0 > 0.0); // the box is past it at t1
    let s = rising.first_contact(xi, p, p, 0.0, 1.0 / 60.0).unwrap();
    assert!(rising.distance_at(p, s / 60.0).0 - xi <= 0.1 * xi + 1e-6);
}

/// Spot scaled to about 0.5 m, standing on nothing, and a cloth dropped onto its back.
#[test]
fn cloth_dropped_on_spot_ends_outside_it() {
    let spot = spot();
    let (lo, hi) = spot.bounding_box();
    let scale = 0.5 / (hi - lo).max_element();
    let center = (lo + hi) * 0.5;
    let placed = TriMesh {
        positions: spot
            .positions
            .iter()
            .map(|&p| (p - center) * scale)
            .collect(),
        triangles: spot.triangles.clone(),
    };
    let thickness = 0.004;
    let grid = SignedDistanceGrid::build(&placed, 64, 0.02, "spot.obj").unwrap();
    let top = placed.bounding_box().1.y;
    let cloth =
        generators::rectangle_grid(0.3, 0.3, 13, 13).translated(Vec3::new(0.0, top + 0.03, 0.0));
    let mut b = ModelBuilder::new();
    b.add_membrane(
        &cloth,
        &MembraneParams {
            material: Material::Stretching(Stretching { s0: 500.0, n: 3 }),
            bending: 0.01,
            thickness,
            ..Default::default()
        },
    )
    .unwrap();
    b.add_obstacle(Obstacle {
        shape: Shape::mesh(grid.clone()),
        thickness: 0.0,
        friction: 0.3,
        motion: RigidMotion::fixed(),
    });
    let model = b.build().unwrap();
    let mut state = State::at_rest(&model);
    let params = SolverParams {
        time_step: 1.0 / 240.0,
        max_iterations: 20,
        ..Default::default()
    };
    let mut solver = Solver::new(&model, params, &state);
    for _ in 0..96 {
        solver.step(&model, &mut state).unwrap();
    }
    let lowest = state
        .positions
        .iter()
        .map(|p| p.y)
        .fold(Real::INFINITY, Real::min);
    assert!(
        lowest < top,
        "the cloth should have draped (lowest {lowest})"
    );
    let tolerance = 0.1 * thickness;
    for (i, &p) in state.positions.iter().enumerate() {
        let (d, _) = grid.signed_distance(p);
        assert!(
            d >= thickness - tolerance,
            "vertex {i} at {p}: SDF {d} < clearance {thickness}"
        );
    }
}

fn scene_with(dir: &Path, obstacle: &str) -> PathBuf {
    let path = dir.join("scene.toml");
    std::fs::write(
        &path,
        format!(
            r#"name = "mesh-obstacle"
[output]
frames = 1
[[membrane]]
mesh = {{ generator = "grid", size = [0.2, 0.2], resolution = [3, 3] }}
[[obstacle]]
{obstacle}
"#
        ),
    )
    .unwrap();
    path
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pericloth-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn scenes_load_mesh_obstacles_and_name_bad_files() {
    let dir = temp_dir("mesh-obstacle");
    // the built-in mesh, placed by a transform
    let path = scene_with(
        &dir,
        r#"shape = "mesh"
mesh = "builtin:spot"
resolution = 24
transform = { scale = 0.3, translate = [0.0, -0.5, 0.0] }"#,
    );
    let loaded = pericloth::scene::load(path.to_str().unwrap(), &[]).unwrap();
    let built = loaded.build().unwrap();
    let Shape::Mesh { grid } = &built.model.obstacles[0].shape else {
        panic!("not a mesh obstacle");
    };
    let (lo, hi) = grid.mesh().bounding_box();
    assert!(((hi - lo).max_element() - 0.3 * 1.5).abs() < 0.2);
    assert!(hi.y < 0.0);
    // a file relative to the scene's directory, written as an absolute path when resolved
    let sphere = generators::sphere_shell(0.1, 2);
    std::fs::write(
        dir.join("ball.obj"),
        pericloth::io::obj(&sphere.positions, &sphere.triangles),
    )
    .unwrap();
    let path = scene_with(&dir, "shape = \"mesh\"\nmesh = \"ball.obj\"");
    let loaded = pericloth::scene::load(path.to_str().unwrap(), &[]).unwrap();
    assert!(loaded
        .resolved
        .contains(&dir.join("ball.obj").display().to_string()));
    loaded.build().unwrap();
    // a missing file
    let path = scene_with(&dir, "shape = \"mesh\"\nmesh = \"nothing-here.obj\"");
    let e = pericloth::scene::load(path.to_str().unwrap(), &[])
        .unwrap()
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("obstacle.0") && e.contains("nothing-here.obj"),
        "{e}"
    );
    // an open surface
    let sheet = generators::rectangle_grid(0.2, 0.2, 4, 4);
    std::fs::write(
        dir.join("sheet.obj"),
        pericloth::io::obj(&sheet.positions, &sheet.triangles),
    )
    .unwrap();
    let path = scene_with(&dir, "shape = \"mesh\"\nmesh = \"sheet.obj\"");
    let e = pericloth::scene::load(path.to_str().unwrap(), &[])
        .unwrap()
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("sheet.obj") && e.contains("not closed"), "{e}");
    // keys checked at load time
    let path = scene_with(&dir, "shape = \"mesh\"");
    let e = pericloth::scene::load(path.to_str().unwrap(), &[])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("obstacle.0") && e.contains("`mesh`"), "{e}");
    let path = scene_with(&dir, "shape = \"mesh\"\nmesh = \"builtin:teapot\"");
    let e = pericloth::scene::load(path.to_str().unwrap(), &[])
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("builtin:teapot") && e.contains("builtin:spot"),
        "{e}"
    );
    let path = scene_with(
        &dir,
        "shape = \"mesh\"\nmesh = \"builtin:spot\"\nresolution = 1",
    );
    let e = pericloth::scene::load(path.to_str().unwrap(), &[])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("resolution"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
