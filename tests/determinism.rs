//! Bit-identical results whatever the number of threads.
//!
//! Every kernel writes only its own vertex and every reduction is either a maximum (associative
//! and commutative, so order-free) or a sum taken in vertex order, so a step must give exactly
//! the same bits on 1, 2 or more threads. The scenes run inside dedicated rayon pools of k
//! threads, and positions, velocities, the step reports and the potential traces are compared
//! by their bit patterns (`to_bits`, so that even `-0.0` vs `0.0` or NaN payloads would count).

mod common;

use common::hanging_cloth;
use pericloth::material::{Material, Stretching};
use pericloth::math::{Real, Vec3};
use pericloth::mesh::generators;
use pericloth::model::{MembraneParams, Model, ModelBuilder, Obstacle, RigidMotion, Shape, State};
use pericloth::solver::{Solver, SolverMethod, SolverParams};

/// Everything a run produces, as bit patterns.
#[derive(Debug, PartialEq, Eq)]
struct Fingerprint {
    positions: Vec<[u64; 3]>,
    velocities: Vec<[u64; 3]>,
    /// Per step: iterations, residual bits, obstacle contacts.
    reports: Vec<(usize, u64, usize)>,
    /// Incremental potential after every iteration of every step.
    potentials: Vec<u64>,
    time: u64,
}

fn bits(v: Vec3) -> [u64; 3] {
    [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]
}

fn simulate(model: &Model, params: SolverParams, steps: usize) -> Fingerprint {
    let mut state = State::at_rest(model);
    let mut solver = Solver::new(model, params, &state);
    let mut reports = Vec::new();
    let mut potentials = Vec::new();
    for _ in 0..steps {
        solver.potential_trace = Some(Vec::new());
        let r = solver.step(model, &mut state).expect("step");
        potentials.extend(
            solver
                .potential_trace
                .take()
                .unwrap_or_default()
                .iter()
                .map(|g| g.to_bits()),
        );
        reports.push((r.iterations, r.residual.to_bits(), r.obstacle_contacts));
    }
    Fingerprint {
        positions: state.positions.iter().map(|&p| bits(p)).collect(),
        velocities: state.velocities.iter().map(|&v| bits(v)).collect(),
        reports,
        potentials,
        time: state.time.to_bits(),
    }
}

/// Runs `simulate` in a fresh pool of `threads` threads.
fn on_threads(threads: usize, model: &Model, params: SolverParams, steps: usize) -> Fingerprint {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        assert_eq!(rayon::current_num_threads(), threads);
        simulate(model, params, steps)
    })
}

/// Compares runs on 1, 2 and 3 threads (and 2 threads twice); names the first difference.
fn assert_thread_count_independent(
    model: &Model,
    params: SolverParams,
    steps: usize,
) -> Fingerprint {
    let reference = on_threads(1, model, params, steps);
    for threads in [2, 2, 3] {
        let other = on_threads(threads, model, params, steps);
        if let Some(i) =
            (0..reference.positions.len()).find(|&i| reference.positions[i] != other.positions[i])
        {
            panic!(
                "{threads} threads: vertex {i} at {:?}, 1 thread: {:?}",
                other.positions[i].map(Real::from_bits),
                reference.positions[i].map(Real::from_bits)
            );
        }
        assert_eq!(
            reference.reports, other.reports,
            "{threads} threads: step reports"
        );
        assert_eq!(
            reference.potentials, other.potentials,
            "{threads} threads: potential traces"
        );
        assert_eq!(reference, other, "{threads} threads");
    }
    reference
}

/// The hanging cloth on a jittered mesh (irregular valences, so the per-vertex work differs).
#[test]
fn hanging_jittered_cloth_is_bit_identical_on_1_and_2_threads() {
    let (model, _) = hanging_cloth(24, 500.0, 20.0, 0.1);
    let params = SolverParams {
        time_step: 1e-3,
        max_iterations: 30,
        force_tolerance: 0.0,
        tolerance: 1e-7,
        ..Default::default()
    };
    let f = assert_thread_count_independent(&model, params, 15);
    // the scene moved: the test compares a real computation, not the rest state
    let moved = f
        .positions
        .iter()
        .zip(&model.rest_positions)
        .map(|(p, x)| {
            (Vec3::new(
                Real::from_bits(p[0]),
                Real::from_bits(p[1]),
                Real::from_bits(p[2]),
            ) - *x)
                .length()
        })
        .fold(0.0, Real::max);
    assert!(moved > 1e-3, "the cloth barely moved ({moved:e} m)");
}

/// A jittered cloth over a sphere with friction and a little bending.
fn cloth_over_sphere() -> Model {
    let mesh = generators::jittered_grid(0.8, 0.8, 25, 25, 0.2, 3)
        .translated(Vec3::new(0.05, 0.26, -0.03));
    let mut b = ModelBuilder::new();
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0: 500.0, n: 3 }),
        bending: 0.01,
        thickness: 0.003,
        density: 0.2,
        ..Default::default()
    };
    b.add_membrane(&mesh, &params).expect("membrane");
    b.add_obstacle(Obstacle {
        shape: Shape::Sphere {
            center: Vec3::ZERO,
            radius: 0.25,
        },
        thickness: 0.002,
        friction: 0.4,
        motion: RigidMotion::fixed(),
    });
    b.build().expect("model")
}

/// The cloth dropped onto the sphere: obstacle projection and friction in the loop.
#[test]
fn cloth_on_a_sphere_is_bit_identical_on_1_and_2_threads() {
    let model = cloth_over_sphere();
    let params = SolverParams {
        time_step: 2e-3,
        max_iterations: 20,
        force_tolerance: 0.0,
        tolerance: 1e-7,
        ..Default::default()
    };
    let f = assert_thread_count_independent(&model, params, 80);
    let contacts = f.reports.iter().map(|r| r.2).max().unwrap_or(0);
    eprintln!("largest number of contacts in a step: {contacts}");
    assert!(
        contacts > 10,
        "the cloth barely touched the sphere ({contacts} contacts)"
    );
}

/// `newton-pcg` on the same drop: its CG dot products and line-search energies are summed per
/// fixed chunk, so it is bit-identical on any thread count too.
#[test]
fn newton_pcg_on_a_sphere_is_bit_identical_on_1_and_2_threads() {
    let model = cloth_over_sphere();
    let params = SolverParams {
        time_step: 2e-3,
        max_iterations: 20,
        force_tolerance: 1e-3,
        method: SolverMethod::NewtonPcg,
        ..Default::default()
    };
    let f = assert_thread_count_independent(&model, params, 60);
    let contacts = f.reports.iter().map(|r| r.2).max().unwrap_or(0);
    assert!(
        contacts > 10,
        "the cloth barely touched the sphere ({contacts} contacts)"
    );
}
