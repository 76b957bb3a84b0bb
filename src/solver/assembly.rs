//! The Newton system `A = M + h² (H + H_obstacles)` of `newton-pcg` assembled as a sparse
//! matrix of 3×3 blocks ([`BlockCsr`]), for the multigrid preconditioner of
//! [`super::multigrid`] and a cheaper CG product than the matrix-free one.
//!
//! Vertex i's energy `W_i` reads its stencil `S_i = {i} ∪ bonds(i)` (the 1-ring: bonds and
//! fans), so its Gauss–Newton Hessian ([`super::hessian`]) is an `|S_i|×|S_i|` block matrix and
//! `H` couples each vertex with its 2-ring. The blocks are taken from the matrix-free product
//! itself: `H_i e_{a,d}` for each stencil vertex a ≠ i and axis d is the product's response
//! ([`product_response`]) to a unit displacement, gathered at each stencil vertex as
//! [`product_gather`] gathers it (the same per-bond terms) — so the assembled `A v` equals the
//! matrix-free product to rounding (tested), with no second copy of the Hessian's algebra; the
//! column of i itself is minus the sum of the others (a common translation moves no `∇W_i`).
//! Then each row sums the blocks of the stencils it belongs to, in a fixed order (the same
//! bits on any thread count).
//!
//! [`product_gather`]: super::hessian::product_gather

use super::hessian::{fan_difference, product_response, ProductInputs, VertexHessian};
use super::kernels::{through_bond, wing_difference, wing_difference_of, NeighborTerms};
use crate::math::{outer, Mat3, Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;

/// A sparse matrix of 3×3 blocks in compressed rows (columns sorted per row).
#[derive(Clone, Debug, Default)]
pub struct BlockCsr {
    /// Row r's entries are `offsets[r]..offsets[r + 1]`.
    pub offsets: Vec<usize>,
    /// Block column of each entry.
    pub columns: Vec<u32>,
    /// Block of each entry.
    pub values: Vec<Mat3>,
    /// The entry of each row's diagonal block.
    pub diagonal: Vec<usize>,
}

impl BlockCsr {
    /// A matrix with the given rows' sorted, unique columns (each row holding its diagonal) and
    /// zero blocks.
    pub fn from_rows(rows: &[Vec<u32>]) -> BlockCsr {
        let mut offsets = Vec::with_capacity(rows.len() + 1);
        offsets.push(0);
        let mut columns = Vec::new();
        let mut diagonal = Vec::with_capacity(rows.len());
        for (r, row) in rows.iter().enumerate() {
            let d = row
                .binary_search(&(r as u32))
                .expect("every row holds its diagonal");
            diagonal.push(columns.len() + d);
            columns.extend_from_slice(row);
            offsets.push(columns.len());
        }
        let values = vec![Mat3::ZERO; columns.len()];
        BlockCsr {
            offsets,
            columns,
            values,
            diagonal,
        }
    }

    /// Number of block rows.
    pub fn rows(&self) -> usize {
        self.diagonal.len()
    }

    /// Columns of row r.
    #[inline]
    pub fn row_columns(&self, r: usize) -> &[u32] {
        &self.columns[self.offsets[r]..self.offsets[r + 1]]
    }

    /// `(A x)_r`.
    #[inline]
    pub fn row_product(&self, x: &[Vec3], r: usize) -> Vec3 {
        let range = self.offsets[r]..self.offsets[r + 1];
        let mut sum = Vec3::ZERO;
        for (&c, a) in self.columns[range.clone()].iter().zip(&self.values[range]) {
            sum += *a * x[c as usize];
        }
        sum
    }

    /// `out = A x`.
    pub fn multiply(&self, x: &[Vec3], out: &mut [Vec3]) {
        out.par_iter_mut()
            .enumerate()
            .with_min_len(64)
            .for_each(|(r, o)| *o = self.row_product(x, r));
    }
}

/// Every vertex's stencil blocks at `y` into `local` (vertex i's at `offsets[i]..offsets[i+1]`;
/// only the diagonal blocks with `diagonal_only`), in parallel.
#[allow(clippy::too_many_arguments)]
fn fill_stencils(
    model: &Model,
    y: &[Vec3],
    hessian: &[VertexHessian],
    neighbors: &[NeighborTerms],
    reverse_bond: &[u32],
    local: &mut [Mat3],
    offsets: &[usize],
    diagonal_only: bool,
) {
    let mut blocks = split_by(local, offsets);
    blocks.par_iter_mut().enumerate().for_each(|(i, out)| {
        stencil_blocks(
            model,
            y,
            hessian,
            neighbors,
            reverse_bond,
            i,
            diagonal_only,
            out,
        );
    });
}

/// `data` split at `offsets` (`offsets[0] = 0`, last = `data.len()`).
pub fn split_by<'a, T>(mut data: &'a mut [T], offsets: &[usize]) -> Vec<&'a mut [T]> {
    let mut parts = Vec::with_capacity(offsets.len().saturating_sub(1));
    for w in offsets.windows(2) {
        let (head, tail) = data.split_at_mut(w[1] - w[0]);
        parts.push(head);
        data = tail;
    }
    parts
}

