//! The Newton system `A = M + h² (H + H_obstacles)` of `newton-pcg` assembled as a sparse
//! matrix of 3×3 blocks ([`BlockCsr`]), for the multigrid preconditioner of
//! [`super::multigrid`] and a cheaper CG product than the matrix-free one.
//!
//! Vertex i's energy `W_i` reads its stencil `S_i = {i} ∪ bonds(i)` (the 1-ring: bonds and
//! fans), so its Gauss–Newton Hessian ([`super::hessian`]) is an `|S_i|×|S_i|` block matrix and
//! `H` couples each vertex with its 2-ring. The blocks are written down from the linearised
//! gradient of [`super::hessian`] (`stencil_blocks`): a unit move of a stencil vertex moves
//! `F_i` by a rank-two matrix (the bond's and the normal's), and each term of `∇W_i` reads
//! `dP_i` through one stencil vector, so each block is a few 3×3 products in the singular-value
//! frame. They equal the matrix-free product's responses to unit displacements to rounding
//! (tested against [`product_gather`]; 1e-15 of the largest block against the earlier
//! assembly, which took them as those responses, 3 (|S_i| − 1) per vertex, 1.4× slower:
//! cloth-over-ball, one thread, 11.5 → 8.3 ms per assembly). The column of i itself is minus
//! the sum of the others (a common translation moves no `∇W_i`). Then each row sums the blocks
//! of the stencils it belongs to, in a fixed order (the same bits on any thread count).
//!
//! [`product_gather`]: super::hessian::product_gather

