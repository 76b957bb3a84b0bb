//! Rigid obstacles in the potential of `newton-pcg` (issue #10, item 5): a log barrier
//! (Eq. 4) on each free vertex's gap to each obstacle at the step's end, so that the Newton
//! step sees the contact's stiffness and no projection clips it.
//!
//! With ξ the membrane's clearance (the obstacle's own thickness is in its distance) and `d`
//! the vertex's distance beyond it (`d ≥ 0` is the swept projection's feasible set):
//!
//! ```text
//! g   = d + FLOOR ξ                       the barrier's gap (0 at d = −FLOOR ξ)
//! E_j = κ_j B(g; d̂),  d̂ = SUPPORT ξ       Eq. 4, summed over the obstacles
//! κ_j = LOAD m_j g₀ / |B′(d̂/2; d̂)|        the push at half the support is LOAD × the weight
//! ∇E_j = κ_j B′(g) n,   ∇²E_j ≈ κ_j B″(g) n nᵀ
//! ```
//!
//! so the barrier acts below `d = (SUPPORT − FLOOR) ξ`, a vertex that the projection left on
//! the surface (`d = 0`) feels a finite push, and no iterate comes closer than `(1 − FLOOR) ξ`.
//! The Hessian leaves out `κ B′(g) ∇²d`, which is negative semi-definite for convex obstacles
//! (`B′ ≤ 0`, `∇²d ⪰ 0`), so the block stays positive semi-definite.
//!
//! **Friction** (lagged, as IPC's, Li et al. 2020 §5): for each step the normal force
//! `λ = κ |B′(g)|` and normal `n` of the closest acting obstacle at the step's start are
//! frozen ([`Lag`]; re-lagging at every Newton iteration converges only linearly, ~0.7
//! per iteration on the drop2500 cloth), and the vertex gets the potential `μ λ f₀(‖u‖)`, with `u` its tangential
//! displacement over the step relative to the obstacle's material point under its start and
//! `f₀` the C¹ smoothing of `|u|` below `ε_v h` (`f₁ = f₀′ = 2x/εh − x²/(εh)²`, then 1), so
//! static friction is a spring that lets a loaded vertex creep at most `ε_v / 2`. Its exact
//! Hessian block is PSD (`f₁′ ≥ 0`).
//! The step solves Coulomb's law with the normal force one step old (first order in h).
//!
//! **Step bound.** A trial `y_j + t_j x_j` keeps every gap above `KEEP` × its value at `y`:
//! each vertex's `t_j` is at most the conservative-advancement fraction
//! (`ObstacleFrame::first_contact_at_end_within`, the obstacle at the step's end) at which its
//! path comes that close, evaluated only where the 1-Lipschitz distance does not already rule
//! it out.

use super::local::ObstacleContact;
use super::residual::STANDARD_GRAVITY;
use super::CHUNK;
use crate::contact::barrier::{log_barrier, log_barrier_derivative, log_barrier_second_derivative};
use crate::math::{Real, Sym3, Vec3};
use crate::model::obstacle_frame::{ObstacleFrame, PartCull};
use crate::model::Model;
use rayon::prelude::*;

/// Where the barrier is singular, below the clearance, as a fraction of ξ.
pub const FLOOR: Real = 0.1;
/// The barrier's support `d̂` as a fraction of ξ.
pub const SUPPORT: Real = 0.5;
/// The push at half the support, in weights at standard gravity.
pub const LOAD: Real = 10.0;
/// The fraction of its gap a trial step may leave a vertex.
pub const KEEP: Real = 0.1;
/// The fraction of its gap the initial iterate of a step leaves a vertex (a smaller one lets
/// a loaded vertex's gap shrink tenfold per step, until its barrier takes ~20 iterations to
/// push it back: 8e4 weights on cloth-on-table's top).
pub const INITIAL_KEEP: Real = 0.9;
/// The least fraction of a step's descent that the step filtered per vertex must keep to be
/// taken instead of the whole step's bound ([`bound_step`]): one vertex pressed against an
/// obstacle held the whole cloth-pile to t = 0.04–0.3 per Newton iteration (frame 8: 4 → 1
/// steps at the cap with the filter).
pub const FILTERED_DESCENT: Real = 0.5;
/// `ε_v` [m/s]: the sliding speed below which friction is a spring (module docs). At 1 mm/s
/// the spring is ~1e4 × stiffer than a vertex's inertia at h = 1 ms and cloth-on-table left
/// 195 of 510 steps at the cap (12 at 10 mm/s, with its drape within 0.3 mm of the
/// projection's post-solve friction).
pub const STATIC_SPEED: Real = 1e-2;

