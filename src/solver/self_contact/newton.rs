//! Self-contact in `newton-pcg`'s potential: the pairs' barrier as a term of
//! `G(y) = Σ ½ m ‖y − ỹ‖² + h² E(y) + Σ_pairs κ_p Ψ(d_p(y))` instead of the paper's local step.
//!
//! - `Ψ` is the pair energy of [`crate::contact::barrier`] (Eq. 4 with Eq. 51's rescaling: a
//!   bounded push, linear below ξ), on the same candidate pairs, with the same barrier
//!   constants and weights `w_p` (Eq. 47) as the local step; `κ_p = w_p m̄_p` with `m̄_p` the mean
//!   mass of the pair's vertices, so that the push on a vertex is what the local step's
//!   objective balances, `m w Ψ′`, on a mesh of equal masses.
//! - Below ξ the pair energy is linear (its push bounded, Fig. 8), which gives Newton no
//!   curvature where the clamp stops a pair (at ξ/2 for a pair that starts beyond ξ): a
//!   stronger load drives the step into the CCD and the line search stalls (the twisting tube:
//!   11 % of its ci steps at the cap). So the potential adds a log barrier below ξ that is
//!   singular at ξ/2, `Ψ_N(d) = Ψ(d) + c B(d − ξ/2; ξ/2)` (Eq. 4's B, C² at ξ), with `c` set so
//!   that its push at 3ξ/4 equals Ψ's largest, and continued as its second-order Taylor
//!   expansion below 0.51 ξ (finite for a pair that is already closer). The continuation
//!   starts that close to the singularity because below it the push only grows linearly: from
//!   0.55 ξ the twisted tube's load drove pairs to 0.29 ξ (0.92 mm of ξ = 3.2 mm, pairs
//!   170–485 mm apart at rest); from 0.51 ξ its closest pair stays at 0.50 ξ. Between steps
//!   the continuation adapts to the load as IPC's κ does ([`SelfContact::adapt_inner_barrier`]):
//!   where a pair ends a step inside it, its gap beyond ξ/2 halves for the steps that follow
//!   (from [`INNER_GAP`] down to [`MIN_INNER_GAP`], carried in the checkpoint), since under a
//!   load that grows over many steps (the tube's twist) the fixed 0.51 ξ let the closest pair
//!   creep to 0.487 ξ.
//! - Gradient `κ Ψ_N′(d) c_k n` at vertex k of the pair (`∂d/∂y_k = c_k n`); Hessian its
//!   Gauss–Newton part `κ Ψ″(d) (c n)(c n)ᵀ` (PSD; without the term `κ Ψ′ ∇²d`) in the
//!   preconditioner's diagonal blocks and, under `solver.contact.exact_hessian = false`, in
//!   the CG product (by default the product is exact: below).
//! - Nearly parallel edges (IPC's mollifier, Li et al. 2020 §4.3): the edge–edge distance is
//!   not differentiable where two edges are parallel, and its curvature grows without bound as
//!   they become so (the closest points run along the edges), which stalled Newton in stacked
//!   layers — identical meshes, every edge over a parallel one (three layers on the ball: half
//!   the steps of the frames in contact at the cap, the iterate cycling between two states
//!   1.6e-8 m apart). An edge–edge pair's energy is `m(s) κ Ψ_N(d)` with `s = ‖e_a × e_b‖²`,
//!   `m(s) = 2 s/ε − s²/ε²` below `ε = 10⁻³ ‖ē_a‖² ‖ē_b‖²` (rest lengths; C¹ at ε) and 1
//!   above: it fades out below ~1.8°, where the point–triangle pairs of the same vertices
//!   carry the contact. Its gradient adds `κ Ψ_N m′(s) ∂s/∂y`; the Hessian is the
//!   Gauss–Newton part scaled by `m` plus `2 κ Ψ_N m′ J_uᵀ J_u` (`u = e_a × e_b`, `s = ‖u‖²`:
//!   the Gauss–Newton part of `κ Ψ_N m′ ∇²s`, PSD); the rest (`m″ < 0`, the cross terms
//!   `m′ Ψ′`) is in the exact product only (below). Without the `J_u` term the mollifier's
//!   push, which turns the edges towards parallel, was missing from the model: in the twisted
//!   tube, whose folds turn edges through parallel, frames 44–47 had 106 of 136 steps at the
//!   cap (19 without the mollifier, 18 with the term).
//! - `solver.contact.exact_hessian` (default on): the Gauss–Newton Hessian leaves out
//!   `κ Ψ′ ∇²d` (and the mollifier's other terms), the curvature of the distance: tangential,
//!   of size `|κΨ′|/d` for a point over a point or an edge and `|κΨ′|/ℓ` through the rotation
//!   of a face or an edge of length ℓ. Where many pairs push hard at distances comparable to
//!   the edges — the shooting shell's impact: 151 pairs on one vertex at 14–30 mm (the reach
//!   is 5ξ = 30.5 mm), pushing with 440 weights — it is a large part of the stiffness, and
//!   Newton's full steps cut the force residual only by ~0.55 per iteration (the change of the
//!   contact forces over a step mispredicted by the product: 2.3 weights of 440, the elastic
//!   part by 5e-3). The exact product applies, per pair, `κ Ψ″ ∇d (∇d·δ) + κ Ψ′ ∇²d δ` with
//!   `∇²d δ` from the closest features' parametrisation without forming the 12 × 12 matrix
//!   ([`DistanceCurvature`], `contact::distance::curvature`), and for a mollified pair also
//!   `κ Ψ m′` times the bilinear part of `∇²s`, the cross terms `m′ κ Ψ′ (∇s ∇dᵀ + ∇d ∇sᵀ)`
//!   and `m″ κ Ψ ∇s ∇sᵀ` ([`MollifiedPair::exact_rest`]): every term of the pair energy's
//!   Hessian, so the product is the forces' derivative wherever no pair changes region (the
//!   unit test: 2–5e-4 off a central difference, Gauss–Newton 18–31 %). Leaving the
//!   mollifier's terms out (their curvature only) left 7 and 15 of the shell's 34-step frames
//!   2–3 at the cap. Pairs run in parallel, summed in pair order. The exact Hessian need not
//!   be positive: a CG that meets a non-positive curvature solves again with the Gauss–Newton
//!   product (that Newton iteration only). The preconditioner keeps the Gauss–Newton blocks.
//! - Certified iterates: the Newton start is clamped from the step's start
//!   ([`SelfContact::newton_start`]); a line-search trial is only evaluated when the additive
//!   CCD finds no pair reaching the clamp's floor on the segment from the current iterate
//!   ([`SelfContact::newton_trial`]), and an accepted trial becomes the certified
//!   configuration. So the final CCD pass of the step moves nothing, and every iterate is
//!   intersection-free.
//!
//! - Friction between membranes (IPC's lagged, smoothed Coulomb, as `obstacle_barrier` does
//!   against obstacles): the pairs within reach at the step's start fix their closest-point
//!   coefficients `c`, normal `n` and normal force `λ = κ |Ψ_N′(d)|` ([`PairFriction`]); the
//!   potential gets `μ λ f₀(‖u‖)` with `u = (I − n nᵀ) Σ c_k (y_k − x_k)` the tangential
//!   relative displacement over the step, `f₀` smoothed below `ε_v h` (a spring below
//!   `ε_v` = 10 mm/s); gradient `c_k μ λ f₁(‖u‖)/‖u‖ u`, exact PSD Hessian blocks
//!   `c_k c_l μ λ [f₁/‖u‖ (I − n nᵀ) + (f₁′ ‖u‖ − f₁)/‖u‖ ûûᵀ]`.
//!
//! Sums over pairs run in pair order (deterministic on any thread count).

