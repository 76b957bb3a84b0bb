//! Aggregation multigrid for the Newton system of `newton-pcg` (`solver.preconditioner =
//! "multigrid"`): one symmetric V-cycle per CG iteration as its preconditioner.
//!
//! - Hierarchy (once per model, from the mesh graph): each level groups its nodes into
//!   aggregates — a node with its neighbours where none of them is taken yet, then each node
//!   left over joins a neighbouring aggregate — and the next level's graph is the quotient.
//!   Kinematic vertices belong to no aggregate. Coarsening stops at [`COARSEST`] nodes.
//! - Prolongation `P`: piecewise constant (each vertex moves with its aggregate's 3
//!   translations), so the Galerkin matrix `A_c = Pᵀ A P` is the sum of the blocks between two
//!   aggregates — a scatter along a map fixed with the pattern, no sparse products.
//! - Smoother: l1 block Jacobi, `x ← x + M⁻¹ (r − A x)` with `M_j = A_jj + diag(Σ_{k≠j} |A_jk|)`
//!   (row sums of absolute entries), which converges for any SPD `A` without a damping
//!   parameter (Baker, Falgout, Kolev & Yang 2011); [`SWEEPS`] before and after the coarse
//!   correction, so the cycle is symmetric positive definite, as CG needs.
//! - Coarsest level: dense Cholesky of its `3N × 3N` matrix.
//!
//! Every kernel runs over rows of flat arrays; sums run in a fixed order (the same bits on any
//! thread count). The setup is in double precision; the cycle runs in single precision on
//! SIMD lanes (`Mat3A` blocks, `Vec3A` vectors: a block product is three lane multiplies, and
//! the cycle took 0.52 → 0.30 ms at cloth-over-ball's 3,600 vertices on 2 threads against
//! scalar single-precision blocks on double vectors), so it is symmetric to single-precision
//! rounding, which CG tolerates as a preconditioner.

use super::assembly::{split_by, BlockCsr};
use crate::math::{Mat3, Real, Sym3, Vec3};
use crate::model::Model;
use glam::{Mat3A, Vec3A};
use rayon::prelude::*;

/// Levels with at most this many nodes are solved directly.
pub const COARSEST: usize = 100;
/// Smoothing sweeps before and after each coarse correction.
pub const SWEEPS: usize = 2;
/// Fewest rows per parallel task in the cycle (512 was slower on cloth-over-ball: its second
/// level, ~500 rows, then ran on one thread).
const MIN_ROWS: usize = 64;
/// A node in no aggregate.
const NONE: u32 = u32::MAX;

/// An undirected graph in compressed rows.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    /// Node r's neighbours are `neighbors[offsets[r]..offsets[r + 1]]`.
    pub offsets: Vec<usize>,
    /// Neighbours (not the node itself).
    pub neighbors: Vec<u32>,
}

impl Graph {
    /// The mesh graph of `model`: each vertex's bonds (its 1-ring).
    pub fn of_bonds(model: &Model) -> Graph {
        Graph {
            offsets: model.bond_offsets.iter().map(|&o| o as usize).collect(),
            neighbors: model.bond_neighbor.clone(),
        }
    }

    fn nodes(&self) -> usize {
        self.offsets.len() - 1
    }

    fn of(&self, r: usize) -> &[u32] {
        &self.neighbors[self.offsets[r]..self.offsets[r + 1]]
    }

    fn from_rows(rows: Vec<Vec<u32>>) -> Graph {
        let mut offsets = vec![0];
        let mut neighbors = Vec::new();
        for row in rows {
            neighbors.extend(row);
            offsets.push(neighbors.len());
        }
        Graph { offsets, neighbors }
    }
}