/// The frozen friction of one vertex for one Newton iteration (module docs).
#[derive(Clone, Copy, Debug, Default)]
pub struct Lag {
    /// Obstacle index + 1 (0: no friction).
    pub obstacle: u32,
    /// Its normal at the lagged point.
    pub normal: Vec3,
    /// `μ λ` [N].
    pub limit: Real,
    /// The vertex's position at the step's start, in the obstacle's body frame then.
    pub body_point: Vec3,
}

/// The lag of free vertex `j` from its term at the current iterate.
pub fn lag(frames: &[ObstacleFrame], term: &ObstacleTerm, start: Vec3) -> Lag {
    let c = term.contact;
    if c.obstacle == 0 {
        return Lag::default();
    }
    let f = &frames[c.obstacle as usize - 1];
    Lag {
        obstacle: c.obstacle,
        normal: c.normal,
        limit: f.obstacle.friction * term.normal_force,
        body_point: f.body_point_at_start(start),
    }
}

/// What the obstacles add at one vertex: energy, gradient, Hessian block, and the closest
/// obstacle whose barrier acts (for friction and the residual's reaction).
#[derive(Clone, Copy, Debug, Default)]
pub struct ObstacleTerm {
    /// `Σ κ B(g)` [J]; infinite when a gap is not positive.
    pub energy: Real,
    /// `∂E/∂y_j` [N].
    pub gradient: Vec3,
    /// `Σ κ B″(g) n nᵀ` (+ friction's block) [N/m].
    pub hessian: Sym3,
    /// `κ |B′(g)|` of the closest acting obstacle [N].
    pub normal_force: Real,
    /// The closest acting obstacle (`obstacle == 0`: none).
    pub contact: ObstacleContact,
}

/// The obstacles over the step from `t0` to `t1` (their end poses are what the barrier reads).
pub fn frames(model: &Model, t0: Real, t1: Real) -> Vec<ObstacleFrame<'_>> {
    model
        .obstacles
        .iter()
        .map(|o| ObstacleFrame::new(o, t0, t1))
        .collect()
}

/// `κ_j` of the module docs [N/m].
#[inline]
pub fn stiffness(model: &Model, j: usize) -> Real {
    let support = SUPPORT * model.membrane(j).thickness;
    LOAD * model.masses[j] * STANDARD_GRAVITY / -log_barrier_derivative(0.5 * support, support)
}

/// The barrier's gap `g` of a vertex at thickened distance `d` of membrane clearance `xi`.
#[inline]
fn gap(d: Real, xi: Real) -> Real {
    d - xi + FLOOR * xi
}

/// [`ObstacleTerm`] of free vertex `j` at `p`, with friction `lag` over a step of `h`.
pub fn vertex_term(
    model: &Model,
    frames: &[ObstacleFrame],
    p: Vec3,
    j: usize,
    lag: &Lag,
    h: Real,
) -> ObstacleTerm {
    let mut term = ObstacleTerm::default();
    if model.kinematic[j] || frames.is_empty() {
        return term;
    }
    let xi = model.membrane(j).thickness;
    let support = SUPPORT * xi;
    let kappa = stiffness(model, j);
    let mut closest = Real::INFINITY;
    for (k, f) in frames.iter().enumerate() {
        let mut cull = PartCull::NONE;
        let Some((d, n)) = f.distance_at_end_unless_beyond(p, xi, support, &mut cull) else {
            continue;
        };
        let g = gap(d, xi);
        if g >= support {
            continue;
        }
        if g.is_nan() || g <= 0.0 {
            term.energy = Real::INFINITY;
            continue;
        }
        term.energy += kappa * log_barrier(g, support);
        term.gradient += n * (kappa * log_barrier_derivative(g, support));
        term.hessian += Sym3::outer_self(n) * (kappa * log_barrier_second_derivative(g, support));
        if g < closest {
            closest = g;
            term.contact = ObstacleContact {
                obstacle: k as u32 + 1,
                normal: n,
            };
            term.normal_force = -kappa * log_barrier_derivative(g, support);
        }
    }
    if lag.obstacle != 0 && lag.limit > 0.0 {
        add_friction(&mut term, &frames[lag.obstacle as usize - 1], p, lag, h);
    }
    term
}