use super::SelfContact;
use crate::contact::barrier::{
    log_barrier, log_barrier_derivative, log_barrier_second_derivative, Barrier,
};
use crate::contact::clamp::clamp_to_time_of_impact;
use crate::contact::distance::DistanceCurvature;
use crate::contact::pairs::{ContactPair, PairGeometry, PairKind};
use crate::math::{Real, Sym3, Vec3};
use crate::model::Model;
use crate::solver::obstacle_barrier::{friction_profile, STATIC_SPEED};
use rayon::prelude::*;
use std::time::Instant;

/// The pairs within their barrier's reach at an iterate and their terms (module docs).
#[derive(Clone, Debug, Default)]
pub struct ContactBarrier {
    pairs: Vec<ContactPair>,
    geometry: Vec<PairGeometry>,
    /// `m_p κ_p Ψ′(d_p)` (≤ 0; `m_p` the mollifier, 1 but for nearly parallel edges).
    first: Vec<Real>,
    /// `m_p κ_p Ψ″(d_p)` (≥ 0).
    second: Vec<Real>,
    /// The mollified pairs (module docs).
    mollified: Vec<MollifiedPair>,
    /// `solver.contact.exact_hessian`: each pair's distance Hessian (`∇²d`, applied by the
    /// product: module docs); empty otherwise.
    curvatures: Vec<DistanceCurvature>,
    /// Whether [`ContactBarrier::add_product`] applies the exact Hessian (where `curvatures`
    /// is filled; the solver turns it off for a CG that met a non-positive curvature).
    pub exact_product: bool,
    /// `Σ m_p κ_p Ψ(d_p)`.
    pub energy: Real,
    /// The exact product's per-pair terms: a buffer kept across products at the largest size
    /// it reached (96 bytes per pair).
    product_terms: Vec<[Vec3; 4]>,
}

/// One pair's terms in [`SelfContact::newton_barrier`]: the pair, its geometry and curvature,
/// `m κ Ψ′`, `m κ Ψ″`, `m κ Ψ` and the mollified pair (None: beyond its reach).
pub(super) type BarrierTerm = Option<(
    ContactPair,
    (PairGeometry, Option<DistanceCurvature>),
    Real,
    Real,
    Real,
    Option<MollifiedPair>,
)>;

/// A mollified pair of a [`ContactBarrier`]: its index, the mollifier's force term
/// `κ Ψ m′(s) ∂s/∂y_k`, and for its Hessian term `2 κ Ψ m′ J_uᵀ J_u` (the Gauss–Newton part of
/// `κ Ψ m′ ∇²s`, `s = ‖u‖²`, `u = e_a × e_b`) the weight and the edges; for the exact product
/// (`solver.contact.exact_hessian`) also the factors of the other terms.
#[derive(Clone, Copy, Debug)]
pub(super) struct MollifiedPair {
    pair: u32,
    gradient: [Vec3; 4],
    weight: Real,
    edges: [Vec3; 2],
    /// `m′ κ Ψ_N′`, of the cross terms `m′ κ Ψ_N′ (∇s ∇dᵀ + ∇d ∇sᵀ)`.
    cross: Real,
    /// `m″ κ Ψ_N`, of `m″ κ Ψ_N ∇s ∇sᵀ`.
    curvature: Real,
}

impl MollifiedPair {
    /// `w J_uᵀ J_u δ` at the edges' vertices for vertex displacements `δ` (`[a0, a1, b0, b1]`).
    fn product(&self, d: [Vec3; 4]) -> [Vec3; 4] {
        let [ea, eb] = self.edges;
        let du = (d[1] - d[0]).cross(eb) + ea.cross(d[3] - d[2]);
        let (ga, gb) = (eb.cross(du) * self.weight, du.cross(ea) * self.weight);
        [-ga, ga, -gb, gb]
    }

    /// The mollified energy's Hessian beyond the Gauss–Newton part scaled by `m`, applied to
    /// `δ`: [`MollifiedPair::product`], `κ Ψ m′` times the bilinear part of `∇²s`
    /// (`δᵀ∇²s δ = 2‖δu‖² + 4 u·(δe_a × δe_b)`), the cross terms and `m″ κ Ψ ∇s ∇sᵀ` (`g` the
    /// pair's geometry, `∇_k d = c_k n`).
    fn exact_product(&self, d: [Vec3; 4], g: &PairGeometry) -> [Vec3; 4] {
        let [ea, eb] = self.edges;
        let u = ea.cross(eb);
        let s_gradient = s_gradient(self.edges, u);
        let (da, db) = (d[1] - d[0], d[3] - d[2]);
        // 2 × ½ weight = 2 κ Ψ m′ / 2 … times 2 δe × u
        let (ba, bb) = (db.cross(u) * self.weight, u.cross(da) * self.weight);
        let along_s: Real = (0..4).map(|k| s_gradient[k].dot(d[k])).sum();
        let along_d = g.along(&d);
        let bilinear = [-ba, ba, -bb, bb];
        let gauss_newton = self.product(d);
        [0, 1, 2, 3].map(|k| {
            gauss_newton[k]
                + bilinear[k]
                + s_gradient[k] * (self.cross * along_d + self.curvature * along_s)
                + g.normal * (g.coefficients[k] * self.cross * along_s)
        })
    }

    /// The diagonal 3×3 blocks of that term: `w [e_b]×ᵀ[e_b]×` at a's vertices, `w [e_a]×ᵀ[e_a]×`
    /// at b's.
    fn blocks(&self) -> [Sym3; 4] {
        let cross_square =
            |e: Vec3| (Sym3::from_scale(e.length_squared()) - Sym3::outer_self(e)) * self.weight;
        let (a, b) = (cross_square(self.edges[1]), cross_square(self.edges[0]));
        [a, a, b, b]
    }
}

/// IPC's mollifier threshold, a fraction of `‖ē_a‖² ‖ē_b‖²` (module docs).
const MOLLIFIER_FRACTION: Real = 1e-3;

/// The mollifier of an edge–edge pair at its positions (module docs).
#[derive(Clone, Copy, Debug)]
pub struct Mollifier {
    /// `m(s)`.
    pub value: Real,
    /// `m′(s)`.
    pub slope: Real,
    /// `m″(s)`.
    pub curvature: Real,
    /// `u = e_a × e_b` and the edges `[e_a, e_b]`.
    u: Vec3,
    edges: [Vec3; 2],
}

