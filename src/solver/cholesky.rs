//! `solver.preconditioner = "cholesky"`: a sparse Cholesky factor `L Lᵀ` of `newton-pcg`'s
//! assembled system `A = M + ĥ² H` ([`super::assembly`]) plus the iterate's diagonal obstacle
//! and self-contact blocks, as CG's preconditioner `B = (L Lᵀ)⁻¹`.
//!
//! The pattern is the assembly's, fixed per model: its symbolic analysis (a fill-reducing
//! ordering, [`super::ordering`], and the supernodal structure, faer) is done once, and each set-up
//! of the step's system (where multigrid would set up its hierarchy) is one numeric
//! factorization into the same buffers. In the step that sets it up, CG's product is that same
//! assembled matrix with the iterate's obstacle blocks and self-contact terms, so where these
//! did not change since the set-up the preconditioned system is the identity and CG stops
//! after one iteration; else it corrects for what changed. A later step that holds the factor
//! assembles nothing: its product is the matrix-free one ([`super::projected_newton`]). The
//! factorization and the solves run on one thread (`Par::Seq`), so the result has the same
//! bits on any thread count.

use super::assembly::BlockCsr;
use super::ordering::nested_dissection;
use crate::math::{Real, Sym3, Vec3};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{LltParams, LltRegularization};
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side, Spec};

/// The factor's scalar: `f32` for CG's preconditioner (the default), `f64` where the factor
/// solves a system exactly (the patch-test weights' Gauss–Newton steps, `model::weights`).
pub trait Scalar: faer::traits::RealField + Copy {
    /// `x` rounded to the scalar.
    fn from_real(x: Real) -> Self;
    /// The scalar as a `Real`.
    fn to_real(self) -> Real;
}

impl Scalar for f32 {
    fn from_real(x: Real) -> Self {
        x as f32
    }
    fn to_real(self) -> Real {
        self as Real
    }
}

impl Scalar for f64 {
    fn from_real(x: Real) -> Self {
        x
    }
    fn to_real(self) -> Real {
        self
    }
}

/// One thread: the same bits on any thread count (two threads factorized 8.0 → 9.0 ms
/// and solved no faster on drop2500's 7,500 unknowns).
const PAR: Par = Par::Seq;

/// The nested dissection is taken where its factor has at most this fraction of AMD's
/// nonzeros. A dissection that fills only a little less ran slower, factor and solves alike:
/// cloth-over-ball (2.47M against 2.60M nonzeros, fewer flops too) 6–18 % slower in two pairs
/// of runs, drop2500 (1.530M against 1.535M) the same or slower; the skirts (13.1M against
/// 19.7M, 1.18M against 1.41M) 1.1–1.46× faster (docs/scenes.md).
const DISSECTION_FILL: f64 = 0.9;

/// Which fill-reducing ordering a factor was built on ([`SparseCholesky::new`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ordering {
    /// faer's approximate minimum degree on the scalar pattern.
    Amd,
    /// METIS's nested dissection of the block graph ([`nested_dissection`]).
    NestedDissection,
}

/// The factor of one assembled pattern (module docs), in single precision unless `T` says.
pub struct SparseCholesky<T: Scalar = f32> {
    /// The scalar upper triangle of `A` in compressed columns (`3 × rows` columns).
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<T>,
    /// For each scalar value: its block entry in the `BlockCsr` and the position within the
    /// block's column-major array.
    source: Vec<(u32, u8)>,
    /// Each block row's diagonal scalar values (upper triangle, column-major: `(0,0)`,
    /// `(0,1)`, `(1,1)`, `(0,2)`, `(1,2)`, `(2,2)`).
    diagonal: Vec<[u32; 6]>,
    symbolic: SymbolicCholesky<usize>,
    /// The fill-reducing ordering the factor was built on.
    pub ordering: Ordering,
    factor: Vec<T>,
    /// Whether `factor` holds a factorization (false after one met a non-positive pivot).
    pub valid: bool,
    scratch: MemBuffer,
    rhs: Vec<T>,
}

impl<T: Scalar> SparseCholesky<T> {
    /// The symbolic analysis of `matrix`'s pattern under AMD and under the block graph's
    /// nested dissection, keeping the dissection where its factor has at most
    /// [`DISSECTION_FILL`] of AMD's nonzeros; `None` if faer refuses both (out of memory).
    pub fn new(matrix: &BlockCsr) -> Option<SparseCholesky<T>> {
        Self::with_dissection_fill(matrix, DISSECTION_FILL)
    }