/// One level below the finest's matrix: its aggregation and the next level's matrix.
#[derive(Debug, Default)]
struct Level {
    /// Node → its aggregate (a node of the next level), or [`NONE`].
    aggregate: Vec<u32>,
    /// Next-level node → its nodes here.
    member_offsets: Vec<usize>,
    members: Vec<u32>,
    /// For each entry of this level's matrix: the entry of the next level's matrix it adds to.
    coarse_slots: Vec<u32>,
    /// This level's smoother `M⁻¹` per node (setup) …
    smoother: Vec<Mat3>,
    /// … and the cycle's copies in single precision: the smoother and this level's matrix
    /// (level 0's with the extra diagonal folded in), on the pattern of the double one.
    smoother32: Vec<Mat3A>,
    values32: Vec<Mat3A>,
    /// The vectors of the cycle, in single precision (SIMD lanes: `Vec3A`).
    x: Vec<Vec3A>,
    r: Vec<Vec3A>,
    t: Vec<Vec3A>,
}

/// The multigrid hierarchy and its numeric state (module docs).
#[derive(Debug, Default)]
pub struct Multigrid {
    /// Levels 0 (the assembled matrix, passed in) to L−1.
    levels: Vec<Level>,
    /// The matrices of levels 1..=L (`coarse[l − 1]` is level l's).
    coarse: Vec<BlockCsr>,
    /// Extra diagonal blocks of level 0 (self-contact), added to the passed matrix.
    extra: Vec<Sym3>,
    coarsest: Coarsest,
}

/// The coarsest level's direct solve.
#[derive(Debug, Default)]
struct Coarsest {
    /// Cholesky factor of its matrix (row major, lower), or empty when that failed …
    factor: Vec<Real>,
    /// … and then its smoother.
    smoother: Vec<Mat3>,
    /// Its right-hand side and solution, and the solve's scalars.
    r: Vec<Vec3>,
    x: Vec<Vec3>,
    work: Vec<Real>,
}

impl Multigrid {
    /// The hierarchy for a fine matrix pattern `fine`, the mesh graph `graph` and the nodes
    /// left out of the coarse spaces (kinematic vertices).
    pub fn new(fine: &BlockCsr, graph: &Graph, excluded: &[bool]) -> Multigrid {
        let mut levels = Vec::new();
        let mut coarse: Vec<BlockCsr> = Vec::new();
        let mut graph = graph.clone();
        let mut excluded = excluded.to_vec();
        loop {
            let matrix = coarse.last().unwrap_or(fine);
            let n = matrix.rows();
            if n <= COARSEST {
                break;
            }
            let (aggregate, count) = aggregate(&graph, &excluded);
            if count == 0 || count * 10 > n * 9 {
                break;
            }
            let (member_offsets, members) = members_of(&aggregate, count);
            let groups = (&aggregate[..], &member_offsets[..], &members[..]);
            let next_matrix =
                BlockCsr::from_rows(&quotient(groups, |m| matrix.row_columns(m), true));
            let next_graph = Graph::from_rows(quotient(groups, |m| graph.of(m), false));
            let coarse_slots = coarse_slots(matrix, &aggregate, &next_matrix);
            levels.push(Level {
                aggregate,
                member_offsets,
                members,
                coarse_slots,
                smoother: vec![Mat3::ZERO; n],
                smoother32: vec![Mat3A::ZERO; n],
                values32: vec![Mat3A::ZERO; matrix.values.len()],
                x: vec![Vec3A::ZERO; n],
                r: vec![Vec3A::ZERO; n],
                t: vec![Vec3A::ZERO; n],
            });
            coarse.push(next_matrix);
            graph = next_graph;
            excluded = vec![false; count];
        }
        let top = coarse.last().unwrap_or(fine).rows();
        Multigrid {
            levels,
            coarse,
            extra: vec![Sym3::ZERO; fine.rows()],
            coarsest: Coarsest {
                r: vec![Vec3::ZERO; top],
                x: vec![Vec3::ZERO; top],
                work: vec![0.0; 3 * top],
                ..Coarsest::default()
            },
        }
    }

    /// Node counts per level, finest first.
    pub fn sizes(&self, fine: &BlockCsr) -> Vec<usize> {
        std::iter::once(fine.rows())
            .chain(self.coarse.iter().map(|m| m.rows()))
            .collect()
    }