impl Mollifier {
    /// The mollifier at `x = [a0, a1, b0, b1]`, or None where it is 1 (vertex–triangle pairs,
    /// edges at an angle).
    pub fn at(p: &ContactPair, x: &[Vec3; 4], rest: &[Vec3]) -> Option<Mollifier> {
        if p.kind != PairKind::EdgeEdge {
            return None;
        }
        let [a0, a1, b0, b1] = p.vertices.map(|v| rest[v as usize]);
        let threshold =
            MOLLIFIER_FRACTION * (a1 - a0).length_squared() * (b1 - b0).length_squared();
        let edges = [x[1] - x[0], x[3] - x[2]];
        let u = edges[0].cross(edges[1]);
        let s = u.length_squared();
        if s >= threshold {
            return None;
        }
        let r = s / threshold;
        Some(Mollifier {
            value: r * (2.0 - r),
            slope: 2.0 * (1.0 - r) / threshold,
            curvature: -2.0 / (threshold * threshold),
            u,
            edges,
        })
    }

    /// `m′(s) ∂s/∂x_k`.
    pub fn gradient(&self) -> [Vec3; 4] {
        s_gradient(self.edges, self.u).map(|g| g * self.slope)
    }
}

/// `∂s/∂x_k` of `s = ‖u‖²`, `u = e_a × e_b` (`∂s/∂e_a = 2 e_b × u`, `∂s/∂e_b = 2 u × e_a`).
fn s_gradient([ea, eb]: [Vec3; 2], u: Vec3) -> [Vec3; 4] {
    let (da, db) = (eb.cross(u) * 2.0, u.cross(ea) * 2.0);
    [-da, da, -db, db]
}

/// `m κ Ψ_N` of a pair at `y` (`psi` = `κ Ψ_N(d)`; [`Mollifier`]).
fn mollified_energy(p: &ContactPair, y: &[Vec3], rest: &[Vec3], psi: Real) -> Real {
    Mollifier::at(p, &p.gather(y), rest).map_or(psi, |m| m.value * psi)
}

/// Where `Ψ_N`'s inner barrier is singular, as a fraction of ξ (module docs).
const INNER_SINGULAR: Real = 0.5;
/// Where its Taylor continuation starts at first, beyond the singularity, as a fraction of ξ
/// (at 0.51 ξ; module docs).
pub const INNER_GAP: Real = 0.01;
/// The closest the continuation may move to the singularity (five halvings of
/// [`INNER_GAP`]: a push at the continuation 32 times the first's, its stiffness 1024 times).
pub const MIN_INNER_GAP: Real = INNER_GAP / 32.0;

/// `(Ψ_N, Ψ_N′, Ψ_N″)` at distance `d`, the inner barrier continued below `(½ + gap) ξ`
/// (module docs).
pub fn newton_pair_terms(b: &Barrier, d: Real, gap: Real) -> (Real, Real, Real) {
    let mut terms = if d >= b.reach() {
        (0.0, 0.0, 0.0)
    } else {
        (b.pair_energy(d), b.derivative(d), b.second_derivative(d))
    };
    let xi = b.thickness;
    if d < xi {
        let support = (1.0 - INNER_SINGULAR) * xi;
        let c = b.max_derivative() / -log_barrier_derivative(0.5 * support, support);
        let g_min = gap * xi;
        let g = d - INNER_SINGULAR * xi;
        let (e, d1, d2) = if g > g_min {
            (
                log_barrier(g, support),
                log_barrier_derivative(g, support),
                log_barrier_second_derivative(g, support),
            )
        } else {
            let (e0, d10, d20) = (
                log_barrier(g_min, support),
                log_barrier_derivative(g_min, support),
                log_barrier_second_derivative(g_min, support),
            );
            let s = g - g_min;
            (e0 + d10 * s + 0.5 * d20 * s * s, d10 + d20 * s, d20)
        };
        terms.0 += c * e;
        terms.1 += c * d1;
        terms.2 += c * d2;
    }
    terms
}

/// `κ_p = w_p m̄_p` (module docs).
fn kappa(model: &Model, p: &ContactPair) -> Real {
    let mass: Real = p.vertices.iter().map(|&v| model.masses[v as usize]).sum();
    p.weight * 0.25 * mass
}

impl ContactBarrier {
    /// Pairs within reach.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether no pair is within reach.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Adds `−∂/∂y Σ κ Ψ` to `r` (the step residual `−∇G`); kinematic vertices untouched.
    pub fn add_forces(&self, model: &Model, r: &mut [Vec3]) {
        for ((p, g), &first) in self.pairs.iter().zip(&self.geometry).zip(&self.first) {
            for (&v, &c) in p.vertices.iter().zip(&g.coefficients) {
                if !model.kinematic[v as usize] {
                    r[v as usize] -= g.normal * (first * c);
                }
            }
        }
        for m in &self.mollified {
            for (&v, d) in self.pairs[m.pair as usize].vertices.iter().zip(&m.gradient) {
                if !model.kinematic[v as usize] {
                    r[v as usize] -= *d;
                }
            }
        }
    }

    /// Adds the diagonal 3×3 blocks of the Gauss–Newton Hessian, `κ Ψ″ c_k² n nᵀ`.
    pub fn add_blocks(&self, model: &Model, blocks: &mut [Sym3]) {
        for ((p, g), &second) in self.pairs.iter().zip(&self.geometry).zip(&self.second) {
            if second == 0.0 {
                continue;
            }
            let nn = Sym3::outer_self(g.normal);
            for (&v, &c) in p.vertices.iter().zip(&g.coefficients) {
                if !model.kinematic[v as usize] {
                    blocks[v as usize] += nn * (second * c * c);
                }
            }
        }
        for m in &self.mollified {
            for (&v, b) in self.pairs[m.pair as usize].vertices.iter().zip(m.blocks()) {
                if !model.kinematic[v as usize] {
                    blocks[v as usize] += b;
                }
            }
        }
    }

    /// Whether the exact Hessian is available (`solver.contact.exact_hessian`).
    pub fn has_exact(&self) -> bool {
        !self.curvatures.is_empty()
    }

    /// `hp += H_contact p` with the exact Hessian where [`ContactBarrier::exact_product`] is
    /// set and available, else the Gauss–Newton one (kinematic rows untouched).
    pub fn add_product(&mut self, model: &Model, p: &[Vec3], hp: &mut [Vec3]) {
        if self.exact_product && self.has_exact() {
            self.add_exact_product(model, p, hp);
            return;
        }
        self.add_gauss_newton_product(model, p, hp);
    }