/// Where each stencil block of each vertex goes in the assembled matrix (built once per model).
#[derive(Clone, Debug, Default)]
pub struct Assembly {
    /// Vertex i's stencil blocks are `local_offsets[i]..local_offsets[i + 1]` of `local`, row
    /// by row (`|S_i|²` blocks; stencil position 0 is i, then its bonds in order).
    local_offsets: Vec<usize>,
    /// For each stencil block: its entry within its row of the matrix.
    slots: Vec<u32>,
    /// For each bond i → j, the index of the bond j → i.
    reverse_bond: Vec<u32>,
    /// Row r sums the stencil rows `sources[source_offsets[r]..source_offsets[r + 1]]`, each
    /// `(first block in local, |S_i|)`.
    source_offsets: Vec<usize>,
    sources: Vec<(usize, usize)>,
    /// The stencil blocks of the last assembly.
    local: Vec<Mat3>,
    /// `A` (elastic Hessian and mass of the last assembly).
    pub matrix: BlockCsr,
}

impl Assembly {
    /// The pattern of `A` for `model`: every vertex's 2-ring.
    pub fn new(model: &Model) -> Assembly {
        let n = model.vertex_count();
        let stencil = |i: usize| {
            std::iter::once(i as u32).chain(model.bond_neighbor[model.bonds(i)].iter().copied())
        };
        let reverse_bond = crate::model::reverse_bonds(&model.bond_offsets, &model.bond_neighbor);
        let rows: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .map(|r| {
                let mut row: Vec<u32> = stencil(r).flat_map(|i| stencil(i as usize)).collect();
                row.sort_unstable();
                row.dedup();
                row
            })
            .collect();
        let matrix = BlockCsr::from_rows(&rows);
        let mut local_offsets = Vec::with_capacity(n + 1);
        local_offsets.push(0);
        let mut slots = Vec::new();
        for i in 0..n {
            let s: Vec<u32> = stencil(i).collect();
            for &b in &s {
                let row = matrix.row_columns(b as usize);
                for &a in &s {
                    slots.push(row.binary_search(&a).expect("2-ring pattern") as u32);
                }
            }
            local_offsets.push(slots.len());
        }
        let mut source_offsets = Vec::with_capacity(n + 1);
        source_offsets.push(0);
        let mut sources = Vec::new();
        for r in 0..n {
            let s = model.bonds(r).len() + 1;
            sources.push((local_offsets[r], s));
            for k in model.bonds(r) {
                let i = model.bond_neighbor[k] as usize;
                let si = model.bonds(i).len() + 1;
                // r's position in S_i: 1 + its place among i's bonds
                let at = 1 + reverse_bond[k] as usize - model.bonds(i).start;
                sources.push((local_offsets[i] + at * si, si));
            }
            source_offsets.push(sources.len());
        }
        let local = vec![Mat3::ZERO; *local_offsets.last().unwrap_or(&0)];
        Assembly {
            local_offsets,
            slots,
            reverse_bond,
            source_offsets,
            sources,
            local,
            matrix,
        }
    }

