//! Bond weights `ω_ij` (the influence function of Eq. 13–14) chosen so that the discrete
//! membrane passes the patch test on irregular meshes (issue #14 item 5).
//!
//! With `E = Σ_i V_i Ψ(F_i)` and `F_i = (Σ_j ω_ij (y_j − y_i) ξ_ijᵀ + …) K_i(ω)⁻¹`, an affine
//! state (`F_i = F`, the stress `P` the same at every vertex) leaves the interior force
//! `f_k = −P g_k` with
//!
//! ```text
//! g_k(ω) = P_k Σ_{b: k→i} (ω_ik C_i + ω_ki C_k) ξ_ki,    C_i = V_i K_i(ω)⁻¹
//! ```
//!
//! (`P_k` the projection onto k's tangent plane). With `ω = 1` it is of the order of a bond
//! force wherever the 1-ring is not point-symmetric (any irregular mesh): its first-moment part
//! made a jittered strip 48 % too soft, and zeroing only that part (the earlier weights) still
//! left 0.77–1.44 bond forces, not falling under refinement. The weights are directed
//! (`ω_ij` need not equal `ω_ji`; the gathers read the reverse bond's, `Model::bond_weight_back`)
//! and moved from 1 until `g_k = 0` at every interior vertex: Gauss–Newton on the constraints in
//! `θ = ln ω` (so every weight stays positive, steps damped to `|δθ| ≤ 1`), each step the
//! minimum-norm correction `δθ = −Jᵀ (J Jᵀ)⁻¹ g` with the exact Jacobian (through `K⁻¹` too:
//! alternating a linear solve with `K(ω)` does not converge). `J` is explicit, one sparse
//! column per bond; `J Jᵀ` is factorised by a sparse Cholesky (faer: CG needed thousands of
//! iterations, since `Σ_k g_k = 0` for any weights, which makes `J Jᵀ` Laplacian-like;
//! `solver::cholesky`'s factor in double precision, with its fill-reducing ordering). It
//! converges quadratically to rounding (`|g_k|` below 1e-13 of its terms) in 6–9 steps on our
//! jittered grids. A mesh that is regular to [`REGULAR`] keeps unit weights. The paper's Jacobi
//! block carries the weights through (`A_ij = h² (ω_ij B_i + ω_ji B_j)`, `solver::kernels`):
//! with unit blocks the largest eigenvalue of `D⁻¹∂²E` on a 0.49-jittered grid was 3.2 > 2.

use super::build::shape_tensor;
use crate::math::{outer, Mat3, Real, Sym3, Vec3};
use crate::solver::assembly::{split_by, BlockCsr};
use crate::solver::cholesky::SparseCholesky;
use rayon::prelude::*;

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
    /// Whether the vertex's 1-ring is closed (its `g_k` is constrained).
    pub interior: &'a [bool],
    /// Rest bond `ξ_ij = x_j − x_i` per bond.
    pub rest: &'a [Vec3],
}

impl BondGraph<'_> {
    fn bonds(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i] as usize..self.offsets[i + 1] as usize
    }

    fn bond(&self, b: usize) -> (usize, Vec3) {
        (self.neighbor[b] as usize, self.rest[b])
    }

    fn tangent(&self, i: usize, v: Vec3) -> Vec3 {
        let n = self.normals[i];
        v - n * n.dot(v)
    }
}

/// Relative size of `g_k` (to the sum of its terms' lengths) that counts as satisfied.
const TOLERANCE: Real = 1e-13;
/// A mesh whose worst `|g_k|` at unit weights is below this fraction of its terms keeps them
/// (a 224 × 90 tube: 3.4e-6, from its curvature and end rows, far below a visible force). The
/// rows next to a flat grid's boundary start at ~1e-2 and are corrected (weights 0.92–1.07 on
/// the hanging cloth's grid), a jittered grid (0.3) starts at 0.5 (weights 0.09–9.1).
const REGULAR: Real = 1e-4;
/// Gauss–Newton steps at most.
const MAX_STEPS: usize = 40;

/// `V_i K_i⁻¹` and `K_i⁻¹` (Eq. 13, [`super::build::shape_tensor`]) at the weights `w`.
fn tensors(graph: &BondGraph, volumes: &[Real], w: &[Real]) -> (Vec<Mat3>, Vec<Mat3>) {
    let kinv: Vec<Mat3> = (0..graph.positions.len())
        .into_par_iter()
        .map(|i| shape_tensor(graph.rest, w, graph.bonds(i), graph.normals[i]).0)
        .collect();
    let c = kinv.iter().zip(volumes).map(|(k, &v)| *k * v).collect();
    (c, kinv)
}

