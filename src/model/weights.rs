//! Bond weights `ω_ij` (the influence function of Eq. 13–14) chosen so that the discrete
//! membrane passes the patch test on irregular meshes.
//!
//! With `E = Σ_i V_i Ψ(F_i)` and `F_i = (Σ_j ω_ij (y_j − y_i) ξ_ijᵀ + …) K_i⁻¹`, an affine state
//! (`F_i = F`, stress `P` everywhere) leaves the interior force
//! `f_j = P Σ_k ω_jk (V_j K_j⁻¹ + V_k K_k⁻¹) ξ_jk` for symmetric weights. With `ω = 1` its
//! first-moment part `Σ_k ξ_jk` is of the order of a whole bond wherever the 1-ring is not
//! point-symmetric (any irregular mesh): the membrane comes out far too soft (a 48 % strain
//! error on a jittered strip). We take the symmetric weights closest to 1 whose first moment
//! vanishes in the tangent plane of every interior vertex,
//!
//! ```text
//! min Σ_e (ω_e − 1)²   s.t.   P_j Σ_k ω_jk m_jk = 0   for every interior vertex j,  m = ξ,
//! ```
//!
//! whose solution is `ω_jk = 1 − (λ_j − λ_k)·m_jk` with the multipliers `λ` (tangent vectors,
//! zero on the boundary) solving the Laplacian-like system `P_j Σ_k m_jk m_jkᵀ (λ_j − λ_k) =
//! P_j Σ_k m_jk`, solved by block-Jacobi preconditioned conjugate gradients. On a
//! point-symmetric grid the right-hand side is zero and every weight stays 1. This brings the
//! jittered strip within 5 % of the analytic stretch; the remaining variation of `V_j K_j⁻¹`
//! between neighbours still leaves an oscillating interior force at affine states (the full
//! condition with `m_jk = (V_j K_j⁻¹ + V_k K_k⁻¹) ξ_jk` does not converge when alternated with
//! `K(ω)`; see the ignored patch test in tests/analytic_uniaxial.rs).

use crate::math::{outer, Mat3, Real, Vec3};
use rayon::prelude::*;

/// Smallest weight kept (a weight clamped here leaves a small first moment).
pub const MIN_BOND_WEIGHT: Real = 0.05;

/// A vertex's first moment below this fraction of its bonds' summed length is rounding.
const NOISE_MOMENT: Real = 1e-10;

/// CG stops when `|r|²` has not fallen by [`STALL_FACTOR`] over this many iterations.
const STALL_WINDOW: usize = 50;
const STALL_FACTOR: Real = 0.98;

/// The CSR bond structure the weights are computed on.
pub struct BondGraph<'a> {
    /// Rest positions.
    pub positions: &'a [Vec3],
    /// CSR offsets.
    pub offsets: &'a [u32],
    /// Neighbour of each bond.
    pub neighbor: &'a [u32],
    /// Rest normal per vertex (defines the tangent plane).
    pub normals: &'a [Vec3],
    /// Whether the vertex's 1-ring is closed (its first moment is constrained).
    pub interior: &'a [bool],
    /// Per bond `j → k` the vector `m_jk` whose weighted sum must vanish at `j`; antisymmetric
    /// (`m_kj = −m_jk`). The interior force of an affine state is `−P Σ_k ω_jk m_jk` for
    /// `m_jk = (V_j K_j⁻¹ + V_k K_k⁻¹) ξ_jk`.
    pub moments: &'a [Vec3],
}

impl BondGraph<'_> {
    fn bonds(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i] as usize..self.offsets[i + 1] as usize
    }

    fn bond(&self, b: usize) -> (usize, Vec3) {
        (self.neighbor[b] as usize, self.moments[b])
    }

    fn tangent(&self, i: usize, v: Vec3) -> Vec3 {
        let n = self.normals[i];
        v - n * n.dot(v)
    }

    /// `(A λ)_j = P_j Σ_k ξ_jk ξ_jkᵀ (λ_j − λ_k)` on interior vertices, 0 elsewhere.
    fn apply(&self, lambda: &[Vec3], out: &mut [Vec3]) {
        out.par_iter_mut().enumerate().for_each(|(j, o)| {
            *o = Vec3::ZERO;
            if !self.interior[j] {
                return;
            }
            let mut sum = Vec3::ZERO;
            for b in self.bonds(j) {
                let (k, xi) = self.bond(b);
                sum += xi * xi.dot(lambda[j] - lambda[k]);
            }
            *o = self.tangent(j, sum);
        });
    }
}

fn dot(a: &[Vec3], b: &[Vec3]) -> Real {
    // sequential: the result must not depend on the thread count
    a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum()
}

/// Symmetric bond weights with zero tangential first moment at interior vertices (module docs).
/// Returned per CSR bond (`ω_ij` at bond `i → j` equals `ω_ji` at `j → i`).
pub fn first_moment_weights(graph: &BondGraph) -> Vec<Real> {
    let n = graph.positions.len();
    // a first moment at the rounding level of its bonds is a symmetric 1-ring (a regular
    // grid, a tube): it stays zero, so that rounding noise is never "solved" for
    let rhs: Vec<Vec3> = (0..n)
        .map(|j| {
            if !graph.interior[j] {
                return Vec3::ZERO;
            }
            let (sum, size) = graph
                .bonds(j)
                .map(|b| graph.bond(b).1)
                .fold((Vec3::ZERO, 0.0), |(s, l), m| (s + m, l + m.length()));
            let moment = graph.tangent(j, sum);
            if moment.length() <= NOISE_MOMENT * size {
                Vec3::ZERO
            } else {
                moment
            }
        })
        .collect();
    let mut lambda = vec![Vec3::ZERO; n];
    if rhs.iter().any(|m| *m != Vec3::ZERO) {
        solve(graph, &rhs, &mut lambda);
    }
    let mut weights = Vec::with_capacity(graph.neighbor.len());
    for i in 0..n {
        for b in graph.bonds(i) {
            let (j, m) = graph.bond(b);
            let w = 1.0 - (lambda[i] - lambda[j]).dot(m);
            weights.push(if w.is_finite() {
                w.max(MIN_BOND_WEIGHT)
            } else {
                1.0
            });
        }
    }
    weights
}