    /// Fills `matrix` with `A = M + h² H` at `y` (pass A's `hessian` and `neighbors` at `y`;
    /// `M` the inertia weights, [`super::attachment`]); kinematic rows and columns are those of
    /// the identity. Barrier blocks are the multigrid set-up's diagonal additions
    /// ([`super::multigrid::Multigrid::setup`]), not the matrix's.
    #[allow(clippy::too_many_arguments)]
    pub fn assemble(
        &mut self,
        model: &Model,
        inertia: &[Real],
        y: &[Vec3],
        hessian: &[VertexHessian],
        neighbors: &[NeighborTerms],
        h2: Real,
    ) {
        fill_stencils(
            model,
            y,
            hessian,
            neighbors,
            &self.reverse_bond,
            &mut self.local,
            &self.local_offsets,
            false,
        );
        let (local, slots) = (&self.local, &self.slots);
        let (source_offsets, sources) = (&self.source_offsets, &self.sources);
        let diagonal_entry = &self.matrix.diagonal;
        let row_offsets = &self.matrix.offsets;
        let columns = &self.matrix.columns;
        let mut rows = split_by(&mut self.matrix.values, row_offsets);
        rows.par_iter_mut().enumerate().for_each(|(r, row)| {
            row.fill(Mat3::ZERO);
            let d = diagonal_entry[r] - row_offsets[r];
            if model.kinematic[r] {
                row[d] = Mat3::IDENTITY;
                return;
            }
            for &(start, len) in &sources[source_offsets[r]..source_offsets[r + 1]] {
                for (block, &slot) in local[start..start + len]
                    .iter()
                    .zip(&slots[start..start + len])
                {
                    row[slot as usize] += *block;
                }
            }
            let cols = &columns[row_offsets[r]..row_offsets[r + 1]];
            for (a, &c) in row.iter_mut().zip(cols) {
                *a = if model.kinematic[c as usize] {
                    Mat3::ZERO
                } else {
                    *a * h2
                };
            }
            row[d] += Mat3::from_diagonal(Vec3::splat(inertia[r]));
        });
    }
}

/// The diagonal entries of `M + h² H` (Wang & Yang 2016's Jacobi preconditioner): per vertex
/// the diagonal of its block `m_j I + h² Σ_i ∂²W_i/∂y_j²` over the stencils holding j, each
/// term taken as [`Assembly::assemble`] takes it ([`stencil_blocks`], only the stencils'
/// diagonal blocks), so it equals the assembled matrix's diagonal (tested). What depends on
/// the model alone is built once.
#[derive(Clone, Debug, Default)]
pub struct HessianDiagonal {
    /// For each bond i → j, the index of the bond j → i.
    reverse_bond: Vec<u32>,
    /// Vertex i's stencil diagonal blocks are `offsets[i]..offsets[i + 1]` of `local`
    /// (`bond_offsets[i] + i`: position 0 is i, then its bonds).
    offsets: Vec<usize>,
    local: Vec<Mat3>,
}

impl HessianDiagonal {
    /// The layout for `model`.
    pub fn new(model: &Model) -> HessianDiagonal {
        let n = model.vertex_count();
        let offsets: Vec<usize> = (0..=n)
            .map(|i| model.bond_offsets[i] as usize + i)
            .collect();
        HessianDiagonal {
            reverse_bond: crate::model::reverse_bonds(&model.bond_offsets, &model.bond_neighbor),
            local: vec![Mat3::ZERO; offsets[n]],
            offsets,
        }
    }