use super::hessian::VertexHessian;
use super::kernels::{wing_difference, NeighborTerms};
use crate::math::{outer, Mat3, Real, Vec3};
use crate::model::{Model, NO_VERTEX};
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
    // (each thread's rows buffer kept across its vertices)
    blocks
        .par_iter_mut()
        .enumerate()
        .for_each_init(Vec::new, |rows, (i, out)| {
            stencil_blocks(
                model,
                y,
                hessian,
                neighbors,
                reverse_bond,
                i,
                diagonal_only,
                rows,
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

/// `[a]ₓ`: `[a]ₓ x = a × x`.
#[inline(always)]
fn cross_matrix(a: Vec3) -> Mat3 {
    Mat3::from_cols(a.cross(Vec3::X), a.cross(Vec3::Y), a.cross(Vec3::Z))
}

/// `N` with `ℍ̂(û r̂ᵀ) ζ̂ = N û`: the singular-value frame's `ℍ⁺` ([`VertexHessian::apply`])
/// on a rank-one `dF̂ = û r̂ᵀ`, applied to `ζ̂` (module docs of [`super::hessian`]).
#[inline(always)]
fn rank_one_response(h: &VertexHessian, r: Vec3, z: Vec3) -> Mat3 {
    let p = &h.principal;
    // the diagonal: `dP̂_aa = Σ_k ℍ_ak û_k r̂_k`, read by ζ̂_a
    let mut n = [
        [p.xx * r.x * z.x, p.xy * r.y * z.x, p.xz * r.z * z.x],
        [p.xy * r.x * z.y, p.yy * r.y * z.y, p.yz * r.z * z.y],
        [p.xz * r.x * z.z, p.yz * r.y * z.z, p.zz * r.z * z.z],
    ];
    // each pair a < b: `dP̂_ab = α x + β y`, `dP̂_ba = β x + α y` with `x = û_a r̂_b`,
    // `y = û_b r̂_a`, α and β the half sum and half difference of its two modes
    for (slot, (a, b)) in PAIRS.into_iter().enumerate() {
        let (ts, td) = (h.twist_sum[slot], h.twist_difference[slot]);
        let (alpha, beta) = (0.5 * (ts + td), 0.5 * (ts - td));
        n[a][a] += alpha * r[b] * z[b];
        n[a][b] += beta * r[a] * z[b];
        n[b][a] += beta * r[b] * z[a];
        n[b][b] += alpha * r[a] * z[a];
    }
    Mat3::from_cols(
        Vec3::new(n[0][0], n[1][0], n[2][0]),
        Vec3::new(n[0][1], n[1][1], n[2][1]),
        Vec3::new(n[0][2], n[1][2], n[2][2]),
    )
}

/// Pairs of principal directions, in the order of [`VertexHessian`]'s `Vec3` slots.
const PAIRS: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];

/// A stencil row b (the bond i → b) in [`stencil_blocks`]: the reader of its reverse bond's
/// `K⁻¹ ξ_bi`, the reverse bond's weight ω, `ω (y_b − y_i)`, `[y_k₊ − y_k₋]ₓ` of its wings and
/// the wings.
#[derive(Clone, Copy)]
struct StencilRow {
    reader: Reader,
    weight: Real,
    weighted_bond: Vec3,
    wing_cross: Mat3,
    wings: [u32; 2],
}

/// What a stencil quantity `ζ` (a vector that `dP` is applied to) needs: `Vᵀζ`, and for
/// bending `S F⁻ᵀ ζ` and `F⁻ᵀ ζ`, with `P_n(ζ)`, the response of `dP ζ` to the normal's move.
#[derive(Clone, Copy)]
struct Reader {
    rotated: Vec3,
    phi: Vec3,
    psi: Vec3,
    normal: Mat3,
}

/// The blocks `∂(∇W_i)_b/∂y_a` for a, b in vertex i's stencil (row b, column a), written
/// down from the linearised gradient of [`super::hessian`]. A unit move `e` of the stencil
/// vertex of bond c moves `dF = e r_cᵀ + (D_c e) r_nᵀ` (`r_c = ω_c K⁻ᵀ ξ_c`, `r_n = w⊥ K⁻ᵀ n̄`,
/// `D_c e = Π (e × g_c)/|N|` the normal's move, `g_c` the fans' factor), and every term that
/// vertex i's gradient reads of `dP` is `dP ζ` for a stencil vector ζ (the rows' `K⁻¹ ξ_ji`,
/// the normal's `K⁻¹ w⊥ n̄`, the centre's `K⁻¹ Σ ω ξ`), linear in `e`:
/// `dP(e) ζ = Λ_c(ζ) e = [U N(Vᵀr_c, Vᵀζ) Uᵀ + α_c(ζ) C + P_n(ζ) D_c] e` (`N` of
/// [`rank_one_response`]; `α_c`, `P_n`'s `β C` bending's `(q S − C T) F⁻ᵀ`). The blocks equal the
/// matrix-free product's responses to unit moves to rounding (tested); the stencil's own
/// column is minus the sum of the others (a common translation moves no `∇W_i`).
///
/// With `diagonal_only`, `out` has `|S_i|` blocks: `out[a]` is block (a, a) alone. `rows` is
/// scratch.
#[allow(clippy::too_many_arguments)]
fn stencil_blocks(
    model: &Model,
    y: &[Vec3],
    hessian: &[VertexHessian],
    neighbors: &[NeighborTerms],
    reverse_bond: &[u32],
    i: usize,
    diagonal_only: bool,
    rows: &mut Vec<StencilRow>,
    out: &mut [Mat3],
) {
    let bonds = model.bonds(i);
    let m = bonds.len();
    let s = m + 1;
    let h = &hessian[i];
    let yi = y[i];
    let c = neighbors[i].residual_block.to_mat3();
    let g_n = neighbors[i].normal_gradient; // pass A's ∂W_i/∂N_i
    let (n, inv) = (h.normal, h.inv_normal_length);
    let has_normal = inv > 0.0;
    let (u, ut, vt) = (h.u, h.u.transpose(), h.v.transpose());
    let kinv = model.inverse_shape_tensor[i];
    let kinv_t = kinv.transpose();
    let finv_t = h.inverse_deformation.transpose();
    let moment = h.bond_moment.to_mat3();
    let rest_normal = model.rest_normals[i] * model.normal_weight[i];
    let r_n = kinv_t * rest_normal;
    let (r_n_rotated, rho_n) = (vt * r_n, finv_t * r_n);
    let reader = |zeta: Vec3| {
        let (rotated, psi) = (vt * zeta, finv_t * zeta);
        let phi = moment * psi;
        Reader {
            rotated,
            phi,
            psi,
            normal: u * rank_one_response(h, r_n_rotated, rotated) * ut + c * rho_n.dot(phi),
        }
    };
    // the stencil rows' readers (`K⁻¹ ξ_ji` of the reverse bond), the normal's and the centre's
    rows.clear();
    rows.extend(bonds.clone().map(|k| {
        let back = reverse_bond[k] as usize;
        let weight = model.bond_weight_back[back];
        let wings = model.bond_wings[back];
        StencilRow {
            reader: reader(kinv * model.bond_rest[back]),
            weight,
            weighted_bond: (y[model.bond_neighbor[k] as usize] - yi) * weight,
            wing_cross: cross_matrix(wing_difference(y, i, wings)),
            wings,
        }
    }));
    let normal_reader = reader(kinv * rest_normal);
    let centre_reader = reader(kinv * model.bond_sum[i]);
    let (fan_cross, g_n_cross) = (cross_matrix(h.fan_difference), cross_matrix(g_n));
    // the normal's curvature through the stress on it (module docs of `super::hessian`)
    let stress_normal = (Mat3::from_diagonal(Vec3::splat(n.dot(h.normal_stress)))
        + outer(n, h.normal_stress))
        * inv;
    let projector = (Mat3::IDENTITY - outer(n, n)) * inv;
    let fans = &model.fan_pairs[model.fans(i)];
    let pick = |k: u32| if k == NO_VERTEX { i as u32 } else { k };
    let mut centre_row = Mat3::ZERO;
    for column in 1..s {
        let k = bonds.start + column - 1;
        let (j, w) = (model.bond_neighbor[k], model.bond_weight[k]);
        let r_c = kinv_t * (model.bond_rest[k] * w);
        let (r_c_rotated, rho_c) = (vt * r_c, finv_t * r_c);
        let e_c = y[j as usize] - yi;
        // the fans' factor of dN (dN = e × g) and their count of j (first minus second)
        let (mut g, mut count) = (Vec3::ZERO, 0.0);
        for &[a, b] in fans {
            if a == j {
                g += y[b as usize] - yi;
                count += 1.0;
            }
            if b == j {
                g -= y[a as usize] - yi;
                count -= 1.0;
            }
        }
        let normal_move = if has_normal {
            -(projector * cross_matrix(g))
        } else {
            Mat3::ZERO
        };
        let lambda = |r: &Reader| {
            let alpha = rho_c.dot(r.phi) - w * e_c.dot(r.psi);
            u * rank_one_response(h, r_c_rotated, r.rotated) * ut
                + c * alpha
                + r.normal * normal_move
        };
        // dg_N = Γ e: the stress's read through the normal, and the normal's curvature
        let gamma = if has_normal {
            projector * lambda(&normal_reader)
                - stress_normal * normal_move
                - outer(g_n, g.cross(n)) * inv
        } else {
            Mat3::ZERO
        };
        // bending's `X_i`: `q x = C [(ρ_c·x) I + (ρ_n·x) D_c] e`
        let q = |x: Vec3| {
            c * (Mat3::from_diagonal(Vec3::splat(rho_c.dot(x))) + normal_move * rho_n.dot(x))
        };
        // the centre's row: `−dg Σ ω ξ − C ω e + X_i Σ ω e + fans' N × g_N`
        let centre =
            -lambda(&centre_reader) - c * w + q(h.bond_sum) + fan_cross * gamma - g_n_cross * count;
        if diagonal_only {
            centre_row += centre;
        } else {
            out[column] = centre;
        }
        let wanted = if diagonal_only {
            column..column + 1
        } else {
            column..s
        };
        for row in wanted {
            let r = &rows[row - 1];
            // the wings' difference of the unit move
            let sigma =
                (pick(r.wings[0]) == j) as i32 as Real - (pick(r.wings[1]) == j) as i32 as Real;
            let mut block = -(lambda(&r.reader) * r.weight) + r.wing_cross * gamma
                - g_n_cross * sigma
                - q(r.weighted_bond);
            if row == column {
                block += c * r.weight;
            }
            let at = if diagonal_only { row } else { row * s + column };
            out[at] = block;
        }
    }
    if diagonal_only {
        out[0] = -centre_row;
    } else {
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