/// `g_k` and the size of its terms, per vertex (zero off the interior).
fn residual(graph: &BondGraph, c: &[Mat3], w: &[Real], reverse: &[u32]) -> Vec<(Vec3, Real)> {
    (0..graph.positions.len())
        .into_par_iter()
        .map(|k| {
            if !graph.interior[k] {
                return (Vec3::ZERO, 0.0);
            }
            let (mut g, mut size) = (Vec3::ZERO, 0.0);
            for b in graph.bonds(k) {
                let (i, xi) = graph.bond(b);
                let term = (c[i] * w[reverse[b] as usize] + c[k] * w[b]) * xi;
                g += term;
                size += term.length();
            }
            (graph.tangent(k, g), size)
        })
        .collect()
}

/// Column `∂g/∂ω_d` of the bond `d: v → m`, entries merged per vertex: directly at v
/// (`C_v ξ_d`) and m (`−C_v ξ_d`, its term `ω_vm C_v ξ_mv`), and through `K_v`:
/// `δC_v = −C_v Q K_v⁻¹` (`Q = ξξᵀ + ½|ξ|² n_v n_vᵀ`) in `g_v` (`C_v s_v`, s the first moment)
/// and in `g_m'` of every neighbour m' (`−ω_vm' C_v ξ_vm'`).
fn column(
    graph: &BondGraph,
    (c, kinv, first): (&[Mat3], &[Mat3], &[Vec3]),
    w: &[Real],
    v: usize,
    d: usize,
) -> Vec<(u32, Vec3)> {
    let (m, xi) = graph.bond(d);
    let mut entries: Vec<(u32, Vec3)> = Vec::with_capacity(12);
    let nrm = graph.normals[v];
    let q = outer(xi, xi) + outer(nrm, nrm) * (0.5 * xi.length_squared());
    let dc = -(c[v] * q * kinv[v]);
    entries.push((v as u32, c[v] * xi + dc * first[v]));
    entries.push((m as u32, -(c[v] * xi)));
    for b in graph.bonds(v) {
        let (m2, xi2) = graph.bond(b);
        entries.push((m2 as u32, -(dc * xi2) * w[b]));
    }
    entries.retain(|(k, _)| graph.interior[*k as usize]);
    for e in &mut entries {
        e.1 = graph.tangent(e.0 as usize, e.1);
    }
    entries.sort_by_key(|e| e.0);
    let mut merged: Vec<(u32, Vec3)> = Vec::with_capacity(entries.len());
    for (k, d) in entries {
        match merged.last_mut() {
            Some(last) if last.0 == k => last.1 += d,
            _ => merged.push((k, d)),
        }
    }
    merged
}

/// The explicit Jacobian, column per edge.
struct Jacobian {
    columns: Vec<Vec<(u32, Vec3)>>,
}

impl Jacobian {
    /// `t_e = (Jᵀ μ)_e`.
    fn transpose_times(&self, mu: &[Vec3]) -> Vec<Real> {
        self.columns
            .par_iter()
            .map(|col| col.iter().map(|(v, d)| d.dot(mu[*v as usize])).sum())
            .collect()
    }
}

/// `J Jᵀ` as 3×3 blocks on its pattern, which the weights do not change (`J`'s columns keep
/// their entries), with its factor: the pattern, the ordering and the symbolic analysis are
/// made once, each Gauss–Newton step fills the blocks and factorizes.
struct NormalSystem {
    /// `J Jᵀ` (only the blocks on and below the diagonal are filled: what the factor reads).
    matrix: BlockCsr,
    /// Row k's terms `(column d, k's entry in column d)`: `by_row[by_row_offsets[k]..]`.
    by_row_offsets: Vec<usize>,
    by_row: Vec<(u32, u32)>,
    /// The factor in double precision (the solve is exact, not a preconditioner).
    factor: SparseCholesky<f64>,
}

