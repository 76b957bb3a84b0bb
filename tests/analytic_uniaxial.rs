//! Uniaxial stretch of a strip of the A₃ stretching model against its analytic solution.
//!
//! A strip of rest length `L` and width `W` in the XZ plane is pinned at `x = −L/2` and pulled
//! at `x = +L/2` by a total force `F` along +X (spread over the end's vertices by mass, which is
//! the consistent lumping of a uniform traction). No gravity, no bending.
//!
//! With `Ψ = s₀ Σ_m A₃(λ_m)` (Eq. 38–39) the energy is separable in the principal stretches, so
//! there is no Poisson coupling: the transverse stretch stays 1 (`A₃'(1) = 0`) and the axial
//! stretch λ is uniform and solves the membrane equilibrium (energy per unit area, so the stress
//! is a force per unit width)
//!
//! ```text
//!     s₀ A₃'(λ) = s₀ (λ³ − λ⁻³) / 3 = F / W.
//! ```
//!
//! The static equilibrium is found with the solver itself by *dynamic relaxation with kinetic
//! damping*: ordinary implicit Euler steps, and whenever the kinetic energy has passed a maximum
//! all velocities are set to zero. Zeroing velocities does not bias the result: with `vⁿ = 0`
//! the step's implicit Euler system `m (y − yⁿ − h² f_ext/m) = −h² ∂E/∂y` has `y = yⁿ` as its
//! solution exactly when `∂E/∂y(yⁿ) = f_ext`, so the only states the relaxation can come to rest
//! in are static equilibria. Because each step's iteration is truncated (a tolerance), that
//! argument is not taken on trust: the relaxation stops on the *equilibrium residual*
//! `Σ_i |f_ext,i − ∂E/∂y_i|` over the free vertices (computed with [`elastic_gradient`], not
//! with the solver's own convergence measure), and the tests assert that it was reached.
//!
//! Measured (test profile, 2 shared cores), strain error `|(λ−1) − (λ*−1)| / (λ*−1)`
//! for `λ* = 2`: 0.167 % (21 vertices along the strip), 0.134 % (41), 0.081 % (81).

mod common;
use common::{a3_prime, a3_stretch};

use pericloth::material::{Material, Stretching};
use pericloth::math::{Mat3, Real, Vec3};
use pericloth::mesh::{generators, TriMesh};
use pericloth::model::{MembraneParams, Model, ModelBuilder, RigidMotion, State};
use pericloth::solver::{elastic_gradient, Solver, SolverParams};

const LENGTH: Real = 1.0;
const WIDTH: Real = 0.25;
const S0: Real = 500.0;

/// The analytic stretch: the root of `s₀ A₃'(λ) = F/W`.
fn analytic_stretch(force: Real) -> Real {
    a3_stretch(force / (S0 * WIDTH))
}

struct Strip {
    model: Model,
    /// The loaded end (x = +L/2).
    loaded: Vec<u32>,
    force: Real,
}

/// A strip with `nx` vertices along its length (square-ish triangles across the width).
fn strip(nx: usize, jitter: Real, force: Real) -> Strip {
    let nz = ((nx - 1) as Real * WIDTH / LENGTH).round() as usize + 1;
    let mesh: TriMesh = if jitter > 0.0 {
        generators::jittered_grid(LENGTH, WIDTH, nx, nz, jitter, 17)
    } else {
        generators::rectangle_grid(LENGTH, WIDTH, nx, nz)
    };
    let end = |sign: Real| -> Vec<u32> {
        (0..mesh.vertex_count() as u32)
            .filter(|&v| (mesh.positions[v as usize].x - sign * LENGTH / 2.0).abs() < 1e-9)
            .collect()
    };
    let (pinned, loaded) = (end(-1.0), end(1.0));
    assert_eq!(pinned.len(), nz);
    assert_eq!(loaded.len(), nz);
    let mut b = ModelBuilder::new();
    b.gravity(Vec3::ZERO);
    let params = MembraneParams {
        material: Material::Stretching(Stretching { s0: S0, n: 3 }),
        bending: 0.0,
        ..Default::default()
    };
    b.add_membrane(&mesh, &params).expect("membrane");
    b.add_handle(pinned, RigidMotion::fixed());
    b.add_load(loaded.clone(), Vec3::new(force, 0.0, 0.0));
    Strip {
        model: b.build().expect("model"),
        loaded,
        force,
    }
}

