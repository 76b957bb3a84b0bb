//! The Hessian of the elastic energy for the projected Newton method (`solver.method =
//! "newton-pcg"`, [`super::projected_newton`]), applied matrix-free with the same two gathers
//! as the gradient ([`super::kernels`]).
//!
//! Per vertex i the energy is `W_i = V_i Ψ(F_i) + Σ_j ω_ij r̃_ijᵀ W̄_i r̃_ij` with
//! `F_i = M_i K_i⁻¹`. Linearised in a displacement `v` (the Gauss–Newton form):
//!
//! ```text
//! dM_i = Σ_j ω_ij (v_j − v_i) ξ_ijᵀ + w⊥ dn_i n̄_iᵀ,   dn_i = (I − n nᵀ) dN_i / |N_i|,
//! dN_i = Σ_fans (v_a − v_i) × (y_b − y_i) + (y_a − y_i) × (v_b − v_i)
//! dP_i = V_i ℍ⁺_i : (dM_i K_i⁻¹)                  (ℍ⁺ = ∂²Ψ/∂F², partly clamped: below)
//! ```
//!
//! and `H v = Σ_i J_iᵀ dP_i + Σ_i Σ_j ω_ij J_r,ijᵀ 2W̄ J_r,ij v` with `J_i = ∂F_i/∂y` and
//! `J_r,ij` the Jacobian of the bending residual `r̃ = F⁻¹e − ξ` (Gauss–Newton: its second
//! derivative times `r̃` is left out), through `e` and through `F`:
//!
//! ```text
//! dr̃_ij = F⁻¹ (v_j − v_i) − F⁻¹ dF F⁻¹ e_ij
//! J_rᵀ 2ω W̄ dr̃  → direct: ω D dr̃ at j, −ω D dr̃ at i;  through F: −ω D dr̃ (F⁻¹e)ᵀ
//! summed:  δP_b = −D F⁻¹ T F⁻ᵀ + D F⁻¹ dF F⁻¹ S F⁻ᵀ,  T = Σ ω (v_j − v_i) eᵀ,  S = Σ ω e eᵀ
//! ```
//!
//! with `D = 2F⁻ᵀW̄`. The normal's second derivative times the stress on the normal,
//! `q_i = ∂W_i/∂n_i = w⊥ G_i n̄_i`, is kept: with `g_N = Π q/|N|` (`Π = I − n nᵀ`),
//!
//! ```text
//! d g_N = Π dq/|N| − (dn (n·q) + n (dn·q))/|N| − g_N (n·dN)/|N|
//! d(∂N_i/∂y)ᵀ g_N:  (v_k₊ − v_k₋) × g_N at each bond's wings, Σ_fans (v_a − v_b) × g_N at i
//! ```
//!
//! (on a curved or stretched cloth the in-plane image of `F` is not normal to `n`, `q ≠ 0`,
//! and leaving it out was 0.7–1.4 % of `H v` on a cloth rolled onto a cylinder; Newton on
//! cloth-over-ball then converged linearly). Left out: the second derivative of `r̃` (a
//! Gauss–Newton form for bending and hourglass control, ~2·10⁻⁴ of `H v` on the cylinder).
//! Leaving out the path through `F` as well costs Newton its quadratic convergence where
//! bending and hourglass control carry the load (10–20 % error of `H v` on a cloth draped over
//! a ball, the cloth's corners converging linearly at ~0.65 per iteration).
//!
//! **ℍ⁺ in the singular-value frame** (Teran et al. 2005; Smith et al. 2019). With
//! `F = U Σ Vᵀ`, `dF̂ = Uᵀ dF V` and `ψ_a = ∂Ψ/∂σ_a`, `∂P̂/∂F̂` splits into a 3×3 block on the
//! diagonal entries, `∂²Ψ/∂σ_a∂σ_b`, and for each pair a < b a 2×2 block on
//! `(dF̂_ab, dF̂_ba)` with eigenvalues `(ψ_a − ψ_b)/(σ_a − σ_b)` on `(1, 1)/√2` and
//! `(ψ_a + ψ_b)/(σ_a + σ_b)` on `(1, −1)/√2`. The 3×3 block (through its eigenvalues) and the
//! `(1, 1)` modes are clamped at zero; the `(1, −1)` modes are not: they are negative under
//! compression, where clamping them made `H v` 1–3 % wrong on a compressed or sheared cloth
//! and Newton linear, and the step's mass term `M/h²` outweighs them on our scenes. Where it
//! does not, CG meets a non-positive curvature and the step goes on with them clamped too
//! ([`VertexHessian::project`], the nearest PSD ℍ).

