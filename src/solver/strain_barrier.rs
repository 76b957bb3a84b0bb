//! The strain limit in `newton-pcg`'s potential (issue #14, item 7): C-IPC's barrier on the
//! principal stretches of each triangle of a limited membrane,
//! `E_L(y) = Σ_t A_t Σ_{k=1,2} Ψ_L(σ_k(F_t))` with `F_t = [y₁ − y₀, y₂ − y₀] D_m⁻¹` the triangle's
//! 3×2 deformation gradient (`D_m` its rest edges in a frame of its plane, `A_t` its rest area)
//! and `Ψ_L` the barrier of [`crate::material::StretchBarrier`], singular at the limit itself.
//!
//! - The stretches are those the guarantee measures ([`super::strain_limit`]), so a step that
//!   the line search keeps inside its bounds needs no pull-back.
//! - Gradient: `∂σ_k/∂F = u_k v_kᵀ` (`F v_k = σ_k u_k`), so vertex `j` of the triangle gets
//!   `∂σ_k/∂y_j = c_kj u_k` with `c_k = (−w₁ − w₂, w₁, w₂)`, `w = D_m⁻¹ v_k`: one direction and
//!   three coefficients per stretch, like a contact pair's `c n`.
//! - Hessian: the analytic eigensystem of `Σ_k Ψ_L(σ_k(F))` in `F` (Smith, de Goes, Kim 2019,
//!   for a 3×2 `F`), each eigenvalue clamped at zero (PSD): the stretch modes `u_k v_kᵀ` with
//!   `Ψ_L″(σ_k)`; the twist `(u₁v₂ᵀ − u₂v₁ᵀ)/√2` with `(Ψ_L′(σ₁) + Ψ_L′(σ₂))/(σ₁ + σ₂)`; the flip
//!   `(u₁v₂ᵀ + u₂v₁ᵀ)/√2` with the divided difference `(Ψ_L′(σ₁) − Ψ_L′(σ₂))/(σ₁ − σ₂)`; and the
//!   out-of-plane `n v_kᵀ` with `Ψ_L′(σ_k)/σ_k`. A mode `a bᵀ` moves vertex `j` along `c_j(b) a`,
//!   `c(b) = (−w₁ − w₂, w₁, w₂)`, `w = D_m⁻¹ b`. The stretch modes alone (Gauss–Newton) miss the
//!   barrier's tension stiffness: a cloth held at its limit then converged by halves, 30
//!   iterations per step. In the CG product and, its diagonal blocks, in the preconditioner.
//! - Line search: a trial that takes a triangle from inside its bounds to outside is refused
//!   ([`StrainBarrier::trial_energy`]); `Ψ_L` continues as its Taylor expansion just inside
//!   the bound, so a triangle that starts a step outside (a moving handle stretched it) has a
//!   finite energy that pushes it back.
//!
//! Sums run in triangle order (deterministic on any thread count).

use crate::material::StretchBarrier;
use crate::math::{Real, Sym3, Vec3};
use crate::model::Model;
use rayon::prelude::*;

/// One limited triangle: vertices, `D_m⁻¹` (upper triangular, `[[p, q], [0, r]]`), rest area,
/// its membrane's barrier and bounds.
#[derive(Clone, Copy, Debug)]
struct Triangle {
    vertices: [u32; 3],
    inverse: (Real, Real, Real),
    area: Real,
    barrier: StretchBarrier,
    bounds: (Real, Real),
}

/// Most Hessian modes of a triangle (two stretches, twist, flip, two out of plane).
const MODES: usize = 6;

/// Per triangle at an iterate: the energy gradient per vertex, the Hessian's modes (per
/// vertex) and their clamped eigenvalues (`A ×`, zero for an unused mode), the energy, and
/// whether the triangle is inside its bounds.
#[derive(Clone, Copy, Debug, Default)]
struct Terms {
    gradient: [Vec3; 3],
    modes: [[Vec3; 3]; MODES],
    weights: [Real; MODES],
    energy: Real,
    inside: bool,
}

