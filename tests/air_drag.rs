//! Air drag (`[air]`, `model::Air`): a linear drag against the wind, folded into the step's
//! inertia, solved by every method as part of the step's equations.

mod common;

use pericloth::math::{Real, Vec3};
use pericloth::model::{Air, Model, State};
use pericloth::solver::{Integrator, Solver, SolverMethod, SolverParams};

use common::free_cloth;

/// The areal density of `common::free_cloth` [kg/m²].
const DENSITY: Real = 0.2;

fn params(method: SolverMethod, integrator: Integrator, time_step: Real) -> SolverParams {
    SolverParams {
        time_step,
        integrator,
        method,
        max_iterations: 200,
        force_tolerance: 1e-5,
        ..Default::default()
    }
}

/// Velocities after `steps` steps from rest.
fn velocities(model: &Model, params: SolverParams, steps: usize) -> Vec<Vec3> {
    let mut state = State::at_rest(model);
    let mut solver = Solver::new(model, params, &state);
    for _ in 0..steps {
        solver.step(model, &mut state).expect("step");
    }
    state.velocities
}

/// A sheet moving rigidly under gravity `g` and the drag `c` against the wind `w` follows
/// implicit Euler's `v' = (v + h (g + (c/ρ) w)) / (1 + h c/ρ)` exactly, under the paper's
/// iteration and under newton-pcg, and tends to the terminal velocity `w + g ρ/c` (BDF2 too).
#[test]
fn a_falling_sheet_follows_its_drag_to_the_terminal_velocity() {
    let (g, wind) = (Vec3::new(0.0, -9.81, 0.0), Vec3::new(0.5, 0.0, -0.2));
    let drag = 0.4;
    let model = free_cloth(Air { drag, wind }, g);
    let rate = drag / DENSITY;
    let h = 0.01;
    let steps = 30;
    let mut expected = Vec3::ZERO;
    for _ in 0..steps {
        expected = (expected + (g + wind * rate) * h) / (1.0 + h * rate);
    }
    for method in [SolverMethod::Ppd, SolverMethod::NewtonPcg] {
        let v = velocities(&model, params(method, Integrator::ImplicitEuler, h), steps);
        for (j, u) in v.iter().enumerate() {
            assert!(
                (*u - expected).length() < 1e-6 * expected.length(),
                "{method}: vertex {j} moves at {u}, implicit Euler of the drag gives {expected}"
            );
        }
    }
    let terminal = wind + g / rate;
    let v = velocities(
        &model,
        params(SolverMethod::NewtonPcg, Integrator::Bdf2, h),
        800,
    );
    for (j, u) in v.iter().enumerate() {
        assert!(
            (*u - terminal).length() < 1e-4 * terminal.length(),
            "BDF2: vertex {j} moves at {u}, the terminal velocity is {terminal}"
        );
    }
}

/// Without drag the air changes nothing, wind or not: the same bits as a vacuum.
#[test]
fn still_air_without_drag_is_a_vacuum() {
    let g = Vec3::new(0.0, -9.81, 0.0);
    let vacuum = free_cloth(Air::default(), g);
    let windy = free_cloth(
        Air {
            drag: 0.0,
            wind: Vec3::new(3.0, 0.0, 0.0),
        },
        g,
    );
    let p = params(SolverMethod::NewtonPcg, Integrator::ImplicitEuler, 1e-3);
    assert_eq!(velocities(&vacuum, p, 20), velocities(&windy, p, 20));
}