/// IPC's smoothed friction at slip `x ≥ 0` with `eh = ε_v h`: `(f₀, f₁/x, (f₁′x − f₁)/x)`,
/// the potential per unit `μλ`, its slope over `x` and its curvature along the slip (≤ 0).
pub(crate) fn friction_profile(x: Real, eh: Real) -> (Real, Real, Real) {
    if x < eh {
        let r = x / eh;
        (
            eh * (r * r - r * r * r / 3.0 + 1.0 / 3.0),
            (2.0 - r) / eh,
            -r / eh,
        )
    } else {
        (x, 1.0 / x, -1.0 / x)
    }
}

/// `μ λ f₀(‖u‖)` of the module docs, its gradient and PSD block.
fn add_friction(term: &mut ObstacleTerm, f: &ObstacleFrame, p: Vec3, lag: &Lag, h: Real) {
    let n = lag.normal;
    let relative = p - f.world_point_at_end(lag.body_point);
    let u = relative - n * relative.dot(n);
    let x = u.length();
    let (f0, f1_over_x, along) = friction_profile(x, STATIC_SPEED * h);
    term.energy += lag.limit * f0;
    term.gradient += u * (lag.limit * f1_over_x);
    // the exact Hessian μλ [f₁/x (I − n nᵀ) + (f₁′x − f₁)/x ûûᵀ]: PSD, as f₁′ ≥ 0
    let tangent = Sym3::from_scale(1.0) - Sym3::outer_self(n);
    let u_hat = if x > 0.0 { u / x } else { Vec3::ZERO };
    term.hessian += (tangent * f1_over_x + Sym3::outer_self(u_hat) * along) * lag.limit;
}

/// [`vertex_term`] of every vertex of `y`.
pub fn terms(
    model: &Model,
    frames: &[ObstacleFrame],
    y: &[Vec3],
    lags: &[Lag],
    h: Real,
    out: &mut [ObstacleTerm],
) {
    out.par_iter_mut()
        .enumerate()
        .for_each(|(j, t)| *t = vertex_term(model, frames, y[j], j, &lags[j], h));
}

/// The obstacles' bound on a descent step `x` from `y` of a potential `G`, with `r = −∇G` and
/// `slope = r·x > 0` (module docs): each vertex's move shortened to its own bound `t_j`, the
/// largest `t ≤ 1` for which `y_j + t x_j` keeps [`KEEP`] of its gap (into `bounds`), where
/// that keeps at least [`FILTERED_DESCENT`] of the descent (then `x` is the shortened step and
/// `t = 1`), else the whole step's bound, the smallest `t_j` (`x` unchanged). Returns `t` and
/// the descent `r·x` of the step to take.
pub fn bound_step(
    model: &Model,
    frames: &[ObstacleFrame],
    (y, r, slope): (&[Vec3], &[Vec3], Real),
    x: &mut [Vec3],
    bounds: &mut [Real],
) -> (Real, Real) {
    if frames.is_empty() {
        return (1.0, slope);
    }
    // (filtered descent, least bound) per fixed chunk, summed in chunk order: the same bits on
    // any thread count
    let moves = &*x;
    let partial: Vec<(Real, Real)> = bounds
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, ts)| {
            let mut sum_least: (Real, Real) = (0.0, 1.0);
            for (k, t) in ts.iter_mut().enumerate() {
                let j = c * CHUNK + k;
                *t = vertex_step_bound(model, frames, j, y[j], moves[j], KEEP);
                sum_least = (sum_least.0 + r[j].dot(moves[j]) * *t, sum_least.1.min(*t));
            }
            sum_least
        })
        .collect();
    let (filtered, least) = partial
        .iter()
        .fold((0.0, 1.0), |(a, l), (b, m)| (a + b, Real::min(l, *m)));
    if least >= 1.0 {
        (1.0, slope)
    } else if filtered >= FILTERED_DESCENT * slope {
        x.par_iter_mut()
            .zip(bounds.par_iter())
            .for_each(|(x, t)| *x *= *t);
        (1.0, filtered)
    } else {
        (least, slope)
    }
}