/// `Σ_i |f_ext,i + m_i g − ∂E/∂y_i|` over the free vertices [N].
fn equilibrium_residual(model: &Model, y: &[Vec3]) -> Real {
    let g = elastic_gradient(model, y);
    (0..model.vertex_count())
        .filter(|&i| !model.kinematic[i])
        .map(|i| (model.external_forces[i] + model.gravity * model.masses[i] - g[i]).length())
        .sum()
}

struct Relaxed {
    state: State,
    residual: Real,
    steps: usize,
}

/// Dynamic relaxation with kinetic damping (module docs) until the equilibrium residual is below
/// `rel_tol × F`, or `max_steps`.
fn relax(s: &Strip, h: Real, rel_tol: Real, max_steps: usize) -> Relaxed {
    let model = &s.model;
    let mut state = State::at_rest(model);
    let params = SolverParams {
        time_step: h,
        max_iterations: 300,
        force_tolerance: 0.0,
        tolerance: 1e-9,
        jacobi_sweeps: 1,
        step_length: true,
        ..Default::default()
    };
    let mut solver = Solver::new(model, params, &state);
    let mut previous_ke = 0.0;
    let mut residual = Real::INFINITY;
    for step in 1..=max_steps {
        solver.step(model, &mut state).expect("step");
        let ke = state.kinetic_energy(model);
        if ke < previous_ke {
            state.velocities.iter_mut().for_each(|v| *v = Vec3::ZERO);
            previous_ke = 0.0;
        } else {
            previous_ke = ke;
        }
        residual = equilibrium_residual(model, &state.positions);
        if residual < rel_tol * s.force {
            return Relaxed {
                state,
                residual,
                steps: step,
            };
        }
    }
    Relaxed {
        state,
        residual,
        steps: max_steps,
    }
}

/// Stretch measured from the mean displacement of the loaded end: `1 + ū_x / L`.
fn measured_stretch(s: &Strip, y: &[Vec3]) -> Real {
    let u: Real = s
        .loaded
        .iter()
        .map(|&v| y[v as usize].x - s.model.rest_positions[v as usize].x)
        .sum::<Real>()
        / s.loaded.len() as Real;
    1.0 + u / LENGTH
}

/// Mean width of the deformed strip over its middle 60 %: mean z of the vertices of the side
/// `z = +W/2` minus that of the side `z = −W/2` (side vertices of both generators stay on their
/// side at rest).
fn mid_width(s: &Strip, y: &[Vec3]) -> Real {
    let x = &s.model.rest_positions;
    let side_mean = |sign: Real| {
        let v: Vec<usize> = (0..x.len())
            .filter(|&i| (x[i].z - sign * WIDTH / 2.0).abs() < 1e-9 && x[i].x.abs() < 0.3 * LENGTH)
            .collect();
        assert!(!v.is_empty());
        v.iter().map(|&i| y[i].z).sum::<Real>() / v.len() as Real
    };
    side_mean(1.0) - side_mean(-1.0)
}

const REL_TOL: Real = 1e-5;
const TIME_STEP: Real = 1.25e-4;

struct Outcome {
    stretch: Real,
    exact: Real,
    strain_error: Real,
}