    /// The numeric setup for the matrix `fine + diag(extra)` (`extra(j)`: row j's diagonal
    /// addition): coarse matrices, smoothers and the coarsest factor.
    pub fn setup(&mut self, fine: &BlockCsr, extra: impl Fn(usize) -> Sym3 + Sync) {
        self.extra
            .par_iter_mut()
            .enumerate()
            .for_each(|(j, e)| *e = extra(j));
        for l in 0..self.levels.len() {
            let (done, rest) = self.coarse.split_at_mut(l);
            let matrix = if l == 0 { fine } else { &done[l - 1] };
            let extra = (l == 0).then_some(self.extra.as_slice());
            let level = &mut self.levels[l];
            l1_smoother(matrix, extra, &mut level.smoother);
            galerkin(matrix, extra, level, &mut rest[0]);
            single_precision(matrix, extra, level);
        }
        let top = self.coarse.last().unwrap_or(fine);
        let extra = self.coarse.is_empty().then_some(self.extra.as_slice());
        let c = &mut self.coarsest;
        c.factor = dense_cholesky(top, extra);
        if c.factor.is_empty() {
            // rounding made the coarsest matrix indefinite: one smoothing sweep instead
            c.smoother.resize(top.rows(), Mat3::ZERO);
            l1_smoother(top, extra, &mut c.smoother);
        }
    }

    /// `z = B r`, one V-cycle from zero (module docs).
    pub fn apply(&mut self, fine: &BlockCsr, r: &[Vec3], z: &mut [Vec3]) {
        let depth = self.levels.len();
        if depth == 0 {
            let c = &mut self.coarsest;
            solve_coarsest(&c.factor, &c.smoother, &mut c.work, r, z);
            return;
        }
        self.levels[0]
            .r
            .par_iter_mut()
            .zip(r.par_iter())
            .with_min_len(MIN_ROWS)
            .for_each(|(single, r)| *single = r.as_vec3().into());
        // down: smooth (the first sweep from x = 0 is x = M⁻¹ r), restrict the residual
        for l in 0..depth {
            let matrix = if l == 0 { fine } else { &self.coarse[l - 1] };
            let (here, below) = self.levels.split_at_mut(l + 1);
            let level = &mut here[l];
            let rl = &level.r;
            let (a, smoother, x) = (
                (matrix, &level.values32[..]),
                &level.smoother32,
                &mut level.x,
            );
            x.par_iter_mut()
                .zip(smoother.par_iter().zip(rl.par_iter()))
                .with_min_len(MIN_ROWS)
                .for_each(|(x, (m, r))| *x = *m * *r);
            for _ in 1..SWEEPS {
                sweep(a, smoother, rl, x, &mut level.t);
            }
            residual(a, rl, x, &mut level.t);
            let (t, offsets, members) = (&level.t, &level.member_offsets, &level.members);
            let restrict = |c: usize| {
                members[offsets[c]..offsets[c + 1]]
                    .iter()
                    .map(|&m| t[m as usize])
                    .fold(Vec3A::ZERO, |a, b| a + b)
            };
            match below.first_mut() {
                Some(next) => next
                    .r
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(MIN_ROWS)
                    .for_each(|(c, rc)| *rc = restrict(c)),
                None => self
                    .coarsest
                    .r
                    .iter_mut()
                    .enumerate()
                    .for_each(|(c, rc)| *rc = restrict(c).as_dvec3()),
            }
        }
        let c = &mut self.coarsest;
        solve_coarsest(&c.factor, &c.smoother, &mut c.work, &c.r, &mut c.x);
        // up: prolong the correction, smooth
        for l in (0..depth).rev() {
            let matrix = if l == 0 { fine } else { &self.coarse[l - 1] };
            let (here, below) = self.levels.split_at_mut(l + 1);
            let level = &mut here[l];
            let aggregate = &level.aggregate;
            let coarsest = &self.coarsest.x;
            let next = below.first().map(|next| &next.x);
            let correction = |c: usize| match next {
                Some(x) => x[c],
                None => coarsest[c].as_vec3().into(),
            };
            level
                .x
                .par_iter_mut()
                .enumerate()
                .with_min_len(MIN_ROWS)
                .for_each(|(k, x)| {
                    if aggregate[k] != NONE {
                        *x += correction(aggregate[k] as usize);
                    }
                });
            let a = (matrix, &level.values32[..]);
            for _ in 0..SWEEPS {
                sweep(a, &level.smoother32, &level.r, &mut level.x, &mut level.t);
            }
        }
        z.par_iter_mut()
            .zip(self.levels[0].x.par_iter())
            .with_min_len(MIN_ROWS)
            .for_each(|(z, x)| *z = x.as_dvec3());
    }
}