/// [`bound_step`]'s `t_j` of free vertex `j` moving from `a` by `dx`, keeping `keep` (< 1) of
/// its gaps.
pub fn vertex_step_bound(
    model: &Model,
    frames: &[ObstacleFrame],
    j: usize,
    a: Vec3,
    dx: Vec3,
    keep: Real,
) -> Real {
    let step = dx.length();
    if model.kinematic[j] || step == 0.0 {
        return 1.0;
    }
    let xi = model.membrane(j).thickness;
    // beyond this thickened distance the step cannot take `1 − keep` of the gap
    let safe = step / (1.0 - keep);
    let mut t: Real = 1.0;
    for f in frames {
        let mut cull = PartCull::NONE;
        let Some((d, _)) = f.distance_at_end_unless_beyond(a, xi, safe, &mut cull) else {
            continue;
        };
        let g = gap(d, xi);
        if g - step >= keep * g {
            continue;
        }
        // advance to within a tenth of the way from the target to the gap
        let target = xi - FLOOR * xi + keep * g.max(0.0);
        let tolerance = (0.1 * (1.0 - keep) * g).max(1e-12);
        if let Some(s) = f.first_contact_at_end_within(target, a, a + dx, tolerance, &mut cull) {
            t = t.min(s);
        }
    }
    t
}