impl NormalSystem {
    /// The pattern of `J Jᵀ` for `jac`'s columns; `None` where the factor cannot be analysed.
    fn new(n: usize, jac: &Jacobian) -> Option<NormalSystem> {
        let mut rows: Vec<Vec<u32>> = (0..n as u32).map(|k| vec![k]).collect();
        let mut terms: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n];
        for (d, col) in jac.columns.iter().enumerate() {
            for (at, (k, _)) in col.iter().enumerate() {
                rows[*k as usize].extend(col.iter().map(|(l, _)| *l));
                terms[*k as usize].push((d as u32, at as u32));
            }
        }
        for row in &mut rows {
            row.sort_unstable();
            row.dedup();
        }
        let matrix = BlockCsr::from_rows(&rows);
        let factor = SparseCholesky::new(&matrix)?;
        let mut by_row_offsets = Vec::with_capacity(n + 1);
        by_row_offsets.push(0);
        let mut by_row = Vec::new();
        for t in terms {
            by_row.extend(t);
            by_row_offsets.push(by_row.len());
        }
        Some(NormalSystem {
            matrix,
            by_row_offsets,
            by_row,
            factor,
        })
    }

    /// Fills `J Jᵀ` with `s_k n_k n_kᵀ` added on interior rows (`s_k` its diagonal block's
    /// trace: the tangent solution is unchanged, the normal direction no longer singular) and
    /// the identity on the others, and factorizes it; false where it is not positive definite.
    fn factorize(&mut self, graph: &BondGraph, jac: &Jacobian) -> bool {
        let m = &mut self.matrix;
        let (offsets, columns, diagonal) = (&m.offsets, &m.columns, &m.diagonal);
        let (by_row_offsets, by_row) = (&self.by_row_offsets, &self.by_row);
        let mut rows = split_by(&mut m.values, offsets);
        rows.par_iter_mut().enumerate().for_each(|(k, row)| {
            row.fill(Mat3::ZERO);
            let cols = &columns[offsets[k]..offsets[k + 1]];
            // (k, l) for l ≤ k: Σ over the columns d holding k of a_k(d) b_l(d)ᵀ
            for &(d, at) in &by_row[by_row_offsets[k]..by_row_offsets[k + 1]] {
                let col = &jac.columns[d as usize];
                let a = col[at as usize].1;
                for (l, b) in col.iter().filter(|(l, _)| *l as usize <= k) {
                    let slot = cols.binary_search(l).expect("J Jᵀ's pattern");
                    row[slot] += outer(a, *b);
                }
            }
            let entry = &mut row[diagonal[k] - offsets[k]];
            if graph.interior[k] {
                let trace = entry.x_axis.x + entry.y_axis.y + entry.z_axis.z;
                let nrm = graph.normals[k];
                *entry += outer(nrm, nrm) * trace.max(Real::MIN_POSITIVE);
            } else {
                *entry = Mat3::IDENTITY;
            }
        });
        self.factor.factorize(&self.matrix, |_| Sym3::ZERO)
    }
}

/// Solves `J Jᵀ μ = g` (tangent `g`, zero off the interior) by the sparse Cholesky factor of
/// [`NormalSystem`] (made on the first call and kept in `system`: the pattern of `J` does not
/// change between steps); `None` where the system is not positive definite.
fn solve(
    graph: &BondGraph,
    jac: &Jacobian,
    g: &[Vec3],
    system: &mut Option<NormalSystem>,
) -> Option<Vec<Vec3>> {
    if system.is_none() {
        *system = NormalSystem::new(g.len(), jac);
    }
    let system = system.as_mut()?;
    if !system.factorize(graph, jac) {
        return None;
    }
    let mut mu = vec![Vec3::ZERO; g.len()];
    system.factor.solve(g, &mut mu);
    for (k, m) in mu.iter_mut().enumerate() {
        *m = graph.tangent(k, *m);
    }
    mu.iter().all(|m| m.is_finite()).then_some(mu)
}

/// The worst `|g_k|` relative to the sum of its terms' lengths.
fn worst(res: &[(Vec3, Real)]) -> Real {
    res.iter()
        .filter(|(_, size)| *size > 0.0)
        .map(|(g, size)| g.length() / size)
        .fold(0.0, Real::max)
}