/// Block-Jacobi preconditioned CG for `A λ = rhs` in the tangent planes.
fn solve(graph: &BondGraph, rhs: &[Vec3], lambda: &mut [Vec3]) {
    let n = rhs.len();
    // preconditioner: inverse of the diagonal block P Σ ξξᵀ P, regularised along the normal
    let precond: Vec<Mat3> = (0..n)
        .map(|j| {
            if !graph.interior[j] {
                return Mat3::ZERO;
            }
            let mut k = Mat3::ZERO;
            for b in graph.bonds(j) {
                let xi = graph.tangent(j, graph.bond(b).1);
                k += outer(xi, xi);
            }
            let nrm = graph.normals[j];
            let trace = k.x_axis.x + k.y_axis.y + k.z_axis.z;
            (k + outer(nrm, nrm) * trace.max(1e-300)).inverse()
        })
        .collect();
    let precondition = |r: &[Vec3], z: &mut [Vec3]| {
        z.par_iter_mut()
            .enumerate()
            .for_each(|(j, zj)| *zj = graph.tangent(j, precond[j] * r[j]));
    };
    let mut r = rhs.to_vec();
    let mut z = vec![Vec3::ZERO; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut ap = vec![Vec3::ZERO; n];
    let mut rz = dot(&r, &z);
    let target = 1e-24 * dot(rhs, rhs);
    // the projected system need not be consistent (the tangent planes of a curved surface):
    // its residual then stalls, and rounding makes CG diverge beyond that point; it stops
    // there with the best iterate of its checkpoints
    let mut best = (dot(&r, &r), lambda.to_vec());
    for it in 1..=20 * n.max(50) {
        graph.apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if pap <= 0.0 {
            break;
        }
        let alpha = rz / pap;
        lambda
            .par_iter_mut()
            .zip(&p)
            .for_each(|(l, pi)| *l += *pi * alpha);
        r.par_iter_mut()
            .zip(&ap)
            .for_each(|(ri, api)| *ri -= *api * alpha);
        let rr = dot(&r, &r);
        if rr <= target {
            break;
        }
        if it % STALL_WINDOW == 0 {
            let improved = rr < STALL_FACTOR * best.0;
            if rr < best.0 {
                best.0 = rr;
                best.1.copy_from_slice(lambda);
            }
            if !improved {
                lambda.copy_from_slice(&best.1);
                break;
            }
        }
        precondition(&r, &mut z);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        p.par_iter_mut()
            .zip(&z)
            .for_each(|(pi, zi)| *pi = *zi + *pi * beta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generators;
    use crate::model::{MembraneParams, Model, ModelBuilder};
    use std::time::Instant;

    fn model(mesh: &crate::mesh::TriMesh) -> Model {
        let mut b = ModelBuilder::default();
        b.add_membrane(mesh, &MembraneParams::default()).unwrap();
        b.build().unwrap()
    }

    #[test]
    fn a_symmetric_fine_tube_keeps_unit_weights_and_builds_quickly() {
        // 20K vertices: the summed rounding of its (zero) first moments once passed the old
        // global threshold, and CG then "solved" noise for 20 n iterations (about 15 s)
        let clock = Instant::now();
        let m = model(&generators::tube(0.25, 1.0, 224, 90));
        assert!(m.bond_weight.iter().all(|&w| w == 1.0));
        assert!(clock.elapsed().as_secs_f64() < 20.0);
    }

    #[test]
    fn an_irregular_sheet_gets_weights_with_a_vanishing_tangential_first_moment() {
        let m = model(&generators::jittered_grid(1.0, 0.5, 41, 21, 0.1, 5));
        let (mut worst, mut before): (Real, Real) = (0.0, 0.0);
        let mut checked = 0;
        let lo = m
            .rest_positions
            .iter()
            .fold(Vec3::INFINITY, |a, &p| a.min(p));
        let hi = m
            .rest_positions
            .iter()
            .fold(Vec3::NEG_INFINITY, |a, &p| a.max(p));
        for i in 0..m.vertex_count() {
            let bonds = m.bonds(i);
            let rest =
                |b: usize| m.rest_positions[m.bond_neighbor[b] as usize] - m.rest_positions[i];
            // interior vertices of the flat sheet: none of the border's (spacing 0.025)
            let p = m.rest_positions[i];
            let border = (p - lo).min(hi - p);
            // (a weight clamped at MIN_BOND_WEIGHT leaves a moment)
            if border.x.min(border.z) < 0.01
                || bonds.clone().any(|b| m.bond_weight[b] <= MIN_BOND_WEIGHT)
            {
                continue;
            }
            checked += 1;
            let size: Real = bonds.clone().map(|b| rest(b).length()).sum();
            let weighted: Vec3 = bonds.clone().map(|b| rest(b) * m.bond_weight[b]).sum();
            let plain: Vec3 = bonds.map(rest).sum();
            worst = worst.max(weighted.length() / size);
            before = before.max(plain.length() / size);
        }
        assert!(before > 0.05, "the jittered sheet is irregular: {before}");
        assert!(checked > 500, "{checked} vertices checked");
        assert!(
            worst < 1e-6,
            "first moment left: {worst:.3e} of {before:.3e}"
        );
    }
}
