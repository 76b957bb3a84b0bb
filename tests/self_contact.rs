//! Self-contact in the solver (issue #3): the local step's objective, the CCD guarantee over
//! fast motion, stacked layers, and friction between membranes.

mod common;

use pericloth::contact::certify::{intersecting_pairs, min_distance};
use pericloth::contact::grid::Aabb;
use pericloth::contact::local_step::{barrier_descent, DescentScratch};
use pericloth::contact::pairs::ContactTopology;
use pericloth::material::{Material, Stretching};
use pericloth::math::{Real, Vec3};
use pericloth::mesh::generators;
use pericloth::model::{MembraneParams, Model, ModelBuilder, RigidMotion, State};
use pericloth::solver::{Solver, SolverParams};

/// `layers` square sheets (side `size`, `n × n` vertices) stacked `gap` apart along +Y.
fn stacked_sheets(layers: usize, size: Real, n: usize, gap: Real, friction: Real) -> Model {
    stacked_sheets_pinned(layers, size, n, gap, friction, &[])
}

/// As [`stacked_sheets`], with the listed vertices of the first sheet pinned.
fn stacked_sheets_pinned(
    layers: usize,
    size: Real,
    n: usize,
    gap: Real,
    friction: Real,
    pinned: &[u32],
) -> Model {
    let mut b = ModelBuilder::new();
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0: 500.0, n: 3 }),
        bending: 0.01,
        friction,
        ..Default::default()
    };
    let sheet = generators::jittered_grid(size, size, n, n, 0.2, 3);
    for k in 0..layers {
        b.add_membrane(
            &sheet.translated(Vec3::new(0.0, k as Real * gap, 0.0)),
            &params,
        )
        .unwrap();
    }
    if !pinned.is_empty() {
        b.add_handle(pinned.to_vec(), RigidMotion::default());
    }
    b.build().unwrap()
}

#[test]
fn local_step_never_increases_its_objective() {
    // two sheets 1 mm apart (inside the 7.5 mm reach), wrinkled at random
    let model = stacked_sheets(2, 0.3, 9, 0.001, 0.0);
    let mut s = 5u64;
    let y: Vec<Vec3> = model
        .rest_positions
        .iter()
        .map(|&p| {
            p + Vec3::new(
                0.0,
                2e-4 * common::noise(&mut s),
                2e-4 * common::noise(&mut s),
            )
        })
        .collect();
    assert!(intersecting_pairs(&y, &model.triangles).is_empty());
    let mut topo = ContactTopology::new(&model, 4.0, 0.1);
    let boxes: Vec<Aabb> = y
        .iter()
        .map(|&p| Aabb::of_points(&[p]).inflated(0.01))
        .collect();
    let pairs = topo.candidates(&boxes, &model.rest_positions);
    let mut z = y.clone();
    let mut scratch = DescentScratch::tracing();
    let kinematic = vec![false; y.len()];
    for stiffness in [1e-3, 1.0] {
        z.copy_from_slice(&y);
        let out = barrier_descent(
            &pairs,
            &y,
            &mut z,
            &kinematic,
            stiffness,
            30,
            &mut scratch,
            &|_, p| p,
        );
        assert!(out.steps > 5 && out.active_pairs > 0, "{out:?}");
        for w in out.objective.windows(2) {
            assert!(w[1] <= w[0], "objective rose: {:?}", out.objective);
        }
        assert!(out.objective.last().unwrap() < &out.objective[0]);
        // the sheets moved apart
        assert!(min_distance(&z, &model.triangles) > min_distance(&y, &model.triangles));
    }
}

/// Steps `model` from `state` for `steps` steps and asserts that no frame intersects.
fn run_intersection_free(model: &Model, state: &mut State, params: SolverParams, steps: usize) {
    let mut solver = Solver::new(model, params, state);
    for k in 0..steps {
        solver.step(model, state).unwrap();
        let bad = intersecting_pairs(&state.positions, &model.triangles);
        assert!(bad.is_empty(), "step {k}: {} intersecting pairs", bad.len());
    }
}

#[test]
fn a_sheet_shot_through_another_in_one_step_is_stopped() {
    // the upper sheet moves 0.1 m per step towards one 2 cm below: without CCD it would
    // pass straight through
    let model = stacked_sheets(2, 0.2, 6, 0.02, 0.2);
    let mut state = State::at_rest(&model);
    let h = 1e-3;
    for (v, m) in state.velocities.iter_mut().zip(&model.membrane_of) {
        if *m == 1 {
            *v = Vec3::new(0.0, -100.0, 0.0);
        }
    }
    let params = SolverParams {
        time_step: h,
        max_iterations: 10,
        ..Default::default()
    };
    run_intersection_free(&model, &mut state, params, 5);
    // the upper sheet stays above the lower one (vertex by vertex: same rest x, z)
    for i in 0..36 {
        let (lower, upper) = (state.positions[i], state.positions[i + 36]);
        assert!(upper.y > lower.y, "vertex {i}: {upper} below {lower}");
    }

    // and with self-contact off it does tunnel (the test can fail)
    let mut state = State::at_rest(&model);
    for (v, m) in state.velocities.iter_mut().zip(&model.membrane_of) {
        if *m == 1 {
            *v = Vec3::new(0.0, -100.0, 0.0);
        }
    }
    let mut off = params;
    off.contact.enabled = false;
    let mut solver = Solver::new(&model, off, &state);
    solver.step(&model, &mut state).unwrap();
    let upper_min = (36..72)
        .map(|i| state.positions[i].y)
        .fold(Real::MAX, Real::min);
    assert!(upper_min < -0.05);
}