use super::kernels::{gather_bonds, wing_difference, NeighborTerms};
use crate::material::Law;
use crate::math::{outer, svd::svd3, svd::Svd3, Mat3, Real, Sym3, Vec3};
use crate::model::Model;

/// What the Hessian product reads of vertex i (module docs), filled by pass A.
#[derive(Clone, Copy, Debug, Default)]
pub struct VertexHessian {
    /// `U` of `F_i = U Σ Vᵀ`.
    pub u: Mat3,
    /// `V` of `F_i = U Σ Vᵀ`.
    pub v: Mat3,
    /// `V_i ∂²Ψ/∂σ²`, projected to PSD.
    pub principal: Sym3,
    /// `V_i` × the clamped eigenvalues of the pairs (01, 02, 12) on `(1, 1)/√2`…
    pub twist_sum: Vec3,
    /// … and on `(1, −1)/√2`.
    pub twist_difference: Vec3,
    /// The unit deformed normal `n_i` (zero for a collapsed 1-ring).
    pub normal: Vec3,
    /// `1/|N_i|` (zero for a collapsed 1-ring).
    pub inv_normal_length: Real,
    /// `F_i⁻¹` where bending or hourglass control acts (zero elsewhere).
    pub inverse_deformation: Mat3,
    /// `S = Σ_j ω_ij e_ij e_ijᵀ` with `e_ij = y_j − y_i` (pass A's, reused by every CG
    /// iteration of the Newton step, which does not change `y`).
    pub bond_moment: Sym3,
    /// `Σ_j ω_ij e_ij`.
    pub bond_sum: Vec3,
    /// `Σ_fans (y_a − y_b)`, the wings' term of the normal's derivative.
    pub fan_difference: Vec3,
    /// `q_i = ∂W_i/∂n_i = w⊥ G_i n̄_i`, the stress on the normal (for the normal's curvature).
    pub normal_stress: Vec3,
}

/// What the gather of the Hessian product reads of vertex i: the gradient's terms, linearised,
/// and `X_i = −D F⁻¹ dF F⁻¹`, applied to each bond `e_ij` (module docs).
#[derive(Clone, Copy, Debug, Default)]
pub struct ProductTerms {
    /// The linearised [`NeighborTerms`].
    pub neighbor: NeighborTerms,
    /// `X_i`.
    pub residual_matrix: Mat3,
}

/// Pairs of principal directions, in the order of the `Vec3` slots.
const PAIRS: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];

impl VertexHessian {
    /// ℍ⁺ at the (clamped) principal stretches `sigma`, with principal stress `psi`, for a
    /// vertex of volume `volume` (the normal is set by the caller).
    pub fn new(material: &Law, svd: &Svd3, sigma: Vec3, psi: Vec3, volume: Real) -> Self {
        let diagonal = material.principal_stiffness(sigma);
        let cross = material.principal_cross_stiffness(sigma);
        let principal = project_psd(Sym3 {
            xx: diagonal.x,
            yy: diagonal.y,
            zz: diagonal.z,
            xy: cross.x,
            xz: cross.y,
            yz: cross.z,
        });
        let mut twist_sum = Vec3::ZERO;
        let mut twist_difference = Vec3::ZERO;
        for (slot, (a, b)) in PAIRS.into_iter().enumerate() {
            let gap = sigma[a] - sigma[b];
            // (ψ_a − ψ_b)/(σ_a − σ_b), or its limit ∂²Ψ/∂σ_a² − ∂²Ψ/∂σ_a∂σ_b
            let sum_mode = if gap.abs() > 1e-6 * (sigma[a].abs() + sigma[b].abs()) {
                (psi[a] - psi[b]) / gap
            } else {
                0.5 * (diagonal[a] + diagonal[b]) - cross[slot]
            };
            let difference_mode = (psi[a] + psi[b]) / (sigma[a] + sigma[b]);
            twist_sum[slot] = sum_mode.max(0.0) * volume;
            // not clamped: negative under compression, which the step's mass term outweighs
            // (`VertexHessian::project` clamps it where the system is not positive definite)
            twist_difference[slot] = if difference_mode.is_finite() {
                difference_mode * volume
            } else {
                0.0
            };
        }
        VertexHessian {
            u: svd.u,
            v: svd.v,
            principal: principal * volume,
            twist_sum,
            twist_difference,
            normal: Vec3::ZERO,
            inv_normal_length: 0.0,
            inverse_deformation: Mat3::ZERO,
            bond_moment: Sym3::ZERO,
            bond_sum: Vec3::ZERO,
            fan_difference: Vec3::ZERO,
            normal_stress: Vec3::ZERO,
        }
    }