/// The limited triangles and their terms at the current iterate (module docs).
#[derive(Clone, Debug, Default)]
pub struct StrainBarrier {
    triangles: Vec<Triangle>,
    terms: Vec<Terms>,
    /// The triangles whose barrier acts at the iterate (the forces', blocks' and products'
    /// loops run over these alone).
    active: Vec<u32>,
    /// `Σ_t A_t Σ_k Ψ_L(σ_k)` at the iterate [J].
    pub energy: Real,
}

/// The principal stretches, right singular vectors and left ones of the 3×2 `F = [f₁ f₂]`.
#[inline]
fn singular(f1: Vec3, f2: Vec3) -> ([Real; 2], [[Real; 2]; 2], [Vec3; 2]) {
    let (a, b, c) = (f1.dot(f1), f1.dot(f2), f2.dot(f2));
    let half = 0.5 * (a - c);
    let root = (half * half + b * b).sqrt();
    let mean = 0.5 * (a + c);
    let lambda = [mean + root, (mean - root).max(0.0)];
    // the eigenvector of FᵀF for the largest eigenvalue (a stable branch), its normal the other
    let v0 = if root <= 1e-14 * mean.abs() {
        [1.0, 0.0]
    } else if a >= c {
        let (x, y) = (lambda[0] - c, b);
        let n = (x * x + y * y).sqrt();
        [x / n, y / n]
    } else {
        let (x, y) = (b, lambda[0] - a);
        let n = (x * x + y * y).sqrt();
        [x / n, y / n]
    };
    let v = [v0, [-v0[1], v0[0]]];
    let sigma = lambda.map(Real::sqrt);
    let u = [0, 1].map(|k| {
        let fv = f1 * v[k][0] + f2 * v[k][1];
        if sigma[k] > 1e-12 {
            fv / sigma[k]
        } else {
            Vec3::ZERO
        }
    });
    (sigma, v, u)
}

impl Triangle {
    /// `F`'s columns at `y`.
    #[inline]
    fn gradient_columns(&self, y: impl Fn(u32) -> Vec3) -> (Vec3, Vec3) {
        let [a, b, c] = self.vertices.map(y);
        let (d1, d2) = (b - a, c - a);
        let (p, q, r) = self.inverse;
        (d1 * p, d1 * q + d2 * r)
    }

    #[inline]
    fn admits(&self, sigma: [Real; 2]) -> bool {
        sigma[1] >= self.bounds.0 && sigma[0] <= self.bounds.1
    }

    fn terms(&self, y: impl Fn(u32) -> Vec3) -> Terms {
        let (f1, f2) = self.gradient_columns(y);
        let (sigma, v, u) = singular(f1, f2);
        let (p, q, r) = self.inverse;
        let mut t = Terms {
            inside: self.admits(sigma),
            ..Default::default()
        };
        let b = [0, 1].map(|k| self.barrier.terms(sigma[k]));
        t.energy = self.area * (b[0].0 + b[1].0);
        if b[0].1 == 0.0 && b[1].1 == 0.0 && b[0].2 == 0.0 && b[1].2 == 0.0 {
            return t;
        }
        // c(b) of the module docs for b = v_k
        let c = [0, 1].map(|k| {
            let w = (p * v[k][0] + q * v[k][1], r * v[k][1]);
            [-w.0 - w.1, w.0, w.1]
        });
        let mode = |a: Vec3, k: usize| [0, 1, 2].map(|j| a * c[k][j]);
        t.gradient =
            [0, 1, 2].map(|j| (u[0] * (b[0].1 * c[0][j]) + u[1] * (b[1].1 * c[1][j])) * self.area);
        let normal = u[0].cross(u[1]);
        let sum = sigma[0] + sigma[1];
        let gap = sigma[0] - sigma[1];
        let flip = if gap > 1e-8 * sum {
            (b[0].1 - b[1].1) / gap
        } else {
            0.5 * (b[0].2 + b[1].2)
        };
        let half = std::f64::consts::FRAC_1_SQRT_2;
        let (m12, m21) = (mode(u[0], 1), mode(u[1], 0));
        let modes: [([Vec3; 3], Real); MODES] = [
            (mode(u[0], 0), b[0].2),
            (mode(u[1], 1), b[1].2),
            (
                [0, 1, 2].map(|j| (m12[j] - m21[j]) * half),
                (b[0].1 + b[1].1) / sum,
            ),
            ([0, 1, 2].map(|j| (m12[j] + m21[j]) * half), flip),
            (mode(normal, 0), b[0].1 / sigma[0]),
            (mode(normal, 1), b[1].1 / sigma[1].max(1e-12)),
        ];
        for (m, (g, w)) in modes.into_iter().enumerate() {
            let w = self.area * w;
            if w > 0.0 && w.is_finite() {
                t.modes[m] = g;
                t.weights[m] = w;
            }
        }
        t
    }
}