    /// The diagonal at `y` (pass A's `hessian` and `neighbors` there) into `out`; kinematic
    /// vertices get their inertia.
    #[allow(clippy::too_many_arguments)]
    pub fn compute(
        &mut self,
        model: &Model,
        inertia: &[Real],
        y: &[Vec3],
        hessian: &[VertexHessian],
        neighbors: &[NeighborTerms],
        h2: Real,
        out: &mut [Vec3],
    ) {
        fill_stencils(
            model,
            y,
            hessian,
            neighbors,
            &self.reverse_bond,
            &mut self.local,
            &self.offsets,
            true,
        );
        let (local, offsets, reverse_bond) = (&self.local, &self.offsets, &self.reverse_bond);
        out.par_iter_mut().enumerate().for_each(|(r, d)| {
            if model.kinematic[r] {
                *d = Vec3::splat(inertia[r]);
                return;
            }
            let mut sum = local[offsets[r]];
            for k in model.bonds(r) {
                let i = model.bond_neighbor[k] as usize;
                // r's position in S_i: 1 + its place among i's bonds
                sum += local[offsets[i] + 1 + reverse_bond[k] as usize - model.bonds(i).start];
            }
            let diagonal = Vec3::new(sum.x_axis.x, sum.y_axis.y, sum.z_axis.z);
            *d = Vec3::splat(inertia[r]) + diagonal * h2;
        });
    }
}