#[test]
fn falling_layers_land_on_each_other_without_intersecting() {
    // three layers falling onto a pinned sheet: they pile up within a few thicknesses
    let model = stacked_sheets_pinned(4, 0.3, 8, 0.01, 0.3, &[0, 7, 56, 63]);
    let mut state = State::at_rest(&model);
    let params = SolverParams {
        time_step: 2e-3,
        max_iterations: 30,
        ..Default::default()
    };
    run_intersection_free(&model, &mut state, params, 150);
    let d = min_distance(&state.positions, &model.triangles);
    assert!(d > 0.0, "min distance {d}");
    // the top layer came down (the stack is no higher than a few reaches)
    let top_centre = state.positions[3 * 64 + 27].y;
    assert!(top_centre < 0.03 - 0.01, "top layer centre at {top_centre}");
}

/// Distance the upper cloth's centroid moves down a pinned cloth inclined at `theta_deg` in
/// `duration` seconds, with self-contact friction `mu`.
fn slide_on_cloth(theta_deg: Real, mu: Real, duration: Real) -> Real {
    let theta = theta_deg.to_radians();
    let r = pericloth::math::Mat3::from_rotation_z(theta);
    let normal = r * Vec3::Y;
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0: 2000.0, n: 3 }),
        bending: 0.05,
        friction: mu,
        ..Default::default()
    };
    let place = |m: &pericloth::mesh::TriMesh, lift: Real| pericloth::mesh::TriMesh {
        positions: m.positions.iter().map(|&p| r * p + normal * lift).collect(),
        triangles: m.triangles.clone(),
    };
    let base = generators::rectangle_grid(0.5, 0.5, 11, 11);
    let top = generators::jittered_grid(0.2, 0.2, 7, 7, 0.2, 3);
    let mut b = ModelBuilder::new();
    let fixed = b.add_membrane(&place(&base, 0.0), &params).unwrap();
    let moving = b.add_membrane(&place(&top, 0.0065), &params).unwrap();
    b.add_handle(
        (fixed.start as u32..fixed.end as u32).collect(),
        RigidMotion::default(),
    );
    let model = b.build().unwrap();
    let mut state = State::at_rest(&model);
    let solver_params = SolverParams {
        time_step: 2e-3,
        max_iterations: 40,
        ..Default::default()
    };
    let centroid = |s: &State| -> Vec3 {
        s.positions[moving.clone()].iter().copied().sum::<Vec3>() / moving.len() as Real
    };
    // let it settle onto the base (0.1 s), then measure
    let mut solver = Solver::new(&model, solver_params, &state);
    for _ in 0..50 {
        solver.step(&model, &mut state).unwrap();
    }
    let steps = (duration / solver_params.time_step).round() as usize;
    let start = centroid(&state);
    for _ in 0..steps {
        solver.step(&model, &mut state).unwrap();
    }
    assert!(intersecting_pairs(&state.positions, &model.triangles).is_empty());
    let down_slope = r * Vec3::new(-1.0, 0.0, 0.0);
    (centroid(&state) - start).dot(down_slope)
}

#[test]
fn cloth_on_an_inclined_cloth_sticks_below_the_friction_angle_and_slides_above() {
    let stuck = slide_on_cloth(10.0, 0.6, 0.3);
    let sliding = slide_on_cloth(40.0, 0.2, 0.3);
    // free sliding at 40° with μ = 0.2 would cover ½ g (sin θ − μ cos θ) t² = 0.21 m
    assert!(stuck.abs() < 0.005, "tan θ < μ: moved {stuck} m");
    assert!(sliding > 0.05, "tan θ > μ: moved only {sliding} m");
}

#[test]
fn stacked_layers_in_contact_are_bit_identical_on_1_and_2_threads() {
    let model = stacked_sheets_pinned(3, 0.3, 8, 0.01, 0.3, &[0, 7, 56, 63]);
    let params = SolverParams {
        time_step: 2e-3,
        max_iterations: 20,
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut state = State::at_rest(&model);
            let mut solver = Solver::new(&model, params, &state);
            let mut pairs = 0;
            for _ in 0..80 {
                pairs += solver.step(&model, &mut state).unwrap().contact_pairs;
            }
            (state, pairs)
        })
    };
    let (one, pairs) = run(1);
    let (two, pairs_two) = run(2);
    assert!(pairs > 0, "the layers never touched");
    assert_eq!(pairs, pairs_two);
    let bits = |s: &State| -> Vec<u64> {
        s.positions
            .iter()
            .chain(&s.velocities)
            .flat_map(|v| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()])
            .collect()
    };
    assert!(
        bits(&one) == bits(&two),
        "positions differ between 1 and 2 threads"
    );
}
