//! Forces against energies: finite differences, rest state, rigid-motion invariance, and the
//! deformation gradient of affine maps (paper §3.2, Eq. 14).

mod common;

use common::*;
use pericloth::math::{Mat3, Real, Vec3};
use pericloth::solver::{elastic_energy, elastic_gradient, kernels};

/// Central finite differences of the total elastic energy against the gathered gradient.
#[test]
fn force_is_the_exact_gradient_of_the_energy_for_every_material_with_bending() {
    for material in all_materials() {
        for mesh in [irregular_patch(), curved_patch()] {
            let model = model_of(&mesh, material, 0.1);
            let y = deform(&model.rest_positions, 0.02, 3);
            let grad = elastic_gradient(&model, &y);
            let scale = grad.iter().map(|g| g.length()).fold(0.0, Real::max);
            assert!(scale > 0.0);
            let h = 1e-6;
            let mut worst: Real = 0.0;
            for i in 0..model.vertex_count() {
                for k in 0..3 {
                    let mut yp = y.clone();
                    let mut ym = y.clone();
                    yp[i][k] += h;
                    ym[i][k] -= h;
                    let fd =
                        (elastic_energy(&model, &yp) - elastic_energy(&model, &ym)) / (2.0 * h);
                    worst = worst.max((fd - grad[i][k]).abs());
                }
            }
            assert!(
                worst < 1e-5 * scale,
                "{material:?}: worst |FD − gradient| = {worst:e}, gradient scale {scale:e}"
            );
        }
    }
}

#[test]
fn rest_state_has_zero_force_under_rigid_motions() {
    let rotations = [
        Mat3::IDENTITY,
        Mat3::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), 2.1),
        Mat3::from_axis_angle(Vec3::X, std::f64::consts::FRAC_PI_2),
    ];
    let translation = Vec3::new(3.0, -7.0, 0.25);
    for material in all_materials() {
        for mesh in [irregular_patch(), curved_patch()] {
            let model = model_of(&mesh, material, 0.3);
            for r in rotations {
                let y: Vec<Vec3> = model
                    .rest_positions
                    .iter()
                    .map(|&x| r * x + translation)
                    .collect();
                let grad = elastic_gradient(&model, &y);
                let worst = grad.iter().map(|g| g.length()).fold(0.0, Real::max);
                // compare with the force of a 1 % stretch
                let stretched: Vec<Vec3> = model.rest_positions.iter().map(|&x| x * 1.01).collect();
                let reference = elastic_gradient(&model, &stretched)
                    .iter()
                    .map(|g| g.length())
                    .fold(0.0, Real::max);
                assert!(
                    worst < 1e-9 * reference,
                    "{material:?}: rigid motion gives force {worst:e} (1 % stretch: {reference:e})"
                );
                let e = elastic_energy(&model, &y);
                assert!(
                    e.abs() < 1e-12,
                    "{material:?}: rigid motion has energy {e:e}"
                );
            }
        }
    }
}

#[test]
fn force_is_rotation_covariant_away_from_rest() {
    let r = Mat3::from_axis_angle(Vec3::new(0.3, -1.0, 0.4).normalize(), 0.9);
    for material in all_materials() {
        let model = model_of(&curved_patch(), material, 0.2);
        let y = deform(&model.rest_positions, 0.01, 9);
        let ry: Vec<Vec3> = y.iter().map(|&p| r * p + Vec3::splat(0.5)).collect();
        let g = elastic_gradient(&model, &y);
        let rg = elastic_gradient(&model, &ry);
        let scale = g.iter().map(|v| v.length()).fold(0.0, Real::max);
        for (a, b) in g.iter().zip(&rg) {
            assert!((r * *a - *b).length() < 1e-9 * scale, "{material:?}");
        }
        let (e, re) = (elastic_energy(&model, &y), elastic_energy(&model, &ry));
        assert!((e - re).abs() < 1e-10 * e.abs());
    }
}