    /// `hp += H p` with each pair's `κ Ψ″ ∇d ∇dᵀ + κ Ψ′ ∇²d` (module docs), pairs in parallel,
    /// summed in pair order, and every term of the mollified pairs' mollifier.
    fn add_exact_product(&mut self, model: &Model, p: &[Vec3], hp: &mut [Vec3]) {
        let free = |v: u32| !model.kinematic[v as usize];
        // (into the kept buffer: a fresh one page-faulted in every CG iteration, 47 MB for
        // the three-layer drop's 492K pairs)
        let mut terms = std::mem::take(&mut self.product_terms);
        (&self.pairs, &self.geometry, &self.first, &self.second)
            .into_par_iter()
            .zip(self.curvatures.par_iter())
            .map(|((pair, g, &first, &second), curvature)| {
                let d = pair
                    .vertices
                    .map(|v| if free(v) { p[v as usize] } else { Vec3::ZERO });
                let along = g.along(&d);
                let bent = g.curvature_product(curvature, &d);
                [0, 1, 2, 3]
                    .map(|k| g.normal * (second * along * g.coefficients[k]) + bent[k] * first)
            })
            .collect_into_vec(&mut terms);
        for (pair, t) in self.pairs.iter().zip(terms.iter()) {
            for (&v, t) in pair.vertices.iter().zip(t) {
                if free(v) {
                    hp[v as usize] += *t;
                }
            }
        }
        self.product_terms = terms;
        for m in &self.mollified {
            let vertices = self.pairs[m.pair as usize].vertices;
            let d = vertices.map(|v| if free(v) { p[v as usize] } else { Vec3::ZERO });
            let h = m.exact_product(d, &self.geometry[m.pair as usize]);
            for (&v, h) in vertices.iter().zip(h) {
                if free(v) {
                    hp[v as usize] += h;
                }
            }
        }
    }

    /// `hp += H_contact p` with the Gauss–Newton Hessian (kinematic rows untouched).
    fn add_gauss_newton_product(&self, model: &Model, p: &[Vec3], hp: &mut [Vec3]) {
        for ((pair, g), &second) in self.pairs.iter().zip(&self.geometry).zip(&self.second) {
            if second == 0.0 {
                continue;
            }
            let free = |v: u32| !model.kinematic[v as usize];
            let along: Real = pair
                .vertices
                .iter()
                .zip(&g.coefficients)
                .filter(|(&v, _)| free(v))
                .map(|(&v, &c)| c * g.normal.dot(p[v as usize]))
                .sum();
            let scale = second * along;
            for (&v, &c) in pair.vertices.iter().zip(&g.coefficients) {
                if free(v) {
                    hp[v as usize] += g.normal * (scale * c);
                }
            }
        }
        self.add_mollifier_product(model, p, hp);
    }

    /// `hp += 2 κ Ψ_N m′ J_uᵀ J_u p` over the mollified pairs (module docs).
    fn add_mollifier_product(&self, model: &Model, p: &[Vec3], hp: &mut [Vec3]) {
        for m in &self.mollified {
            let vertices = self.pairs[m.pair as usize].vertices;
            let free = |v: u32| !model.kinematic[v as usize];
            let d = vertices.map(|v| if free(v) { p[v as usize] } else { Vec3::ZERO });
            for (&v, h) in vertices.iter().zip(m.product(d)) {
                if free(v) {
                    hp[v as usize] += h;
                }
            }
        }
    }
}

/// The lagged friction of one pair for a step (module docs).
#[derive(Clone, Copy, Debug)]
struct PairLag {
    vertices: [u32; 4],
    coefficients: [Real; 4],
    normal: Vec3,
    /// `μ λ`.
    limit: Real,
}

/// Friction between membranes in `newton-pcg`'s potential (module docs): the lags of the
/// step, and per pair at the current iterate the gradient direction and Hessian factor.
#[derive(Clone, Debug, Default)]
pub struct PairFriction {
    lags: Vec<PairLag>,
    /// `μ λ f₁/‖u‖ u` per pair at the iterate.
    push: Vec<Vec3>,
    /// `μ λ [f₁/‖u‖ (I − n nᵀ) + (f₁′‖u‖ − f₁)/‖u‖ ûûᵀ]` per pair at the iterate.
    block: Vec<Sym3>,
}

impl PairFriction {
    /// The lags of a step from the barrier at its start (`at_start`, on the same pairs).
    pub fn lag(&mut self, model: &Model, at_start: &ContactBarrier) {
        self.lags.clear();
        for ((p, g), &first) in at_start
            .pairs
            .iter()
            .zip(&at_start.geometry)
            .zip(&at_start.first)
        {
            let limit = p.friction * first.abs();
            let all_kinematic = p.vertices.iter().all(|&v| model.kinematic[v as usize]);
            if limit > 0.0 && g.distance > 0.0 && !all_kinematic {
                self.lags.push(PairLag {
                    vertices: p.vertices,
                    coefficients: g.coefficients,
                    normal: g.normal,
                    limit,
                });
            }
        }
    }

    /// `u` of a lag at `y` from the step's start `x`.
    fn slip(lag: &PairLag, y: &[Vec3], x: &[Vec3]) -> Vec3 {
        let mut d = Vec3::ZERO;
        for (&v, &c) in lag.vertices.iter().zip(&lag.coefficients) {
            d += (y[v as usize] - x[v as usize]) * c;
        }
        d - lag.normal * lag.normal.dot(d)
    }

    /// `Σ μ λ f₀(‖u‖)` at `y`.
    pub fn energy(&self, y: &[Vec3], x: &[Vec3], h: Real) -> Real {
        let eh = STATIC_SPEED * h;
        self.lags
            .iter()
            .map(|l| l.limit * friction_profile(Self::slip(l, y, x).length(), eh).0)
            .sum()
    }

    /// The terms at the iterate `y` (for the forces, blocks and product); returns the energy.
    pub fn evaluate(&mut self, y: &[Vec3], x: &[Vec3], h: Real) -> Real {
        let eh = STATIC_SPEED * h;
        self.push.clear();
        self.block.clear();
        let mut energy = 0.0;
        for l in &self.lags {
            let u = Self::slip(l, y, x);
            let r = u.length();
            let (f0, f1_over_x, along) = friction_profile(r, eh);
            energy += l.limit * f0;
            self.push.push(u * (l.limit * f1_over_x));
            let tangent = Sym3::from_scale(1.0) - Sym3::outer_self(l.normal);
            let u_hat = if r > 0.0 { u / r } else { Vec3::ZERO };
            self.block
                .push((tangent * f1_over_x + Sym3::outer_self(u_hat) * along) * l.limit);
        }
        energy
    }

    /// Adds `−∇` of the friction potential to `r` (after [`PairFriction::evaluate`]).
    pub fn add_forces(&self, model: &Model, r: &mut [Vec3]) {
        for (l, push) in self.lags.iter().zip(&self.push) {
            for (&v, &c) in l.vertices.iter().zip(&l.coefficients) {
                if !model.kinematic[v as usize] {
                    r[v as usize] -= *push * c;
                }
            }
        }
    }