    /// Clamps the pairs' `(1, −1)/√2` modes at zero, which leaves ℍ⁺ positive semi-definite
    /// (module docs).
    pub fn project(&mut self) {
        self.twist_difference = self.twist_difference.max(Vec3::ZERO);
    }

    /// `V_i ℍ⁺ : dF` (module docs).
    #[inline]
    pub fn apply(&self, df: &Mat3) -> Mat3 {
        let rotated = self.u.transpose() * *df * self.v;
        let entry = |r: usize, c: usize| rotated.col(c)[r];
        let d = self
            .principal
            .mul_vec3(Vec3::new(entry(0, 0), entry(1, 1), entry(2, 2)));
        let mut p = Mat3::from_diagonal(d);
        for (slot, (a, b)) in PAIRS.into_iter().enumerate() {
            let (x, y) = (entry(a, b), entry(b, a));
            let (s, t) = (0.5 * (x + y), 0.5 * (x - y));
            let (ls, lt) = (self.twist_sum[slot] * s, self.twist_difference[slot] * t);
            p.col_mut(b)[a] = ls + lt;
            p.col_mut(a)[b] = ls - lt;
        }
        self.u * p * self.v.transpose()
    }
}

/// The nearest positive semi-definite matrix: `(A + |A|)/2`, `|A| = V |Σ| Vᵀ` from the SVD.
fn project_psd(a: Sym3) -> Sym3 {
    if a.xy == 0.0 && a.xz == 0.0 && a.yz == 0.0 {
        return Sym3 {
            xx: a.xx.max(0.0),
            yy: a.yy.max(0.0),
            zz: a.zz.max(0.0),
            ..Sym3::ZERO
        };
    }
    let svd = svd3(&a.to_mat3());
    let abs = Sym3::sandwich_diag(&svd.v, svd.sigma.abs());
    (a + abs) * 0.5
}

/// Pass A of the Hessian product at positions `y`, displacement `v`: what the gather of
/// vertex i's neighbours reads (the [`NeighborTerms`] of the linearised gradient, module docs).
/// `neighbors[i].residual_block` is the bending block `C_i = 2F⁻ᵀW̄F⁻¹` of the last pass A.
#[inline]
pub fn product_terms(
    model: &Model,
    y: &[Vec3],
    hessian: &[VertexHessian],
    neighbors: &[NeighborTerms],
    v: &[Vec3],
    i: usize,
) -> ProductTerms {
    let inputs = product_inputs(model, y, &hessian[i], v, i);
    product_response(model, &hessian[i], &neighbors[i], &inputs, i)
}

/// What vertex i's linearised terms read of a displacement `v`: `dM_i` of the bonds (the normal's
/// part is added from `dN`), `Σ_j ω_ij (v_j − v_i)`, `T` (module docs; bending only) and `dN_i`.
#[derive(Clone, Copy, Debug)]
pub struct ProductInputs {
    /// `Σ_j ω (v_j − v_i) ξ_ijᵀ`.
    pub dm_bonds: Mat3,
    /// `Σ_j ω (v_j − v_i)`.
    pub dv_sum: Vec3,
    /// `T = Σ_j ω (v_j − v_i) e_ijᵀ` (zero without bending).
    pub t_bonds: Mat3,
    /// `dN_i = Σ_fans (v_a − v_i) × (y_b − y_i) + (y_a − y_i) × (v_b − v_i)`.
    pub dn_sum: Vec3,
}

impl ProductInputs {
    /// No displacement (glam's `Mat3::default()` is the identity, hence no `Default`).
    pub const ZERO: ProductInputs = ProductInputs {
        dm_bonds: Mat3::ZERO,
        dv_sum: Vec3::ZERO,
        t_bonds: Mat3::ZERO,
        dn_sum: Vec3::ZERO,
    };
}