    /// [`Self::new`] with the dissection taken where its fill is at most `fill` of AMD's.
    fn with_dissection_fill(matrix: &BlockCsr, fill: f64) -> Option<SparseCholesky<T>> {
        let rows = matrix.rows();
        let n = 3 * rows;
        let (mut col_ptr, mut row_idx, mut source) = (vec![0], Vec::new(), Vec::new());
        let mut diagonal = vec![[0u32; 6]; rows];
        // column 3c + d of the upper triangle: block row c's entries (r, c) with r ≤ c, by
        // symmetry A[3r + e, 3c + d] = A_cr[d, e], the column-major element 3e + d
        for (c, slots) in diagonal.iter_mut().enumerate() {
            for d in 0..3 {
                for k in matrix.offsets[c]..matrix.offsets[c + 1] {
                    let r = matrix.columns[k] as usize;
                    if r > c {
                        break;
                    }
                    let last = if r == c { d } else { 2 };
                    for e in 0..=last {
                        if r == c {
                            slots[d * (d + 1) / 2 + e] = row_idx.len() as u32;
                        }
                        row_idx.push(3 * r + e);
                        source.push((k as u32, (3 * e + d) as u8));
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let analyse = |ordering: SymmetricOrdering<'_, usize>| {
            factorize_symbolic_cholesky(pattern, Side::Upper, ordering, Default::default()).ok()
        };
        // AMD, or the block graph's nested dissection with each vertex's three unknowns kept
        // together ([`super::ordering`]) where it fills clearly less
        let amd = analyse(SymmetricOrdering::Amd);
        let dissected = nested_dissection(matrix).and_then(|order| {
            let forward: Vec<usize> = order.iter().flat_map(|&v| 3 * v..3 * v + 3).collect();
            let mut inverse = vec![0; n];
            for (k, &j) in forward.iter().enumerate() {
                inverse[j] = k;
            }
            analyse(SymmetricOrdering::Custom(PermRef::new_checked(
                &forward, &inverse, n,
            )))
        });
        let (symbolic, ordering) = match (amd, dissected) {
            (Some(a), Some(d)) if (d.len_val() as f64) <= fill * a.len_val() as f64 => {
                (d, Ordering::NestedDissection)
            }
            (Some(a), _) => (a, Ordering::Amd),
            (None, Some(d)) => (d, Ordering::NestedDissection),
            (None, None) => return None,
        };
        let params = Spec::<LltParams, T>::default();
        let scratch = MemBuffer::try_new(StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<T>(PAR, params),
            symbolic.solve_in_place_scratch::<T>(1, PAR),
        ]))
        .ok()?;
        Some(SparseCholesky {
            values: vec![T::from_real(0.0); row_idx.len()],
            factor: vec![T::from_real(0.0); symbolic.len_val()],
            col_ptr,
            row_idx,
            source,
            diagonal,
            symbolic,
            ordering,
            valid: false,
            scratch,
            rhs: vec![T::from_real(0.0); n],
        })
    }

    /// Factorizes `matrix + diag(extra)` (`extra(j)`: block row j's diagonal addition); false
    /// (and [`Self::valid`] false) where a pivot is not positive.
    pub fn factorize(&mut self, matrix: &BlockCsr, extra: impl Fn(usize) -> Sym3) -> bool {
        for (v, &(k, e)) in self.values.iter_mut().zip(&self.source) {
            *v = T::from_real(matrix.values[k as usize].as_ref()[e as usize]);
        }
        for (j, slots) in self.diagonal.iter().enumerate() {
            let x = extra(j);
            let add = [x.xx, x.xy, x.yy, x.xz, x.yz, x.zz];
            for (&s, a) in slots.iter().zip(add) {
                self.values[s as usize] += T::from_real(a);
            }
        }
        let n = self.rhs.len();
        let a = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(n, n, &self.col_ptr, None, &self.row_idx),
            &self.values,
        );
        self.valid = self
            .symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                a,
                Side::Upper,
                LltRegularization::default(),
                PAR,
                MemStack::new(&mut self.scratch),
                Default::default(),
            )
            .is_ok();
        self.valid
    }

    /// `z = (L Lᵀ)⁻¹ r`.
    pub fn solve(&mut self, r: &[Vec3], z: &mut [Vec3]) {
        for (x, r) in self.rhs.chunks_exact_mut(3).zip(r) {
            for (x, r) in x.iter_mut().zip(r.to_array()) {
                *x = T::from_real(r);
            }
        }
        let n = self.rhs.len();
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.rhs, n, 1),
            PAR,
            MemStack::new(&mut self.scratch),
        );
        for (z, x) in z.iter_mut().zip(self.rhs.chunks_exact(3)) {
            *z = Vec3::new(x[0].to_real(), x[1].to_real(), x[2].to_real());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Mat3;

    /// A random SPD block matrix on a path of `rows` block rows (tridiagonal blocks).
    fn path_matrix(rows: usize) -> BlockCsr {
        let pattern: Vec<Vec<u32>> = (0..rows)
            .map(|r| {
                (r.saturating_sub(1)..(r + 2).min(rows))
                    .map(|c| c as u32)
                    .collect()
            })
            .collect();
        random_spd(&pattern)
    }

    /// A `width × length` strip whose vertices couple within two rings (as peridynamic bonds
    /// do), wrapped along its length like the skirt's annulus.
    fn strip_matrix(width: usize, length: usize) -> BlockCsr {
        let pattern: Vec<Vec<u32>> = (0..width * length)
            .map(|v| {
                let (i, j) = ((v % width) as isize, (v / width) as isize);
                let mut row: Vec<u32> = (-2..=2isize)
                    .flat_map(|di| (-2..=2isize).map(move |dj| (i + di, j + dj)))
                    .filter(|&(a, _)| (0..width as isize).contains(&a))
                    .map(|(a, b)| (a + b.rem_euclid(length as isize) * width as isize) as u32)
                    .collect();
                row.sort();
                row.dedup();
                row
            })
            .collect();
        random_spd(&pattern)
    }

    /// A random symmetric block matrix on a symmetric `pattern`, its diagonal blocks large
    /// enough to make it positive definite.
    fn random_spd(pattern: &[Vec<u32>]) -> BlockCsr {
        let rows = pattern.len();
        let mut m = BlockCsr::from_rows(pattern);
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as Real / (1u64 << 53) as Real) - 0.5
        };
        // off-diagonal blocks B (r, r+1) and Bᵀ (r+1, r); diagonal 8 I + a symmetric part
        for r in 0..rows {
            for k in m.offsets[r]..m.offsets[r + 1] {
                let c = m.columns[k] as usize;
                if c > r {
                    let b = Mat3::from_cols_array(&std::array::from_fn(|_| next()));
                    m.values[k] = b;
                    let back = m.offsets[c]
                        + m.row_columns(c)
                            .iter()
                            .position(|&x| x as usize == r)
                            .unwrap();
                    m.values[back] = b.transpose();
                }
            }
            let s = Mat3::from_cols_array(&std::array::from_fn(|_| next()));
            let width = m.row_columns(r).len() as Real;
            m.values[m.diagonal[r]] = Mat3::IDENTITY * 4.0 * width + s + s.transpose();
        }
        m
    }

    #[test]
    fn the_factor_solves_the_block_system_with_its_extra_diagonal() {
        let m = path_matrix(40);
        let mut chol = SparseCholesky::<f32>::new(&m).unwrap();
        let extra = |j: usize| Sym3 {
            xx: 1.0 + j as Real * 0.1,
            yy: 2.0,
            zz: 3.0,
            xy: 0.3,
            xz: -0.2,
            yz: 0.1,
        };
        assert!(chol.factorize(&m, extra));
        let x: Vec<Vec3> = (0..40)
            .map(|i| Vec3::new(i as Real, 1.0 - i as Real * 0.5, (i as Real).sin()))
            .collect();
        let mut b = vec![Vec3::ZERO; 40];
        m.multiply(&x, &mut b);
        for (j, b) in b.iter_mut().enumerate() {
            *b += extra(j).to_mat3() * x[j];
        }
        let mut solved = vec![Vec3::ZERO; 40];
        chol.solve(&b, &mut solved);
        // a single-precision factor: the solve to ~1e-6 of the solution's size
        let size = x.iter().map(|x| x.length()).fold(0.0, Real::max);
        for (s, x) in solved.iter().zip(&x) {
            assert!((*s - *x).length() < 1e-5 * size, "{s} vs {x}");
        }
    }

    /// On a wrapped strip the factor solves the unpermuted system under either ordering, and
    /// keeps AMD where the dissection fills less by less than the margin (this strip: 0.96 of
    /// AMD's nonzeros).
    #[test]
    fn a_strip_is_solved_on_either_ordering_and_keeps_amd_within_the_margin() {
        let m = strip_matrix(12, 150);
        let rows = m.rows();
        let x: Vec<Vec3> = (0..rows)
            .map(|i| Vec3::new((i as Real * 0.3).cos(), 1.0, (i as Real).sin()))
            .collect();
        let mut b = vec![Vec3::ZERO; rows];
        m.multiply(&x, &mut b);
        let mut fills = Vec::new();
        for (fill, ordering) in [
            (0.0, Ordering::Amd),
            (Real::INFINITY, Ordering::NestedDissection),
        ] {
            let mut chol = SparseCholesky::<f32>::with_dissection_fill(&m, fill).unwrap();
            assert_eq!(chol.ordering, ordering);
            fills.push(chol.symbolic.len_val() as f64);
            assert!(chol.factorize(&m, |_| Sym3::ZERO));
            let mut solved = vec![Vec3::ZERO; rows];
            chol.solve(&b, &mut solved);
            for (s, x) in solved.iter().zip(&x) {
                assert!((*s - *x).length() < 2e-5, "{ordering:?}: {s} vs {x}");
            }
        }
        let ratio = fills[1] / fills[0];
        assert!(ratio < 1.0 && ratio > DISSECTION_FILL, "{ratio}");
        assert_eq!(
            SparseCholesky::<f32>::new(&m).unwrap().ordering,
            Ordering::Amd
        );
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let mut m = path_matrix(10);
        m.values[m.diagonal[4]] = -Mat3::IDENTITY;
        let mut chol = SparseCholesky::<f32>::new(&m).unwrap();
        assert!(!chol.factorize(&m, |_| Sym3::ZERO));
        assert!(!chol.valid);
    }
}