    /// Adds the diagonal blocks `c_k² M`.
    pub fn add_blocks(&self, model: &Model, blocks: &mut [Sym3]) {
        for (l, m) in self.lags.iter().zip(&self.block) {
            for (&v, &c) in l.vertices.iter().zip(&l.coefficients) {
                if !model.kinematic[v as usize] {
                    blocks[v as usize] += *m * (c * c);
                }
            }
        }
    }

    /// `hp += H_friction p`.
    pub fn add_product(&self, model: &Model, p: &[Vec3], hp: &mut [Vec3]) {
        for (l, m) in self.lags.iter().zip(&self.block) {
            let free = |v: u32| !model.kinematic[v as usize];
            let mut q = Vec3::ZERO;
            for (&v, &c) in l.vertices.iter().zip(&l.coefficients) {
                if free(v) {
                    q += p[v as usize] * c;
                }
            }
            let t = *m * q;
            for (&v, &c) in l.vertices.iter().zip(&l.coefficients) {
                if free(v) {
                    hp[v as usize] += t * c;
                }
            }
        }
    }

    /// Whether no pair has friction this step.
    pub fn is_empty(&self) -> bool {
        self.lags.is_empty()
    }
}

impl SelfContact {
    /// Makes the Newton start `y` certified: clamped from the step's start (no threshold), it
    /// becomes the configuration later iterates are swept from. Returns the clamped vertices.
    pub fn newton_start(&mut self, model: &Model, y: &mut [Vec3]) -> usize {
        self.ensure_boxes(model, y);
        self.clamp_from_safe(model, y, 0.0).clamped
    }

    /// The barrier at `y` into `out`: the pairs within reach, their geometry and terms.
    pub fn newton_barrier(&mut self, model: &Model, y: &[Vec3], out: &mut ContactBarrier) {
        let clock = Instant::now();
        self.ensure_boxes(model, y);
        let near = self.pairs_within(y, |p| p.barrier.reach(), false);
        let (pairs, rest, gap) = (&self.pairs, &model.rest_positions, self.inner_gap);
        let exact = self.params.exact_hessian;
        // the buffer is kept across iterations: a fresh one of some hundred bytes per pair
        // within reach page-faulted in every Newton iteration of the three-layer drop
        let mut terms = std::mem::take(&mut self.barrier_terms);
        near.par_iter()
            .map(|&i| {
                let p = pairs[i as usize];
                let (g, curvature) = if exact {
                    let (g, c) = p.geometry_and_curvature(y);
                    (g, Some(c))
                } else {
                    (p.geometry(y), None)
                };
                if g.distance >= p.barrier.reach() {
                    return None;
                }
                let k = kappa(model, &p);
                let (energy, first, second) = newton_pair_terms(&p.barrier, g.distance, gap);
                let (energy, first, second) = (k * energy, k * first, k * second);
                let g = (g, curvature);
                Some(match Mollifier::at(&p, &p.gather(y), rest) {
                    None => (p, g, first, second, energy, None),
                    Some(m) => {
                        let mollified = MollifiedPair {
                            pair: 0, // set once the pair's place in `out` is known
                            gradient: m.gradient().map(|d| d * energy),
                            weight: 2.0 * energy * m.slope,
                            edges: m.edges,
                            cross: m.slope * first,
                            curvature: m.curvature * energy,
                        };
                        let v = m.value;
                        (p, g, v * first, v * second, v * energy, Some(mollified))
                    }
                })
            })
            .collect_into_vec(&mut terms);
        out.pairs.clear();
        out.geometry.clear();
        out.first.clear();
        out.second.clear();
        out.mollified.clear();
        out.curvatures.clear();
        out.energy = 0.0;
        for &(p, (g, curvature), first, second, energy, mollified) in terms.iter().flatten() {
            if let Some(mut mollified) = mollified {
                mollified.pair = out.pairs.len() as u32;
                out.mollified.push(mollified);
            }
            out.pairs.push(p);
            out.geometry.push(g);
            out.curvatures.extend(curvature);
            out.first.push(first);
            out.second.push(second);
            out.energy += energy;
        }
        self.barrier_terms = terms;
        self.active_pairs = out.pairs.len();
        self.timings.local += clock.elapsed().as_secs_f64();
    }

    /// The barrier energy `Σ κ Ψ` at the line-search trial `y`, or None when the segment from
    /// the current certified iterate to `y` is not clear: the additive CCD of the clamp finds a
    /// pair that would reach its floor on it (the trial is then shortened).
    pub fn newton_trial(&mut self, model: &Model, y: &[Vec3]) -> Option<Real> {
        let clock = Instant::now();
        self.trial_distances = None;
        self.ensure_boxes(model, y);
        // nothing within reach on the segment: nothing to sweep either (ξ/2 < reach)
        let near = self.pairs_within(y, |p| p.barrier.reach(), false);
        if near.is_empty() {
            self.timings.local += clock.elapsed().as_secs_f64();
            return Some(0.0);
        }
        let live = self.pairs_within(y, |p| 0.5 * p.barrier.thickness, false);
        let clear = live.is_empty() || {
            // the local step's buffer, unused under newton-pcg
            self.target.copy_from_slice(y);
            let out = clamp_to_time_of_impact(
                &self.pairs,
                live,
                &self.safe,
                &mut self.target,
                &model.kinematic,
                0.0,
            );
            out.clamped == 0 && out.certified
        };
        self.timings.ccd += clock.elapsed().as_secs_f64();
        if !clear {
            return None;
        }
        let clock = Instant::now();
        let (pairs, rest, gap) = (&self.pairs, &model.rest_positions, self.inner_gap);
        let terms: Vec<(Real, Real)> = near
            .par_iter()
            .map(|&i| {
                let p = &pairs[i as usize];
                let d = p.distance(y);
                let psi = kappa(model, p) * newton_pair_terms(&p.barrier, d, gap).0;
                (d, mollified_energy(p, y, rest, psi))
            })
            .collect();
        let energy = terms.iter().map(|t| t.1).sum();
        // the distances at y: clearances at `safe` once y is accepted (newton_accept)
        let distances = near.iter().zip(&terms).map(|(&i, t)| (i, t.0)).collect();
        self.trial_distances = Some(distances);
        self.timings.local += clock.elapsed().as_secs_f64();
        Some(energy)
    }

    /// An accepted trial `y` (cleared by [`SelfContact::newton_trial`]) becomes the certified
    /// configuration, and the distances the trial measured its pairs' clearances there.
    pub fn newton_accept(&mut self, y: &[Vec3]) {
        let measured = self.trial_distances.take();
        self.certify(y);
        if let Some(measured) = measured {
            self.record_clearances(&measured);
        }
    }