/// Whether free vertex `j` at `p` has a positive barrier gap to every obstacle at the step's
/// end.
pub fn is_clear(model: &Model, frames: &[ObstacleFrame], p: Vec3, j: usize) -> bool {
    let xi = model.membrane(j).thickness;
    frames.iter().all(|f| {
        let mut cull = PartCull::NONE;
        f.distance_at_end_unless_beyond(p, xi, 0.0, &mut cull)
            .is_none_or(|(d, _)| gap(d, xi) > 0.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::hanging_cloth_model;
    use crate::model::RigidMotion;
    use crate::model::{Obstacle, Shape};

    fn ball_model() -> Model {
        let (mut model, _) = hanging_cloth_model(5, 500.0, 1.0, 0.2);
        model.kinematic.fill(false);
        model.obstacles = vec![Obstacle {
            shape: Shape::Sphere {
                center: Vec3::ZERO,
                radius: 0.25,
            },
            thickness: 0.0,
            friction: 0.0,
            motion: RigidMotion::fixed(),
        }];
        model
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let model = ball_model();
        let frames = frames(&model, 0.0, 1e-3);
        let xi = model.membrane(0).thickness;
        // a point at a quarter of the support beyond the clearance, off the axes
        let n = Vec3::new(0.3, 1.0, -0.2).normalize();
        let p = n * (0.25 + xi + 0.25 * SUPPORT * xi);
        let t = vertex_term(&model, &frames, p, 0, &Lag::default(), 1e-3);
        assert!(t.energy > 0.0 && t.contact.obstacle == 1);
        assert!(
            t.gradient.dot(n) < 0.0,
            "the energy falls away from the ball"
        );
        let h = 1e-8;
        for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
            let e = |q: Vec3| vertex_term(&model, &frames, q, 0, &Lag::default(), 1e-3).energy;
            let fd = (e(p + axis * h) - e(p - axis * h)) / (2.0 * h);
            let exact = t.gradient.dot(axis);
            assert!(
                (fd - exact).abs() < 1e-5 * t.gradient.length(),
                "{fd} vs {exact}"
            );
        }
        // along the normal the Hessian block is exact (the left-out term is tangential)
        let g = |q: Vec3| {
            vertex_term(&model, &frames, q, 0, &Lag::default(), 1e-3)
                .gradient
                .dot(n)
        };
        let fd = (g(p + n * h) - g(p - n * h)) / (2.0 * h);
        let exact = (t.hessian * n).dot(n);
        assert!((fd - exact).abs() < 1e-4 * exact, "{fd} vs {exact}");
        // beyond the support nothing acts
        let far = n * (0.25 + xi + SUPPORT * xi);
        assert_eq!(
            vertex_term(&model, &frames, far, 0, &Lag::default(), 1e-3).energy,
            0.0
        );
    }

    #[test]
    fn the_push_at_half_the_support_is_load_weights() {
        let model = ball_model();
        let frames = frames(&model, 0.0, 1e-3);
        let xi = model.membrane(0).thickness;
        let d = (SUPPORT * 0.5 - FLOOR) * xi;
        let t = vertex_term(
            &model,
            &frames,
            Vec3::Y * (0.25 + xi + d),
            0,
            &Lag::default(),
            1e-3,
        );
        let weight = model.masses[0] * STANDARD_GRAVITY;
        assert!((t.gradient.length() / weight - LOAD).abs() < 1e-9);
    }

    /// A vertex pressed against the ball shortens its own move, not the others' — unless its
    /// move carries most of the descent, where the whole step is bounded.
    #[test]
    fn the_step_is_bounded_per_vertex_where_that_keeps_the_descent() {
        let model = ball_model();
        let frames = frames(&model, 0.0, 1e-3);
        let xi = model.membrane(0).thickness;
        let n = Vec3::Y;
        let mut y: Vec<Vec3> = (0..model.masses.len())
            .map(|j| Vec3::new(5.0, 5.0 + j as Real, 5.0))
            .collect();
        y[0] = n * (0.25 + xi); // on the clearance: g = FLOOR ξ
        let free_move = Vec3::new(0.01, 0.0, 0.0);
        let mut x = vec![free_move; y.len()];
        x[0] = -n * 0.01; // into the ball, far past the floor
        let r = x.clone(); // −∇G along the step: descent Σ |x_j|²
        let slope = super::super::method::dot(&r, &x);
        let mut bounds = vec![0.0; y.len()];
        let (t, filtered) = bound_step(&model, &frames, (&y, &r, slope), &mut x, &mut bounds);
        assert_eq!(t, 1.0);
        assert!(
            x[1..].iter().all(|&d| d == free_move),
            "a free move was cut"
        );
        let gap_end = (y[0] + x[0]).length() - 0.25 - xi + FLOOR * xi;
        assert!(
            gap_end >= 0.99 * KEEP * FLOOR * xi && gap_end <= 1.5 * KEEP * FLOOR * xi,
            "{gap_end}"
        );
        let expected = slope - 1e-4 + r[0].dot(x[0]);
        assert!(
            (filtered - expected).abs() <= 1e-12 * slope,
            "{filtered} vs {expected}"
        );
        // the pressed vertex's move alone: shortening it loses the descent, so the whole step
        // is bounded, by the same fraction
        let mut x = vec![Vec3::ZERO; y.len()];
        x[0] = -n * 0.01;
        let r = x.clone();
        let (t0, kept) = bound_step(&model, &frames, (&y, &r, 1e-4), &mut x, &mut bounds);
        assert!(t0 > 0.0 && t0 < 0.1, "{t0}");
        assert_eq!((x[0], kept), (-n * 0.01, 1e-4));
        // nothing near an obstacle: the step as it is
        x[0] = n * 0.01;
        assert_eq!(
            bound_step(&model, &frames, (&y, &r, 1e-4), &mut x, &mut bounds),
            (1.0, 1e-4)
        );
    }

    #[test]
    fn the_step_bound_keeps_a_tenth_of_the_gap() {
        let model = ball_model();
        let frames = frames(&model, 0.0, 1e-3);
        let xi = model.membrane(0).thickness;
        let n = Vec3::new(0.0, 1.0, 0.0);
        let start = n * (0.25 + xi); // on the clearance: g = FLOOR ξ
        let mut y = vec![Vec3::new(5.0, 5.0, 5.0); model.masses.len()];
        let mut x = vec![Vec3::ZERO; y.len()];
        y[0] = start;
        x[0] = -n * (0.01); // straight into the ball, far past the floor
                            // (one vertex moving: shortening its move alone would lose the descent, so the bound
                            // is the whole step's)
        let mut bounds = vec![0.0; y.len()];
        let mut least = |x: &[Vec3]| {
            let mut x = x.to_vec();
            let slope = super::super::method::dot(&x, &x);
            bound_step(
                &model,
                &frames,
                (&y, &x.clone(), slope),
                &mut x,
                &mut bounds,
            )
            .0
        };
        let t = least(&x);
        assert!(t > 0.0 && t < 1.0, "{t}");
        let g_end = vertex_term(&model, &frames, y[0] + x[0] * t, 0, &Lag::default(), 1e-3);
        assert!(g_end.energy.is_finite());
        let gap_end = (y[0] + x[0] * t).length() - 0.25 - xi + FLOOR * xi;
        assert!(gap_end >= 0.99 * KEEP * FLOOR * xi, "{gap_end}");
        assert!(
            gap_end <= 1.5 * KEEP * FLOOR * xi,
            "{gap_end}: the bound is not tight"
        );
        // a move away from the ball or along a far vertex is not bounded
        x[0] = n * 0.01;
        assert_eq!(least(&x), 1.0);
    }

    #[test]
    fn friction_is_the_gradient_of_its_potential_and_bounded_by_mu_lambda() {
        let mut model = ball_model();
        model.obstacles[0].friction = 0.4;
        let frames = frames(&model, 0.0, 1e-3);
        let xi = model.membrane(0).thickness;
        let start = Vec3::Y * (0.25 + xi + 0.1 * xi);
        let at_start = vertex_term(&model, &frames, start, 0, &Lag::default(), 1e-3);
        let lag = lag(&frames, &at_start, start);
        assert!((lag.limit - 0.4 * at_start.normal_force).abs() < 1e-15 && lag.limit > 0.0);
        let h = 1e-3;
        // inside the static spring and beyond it
        for slide in [0.3 * STATIC_SPEED * h, 5.0 * STATIC_SPEED * h] {
            let p = start + Vec3::new(slide, 0.0, 0.5 * slide);
            let with = vertex_term(&model, &frames, p, 0, &lag, h);
            let without = vertex_term(&model, &frames, p, 0, &Lag::default(), h);
            let friction = with.gradient - without.gradient;
            assert!(friction.length() <= lag.limit * (1.0 + 1e-12));
            assert!(
                friction.dot(Vec3::new(1.0, 0.0, 0.5)) > 0.0,
                "resists the slide"
            );
            let e = |q: Vec3| vertex_term(&model, &frames, q, 0, &lag, h).energy;
            let eps = 1e-3 * slide;
            for axis in [Vec3::X, Vec3::Z] {
                let fd = (e(p + axis * eps) - e(p - axis * eps)) / (2.0 * eps);
                let exact = with.gradient.dot(axis);
                assert!((fd - exact).abs() < 1e-5 * lag.limit, "{fd} vs {exact}");
            }
        }
    }

    #[test]
    fn newton_pcg_starts_a_loaded_vertex_where_it_rests_inside_the_clearance() {
        use crate::model::State;
        use crate::solver::{Solver, SolverMethod, SolverParams};
        let model = ball_model();
        let xi = model.membrane(0).thickness;
        // the cloth in the plane tangent to the ball at vertex 0, which rests 0.05 ξ inside
        // the clearance (the barrier's floor is at −0.1 ξ) and moves slowly into the ball
        let rest = model.rest_positions[0];
        let offset = Vec3::new(0.0, 0.0, 0.25 + 0.95 * xi) - rest;
        let mut state = State::at_rest(&model);
        for p in state.positions.iter_mut() {
            *p += offset;
        }
        assert!(state
            .positions
            .iter()
            .all(|p| p.length() >= 0.25 + 0.95 * xi - 1e-12));
        state.velocities[0] = Vec3::new(0.0, 0.0, -0.01);
        let gap_of = |p: Vec3| p.length() - 0.25 - xi + FLOOR * xi;
        let start_gap = gap_of(state.positions[0]);
        for method in [SolverMethod::NewtonPcg, SolverMethod::Ppd] {
            let mut params = SolverParams {
                method,
                ..Default::default()
            };
            params.contact.enabled = false;
            let mut solver = Solver::new(&model, params, &state);
            solver.begin_step(&model, &state);
            let y0 = solver.iterate()[0];
            if method == SolverMethod::NewtonPcg {
                // not projected back to the clearance, and clear of the floor
                let g = gap_of(y0);
                assert!(g < FLOOR * xi, "{g}: projected");
                assert!(
                    g >= INITIAL_KEEP * start_gap * (1.0 - 1e-9),
                    "{g} vs {start_gap}"
                );
            } else {
                assert!(y0.length() >= 0.25 + xi * (1.0 - 1e-3), "ppd projects");
            }
        }
    }
}