/// Next-level node → its nodes, as offsets and members, of an aggregation into `count`.
fn members_of(aggregate: &[u32], count: usize) -> (Vec<usize>, Vec<u32>) {
    let mut offsets = vec![0usize; count + 1];
    for &a in aggregate.iter().filter(|a| **a != NONE) {
        offsets[a as usize + 1] += 1;
    }
    for k in 0..count {
        offsets[k + 1] += offsets[k];
    }
    let mut fill = offsets.clone();
    let mut members = vec![0u32; offsets[count]];
    for (node, &a) in aggregate.iter().enumerate().filter(|(_, a)| **a != NONE) {
        members[fill[a as usize]] = node as u32;
        fill[a as usize] += 1;
    }
    (offsets, members)
}

/// Per aggregate, the sorted aggregates its members' `neighbors` belong to (itself included
/// with `keep_self`): the next level's matrix pattern or graph.
fn quotient<'a>(
    (aggregate, offsets, members): (&[u32], &[usize], &[u32]),
    neighbors: impl Fn(usize) -> &'a [u32],
    keep_self: bool,
) -> Vec<Vec<u32>> {
    (0..offsets.len() - 1)
        .map(|c| {
            let mut row: Vec<u32> = members[offsets[c]..offsets[c + 1]]
                .iter()
                .flat_map(|&m| neighbors(m as usize))
                .map(|&k| aggregate[k as usize])
                .filter(|&a| a != NONE && (keep_self || a as usize != c))
                .collect();
            if keep_self {
                row.push(c as u32);
            }
            row.sort_unstable();
            row.dedup();
            row
        })
        .collect()
}

/// For each entry of `matrix`: the entry of the next level's matrix it adds to, or [`NONE`].
fn coarse_slots(matrix: &BlockCsr, aggregate: &[u32], next: &BlockCsr) -> Vec<u32> {
    (0..matrix.rows())
        .flat_map(|r| {
            let a = aggregate[r];
            matrix.row_columns(r).iter().map(move |&c| {
                let b = aggregate[c as usize];
                if a == NONE || b == NONE {
                    return NONE;
                }
                let row = next.row_columns(a as usize);
                (next.offsets[a as usize] + row.binary_search(&b).unwrap()) as u32
            })
        })
        .collect()
}

/// Greedy aggregation of `graph` (module docs): aggregate of each node, and their number.
fn aggregate(graph: &Graph, excluded: &[bool]) -> (Vec<u32>, usize) {
    let n = graph.nodes();
    let mut aggregate = vec![NONE; n];
    let mut count = 0u32;
    let free = |a: &[u32], k: u32| excluded[k as usize] || a[k as usize] == NONE;
    for i in 0..n {
        if excluded[i] || aggregate[i] != NONE {
            continue;
        }
        if graph.of(i).iter().all(|&k| free(&aggregate, k)) {
            aggregate[i] = count;
            for &k in graph.of(i) {
                if !excluded[k as usize] {
                    aggregate[k as usize] = count;
                }
            }
            count += 1;
        }
    }
    // the rest join a neighbouring aggregate of the first pass …
    let first = aggregate.clone();
    for i in 0..n {
        if excluded[i] || aggregate[i] != NONE {
            continue;
        }
        if let Some(&k) = graph.of(i).iter().find(|&&k| first[k as usize] != NONE) {
            aggregate[i] = first[k as usize];
        }
    }
    // … or, with none, form their own
    for i in 0..n {
        if excluded[i] || aggregate[i] != NONE {
            continue;
        }
        aggregate[i] = count;
        for &k in graph.of(i) {
            if !excluded[k as usize] && aggregate[k as usize] == NONE {
                aggregate[k as usize] = count;
            }
        }
        count += 1;
    }
    (aggregate, count as usize)
}