    /// Between steps, the inner barrier's stiffness adapts to the load (issue #14 item 2, as
    /// IPC's κ does): where a pair within reach ends the step `y` inside the continuation,
    /// closer than `(½ + gap) ξ`, the continuation moves halfway to the singularity for the
    /// steps that follow (its push there doubles), down to [`MIN_INNER_GAP`]. Returns whether
    /// it moved.
    pub fn adapt_inner_barrier(&mut self, y: &[Vec3]) -> bool {
        if self.inner_gap <= MIN_INNER_GAP {
            return false;
        }
        let gap = self.inner_gap;
        let edge = |p: &ContactPair| (INNER_SINGULAR + gap) * p.barrier.thickness;
        let near = self.pairs_within(y, edge, false);
        let pairs = &self.pairs;
        let inside = near.par_iter().any(|&i| {
            let p = &pairs[i as usize];
            p.distance(y) < edge(p)
        });
        if inside {
            self.inner_gap = (0.5 * gap).max(MIN_INNER_GAP);
        }
        inside
    }

    /// The barrier's energy at `y` as an energy [J]: `Σ κ_p Ψ(d_p) / h²` over the pairs within
    /// reach (`Ψ_N` where the barrier is `newton-pcg`'s potential, the local step's `Ψ`
    /// otherwise; `κ_p Ψ` is a term of the step's potential `G = ½ m ‖y − ỹ‖² + h² E + Σ κ Ψ`,
    /// so `/h²` puts it beside `E`). The candidates are the current list when `y` lies in its
    /// boxes (after any step), else those of a fresh query on a copy (before the first step),
    /// so the solver's state is never changed. Summed in pair order.
    pub fn barrier_energy(&self, model: &Model, y: &[Vec3], newton: bool) -> Real {
        if !self.pairs.is_empty() && self.boxes_hold(y) {
            return self.barrier_energy_over(model, y, newton);
        }
        let mut fresh = self.clone();
        fresh.certify(y);
        fresh.query(model, &[y]);
        fresh.barrier_energy_over(model, y, newton)
    }