/// [`ProductInputs`] of vertex i for displacement `v`.
#[inline(always)]
fn product_inputs(
    model: &Model,
    y: &[Vec3],
    h: &VertexHessian,
    v: &[Vec3],
    i: usize,
) -> ProductInputs {
    let (yi, vi) = (y[i], v[i]);
    let bonds = model.bonds(i);
    let bending = h.inverse_deformation != Mat3::ZERO;
    let mut inputs = ProductInputs::ZERO;
    for ((&j, &xi), &w) in model.bond_neighbor[bonds.clone()]
        .iter()
        .zip(&model.bond_rest[bonds.clone()])
        .zip(&model.bond_weight[bonds])
    {
        let dv = (v[j as usize] - vi) * w;
        inputs.dm_bonds += outer(dv, xi);
        inputs.dv_sum += dv;
        if bending {
            inputs.t_bonds += outer(dv, y[j as usize] - yi);
        }
    }
    for &[a, b] in &model.fan_pairs[model.fans(i)] {
        let (a, b) = (a as usize, b as usize);
        inputs.dn_sum += (v[a] - vi).cross(y[b] - yi) + (y[a] - yi).cross(v[b] - vi);
    }
    inputs
}

/// Vertex i's linearised terms from its [`ProductInputs`] (module docs).
#[inline(always)]
pub fn product_response(
    model: &Model,
    h: &VertexHessian,
    neighbor: &NeighborTerms,
    inputs: &ProductInputs,
    i: usize,
) -> ProductTerms {
    let bending = h.inverse_deformation != Mat3::ZERO;
    let mut dm = inputs.dm_bonds;
    let has_normal = h.inv_normal_length > 0.0;
    let rest_normal = model.rest_normals[i];
    let w_perp = model.normal_weight[i];
    if has_normal {
        let (n, dn_sum) = (h.normal, inputs.dn_sum);
        let dn = (dn_sum - n * n.dot(dn_sum)) * h.inv_normal_length;
        dm += outer(dn, rest_normal * w_perp);
    }
    let kinv = model.inverse_shape_tensor[i];
    let df = dm * kinv;
    let mut dp = h.apply(&df);
    let c = neighbor.residual_block;
    let mut residual_matrix = Mat3::ZERO;
    let mut direct_self = Vec3::ZERO;
    if bending {
        // δP_b and the direct terms through F (module docs), with D F⁻¹ = C of pass A
        let (finv, c) = (h.inverse_deformation, c.to_mat3());
        let q = c * df * finv;
        dp += (q * h.bond_moment.to_mat3() - c * inputs.t_bonds) * finv.transpose();
        residual_matrix = -q;
        direct_self = q * h.bond_sum;
    }
    let dg = dp * kinv;
    let normal_gradient = if has_normal {
        let (n, inv) = (h.normal, h.inv_normal_length);
        let g = dg * (rest_normal * w_perp);
        // d(Π/|N|) q = −(dn (n·q) + n (dn·q))/|N| − g_N (n·dN)/|N|: the stress on the normal
        // through the normal's second derivative (`g_N = Π q/|N|` of pass A)
        let (q, g_n, dn_sum) = (h.normal_stress, neighbor.normal_gradient, inputs.dn_sum);
        let dn = (dn_sum - n * n.dot(dn_sum)) * inv;
        let curvature = -(dn * n.dot(q) + n * dn.dot(q)) * inv - g_n * (n.dot(dn_sum) * inv);
        (g - n * n.dot(g)) * inv + curvature
    } else {
        Vec3::ZERO
    };
    let self_gradient = -(dg * model.bond_sum[i]) - c * inputs.dv_sum
        + direct_self
        + h.fan_difference.cross(normal_gradient);
    ProductTerms {
        neighbor: NeighborTerms {
            bond_matrix: -dg,
            residual_block: c,
            normal_gradient,
            self_gradient,
        },
        residual_matrix,
    }
}

/// `Σ_fans (x_a − x_b)` over vertex j's fans, of the field `x` (a vertex index to its vector).
#[inline(always)]
pub(crate) fn fan_difference(model: &Model, x: impl Fn(u32) -> Vec3, j: usize) -> Vec3 {
    model.fan_pairs[model.fans(j)]
        .iter()
        .map(|&[a, b]| x(a) - x(b))
        .sum()
}