/// A level's matrix in the cycle: its pattern and its single-precision blocks.
type Single<'a> = (&'a BlockCsr, &'a [Mat3A]);

/// `(A x)_r` in single precision.
#[inline]
fn row_product((pattern, values): Single, x: &[Vec3A], r: usize) -> Vec3A {
    let range = pattern.offsets[r]..pattern.offsets[r + 1];
    let mut sum = Vec3A::ZERO;
    for (&c, a) in pattern.columns[range.clone()].iter().zip(&values[range]) {
        sum += *a * x[c as usize];
    }
    sum
}

/// `t = r − A x`.
fn residual(a: Single, r: &[Vec3A], x: &[Vec3A], t: &mut [Vec3A]) {
    t.par_iter_mut()
        .enumerate()
        .with_min_len(MIN_ROWS)
        .for_each(|(k, t)| *t = r[k] - row_product(a, x, k));
}

/// One smoothing sweep `x ← x + M⁻¹ (r − A x)`, written to `t` and swapped into `x`.
fn sweep(a: Single, smoother: &[Mat3A], r: &[Vec3A], x: &mut Vec<Vec3A>, t: &mut Vec<Vec3A>) {
    let old = &*x;
    t.par_iter_mut()
        .enumerate()
        .with_min_len(MIN_ROWS)
        .for_each(|(k, t)| {
            let d = r[k] - row_product(a, old, k);
            *t = old[k] + smoother[k] * d;
        });
    std::mem::swap(x, t);
}

/// The cycle's single-precision copies of a level's smoother and matrix (`extra` folded
/// into the diagonal blocks).
fn single_precision(matrix: &BlockCsr, extra: Option<&[Sym3]>, level: &mut Level) {
    level
        .smoother32
        .par_iter_mut()
        .zip(level.smoother.par_iter())
        .for_each(|(s, m)| *s = m.as_mat3().into());
    let mut rows = split_by(&mut level.values32, &matrix.offsets);
    rows.par_iter_mut().enumerate().for_each(|(r, row)| {
        let range = matrix.offsets[r]..matrix.offsets[r + 1];
        for (v, a) in row.iter_mut().zip(&matrix.values[range]) {
            *v = a.as_mat3().into();
        }
        if let Some(e) = extra {
            let d = matrix.diagonal[r] - matrix.offsets[r];
            row[d] = (matrix.values[matrix.diagonal[r]] + e[r].to_mat3())
                .as_mat3()
                .into();
        }
    });
}

/// The l1 block-Jacobi smoother `M⁻¹` (module docs).
fn l1_smoother(matrix: &BlockCsr, extra: Option<&[Sym3]>, out: &mut [Mat3]) {
    out.par_iter_mut()
        .enumerate()
        .with_min_len(64)
        .for_each(|(r, m)| {
            let range = matrix.offsets[r]..matrix.offsets[r + 1];
            let d = matrix.diagonal[r];
            let mut l1 = Vec3::ZERO;
            for k in range.filter(|&k| k != d) {
                let a = matrix.values[k].transpose(); // rows as columns
                l1 += a.x_axis.abs() + a.y_axis.abs() + a.z_axis.abs();
            }
            let mut block = matrix.values[d] + Mat3::from_diagonal(l1);
            if let Some(e) = extra {
                block += e[r].to_mat3();
            }
            *m = if block.determinant().abs() > 0.0 {
                block.inverse()
            } else {
                Mat3::ZERO
            };
        });
}

/// The next level's matrix `Pᵀ A P` (module docs).
fn galerkin(matrix: &BlockCsr, extra: Option<&[Sym3]>, level: &Level, next: &mut BlockCsr) {
    let (offsets, members) = (&level.member_offsets, &level.members);
    let slots = &level.coarse_slots;
    let next_offsets = next.offsets.clone();
    let mut rows = split_by(&mut next.values, &next_offsets);
    rows.par_iter_mut().enumerate().for_each(|(c, row)| {
        row.fill(Mat3::ZERO);
        let base = next_offsets[c];
        for &m in &members[offsets[c]..offsets[c + 1]] {
            let m = m as usize;
            let range = matrix.offsets[m]..matrix.offsets[m + 1];
            for (&slot, block) in slots[range.clone()].iter().zip(&matrix.values[range]) {
                if slot != NONE {
                    row[slot as usize - base] += *block;
                }
            }
            if let Some(e) = extra {
                let d = slots[matrix.diagonal[m]] as usize - base;
                row[d] += e[m].to_mat3();
            }
        }
    });
}