    fn barrier_energy_over(&self, model: &Model, y: &[Vec3], newton: bool) -> Real {
        let gap = self.inner_gap;
        let energies: Vec<Real> = self
            .pairs
            .par_iter()
            .map(|p| {
                let d = p.geometry(y).distance;
                if d >= p.barrier.reach() {
                    return 0.0;
                }
                if newton {
                    let psi = kappa(model, p) * newton_pair_terms(&p.barrier, d, gap).0;
                    mollified_energy(p, y, &model.rest_positions, psi)
                } else {
                    kappa(model, p) * p.barrier.pair_energy(d)
                }
            })
            .collect();
        energies.iter().sum::<Real>() / (self.time_step * self.time_step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::barrier::test_barrier as barrier;
    use crate::contact::ContactParams;
    use crate::model::{MembraneParams, ModelBuilder};
    use crate::solver::obstacle_barrier::STATIC_SPEED;

    #[test]
    fn newton_pair_terms_are_consistent_convex_and_singular_at_half_the_thickness() {
        let b = barrier();
        let xi = b.thickness;
        let mut last = Real::INFINITY;
        for k in 0..400 {
            let d = 0.52 * xi + (k as Real) * 0.0125 * xi; // 0.52ξ … past the reach
            let (e, d1, d2) = newton_pair_terms(&b, d, INNER_GAP);
            let h = 1e-10;
            let (ep, d1p, _) = newton_pair_terms(&b, d + h, INNER_GAP);
            let (em, d1m, _) = newton_pair_terms(&b, d - h, INNER_GAP);
            let scale = d1.abs().max(b.max_derivative() * 1e-3);
            assert!(
                ((ep - em) / (2.0 * h) - d1).abs() < 1e-4 * scale,
                "Ψ′ at {d}"
            );
            let fd2 = (d1p - d1m) / (2.0 * h);
            assert!(
                (fd2 - d2).abs() < 1e-4 * d2.abs().max(1.0),
                "Ψ″ at {d}: {fd2} vs {d2}"
            );
            assert!(d2 >= 0.0 && d1 <= 0.0 && e >= 0.0 && e <= last, "at {d}");
            last = e;
            if d >= b.reach() {
                assert_eq!((e, d1, d2), (0.0, 0.0, 0.0));
            }
        }
        // the inner barrier: far stronger than Ψ's bounded push near ξ/2, finite below it
        let near = newton_pair_terms(&b, 0.56 * xi, INNER_GAP).1;
        assert!(near < -5.0 * b.max_derivative(), "{near}");
        assert!(newton_pair_terms(&b, 0.3 * xi, INNER_GAP).0.is_finite());
    }

    /// `(sin f₀a, cos f₁a, sin f₂a)` at `a = k + offset` for vertex k: a deterministic direction.
    fn wave(n: usize, offset: usize, f: [Real; 3]) -> Vec<Vec3> {
        (0..n)
            .map(|k| {
                let a = (k + offset) as Real;
                Vec3::new((f[0] * a).sin(), (f[1] * a).cos(), (f[2] * a).sin())
            })
            .collect()
    }

    /// `vᵀ H v` for the product `add(v, hv)` (`hv += H v`).
    fn quadratic(mut add: impl FnMut(&[Vec3], &mut [Vec3]), v: &[Vec3]) -> Real {
        let mut hv = vec![Vec3::ZERO; v.len()];
        add(v, &mut hv);
        hv.iter().zip(v).map(|(a, b)| a.dot(*b)).sum()
    }

    /// Two 5 × 5 sheets 5 cm apart at rest; the upper one is then laid, wrinkled, within the
    /// barrier's reach of the lower one (positions `y`), where the step starts.
    fn sheets() -> (Model, SelfContact, Vec<Vec3>) {
        sheets_shifted(0.0)
    }

    /// [`sheets`] with the upper sheet's vertices also moved in its plane by up to `shift`
    /// (no vertex over a vertex or an edge of the other sheet: no pair on the boundary between
    /// two regions of its distance, where the distance's Hessian jumps).
    fn sheets_shifted(shift: Real) -> (Model, SelfContact, Vec<Vec3>) {
        let mut builder = ModelBuilder::default();
        let sheet = crate::mesh::generators::rectangle_grid(0.1, 0.1, 5, 5);
        let params = MembraneParams::default();
        builder.add_membrane(&sheet, &params).unwrap();
        builder
            .add_membrane(&sheet.translated(Vec3::new(0.0, 0.05, 0.0)), &params)
            .unwrap();
        let model = builder.build().unwrap();
        let xi = model.membranes[0].thickness;
        let n = model.vertex_count() / 2;
        let mut y = model.rest_positions.clone();
        for (k, p) in y[n..].iter_mut().enumerate() {
            let k = k as Real;
            p.y = xi * (1.3 + 0.4 * (k * 0.7).sin());
            p.x += shift * (k * 1.3).sin();
            p.z += shift * (k * 2.1).cos();
        }
        // the Gauss–Newton product (`the_exact_contact_product_is_the_derivative_of_the_forces`
        // turns the exact one on)
        let params = ContactParams {
            exact_hessian: false,
            ..ContactParams::default()
        };
        let mut contact = SelfContact::new(&model, &params, 1e-3, false).unwrap();
        contact.begin_step(&model, &y, &y);
        (model, contact, y)
    }

    #[test]
    fn contact_forces_match_finite_differences_of_the_barrier_energy_and_the_product_is_psd() {
        let (model, mut contact, y) = sheets();
        let n = y.len() / 2;
        let mut terms = ContactBarrier::default();
        contact.newton_barrier(&model, &y, &mut terms);
        assert!(terms.len() > 10, "{} pairs within reach", terms.len());
        // identical sheets: edges over parallel edges, mollified (their gradient checked too)
        assert!(!terms.mollified.is_empty());
        let mut force = vec![Vec3::ZERO; y.len()];
        terms.add_forces(&model, &mut force);
        let mut energy_at = |x: &[Vec3]| {
            let mut t = ContactBarrier::default();
            contact.newton_barrier(&model, x, &mut t);
            t.energy
        };
        let h = 1e-9;
        let largest = force.iter().map(|f| f.length()).fold(0.0, Real::max);
        assert!(largest > 0.0);
        for v in [n + 7, n + 12, 7, 18] {
            for axis in 0..3 {
                let mut x = y.clone();
                x[v][axis] += h;
                let ep = energy_at(&x);
                x[v][axis] -= 2.0 * h;
                let em = energy_at(&x);
                let fd = -(ep - em) / (2.0 * h);
                let exact = force[v][axis];
                assert!(
                    (fd - exact).abs() <= 1e-4 * largest,
                    "vertex {v} axis {axis}: {fd} vs {exact}"
                );
            }
        }
        // the product is the Gauss–Newton Hessian: positive along the sheets' approach and
        // non-negative along any direction
        let mut approach = vec![Vec3::ZERO; y.len()];
        for s in &mut approach[n..] {
            *s = Vec3::new(0.0, -1.0, 0.0);
        }
        let mut product = |v: &[Vec3], hv: &mut [Vec3]| terms.add_product(&model, v, hv);
        assert!(quadratic(&mut product, &approach) > 0.0);
        for seed in 0..5 {
            let random = wave(y.len(), 31 * seed, [1.3, 2.1, 0.7]);
            assert!(quadratic(&mut product, &random) >= 0.0);
        }
        // the preconditioner's blocks are the product's diagonal blocks (mollified pairs'
        // J_uᵀ J_u term included)
        let mut blocks = vec![Sym3::ZERO; y.len()];
        terms.add_blocks(&model, &mut blocks);
        let mut checked = 0;
        for v in (0..y.len()).filter(|&v| blocks[v] != Sym3::ZERO) {
            for e in Vec3::AXES {
                let mut unit = vec![Vec3::ZERO; y.len()];
                unit[v] = e;
                let mut hv = vec![Vec3::ZERO; y.len()];
                terms.add_product(&model, &unit, &mut hv);
                let expected = blocks[v] * e;
                let scale = expected.length().max(hv[v].length()).max(1e-300);
                assert!((hv[v] - expected).length() <= 1e-12 * scale, "vertex {v}");
            }
            checked += 1;
        }
        assert!(checked > 10);
    }

    /// `solver.contact.exact_hessian`: the product is the derivative of the contact forces
    /// along the direction (central differences of the whole barrier, pairs entering and
    /// leaving the reach included), where the Gauss–Newton product misses the distance's
    /// curvature and the mollifier's other terms. On sheets shifted in their plane: where a
    /// vertex lies exactly over a vertex or an edge, the distance's Hessian jumps between
    /// regions and no product is its derivative.
    #[test]
    fn the_exact_contact_product_is_the_derivative_of_the_forces() {
        let (model, _, y) = sheets_shifted(2e-3);
        let params = ContactParams {
            exact_hessian: true,
            ..ContactParams::default()
        };
        let mut contact = SelfContact::new(&model, &params, 1e-3, false).unwrap();
        contact.begin_step(&model, &y, &y);
        let mut terms = ContactBarrier::default();
        contact.newton_barrier(&model, &y, &mut terms);
        assert!(terms.has_exact() && terms.len() > 10);
        let mut forces_at = |x: &[Vec3]| {
            let mut t = ContactBarrier::default();
            contact.newton_barrier(&model, x, &mut t);
            let mut f = vec![Vec3::ZERO; x.len()];
            t.add_forces(&model, &mut f);
            f
        };
        for seed in 0..3 {
            let v = wave(y.len(), 17 * seed, [0.9, 1.7, 2.3]);
            let step = 1e-9;
            let shifted =
                |t: Real| -> Vec<Vec3> { y.iter().zip(&v).map(|(y, v)| *y + *v * t).collect() };
            let (fp, fm) = (forces_at(&shifted(step)), forces_at(&shifted(-step)));
            // H v = −dF/dt
            let expected: Vec<Vec3> = fp
                .iter()
                .zip(&fm)
                .map(|(p, m)| -(*p - *m) * (0.5 / step))
                .collect();
            let scale = expected.iter().map(|e| e.length()).fold(0.0, Real::max);
            assert!(scale > 0.0);
            let mut error = |exact: bool| {
                terms.exact_product = exact;
                let mut hv = vec![Vec3::ZERO; y.len()];
                terms.add_product(&model, &v, &mut hv);
                hv.iter()
                    .zip(&expected)
                    .map(|(a, b)| (*a - *b).length())
                    .fold(0.0, Real::max)
                    / scale
            };
            let (exact, gauss_newton) = (error(true), error(false));
            // the exact product 2e-4–5e-4 off here (the difference's own error), the
            // Gauss–Newton one 18–31 %
            assert!(exact <= 3e-3, "seed {seed}: exact product off by {exact}");
            assert!(
                gauss_newton > 100.0 * exact,
                "seed {seed}: Gauss–Newton {gauss_newton} vs exact {exact}"
            );
        }
    }

    /// `(m, m′ ∂s/∂x)`, or None where the mollifier is 1.
    fn mollifier(p: &ContactPair, x: &[Vec3; 4], rest: &[Vec3]) -> Option<(Real, [Vec3; 4])> {
        Mollifier::at(p, x, rest).map(|m| (m.value, m.gradient()))
    }

    /// IPC's mollifier: 0 for parallel edges, 1 (and absent) from the threshold on, C¹ there,
    /// and its gradient that of `m(s(x))` by finite differences; vertex–triangle pairs have none.
    #[test]
    fn the_mollifier_fades_parallel_edges_smoothly() {
        let rest = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.01, 0.0, 0.0),
            Vec3::new(0.0, 0.002, 0.0),
            Vec3::new(0.01, 0.002, 0.0),
        ];
        let pair = ContactPair {
            kind: PairKind::EdgeEdge,
            vertices: [0, 1, 2, 3],
            barrier: barrier(),
            friction: 0.0,
            weight: 1.0,
        };
        // edge b turned by θ about y in its plane: s = ‖e_a × e_b‖² = (1e-4 sin θ)²
        let at = |theta: Real| {
            let mut x = [rest[0], rest[1], rest[2], rest[3]];
            x[3] = x[2] + Vec3::new(theta.cos(), 0.0, theta.sin()) * 0.01;
            x
        };
        let (m0, g0) = mollifier(&pair, &at(0.0), &rest).unwrap();
        assert_eq!(m0, 0.0);
        assert!(g0.iter().all(|g| g.length() == 0.0));
        // the threshold: sin² θ = 1e-3
        let edge = 1e-3_f64.sqrt().asin();
        assert!(mollifier(&pair, &at(edge * 1.0001), &rest).is_none());
        let (below, _) = mollifier(&pair, &at(edge * 0.9999), &rest).unwrap();
        assert!((below - 1.0).abs() < 1e-7, "{below}");
        let m = |x: &[Vec3; 4]| mollifier(&pair, x, &rest).map_or(1.0, |(m, _)| m);
        for theta in [0.3 * edge, 0.7 * edge, 0.99 * edge] {
            let x = at(theta);
            let (value, gradient) = mollifier(&pair, &x, &rest).unwrap();
            assert!(value > 0.0 && value < 1.0);
            let largest = gradient.iter().map(|g| g.length()).fold(0.0, Real::max);
            for v in 0..4 {
                for axis in 0..3 {
                    let step = 1e-9;
                    let (mut p, mut q) = (x, x);
                    p[v][axis] += step;
                    q[v][axis] -= step;
                    let fd = (m(&p) - m(&q)) / (2.0 * step);
                    assert!(
                        (fd - gradient[v][axis]).abs() <= 1e-5 * largest,
                        "θ {theta}, vertex {v} axis {axis}: {fd} vs {}",
                        gradient[v][axis]
                    );
                }
            }
        }
        let triangle = ContactPair {
            kind: PairKind::VertexTriangle,
            ..pair
        };
        assert!(mollifier(&triangle, &at(0.0), &rest).is_none());
    }