fn run(nx: usize, jitter: Real, target_stretch: Real) -> Outcome {
    let force = S0 * WIDTH * a3_prime(target_stretch);
    let s = strip(nx, jitter, force);
    let exact = analytic_stretch(force);
    assert!((exact - target_stretch).abs() < 1e-12);
    let start = std::time::Instant::now();
    let r = relax(&s, TIME_STEP, REL_TOL, 4000);
    let y = &r.state.positions;
    let stretch = measured_stretch(&s, y);
    let strain_error = ((stretch - 1.0) - (exact - 1.0)).abs() / (exact - 1.0);
    let width = mid_width(&s, y);
    let out_of_plane = y.iter().map(|p| p.y.abs()).fold(0.0, Real::max);
    eprintln!(
        "nx {nx} jitter {jitter}: λ = {stretch:.6} (analytic {exact:.6}), strain error {:.3} %, \
         residual {:.2e} N of F = {force:.1} N after {} steps ({:.2?}); mid width {width:.6} m",
        100.0 * strain_error,
        r.residual,
        r.steps,
        start.elapsed()
    );
    // equilibrium was actually reached, not just iteration stalling
    assert!(
        r.residual < REL_TOL * force,
        "nx {nx}: no static equilibrium after {} steps: residual {:.3e} N (F = {force} N)",
        r.steps,
        r.residual
    );
    // separable energy: no Poisson contraction, and the strip stays in its plane
    assert!(
        (width - WIDTH).abs() < 1e-3 * WIDTH,
        "nx {nx}: mid-length width {width} m, rest width {WIDTH} m (A₃ has no Poisson effect)"
    );
    assert!(
        out_of_plane < 1e-9,
        "nx {nx}: out-of-plane motion {out_of_plane:e} m"
    );
    Outcome {
        stretch,
        exact,
        strain_error,
    }
}

/// Default resolution (41 vertices along the strip, 40 intervals), moderate and large stretch:
/// the strain `λ − 1` matches the analytic one within 1 % (the issue asks for 5 %; measured
/// 0.15 %). At λ = 2 a linear (small-strain, modulus 2s₀) law would be off by 31 %, so this
/// checks the nonlinear law, not only the modulus.
#[test]
fn strip_stretch_matches_the_analytic_a3_solution() {
    for target in [1.3, 2.0] {
        let o = run(41, 0.0, target);
        assert!(
            o.strain_error < 0.01,
            "λ = {} vs analytic {}: strain error {:.3} %",
            o.stretch,
            o.exact,
            100.0 * o.strain_error
        );
    }
}

/// The same on an irregular mesh (jittered 0.3, random diagonals) of the default resolution.
///
/// With unit bond weights the correspondence model was ~50 % too soft here (λ = 1.443 for
/// λ* = 1.3, getting worse with refinement); the patch-test bond weights of `model::weights`
/// bring it within 1.4 % (measured 1.32 %; 5 % asked).
#[test]
fn strip_stretch_matches_the_analytic_solution_on_an_irregular_mesh() {
    let o = run(41, 0.3, 1.3);
    assert!(
        o.strain_error < 0.02,
        "λ = {} vs analytic {}: strain error {:.3} %",
        o.stretch,
        o.exact,
        100.0 * o.strain_error
    );
}

/// Patch test: the affine uniaxial stretch `y = x + (λ − 1)(x + L/2) e_x` is the exact
/// continuum solution, so the discrete internal force must vanish at every vertex whose 1-ring
/// and its neighbours' 1-rings are away from the boundary. Returns the largest such force
/// relative to `P δ` (principal stress × mean spacing, the size of one bond's force).
fn interior_patch_residual(nx: usize, jitter: Real) -> Real {
    let lambda: Real = 1.3;
    let stress = S0 * a3_prime(lambda);
    let s = strip(nx, jitter, 0.0);
    let model = &s.model;
    let x = &model.rest_positions;
    let y: Vec<Vec3> = x
        .iter()
        .map(|p| Vec3::new(p.x + (lambda - 1.0) * (p.x + LENGTH / 2.0), p.y, p.z))
        .collect();
    let g = elastic_gradient(model, &y);
    let spacing = LENGTH / (nx - 1) as Real;
    let margin = 2.5 * spacing;
    let interior = |p: Vec3| p.x.abs() < LENGTH / 2.0 - margin && p.z.abs() < WIDTH / 2.0 - margin;
    let inner: Vec<usize> = (0..x.len()).filter(|&i| interior(x[i])).collect();
    assert!(
        inner.len() >= nx,
        "nx {nx}: only {} interior vertices",
        inner.len()
    );
    let worst = inner.iter().map(|&i| g[i].length()).fold(0.0, Real::max);
    worst / (stress * spacing)
}