impl StrainBarrier {
    /// The triangles of the limited membranes of `model` (`None` without a strain limit).
    pub fn new(model: &Model) -> Option<Self> {
        let triangles: Vec<Triangle> = model
            .triangles
            .iter()
            .filter_map(|t| {
                let membrane = model.membrane(t[0] as usize);
                let barrier = membrane.barrier?;
                let [x0, x1, x2] = t.map(|v| model.rest_positions[v as usize]);
                let (e1, e2) = (x1 - x0, x2 - x0);
                let a = e1.length();
                let normal = e1.cross(e2);
                if a <= 0.0 || normal.length() <= 1e-12 * a * a {
                    return None; // a degenerate rest triangle has no stretch to limit
                }
                let t1 = e1 / a;
                let t2 = normal.normalize().cross(t1);
                let (b, c) = (e2.dot(t1), e2.dot(t2));
                let (lo, hi) = membrane.strain_limit.bounds();
                Some(Triangle {
                    vertices: *t,
                    inverse: (1.0 / a, -b / (a * c), 1.0 / c),
                    area: 0.5 * a * c,
                    barrier,
                    bounds: (lo, hi),
                })
            })
            .collect();
        (!triangles.is_empty()).then(|| StrainBarrier {
            terms: vec![Terms::default(); triangles.len()],
            active: Vec::new(),
            triangles,
            energy: 0.0,
        })
    }

    /// The terms at the iterate `y`.
    pub fn evaluate(&mut self, y: &[Vec3]) {
        let triangles = &self.triangles;
        self.terms
            .par_iter_mut()
            .zip(triangles.par_iter())
            .for_each(|(t, tri)| *t = tri.terms(|v| y[v as usize]));
        self.energy = self.terms.iter().map(|t| t.energy).sum();
        self.active.clear();
        self.active
            .extend((0..self.terms.len() as u32).filter(|&k| {
                let t = &self.terms[k as usize];
                t.weights.iter().any(|&w| w != 0.0) || t.gradient.iter().any(|g| *g != Vec3::ZERO)
            }));
    }

    /// The acting triangles with their terms.
    fn acting(&self) -> impl Iterator<Item = (&Triangle, &Terms)> {
        self.active
            .iter()
            .map(|&k| (&self.triangles[k as usize], &self.terms[k as usize]))
    }

    /// The barrier's energy at the line-search trial `y` [J], or `None` where the trial takes
    /// a triangle that is inside its bounds at the iterate outside them.
    pub fn trial_energy(&self, y: &[Vec3]) -> Option<Real> {
        let energies: Option<Vec<Real>> = self
            .triangles
            .par_iter()
            .zip(self.terms.par_iter())
            .map(|(tri, now)| {
                let (f1, f2) = tri.gradient_columns(|v| y[v as usize]);
                let (sigma, _, _) = singular(f1, f2);
                if now.inside && !tri.admits(sigma) {
                    return None;
                }
                Some(tri.area * (tri.barrier.terms(sigma[0]).0 + tri.barrier.terms(sigma[1]).0))
            })
            .collect();
        energies.map(|e| e.iter().sum())
    }