/// Pass B of the Hessian product: `(∇²E v)_j` gathered over j's 1-ring from [`product_terms`]
/// and pass A's `neighbors` (whose `∂W_i/∂N_i` meets the second derivative of `N_i`).
#[inline]
pub fn product_gather(
    model: &Model,
    y: &[Vec3],
    neighbors: &[NeighborTerms],
    terms: &[ProductTerms],
    v: &[Vec3],
    j: usize,
) -> Vec3 {
    let mut product = gather_bonds(model, y, v, j, &|i| &terms[i].neighbor);
    // the second derivative of N: d(∂N_i/∂y_j)ᵀ g_N,i, the wings' (and the fans') difference of v
    product += fan_difference(model, |k| v[k as usize], j).cross(neighbors[j].normal_gradient);
    let bonds = model.bonds(j);
    for ((&i, &w), &wings) in model.bond_neighbor[bonds.clone()]
        .iter()
        .zip(&model.bond_weight_back[bonds.clone()])
        .zip(&model.bond_wings[bonds])
    {
        let i = i as usize;
        product += wing_difference(v, i, wings).cross(neighbors[i].normal_gradient);
        let x = &terms[i].residual_matrix;
        if *x != Mat3::ZERO {
            // ω X_i e_ij with e_ij = y_j − y_i
            product += *x * ((y[j] - y[i]) * w);
        }
    }
    product
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::bench::hanging_cloth_model;
    use crate::solver::kernels::newton_terms;
    use crate::solver::{elastic_gradient, vertex_terms_at};

    /// The Hessian product `∇²E v` of the module docs at `y`.
    pub(crate) fn product(model: &Model, y: &[Vec3], v: &[Vec3]) -> Vec<Vec3> {
        product_with(model, y, v, false)
    }

    /// [`product`], with ℍ projected to PSD where `projected`.
    fn product_with(model: &Model, y: &[Vec3], v: &[Vec3], projected: bool) -> Vec<Vec3> {
        let n = y.len();
        let mut hessian = vec![VertexHessian::default(); n];
        let terms: Vec<NeighborTerms> = (0..n)
            .map(|i| newton_terms(model, y, i, &mut hessian[i]).0)
            .collect();
        if projected {
            hessian.iter_mut().for_each(VertexHessian::project);
        }
        let product: Vec<ProductTerms> = (0..n)
            .map(|i| product_terms(model, y, &hessian, &terms, v, i))
            .collect();
        (0..n)
            .map(|j| product_gather(model, y, &terms, &product, v, j))
            .collect()
    }

    fn dot(a: &[Vec3], b: &[Vec3]) -> Real {
        a.iter().zip(b).map(|(p, q)| p.dot(*q)).sum()
    }

    /// Deterministic pseudo-random displacements in [−1, 1]³.
    pub(crate) fn displacement(n: usize, seed: u64) -> Vec<Vec3> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
        };
        (0..n).map(|_| Vec3::new(next(), next(), next())).collect()
    }

    /// A 7 × 7 cloth, with or without bending and hourglass control, turned and moved rigidly.
    pub(crate) fn rigidly_moved_rest(bending: bool) -> (Model, Vec<Vec3>) {
        let (mut model, _) = hanging_cloth_model(7, 500.0, 1.0, 0.2);
        if bending {
            // β of the same order as the hourglass coefficient γ of the model
            let gamma = model.stabilization_coefficient.clone();
            for (b, g) in model.bending_coefficient.iter_mut().zip(gamma) {
                *b = 3.0 * g;
            }
        } else {
            model.bending_coefficient.fill(0.0);
            model.stabilization_coefficient.fill(0.0);
        }
        let r = Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let y = model
            .rest_positions
            .iter()
            .map(|p| r * *p + Vec3::new(0.3, -0.1, 0.2))
            .collect();
        (model, y)
    }

    #[test]
    fn equals_the_exact_hessian_at_a_stress_free_state() {
        // with bending, exact only with the residual's path through F (module docs)
        for bending in [false, true] {
            check_against_finite_differences(bending);
        }
    }

    fn check_against_finite_differences(bending: bool) {
        let (model, y) = rigidly_moved_rest(bending);
        assert_eq!(model.bending_coefficient[0] > 0.0, bending);
        let worst = finite_difference_error(&model, &y);
        assert!(
            worst <= 1e-5,
            "bending {bending}: {worst:e} of the largest entry"
        );
    }

    /// `max_j |(H v)_j − FD_j| / max_j |FD_j|` for a random `v`, FD the central difference of
    /// the exact gradient.
    fn finite_difference_error(model: &Model, y: &[Vec3]) -> Real {
        let v = displacement(y.len(), 3);
        let hv = product(model, y, &v);
        let eps = 1e-7;
        let plus: Vec<Vec3> = y.iter().zip(&v).map(|(p, d)| *p + *d * eps).collect();
        let minus: Vec<Vec3> = y.iter().zip(&v).map(|(p, d)| *p - *d * eps).collect();
        let (gp, gm) = (
            elastic_gradient(model, &plus),
            elastic_gradient(model, &minus),
        );
        let fd: Vec<Vec3> = gp
            .iter()
            .zip(&gm)
            .map(|(a, b)| (*a - *b) / (2.0 * eps))
            .collect();
        let scale = fd.iter().map(|f| f.length()).fold(0.0, Real::max);
        assert!(scale > 0.0);
        let worst = hv.iter().zip(&fd).map(|(a, b)| (*a - *b).length());
        worst.fold(0.0, Real::max) / scale
    }

    #[test]
    fn equals_the_exact_hessian_when_stretched_curved_compressed_or_sheared() {
        // with the normal's second derivative and the twist modes not clamped; bending's
        // Gauss–Newton form (r̃'s second derivative left out) is the one approximation left
        type Shape = fn(Vec3) -> Vec3;
        let shapes: [(&str, Shape); 4] = [
            ("stretched on a cylinder", |p| {
                let a = 1.05 * p.x / 0.5;
                Vec3::new(0.5 * a.sin(), 1.05 * p.y, 0.5 * (1.0 - a.cos()))
            }),
            ("at rest on a cylinder", |p| {
                let a = p.x / 0.5;
                Vec3::new(0.5 * a.sin(), p.y, 0.5 * (1.0 - a.cos()))
            }),
            ("compressed", |p| Vec3::new(0.97 * p.x, 0.97 * p.y, 0.0)),
            ("sheared", |p| Vec3::new(p.x + 0.05 * p.y, p.y, 0.0)),
        ];
        for bending in [false, true] {
            let (mut model, _) = hanging_cloth_model(9, 500.0, 1.0, 0.2);
            if !bending {
                model.bending_coefficient.fill(0.0);
                model.stabilization_coefficient.fill(0.0);
            }
            for (name, shape) in shapes {
                let y: Vec<Vec3> = model.rest_positions.iter().map(|p| shape(*p)).collect();
                let worst = finite_difference_error(&model, &y);
                let limit = if bending { 2e-3 } else { 1e-6 };
                assert!(worst <= limit, "{name}, bending {bending}: {worst:e}");
            }
        }
    }

    #[test]
    fn is_symmetric_and_positive_semidefinite_once_projected_when_stretched_and_folded() {
        let (model, _) = hanging_cloth_model(7, 500.0, 1.0, 0.2);
        // stretched along x, squashed along y, and bent out of plane
        let y: Vec<Vec3> = model
            .rest_positions
            .iter()
            .map(|p| {
                Vec3::new(
                    1.3 * p.x,
                    0.6 * p.y,
                    0.2 * (3.0 * p.x).sin() + 0.1 * p.y * p.y,
                )
            })
            .collect();
        assert!(vertex_terms_at(&model, &y)
            .iter()
            .any(|t| t.max_stretch > 1.2));
        for seed in 0..4 {
            let (u, v) = (
                displacement(y.len(), 2 * seed),
                displacement(y.len(), 2 * seed + 1),
            );
            for projected in [false, true] {
                let hu = product_with(&model, &y, &u, projected);
                let hv = product_with(&model, &y, &v, projected);
                let (uhv, vhu) = (dot(&u, &hv), dot(&v, &hu));
                assert!(
                    (uhv - vhu).abs() <= 1e-10 * (uhv.abs() + vhu.abs()),
                    "projected {projected}: uᵀHv = {uhv:e}, vᵀHu = {vhu:e}"
                );
            }
            // projected: vᵀHv ≥ 0
            let hv = product_with(&model, &y, &v, true);
            assert!(dot(&v, &hv) >= 0.0);
        }
    }

    #[test]
    fn psd_projection_clamps_negative_eigenvalues_only() {
        let a = Sym3 {
            xx: 2.0,
            yy: -1.0,
            zz: 0.5,
            xy: 0.3,
            xz: -0.2,
            yz: 0.7,
        };
        let p = project_psd(a);
        let svd = svd3(&p.to_mat3());
        assert!(svd.sigma.z >= -1e-12, "{:?}", svd.sigma);
        // a PSD matrix is its own projection
        let q = project_psd(p);
        for (x, y) in [(p.xx, q.xx), (p.yy, q.yy), (p.xy, q.xy), (p.yz, q.yz)] {
            assert!((x - y).abs() < 1e-12);
        }
    }
}