/// Lower Cholesky factor (row major) of the dense form of `matrix + diag(extra)`, or empty
/// when a pivot is not positive.
fn dense_cholesky(matrix: &BlockCsr, extra: Option<&[Sym3]>) -> Vec<Real> {
    let n = 3 * matrix.rows();
    let mut a = vec![0.0; n * n];
    for r in 0..matrix.rows() {
        for k in matrix.offsets[r]..matrix.offsets[r + 1] {
            let c = matrix.columns[k] as usize;
            let mut block = matrix.values[k];
            if let (Some(e), true) = (extra, c == r) {
                block += e[r].to_mat3();
            }
            for (q, col) in [block.x_axis, block.y_axis, block.z_axis]
                .iter()
                .enumerate()
            {
                for p in 0..3 {
                    a[(3 * r + p) * n + 3 * c + q] = col[p];
                }
            }
        }
    }
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Vec::new();
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    a
}

/// `x = A⁻¹ b` on the coarsest level: by the factor of [`dense_cholesky`] (`work`: its
/// `3N` scalars), or one smoothing sweep where the factor failed.
fn solve_coarsest(
    factor: &[Real],
    smoother: &[Mat3],
    work: &mut [Real],
    b: &[Vec3],
    x: &mut [Vec3],
) {
    if factor.is_empty() {
        for ((x, m), b) in x.iter_mut().zip(smoother).zip(b) {
            *x = *m * *b;
        }
        return;
    }
    let n = 3 * b.len();
    for (w, v) in work.chunks_exact_mut(3).zip(b) {
        w.copy_from_slice(&v.to_array());
    }
    for i in 0..n {
        let mut s = work[i];
        for k in 0..i {
            s -= factor[i * n + k] * work[k];
        }
        work[i] = s / factor[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = work[i];
        for k in i + 1..n {
            s -= factor[k * n + i] * work[k];
        }
        work[i] = s / factor[i * n + i];
    }
    for (v, c) in x.iter_mut().zip(work.chunks_exact(3)) {
        *v = Vec3::new(c[0], c[1], c[2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::hanging_cloth_model;
    use crate::solver::assembly::Assembly;
    use crate::solver::hessian::tests::displacement;
    use crate::solver::kernels::{newton_terms, NeighborTerms, VertexHessian};

    /// The Newton system of a `n × n` hanging cloth, stretched by 5 % and rippled, at step `h`.
    fn system(n: usize, h: Real) -> (Model, Assembly) {
        let (model, _) = hanging_cloth_model(n, 5000.0, 1.0, 0.2);
        let v = model.vertex_count();
        let y: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| Vec3::new(p.x * 1.05, p.y, 0.01 * (9.0 * p.x).sin()))
            .collect();
        let mut hessian = vec![VertexHessian::default(); v];
        let terms: Vec<NeighborTerms> = (0..v)
            .map(|i| newton_terms(&model, &y, i, &mut hessian[i]).0)
            .collect();
        let mut assembly = Assembly::new(&model);
        assembly.assemble(&model, &model.masses, &y, &hessian, &terms, h * h);
        (model, assembly)
    }

    fn hierarchy(model: &Model, assembly: &Assembly) -> Multigrid {
        let graph = Graph::of_bonds(model);
        let mut multigrid = Multigrid::new(&assembly.matrix, &graph, &model.kinematic);
        multigrid.setup(&assembly.matrix, |_| Sym3::ZERO);
        multigrid
    }

    fn dot(a: &[Vec3], b: &[Vec3]) -> Real {
        a.iter().zip(b).map(|(p, q)| p.dot(*q)).sum()
    }

    /// Free-vertex part of a random vector (CG's vectors are zero at kinematic vertices).
    fn free_random(model: &Model, seed: u64) -> Vec<Vec3> {
        let mut v = displacement(model.vertex_count(), seed);
        for (v, &k) in v.iter_mut().zip(&model.kinematic) {
            if k {
                *v = Vec3::ZERO;
            }
        }
        v
    }

    /// PCG iterations to reduce `‖b − A x‖` by 1e-8.
    fn pcg_iterations(
        matrix: &BlockCsr,
        b: &[Vec3],
        mut precondition: impl FnMut(&[Vec3], &mut [Vec3]),
    ) -> usize {
        let n = b.len();
        let (mut x, mut r) = (vec![Vec3::ZERO; n], b.to_vec());
        let (mut z, mut ap) = (vec![Vec3::ZERO; n], vec![Vec3::ZERO; n]);
        precondition(&r, &mut z);
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let target = 1e-8 * dot(b, b).sqrt();
        for k in 1..=2000 {
            matrix.multiply(&p, &mut ap);
            let a = rz / dot(&p, &ap);
            for j in 0..n {
                x[j] += p[j] * a;
                r[j] -= ap[j] * a;
            }
            if dot(&r, &r).sqrt() <= target {
                return k;
            }
            precondition(&r, &mut z);
            let next = dot(&r, &z);
            for j in 0..n {
                p[j] = z[j] + p[j] * (next / rz);
            }
            rz = next;
        }
        usize::MAX
    }

    #[test]
    fn the_cycle_is_symmetric_positive_definite() {
        let (model, assembly) = system(24, 1.0 / 60.0);
        let mut multigrid = hierarchy(&model, &assembly);
        let sizes = multigrid.sizes(&assembly.matrix);
        assert!(sizes.len() >= 2, "levels {sizes:?}");
        assert!(*sizes.last().unwrap() <= COARSEST, "levels {sizes:?}");
        let n = model.vertex_count();
        let (u, v) = (free_random(&model, 1), free_random(&model, 2));
        let (mut bu, mut bv) = (vec![Vec3::ZERO; n], vec![Vec3::ZERO; n]);
        multigrid.apply(&assembly.matrix, &u, &mut bu);
        multigrid.apply(&assembly.matrix, &v, &mut bv);
        let (ubv, vbu) = (dot(&u, &bv), dot(&v, &bu));
        // the cycle runs in single precision: symmetric to its rounding (1e-7 seen)
        assert!(
            (ubv - vbu).abs() <= 1e-5 * ubv.abs().max(vbu.abs()),
            "{ubv} vs {vbu}"
        );
        for seed in 3..8 {
            let w = free_random(&model, seed);
            let mut bw = vec![Vec3::ZERO; n];
            multigrid.apply(&assembly.matrix, &w, &mut bw);
            assert!(dot(&w, &bw) > 0.0);
        }
    }

    #[test]
    fn cuts_the_cg_iterations_of_a_stiff_cloth_and_grows_slower_with_resolution() {
        // block Jacobi's count grows like the mesh's inverse spacing; one V-cycle per
        // iteration needs several times fewer, and grows less from 20² to 40² vertices
        let mut counts = Vec::new();
        for n in [20, 40] {
            let (model, assembly) = system(n, 1.0 / 60.0);
            let b = free_random(&model, 9);
            let m = &assembly.matrix;
            let inverse: Vec<Mat3> = (0..m.rows())
                .map(|r| m.values[m.diagonal[r]].inverse())
                .collect();
            let jacobi = pcg_iterations(m, &b, |r, z| {
                for ((z, r), d) in z.iter_mut().zip(r).zip(&inverse) {
                    *z = *d * *r;
                }
            });
            let mut multigrid = hierarchy(&model, &assembly);
            let cycle = pcg_iterations(m, &b, |r, z| multigrid.apply(m, r, z));
            counts.push((jacobi, cycle));
        }
        let [(j20, m20), (j40, m40)] = [counts[0], counts[1]];
        assert!(
            m20 * 3 <= j20 && m40 * 3 <= j40,
            "(block Jacobi, multigrid): {counts:?}"
        );
        assert!(
            (m40 as Real / m20 as Real) < (j40 as Real / j20 as Real),
            "(block Jacobi, multigrid): {counts:?}"
        );
    }
}