/// On the criss-cross grid an affine stretch is an exact interior equilibrium.
#[test]
fn affine_stretch_is_an_interior_equilibrium_on_the_regular_grid() {
    for nx in [41, 81] {
        let r = interior_patch_residual(nx, 0.0);
        eprintln!("regular grid nx {nx}: interior force / (P δ) = {r:.3e}");
        assert!(
            r < 1e-9,
            "nx {nx}: interior force at an affine state {r:e} × P δ"
        );
    }
}

/// The same on an irregular mesh (jitter 0.3): zero to rounding. Before the patch-test weights
/// of `model::weights` it was of the order of a bond force and did not fall under refinement:
/// max |f_i| / (P δ) = 1.34 / 1.61 / 1.71 (nx = 41 / 81 / 161) with unit weights, 0.77 / 1.22 /
/// 1.44 with first-moment weights.
#[test]
fn affine_stretch_is_an_interior_equilibrium_on_an_irregular_mesh() {
    let r: Vec<Real> = [41, 81, 161]
        .iter()
        .map(|&nx| interior_patch_residual(nx, 0.3))
        .collect();
    let shown: Vec<String> = r.iter().map(|r| format!("{r:.2e}")).collect();
    eprintln!("jittered grid nx 41, 81, 161: interior force / (P δ) = {shown:?}");
    assert!(
        r.iter().all(|&r| r < 1e-9),
        "interior force at an affine state (× P δ) for nx 41, 81, 161: {r:.3?}"
    );
}

/// Any affine state, not only the uniaxial one: an in-plane stretch with shear, then a rotation
/// out of the plane and a translation, leaves no interior force on the jittered strip.
#[test]
fn a_sheared_rotated_affine_state_is_an_interior_equilibrium_on_an_irregular_mesh() {
    let s = strip(41, 0.3, 0.0);
    let model = &s.model;
    let x = &model.rest_positions;
    let rotation = Mat3::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), 0.7);
    let y: Vec<Vec3> = x
        .iter()
        .map(|p| {
            let sheared = Vec3::new(1.2 * p.x + 0.15 * p.z, p.y, -0.1 * p.x + 0.9 * p.z);
            rotation * sheared + Vec3::new(0.3, -1.0, 2.0)
        })
        .collect();
    let g = elastic_gradient(model, &y);
    let spacing = LENGTH / 40.0;
    let margin = 2.5 * spacing;
    let worst = (0..x.len())
        .filter(|&i| x[i].x.abs() < LENGTH / 2.0 - margin && x[i].z.abs() < WIDTH / 2.0 - margin)
        .map(|i| g[i].length())
        .fold(0.0, Real::max);
    // a bond's force at this strain: the larger principal stress (~ s₀ × 0.2 strain) × δ
    let bond_force = S0 * 0.2 * spacing;
    let edge = (0..x.len())
        .filter(|&i| x[i].x.abs() > LENGTH / 2.0 - 1e-9)
        .map(|i| g[i].length())
        .fold(0.0, Real::max);
    assert!(
        edge > 1e-3 * bond_force,
        "the state is stressed: edge force {edge:e} N"
    );
    assert!(
        worst < 1e-9 * bond_force,
        "interior force at a sheared affine state: {:.3e} × a bond force",
        worst / bond_force
    );
}

/// The stretch error shrinks under refinement: 21 → 41 → 81 vertices along the strip (regular
/// criss-cross grids with the same aspect ratio).
#[test]
fn strip_stretch_error_shrinks_with_refinement() {
    let errors: Vec<Real> = [21, 41, 81]
        .iter()
        .map(|&nx| run(nx, 0.0, 2.0).strain_error)
        .collect();
    assert!(
        errors[0] < 0.05,
        "coarsest strain error {:.3} %",
        100.0 * errors[0]
    );
    assert!(
        errors[1] < errors[0] && errors[2] < errors[1],
        "strain errors do not shrink with refinement: {:?} %",
        errors.iter().map(|e| 100.0 * e).collect::<Vec<_>>()
    );
}