#[test]
fn deformation_gradient_is_exact_for_affine_maps_of_a_flat_irregular_mesh() {
    let model = model_of(&irregular_patch(), all_materials()[1], 0.0);
    let maps = [
        Mat3::from_cols(
            Vec3::new(1.3, 0.1, -0.2),
            Vec3::new(0.2, 0.9, 0.4),
            Vec3::new(-0.1, 0.3, 1.1),
        ),
        Mat3::from_axis_angle(Vec3::Z, 0.7) * Mat3::from_diagonal(Vec3::new(2.0, 1.0, 0.5)),
    ];
    for a in maps {
        let y: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|&x| a * x + Vec3::new(0.1, 0.2, 0.3))
            .collect();
        for i in 0..model.vertex_count() {
            let t = kernels::vertex_terms(&model, &y, i);
            let f = t.inverse_deformation.inverse();
            // in-plane (the rest mesh lies in y = 0): F t = A t exactly
            for tangent in [Vec3::X, Vec3::Z, Vec3::new(0.6, 0.0, -0.8)] {
                let err = (f * tangent - a * tangent).length();
                assert!(err < 1e-12, "vertex {i}: |F t − A t| = {err:e}");
            }
            // normal: the Kirchhoff–Love bond maps n̄ to the deformed unit normal
            let n = (a * Vec3::Z).cross(a * Vec3::X).normalize();
            assert!((f * Vec3::Y - n).length() < 1e-12, "vertex {i}");
        }
    }
}

/// The bending convention of docs/scenes.md: a sheet rolled isometrically onto a cylinder of
/// curvature c stores `k_b ℓ_b² c² / 2` per unit area (averaged over the cylinder's direction in
/// the sheet), at every mesh resolution, regular or irregular, with the default `ℓ_b` (7 mm) and
/// with an explicit one.
#[test]
fn bending_energy_of_a_uniform_curvature_is_the_same_at_every_resolution() {
    use pericloth::material::{Material, Stretching};
    use pericloth::mesh::generators;
    use pericloth::model::{MembraneParams, ModelBuilder, DEFAULT_BENDING_LENGTH};
    let material = Material::Stretching(Stretching { s0: 800.0, n: 3 });
    let (side, radius, kb) = (0.4, 0.5, 0.1);
    for length in [None, Some(0.002)] {
        let l_b = length.unwrap_or(DEFAULT_BENDING_LENGTH);
        let expected = kb * 800.0 * l_b * l_b / (2.0 * radius * radius) * side * side;
        let mut measured = Vec::new();
        for n in [11, 21, 41] {
            for jitter in [0.0, 0.25] {
                let mesh = generators::jittered_grid(side, side, n, n, jitter, 3);
                let mut mean = 0.0;
                let directions = 8;
                for d in 0..directions {
                    let theta = std::f64::consts::PI * d as Real / directions as Real;
                    let (sin, cos) = theta.sin_cos();
                    let energy = |bending: Real| {
                        let mut b = ModelBuilder::new();
                        let params = MembraneParams {
                            material,
                            bending,
                            bending_length: length,
                            ..Default::default()
                        };
                        b.add_membrane(&mesh, &params).expect("membrane");
                        let model = b.build().expect("model");
                        // roll the x–z sheet onto a cylinder whose axis makes θ with z, lengths
                        // across the axis kept
                        let y: Vec<Vec3> = model
                            .rest_positions
                            .iter()
                            .map(|p| {
                                let (u, v) = (cos * p.x - sin * p.z, sin * p.x + cos * p.z);
                                let a = u / radius;
                                let u1 = radius * a.sin();
                                Vec3::new(
                                    cos * u1 + sin * v,
                                    p.y + radius * (1.0 - a.cos()),
                                    -sin * u1 + cos * v,
                                )
                            })
                            .collect();
                        elastic_energy(&model, &y)
                    };
                    mean += (energy(kb) - energy(0.0)) / expected / directions as Real;
                }
                measured.push(mean);
            }
        }
        let (lo, hi) = measured
            .iter()
            .fold((Real::INFINITY, 0.0 as Real), |(a, b), &r| {
                (a.min(r), b.max(r))
            });
        assert!(
            lo > 0.98 && hi < 1.02 && hi - lo < 0.01,
            "ℓ_b = {l_b}: bending energy / (k_b ℓ_b² c² A / 2) at 11², 21², 41² (regular, \
             jittered): {measured:?}"
        );
    }
}