/// Directed weights per CSR bond, moved from 1 until `g_k = 0` at every interior vertex (module
/// docs); 1 where that is already so, and the best iterate where no step improves it.
pub fn patch_test_weights(graph: &BondGraph, volumes: &[Real]) -> Vec<Real> {
    let mut w = vec![1.0; graph.rest.len()];
    let reverse = super::reverse_bonds(graph.offsets, graph.neighbor);
    // the tensors at the current weights, kept from the accepted trial
    let (mut c, mut kinv) = tensors(graph, volumes, &w);
    let mut res = residual(graph, &c, &w, &reverse);
    let mut error = worst(&res);
    if error <= REGULAR {
        return w;
    }
    let n = graph.positions.len();
    let mut system = None;
    let owner: Vec<usize> = (0..n)
        .flat_map(|v| graph.bonds(v).map(move |_| v))
        .collect();
    for _ in 0..MAX_STEPS {
        let first: Vec<Vec3> = (0..n)
            .map(|v| graph.bonds(v).map(|b| graph.rest[b] * w[b]).sum())
            .collect();
        let jac = Jacobian {
            columns: (0..w.len())
                .into_par_iter()
                .map(|d| {
                    let mut col = column(graph, (&c, &kinv, &first), &w, owner[d], d);
                    col.iter_mut().for_each(|e| e.1 *= w[d]);
                    col
                })
                .collect(),
        };
        let g: Vec<Vec3> = res.iter().map(|(g, _)| *g).collect();
        let Some(mu) = solve(graph, &jac, &g, &mut system) else {
            break;
        };
        let step = jac.transpose_times(&mu);
        // in θ = ln ω (weights stay positive), damped to |δθ| ≤ 1
        let largest = step.iter().fold(0.0, |a: Real, d| a.max(d.abs()));
        let scale = (1.0 / largest).min(1.0);
        let trial: Vec<Real> = w
            .iter()
            .zip(&step)
            .map(|(&wb, &d)| wb * (-d * scale).exp())
            .collect();
        let (trial_c, trial_kinv) = tensors(graph, volumes, &trial);
        let trial_res = residual(graph, &trial_c, &trial, &reverse);
        let trial_error = worst(&trial_res);
        if trial_error.partial_cmp(&error) != Some(std::cmp::Ordering::Less) {
            break;
        }
        (w, res, error) = (trial, trial_res, trial_error);
        (c, kinv) = (trial_c, trial_kinv);
        if error <= TOLERANCE {
            break;
        }
    }
    w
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

    /// `g_k` of the built model, recomputed from its arrays (not from this module's code):
    /// `Σ_j (ω_jk V_j K_j⁻¹ + ω_kj V_k K_k⁻¹) ξ_kj` in k's tangent plane, relative to its terms.
    fn patch_residual(m: &Model, k: usize) -> Real {
        let (mut g, mut size) = (Vec3::ZERO, 0.0);
        for b in m.bonds(k) {
            let j = m.bond_neighbor[b] as usize;
            let c = |v: usize| m.inverse_shape_tensor[v] * m.volumes[v];
            let term = (c(j) * m.bond_weight_back[b] + c(k) * m.bond_weight[b]) * m.bond_rest[b];
            g += term;
            size += term.length();
        }
        let n = m.rest_normals[k];
        (g - n * n.dot(g)).length() / size
    }

    #[test]
    fn an_irregular_sheet_gets_positive_weights_that_leave_no_interior_force_at_an_affine_state() {
        let m = model(&generators::jittered_grid(1.0, 0.5, 41, 21, 0.3, 5));
        let interior: Vec<usize> = (0..m.vertex_count())
            .filter(|&k| {
                m.bond_wings[m.bonds(k)]
                    .iter()
                    .all(|w| w[0] != crate::model::NO_VERTEX && w[1] != crate::model::NO_VERTEX)
            })
            .collect();
        assert!(interior.len() > 600, "{} interior vertices", interior.len());
        let worst = interior
            .iter()
            .map(|&k| patch_residual(&m, k))
            .fold(0.0, Real::max);
        assert!(worst < 1e-12, "interior g_k left: {worst:.3e} of its terms");
        // with unit weights the same sheet is far from it
        let unit = (0..m.vertex_count())
            .filter(|k| interior.contains(k))
            .map(|k| {
                let (mut g, mut size) = (Vec3::ZERO, 0.0);
                for b in m.bonds(k) {
                    let j = m.bond_neighbor[b] as usize;
                    let c = |v: usize| m.inverse_shape_tensor[v] * m.volumes[v];
                    let term = (c(j) + c(k)) * m.bond_rest[b];
                    g += term;
                    size += term.length();
                }
                let n = m.rest_normals[k];
                (g - n * n.dot(g)).length() / size
            })
            .fold(0.0, Real::max);
        assert!(unit > 0.05, "the jittered sheet is irregular: {unit:.3e}");
        assert!(m.bond_weight.iter().all(|&w| w > 0.0 && w.is_finite()));
        // directed: the gathers' copy is the reverse bond's weight
        for k in 0..m.vertex_count() {
            for b in m.bonds(k) {
                let j = m.bond_neighbor[b] as usize;
                let back = m
                    .bonds(j)
                    .find(|&r| m.bond_neighbor[r] as usize == k)
                    .unwrap();
                assert_eq!(m.bond_weight_back[b], m.bond_weight[back]);
            }
        }
    }
}