    #[test]
    fn a_trial_through_the_other_sheet_is_refused_and_a_clear_one_priced() {
        let (model, mut contact, y) = sheets();
        let n = y.len() / 2;
        let mut through = y.clone();
        for p in &mut through[n..] {
            p.y -= 0.01; // 1 cm down: through the lower sheet
        }
        assert_eq!(contact.newton_trial(&model, &through), None);
        let mut away = y.clone();
        for p in &mut away[n..] {
            p.y += 0.001;
        }
        let mut terms = ContactBarrier::default();
        contact.newton_barrier(&model, &y, &mut terms);
        let energy = contact.newton_trial(&model, &away).expect("a clear trial");
        assert!(energy < terms.energy, "{energy} vs {}", terms.energy);
    }

    #[test]
    fn membrane_friction_is_the_gradient_of_its_potential_psd_and_bounded_by_mu_lambda() {
        let (model, mut contact, start) = sheets();
        let n = start.len() / 2;
        let mut at_start = ContactBarrier::default();
        contact.newton_barrier(&model, &start, &mut at_start);
        let mut friction = PairFriction::default();
        friction.lag(&model, &at_start);
        assert!(!friction.is_empty());
        let h = 1e-3;
        // the upper sheet slid along x: inside the static spring and beyond it
        for slide in [0.3 * STATIC_SPEED * h, 5.0 * STATIC_SPEED * h] {
            let mut y = start.clone();
            for p in &mut y[n..] {
                p.x += slide;
            }
            friction.evaluate(&y, &start, h);
            let mut force = vec![Vec3::ZERO; y.len()];
            friction.add_forces(&model, &mut force);
            let largest = force.iter().map(|f| f.length()).fold(0.0, Real::max);
            assert!(largest > 0.0);
            // it resists the slide
            let along: Real = force[n..].iter().map(|f| f.x).sum();
            assert!(along < 0.0, "{along}");
            let step = 1e-4 * slide;
            for v in [n + 7, n + 12, 7] {
                for axis in 0..3 {
                    let mut x = y.clone();
                    x[v][axis] += step;
                    let ep = friction.energy(&x, &start, h);
                    x[v][axis] -= 2.0 * step;
                    let em = friction.energy(&x, &start, h);
                    let fd = -(ep - em) / (2.0 * step);
                    assert!(
                        (fd - force[v][axis]).abs() <= 1e-5 * largest,
                        "slide {slide}, vertex {v} axis {axis}: {fd} vs {}",
                        force[v][axis]
                    );
                }
            }
            // each pair pushes its vertices with at most μλ (|c| ≤ 1 per side)
            for (l, push) in friction.lags.iter().zip(&friction.push) {
                assert!(push.length() <= l.limit * (1.0 + 1e-12));
            }
            for seed in 0..4 {
                let v = wave(y.len(), 17 * seed, [0.9, 1.7, 2.3]);
                let product = |v: &[Vec3], hv: &mut [Vec3]| friction.add_product(&model, v, hv);
                assert!(quadratic(product, &v) >= 0.0);
            }
        }
    }

    /// Issue #14 item 2: the inner barrier stiffens between steps where a pair ends inside its
    /// continuation, halving the continuation's gap until the pair is beyond it, never below
    /// the floor, and not for a pair that stays clear of it.
    #[test]
    fn the_inner_barrier_stiffens_where_a_pair_ends_inside_its_continuation() {
        let (model, mut contact, mut y) = sheets();
        let (n, xi) = (y.len() / 2, model.membranes[0].thickness);
        let flat = |y: &mut [Vec3], height: Real| y[n..].iter_mut().for_each(|p| p.y = height);
        flat(&mut y, 0.6 * xi);
        contact.begin_step(&model, &y, &y);
        assert!(!contact.adapt_inner_barrier(&y), "a pair at 0.6 ξ");
        assert_eq!(contact.inner_gap, INNER_GAP);
        // at 0.503 ξ: inside (½ + 0.01) ξ and (½ + 0.005) ξ, beyond (½ + 0.0025) ξ
        flat(&mut y, 0.503 * xi);
        contact.begin_step(&model, &y, &y);
        assert!(contact.adapt_inner_barrier(&y));
        assert!(contact.adapt_inner_barrier(&y));
        assert!(!contact.adapt_inner_barrier(&y));
        assert_eq!(contact.inner_gap, INNER_GAP / 4.0);
        // the stiffer barrier pushes harder there, and its terms stay consistent
        let b = contact.pairs[0].barrier;
        let push = |gap| -newton_pair_terms(&b, 0.503 * xi, gap).1;
        assert!(push(INNER_GAP / 4.0) > 1.5 * push(INNER_GAP));
        // a pair at the singularity: the gap halves down to its floor and stops there
        flat(&mut y, 0.5 * xi);
        contact.begin_step(&model, &y, &y);
        let mut halvings = 0;
        while contact.adapt_inner_barrier(&y) {
            halvings += 1;
            assert!(halvings <= 5, "the floor holds");
        }
        assert_eq!(contact.inner_gap, MIN_INNER_GAP);
        // the gap is carried by the persistent state
        assert_eq!(contact.persistent_state().inner_gap, MIN_INNER_GAP);
    }
}
