//! Coulomb friction against an analytic obstacle: a cloth resting on a plane inclined at θ stays
//! put for tan θ < μ and slides with acceleration g (sin θ − μ cos θ) for tan θ > μ.

use pericloth::material::{Material, Stretching};
use pericloth::math::{Mat3, Real, Vec3};
use pericloth::mesh::{generators, TriMesh};
use pericloth::model::{MembraneParams, ModelBuilder, Obstacle, RigidMotion, Shape, State};
use pericloth::solver::{Solver, SolverParams};

/// Distance the cloth's centroid travels down the slope in `duration` seconds.
fn slide(theta_deg: Real, mu: Real, duration: Real) -> Real {
    let theta = theta_deg.to_radians();
    let r = Mat3::from_rotation_z(theta);
    let normal = r * Vec3::Y;
    let thickness = 0.002;
    let flat = generators::jittered_grid(0.3, 0.3, 8, 8, 0.2, 3);
    let mesh = TriMesh {
        positions: flat
            .positions
            .iter()
            .map(|&p| r * p + normal * thickness)
            .collect(),
        triangles: flat.triangles,
    };
    let mut b = ModelBuilder::new();
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0: 2000.0, n: 3 }),
        bending: 0.05,
        thickness,
        ..Default::default()
    };
    b.add_membrane(&mesh, &params).unwrap();
    b.add_obstacle(Obstacle {
        shape: Shape::Plane {
            point: Vec3::ZERO,
            normal,
        },
        thickness: 0.0,
        friction: mu,
        motion: RigidMotion::fixed(),
    });
    let model = b.build().unwrap();
    let mut state = State::at_rest(&model);
    let params = SolverParams {
        time_step: 2e-3,
        max_iterations: 20,
        force_tolerance: 0.0,
        tolerance: 1e-9,
        ..Default::default()
    };
    let mut solver = Solver::new(&model, params, &state);
    let centroid =
        |s: &State| s.positions.iter().copied().sum::<Vec3>() / s.positions.len() as Real;
    let start = centroid(&state);
    let steps = (duration / params.time_step).round() as usize;
    for _ in 0..steps {
        solver.step(&model, &mut state).unwrap();
    }
    let moved = centroid(&state) - start;
    // down the slope is −(r · X) for a rotation about Z by θ > 0
    let down = -(r * Vec3::X);
    moved.dot(down)
}

#[test]
fn cloth_sticks_when_tan_theta_is_below_mu() {
    for (theta, mu) in [(20.0, 0.5), (30.0, 0.7), (10.0, 0.2)] {
        let d = slide(theta, mu, 0.5);
        assert!(d.abs() < 1e-3, "θ = {theta}°, μ = {mu}: slid {d} m");
    }
}

#[test]
fn cloth_slides_when_tan_theta_exceeds_mu_at_the_coulomb_rate() {
    let duration = 0.5;
    for (theta, mu) in [(30.0, 0.3), (40.0, 0.5), (20.0, 0.0)] {
        let d = slide(theta, mu, duration);
        let t = (theta as Real).to_radians();
        let expected = 0.5 * 9.8 * (t.sin() - mu * t.cos()) * duration * duration;
        assert!(
            (d - expected).abs() < 0.1 * expected,
            "θ = {theta}°, μ = {mu}: slid {d} m, Coulomb predicts {expected} m"
        );
    }
}