/// The blocks `∂(∇W_i)_b/∂y_a` for a, b in vertex i's stencil (row b, column a): the
/// matrix-free product's response ([`product_response`]) to one unit displacement at a time,
/// whose [`ProductInputs`] are written down directly (module docs).
///
/// With `diagonal_only`, `out` has `|S_i|` blocks: `out[a]` is block (a, a) alone (the rows of
/// the other stencil vertices are not gathered).
#[allow(clippy::too_many_arguments)]
fn stencil_blocks(
    model: &Model,
    y: &[Vec3],
    hessian: &[VertexHessian],
    neighbors: &[NeighborTerms],
    reverse_bond: &[u32],
    i: usize,
    diagonal_only: bool,
    out: &mut [Mat3],
) {
    let bonds = model.bonds(i);
    let s = bonds.len() + 1;
    let h = &hessian[i];
    let bending = h.inverse_deformation != Mat3::ZERO;
    let yi = y[i];
    let weight_sum: Real = model.bond_weight[bonds.clone()].iter().sum();
    // the stencil's own column follows from the others where every row is wanted: `∇W_i` reads
    // only differences of positions, so a common translation of the stencil moves nothing and
    // each row's blocks sum to zero (one response in |S_i| saved)
    let first = if diagonal_only { 0 } else { 1 };
    // per stencil row (a bond i → b): its reverse bond's rest vector and weight, `y_b − y_i`
    // weighted, and the wings' difference of y (the same for every column)
    let rows_of = |row: usize| {
        let k = bonds.start + row - 1;
        let (b, back) = (model.bond_neighbor[k] as usize, reverse_bond[k] as usize);
        let w = model.bond_weight_back[back];
        let wings = model.bond_wings[back];
        (
            model.bond_rest[back],
            w,
            (y[b] - yi) * w,
            wing_difference(y, i, wings),
            wings,
        )
    };
    let g_n = neighbors[i].normal_gradient; // pass A's ∂W_i/∂N_i
    for column in first..s {
        // the fans' part of dN for a unit move of the stencil vertex: dN = e × g
        let g = if column == 0 {
            h.fan_difference
        } else {
            let j = model.bond_neighbor[bonds.start + column - 1];
            let mut g = Vec3::ZERO;
            for &[a, b] in &model.fan_pairs[model.fans(i)] {
                if a == j {
                    g += y[b as usize] - yi;
                }
                if b == j {
                    g -= y[a as usize] - yi;
                }
            }
            g
        };
        // the unit move at the stencil vertex `u`, as `product_gather`'s second derivative of
        // N reads it (fans' and wings' differences of v)
        let u = if column == 0 {
            i as u32
        } else {
            model.bond_neighbor[bonds.start + column - 1]
        };
        // rows: the diagonal block alone, or (the Gauss–Newton Hessian being symmetric) the
        // rows from the column's on, the others filled as transposes below
        let rows = if !diagonal_only {
            column..s
        } else if column == 0 {
            0..0
        } else {
            column..column + 1
        };
        for (d, e) in Vec3::AXES.into_iter().enumerate() {
            let inputs = if column == 0 {
                ProductInputs {
                    dm_bonds: -outer(e, model.bond_sum[i]),
                    dv_sum: -e * weight_sum,
                    t_bonds: if bending {
                        -outer(e, h.bond_sum)
                    } else {
                        Mat3::ZERO
                    },
                    dn_sum: e.cross(g),
                }
            } else {
                let k = bonds.start + column - 1;
                let (j, w) = (model.bond_neighbor[k] as usize, model.bond_weight[k]);
                ProductInputs {
                    dm_bonds: outer(e * w, model.bond_rest[k]),
                    dv_sum: e * w,
                    t_bonds: if bending {
                        outer(e * w, y[j] - yi)
                    } else {
                        Mat3::ZERO
                    },
                    dn_sum: e.cross(g),
                }
            };
            let t = product_response(model, h, &neighbors[i], &inputs, i);
            let unit = |k: u32| if k == u { e } else { Vec3::ZERO };
            if !diagonal_only || column == 0 {
                let fans = fan_difference(model, unit, i);
                *out[column].col_mut(d) = t.neighbor.self_gradient + fans.cross(g_n);
            }
            let n = &t.neighbor;
            for row in rows.clone() {
                let (rest, w, dy, wy, wings) = rows_of(row);
                // v_b − v_i of the unit move
                let dv = match column {
                    0 => -e,
                    c if c == row => e,
                    _ => Vec3::ZERO,
                };
                // as `product_gather` gathers vertex i's terms at b (through M_i and the
                // residual r̃_ib, the normal N_i, and X_i)
                let gathered = through_bond(n, rest, w, dv)
                    + wy.cross(n.normal_gradient)
                    + wing_difference_of(unit, i, wings).cross(g_n)
                    + t.residual_matrix * dy;
                let at = if diagonal_only { row } else { row * s + column };
                *out[at].col_mut(d) = gathered;
            }
        }
    }
    if !diagonal_only {
        for column in 1..s {
            for row in column + 1..s {
                out[column * s + row] = out[row * s + column].transpose();
            }
        }
        for row in out.chunks_exact_mut(s) {
            row[0] = -row[1..].iter().fold(Mat3::ZERO, |a, b| a + *b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::hessian::tests::{displacement, product, rigidly_moved_rest};
    use crate::solver::kernels::newton_terms;

    fn max_abs(m: &Mat3) -> Real {
        m.to_cols_array().iter().fold(0.0, |a, b| a.max(b.abs()))
    }

    /// A stretched, folded state of the rigidly moved 7 × 7 cloth.
    fn deformed(bending: bool) -> (Model, Vec<Vec3>) {
        let (model, y) = rigidly_moved_rest(bending);
        let y = y
            .iter()
            .enumerate()
            .map(|(k, p)| *p * 1.1 + Vec3::new(0.0, 0.0, 0.03 * (k as Real).sin()))
            .collect();
        (model, y)
    }

    /// The deformed cloth with vertex `pinned` kinematic, and pass A's Hessian data and
    /// gathered terms there.
    fn system(
        bending: bool,
        pinned: usize,
    ) -> (Model, Vec<Vec3>, Vec<VertexHessian>, Vec<NeighborTerms>) {
        let (mut model, y) = deformed(bending);
        model.kinematic[pinned] = true;
        let n = model.vertex_count();
        let mut hessian = vec![VertexHessian::default(); n];
        let terms = (0..n)
            .map(|i| newton_terms(&model, &y, i, &mut hessian[i]).0)
            .collect();
        (model, y, hessian, terms)
    }

    #[test]
    fn assembled_product_equals_the_matrix_free_one_and_is_symmetric() {
        for bending in [false, true] {
            let (model, y, hessian, terms) = system(bending, 3);
            let n = model.vertex_count();
            let h2 = 1e-4;
            let mut assembly = Assembly::new(&model);
            assembly.assemble(&model, &model.masses, &y, &hessian, &terms, h2);
            // kinematic vertices do not move (CG's p is zero there)
            let mut v = displacement(n, 3);
            for (v, _) in v.iter_mut().zip(&model.kinematic).filter(|(_, k)| **k) {
                *v = Vec3::ZERO;
            }
            let hv = product(&model, &y, &v);
            let mut got = vec![Vec3::ZERO; n];
            assembly.matrix.multiply(&v, &mut got);
            let scale = hv.iter().map(|e| e.length()).fold(0.0, Real::max) * h2;
            assert!(scale > 0.0);
            for j in (0..n).filter(|&j| !model.kinematic[j]) {
                let expected = v[j] * model.masses[j] + hv[j] * h2;
                assert!(
                    (got[j] - expected).length() <= 1e-10 * scale,
                    "bending {bending}, vertex {j}: {} vs {expected}",
                    got[j]
                );
            }
            assert!((0..n).all(|j| !model.kinematic[j] || got[j] == Vec3::ZERO));
            // symmetric, as the Gauss–Newton Hessian is
            let m = &assembly.matrix;
            let size = m.values.iter().map(max_abs).fold(0.0, Real::max);
            for r in 0..n {
                for (k, &c) in m.row_columns(r).iter().enumerate() {
                    let c = c as usize;
                    let back = m.row_columns(c).binary_search(&(r as u32)).unwrap();
                    let gap =
                        m.values[m.offsets[r] + k] - m.values[m.offsets[c] + back].transpose();
                    assert!(
                        max_abs(&gap) <= 1e-10 * size,
                        "block ({r}, {c}) is not the transpose of ({c}, {r})"
                    );
                }
            }
        }
    }

    /// Wang & Yang's preconditioner is the assembled matrix's diagonal (the matrix is tested
    /// against the matrix-free product above, which is tested against finite differences of
    /// the gradient in `solver::hessian`).
    #[test]
    fn the_hessian_diagonal_is_the_assembled_matrix_diagonal() {
        for bending in [false, true] {
            let (model, y, hessian, terms) = system(bending, 5);
            let n = model.vertex_count();
            let h2 = 1e-4;
            let mut assembly = Assembly::new(&model);
            assembly.assemble(&model, &model.masses, &y, &hessian, &terms, h2);
            let mut diagonal = vec![Vec3::ZERO; n];
            HessianDiagonal::new(&model).compute(
                &model,
                &model.masses,
                &y,
                &hessian,
                &terms,
                h2,
                &mut diagonal,
            );
            let m = &assembly.matrix;
            for (j, got) in diagonal.iter().enumerate() {
                let block = m.values[m.diagonal[j]];
                let expected = if model.kinematic[j] {
                    Vec3::splat(model.masses[j])
                } else {
                    Vec3::new(block.x_axis.x, block.y_axis.y, block.z_axis.z)
                };
                let scale = block
                    .to_cols_array()
                    .iter()
                    .fold(0.0, |a: Real, b| a.max(b.abs()));
                assert!(
                    (*got - expected).length() <= 1e-12 * scale,
                    "bending {bending}, vertex {j}: {got} vs {expected}"
                );
                // the elastic part is there (not only the mass)
                if !model.kinematic[j] {
                    assert!((*got - Vec3::splat(model.masses[j])).length() > 1e-6 * scale);
                }
            }
        }
    }
}