    /// Adds `−h² ∂E_L/∂y` to `r` (the step residual `−∇G`); kinematic vertices untouched.
    pub fn add_forces(&self, model: &Model, h2: Real, r: &mut [Vec3]) {
        for (tri, t) in self.acting() {
            for (&v, g) in tri.vertices.iter().zip(&t.gradient) {
                if !model.kinematic[v as usize] {
                    r[v as usize] -= *g * h2;
                }
            }
        }
    }

    /// Adds the diagonal 3×3 blocks of `h²` times the projected Hessian.
    pub fn add_blocks(&self, model: &Model, h2: Real, blocks: &mut [Sym3]) {
        for (tri, t) in self.acting() {
            for (g, &w) in t.modes.iter().zip(&t.weights) {
                if w == 0.0 {
                    continue;
                }
                for (&v, a) in tri.vertices.iter().zip(g) {
                    if !model.kinematic[v as usize] {
                        blocks[v as usize] += Sym3::outer_self(*a) * (h2 * w);
                    }
                }
            }
        }
    }

    /// Adds `h²` times the projected Hessian applied to `p` to `hp` (free rows and columns).
    pub fn add_product(&self, model: &Model, h2: Real, p: &[Vec3], hp: &mut [Vec3]) {
        let free = |v: u32| !model.kinematic[v as usize];
        for (tri, t) in self.acting() {
            for (g, &w) in t.modes.iter().zip(&t.weights) {
                if w == 0.0 {
                    continue;
                }
                let along: Real = tri
                    .vertices
                    .iter()
                    .zip(g)
                    .filter(|(&v, _)| free(v))
                    .map(|(&v, a)| a.dot(p[v as usize]))
                    .sum();
                let scale = h2 * w * along;
                for (&v, a) in tri.vertices.iter().zip(g) {
                    if free(v) {
                        hp[v as usize] += *a * scale;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::StrainLimit;
    use crate::mesh::generators;
    use crate::model::{MembraneParams, ModelBuilder};

    fn limited_sheet() -> Model {
        let mut b = ModelBuilder::default();
        let sheet = generators::rectangle_grid(0.1, 0.1, 5, 5);
        let params = MembraneParams {
            strain_limit: StrainLimit {
                min: Some(0.9),
                max: Some(1.1),
            },
            ..MembraneParams::default()
        };
        b.add_membrane(&sheet, &params).unwrap();
        b.build().unwrap()
    }

    /// A state near both bounds: stretched 8 % along x, compressed 8 % along z, sheared, moved
    /// out of plane (the sheet lies in the x–z plane).
    fn stretched(model: &Model) -> Vec<Vec3> {
        model
            .rest_positions
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let s = 0.01 * ((i * 7919 % 13) as Real / 13.0 - 0.5);
                Vec3::new(
                    1.08 * p.x + 0.02 * p.z,
                    p.y + 0.01 * p.x + s * 0.01,
                    0.92 * p.z,
                )
            })
            .collect()
    }

    #[test]
    fn forces_are_minus_the_energy_gradient_and_the_rest_state_is_free() {
        let model = limited_sheet();
        let mut b = StrainBarrier::new(&model).unwrap();
        b.evaluate(&model.rest_positions);
        assert_eq!(b.energy, 0.0);
        let y = stretched(&model);
        b.evaluate(&y);
        assert!(b.energy > 0.0);
        let mut r = vec![Vec3::ZERO; y.len()];
        b.add_forces(&model, 1.0, &mut r);
        let h = 1e-7;
        for v in [0, 5, 12, 24] {
            for axis in 0..3 {
                let mut plus = y.clone();
                let mut minus = y.clone();
                plus[v][axis] += h;
                minus[v][axis] -= h;
                let fd =
                    (b.trial_energy(&plus).unwrap() - b.trial_energy(&minus).unwrap()) / (2.0 * h);
                assert!(
                    (fd + r[v][axis]).abs() <= 1e-5 * r[v].length().max(1e-6),
                    "vertex {v} axis {axis}: {fd} vs {}",
                    -r[v][axis]
                );
            }
        }
    }

    #[test]
    fn the_product_is_the_derivative_of_the_forces_and_the_blocks_its_diagonal() {
        // only the upper bound acts (every eigenvalue positive, none clamped): the product is
        // the exact Hessian, the derivative of the forces
        let model = limited_sheet();
        let mut b = StrainBarrier::new(&model).unwrap();
        let y: Vec<Vec3> = stretched(&model)
            .iter()
            .zip(&model.rest_positions)
            .map(|(s, p)| Vec3::new(s.x, s.y, 0.98 * p.z + 0.01 * p.x))
            .collect();
        b.evaluate(&y);
        let n = model.vertex_count();
        let p: Vec<Vec3> = (0..n)
            .map(|i| {
                Vec3::new(
                    (i % 3) as Real - 1.0,
                    (i % 5) as Real * 0.2,
                    0.3 - (i % 2) as Real,
                )
            })
            .collect();
        let mut hp = vec![Vec3::ZERO; n];
        b.add_product(&model, 1.0, &p, &mut hp);
        let force_at = |y: &[Vec3]| {
            let mut b = StrainBarrier::new(&model).unwrap();
            b.evaluate(y);
            let mut r = vec![Vec3::ZERO; n];
            b.add_forces(&model, 1.0, &mut r);
            r
        };
        let h = 1e-8;
        let plus: Vec<Vec3> = y.iter().zip(&p).map(|(y, p)| *y + *p * h).collect();
        let minus: Vec<Vec3> = y.iter().zip(&p).map(|(y, p)| *y - *p * h).collect();
        let (fp, fm) = (force_at(&plus), force_at(&minus));
        let scale = hp.iter().map(|v| v.length()).fold(0.0, Real::max);
        assert!(scale > 0.0);
        for j in 0..n {
            let fd = -(fp[j] - fm[j]) / (2.0 * h);
            assert!(
                (fd - hp[j]).length() <= 1e-4 * scale,
                "vertex {j}: {fd} vs {}",
                hp[j]
            );
        }
        let mut blocks = vec![Sym3::ZERO; n];
        b.add_blocks(&model, 1.0, &mut blocks);
        for v in [0, 6, 18] {
            let mut e = vec![Vec3::ZERO; n];
            e[v] = Vec3::X;
            let mut he = vec![Vec3::ZERO; n];
            b.add_product(&model, 1.0, &e, &mut he);
            let block = blocks[v].mul_vec3(Vec3::X);
            assert!((he[v] - block).length() <= 1e-9 * block.length().max(1e-9));
        }
    }

    #[test]
    fn the_stretches_are_those_the_guarantee_measures_and_rigid_motions_change_nothing() {
        let model = limited_sheet();
        let b = StrainBarrier::new(&model).unwrap();
        let y = stretched(&model);
        let rotation =
            crate::math::Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let moved: Vec<Vec3> = y
            .iter()
            .map(|p| rotation * *p + Vec3::new(0.3, -1.0, 2.0))
            .collect();
        for tri in &b.triangles {
            let at = |y: &[Vec3]| {
                let (f1, f2) = tri.gradient_columns(|v| y[v as usize]);
                singular(f1, f2).0
            };
            let rest = tri.vertices.map(|v| model.rest_positions[v as usize]);
            let now = tri.vertices.map(|v| y[v as usize]);
            let (lo, hi) = super::super::strain_limit::triangle_stretches(rest, now);
            let s = at(&y);
            assert!((s[0] - hi).abs() < 1e-12 && (s[1] - lo).abs() < 1e-12);
            let m = at(&moved);
            assert!((m[0] - s[0]).abs() < 1e-12 && (m[1] - s[1]).abs() < 1e-12);
        }
    }

    #[test]
    fn a_trial_that_leaves_the_bounds_is_refused() {
        let model = limited_sheet();
        let mut b = StrainBarrier::new(&model).unwrap();
        b.evaluate(&model.rest_positions);
        let far: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| Vec3::new(1.2 * p.x, p.y, p.z))
            .collect();
        assert!(b.trial_energy(&far).is_none());
        // from outside, a trial anywhere is evaluated (finite)
        b.evaluate(&far);
        let e = b.trial_energy(&far).unwrap();
        assert!(e.is_finite() && e > 0.0);
    }
}
