//! Per-vertex kernels of the global step. Pure functions of flat arrays: no IO, no allocation,
//! no atomics — each writes only its own vertex, so they run unchanged under rayon or as one
//! GPU thread per vertex.
//!
//! The elastic energy is `E(y) = Σ_i W_i(y)` with, per vertex i,
//!
//! ```text
//! W_i = V_i Ψ(F_i) + Σ_j ω_ij r̃_ijᵀ W̄_i r̃_ij,   r̃_ij = F_i⁻¹ (y_j − y_i) − (x_j − x_i),
//! W̄_i = β_i n̄_i n̄_iᵀ + γ_i (I − n̄_i n̄_iᵀ)
//! ```
//!
//! where `F_i = M_i K_i⁻¹` (Eq. 14), `M_i = Σ_j ω_ij (y_j − y_i) ξ_ijᵀ + w⊥ n_i n̄_iᵀ`, `ω_ij`
//! the bond weights of `model::weights` (every bond sum below carries them), and `n_i` is
//! the unit area-weighted normal of the deformed 1-ring (the virtual bond, Eq. 12). The first
//! term is the stretching energy (Eq. 38 or 35), the second is Eq. 41's bending measure (normal
//! part, weight β) plus hourglass control (in-plane part, weight γ).
//!
//! [`vertex_terms`] evaluates `W_i` and the derivatives of `W_i` that the gather needs;
//! [`gradient_and_diagonal`] gathers `∂E/∂y_j` exactly (so `f = −∂E/∂y` is checked by finite
//! differences) and the 3×3 block-Jacobi preconditioner of Eq. 24–25/43 (the positive,
//! implicit force-state blocks `A_ij`), which is kept separate from the force.
//!
//! **How the derivatives are arranged.** With `G_i = ∂W_i/∂M_i` (the force state), `D_i = 2 F⁻ᵀ W̄`
//! and `C_i = D_i F⁻¹ = 2 F⁻ᵀ W̄ F⁻¹`, the derivative of `W_i` with respect to a neighbour
//! `y_j` is
//!
//! ```text
//! ∂W_i/∂y_j = (D_i − G_i) ξ_ji + C_i (y_j − y_i) + (y_k₊ − y_k₋) × ∂W_i/∂N_i
//! ```
//!
//! (through `M_i`, through the residual `r̃_ij` directly, and through the normal `N_i`; `k±`
//! are the wings of the bond). Pass A stores `E_i = D_i − G_i`, `C_i` and `∂W_i/∂N_i`
//! ([`NeighborTerms`]), so the gather reads three small blocks per bond and does no
//! per-bond matrix inversion or residual weighting. Inside pass A the sum over bonds of the
//! residual terms collapses to 3×3 products, because `Σ_j r̃ q_jᵀ = (F⁻¹ S − M̃ᵀ) F⁻ᵀ` with
//! `q_j = F⁻¹ e_j`, `S = Σ e eᵀ` and `M̃ = Σ e ξᵀ` (`e = y_j − y_i`): one loop over the bonds
//! accumulates `M̃`, `S` and `Σ e`.

pub use super::hessian::VertexHessian;
use crate::material::Law;
use crate::math::{outer, svd::svd3, Mat3, Real, Sym3, Vec3};
use crate::model::{Model, NO_VERTEX};

/// What the gather of a neighbour j reads of vertex i (per bond j → i it adds
/// `E_i ξ_ji + C_i (y_j − y_i) + (y_k₊ − y_k₋) × ∂W_i/∂N_i` to `∂E/∂y_j`, module docs), plus
/// `∂W_i/∂y_i`, which only vertex i's own gather reads.
#[derive(Clone, Copy, Debug, Default)]
pub struct NeighborTerms {
    /// `E_i = 2 F⁻ᵀ W̄ − G_i`, with `G_i = ∂W_i/∂M_i = (V_i P_i + P_b,i) K_i⁻¹` (the force state
    /// of Eq. 8, generalised).
    pub bond_matrix: Mat3,
    /// `C_i = 2 F⁻ᵀ W̄ F⁻¹` (zero without bending and hourglass control).
    pub residual_block: Sym3,
    /// `∂W_i/∂N_i` where `N_i` is the (unnormalised) sum of the 1-ring's cross products.
    pub normal_gradient: Vec3,
    /// `∂W_i/∂y_i`.
    pub self_gradient: Vec3,
}

/// What vertex i's own energy contributes (pass A), with the diagnostics the solver does not
/// keep per iteration (energy, `F⁻¹`, `G`).
#[derive(Clone, Copy, Debug, Default)]
pub struct VertexTerms {
    /// What the gather reads.
    pub neighbor: NeighborTerms,
    /// Symmetric block `B_i = c_i U diag(max(P̂⁺/λ, ∂P̂/∂λ)) Uᵀ + 2 F⁻ᵀ W̄ F⁻¹`: the bond block
    /// of Eq. 43 is `A_ij = h² (ω_ij B_i + ω_ji B_j)`.
    pub block: Sym3,
    /// `G_i = ∂W_i/∂M_i`.
    pub stress: Mat3,
    /// `F⁻¹ = V Σ⁻¹ Uᵀ` with clamped singular values.
    pub inverse_deformation: Mat3,
    /// `W_i` [J].
    pub energy: Real,
    /// Largest principal stretch `σ₁` (unclamped).
    pub max_stretch: Real,
}

/// Pass A: deformation gradient, SVD, stresses and bending terms of vertex `i` at positions `y`.
pub fn vertex_terms(model: &Model, y: &[Vec3], i: usize) -> VertexTerms {
    evaluate::<true, false>(model, y, i, &mut VertexHessian::default())
}

/// Pass A as the solver runs it: only what the gathers read (no energy).
#[inline]
pub fn gather_terms(model: &Model, y: &[Vec3], i: usize) -> (NeighborTerms, Sym3) {
    let t = evaluate::<false, false>(model, y, i, &mut VertexHessian::default());
    (t.neighbor, t.block)
}

/// Pass A with what the Hessian product reads ([`VertexHessian`]) and no energy: Wang & Yang's
/// exact Hessian diagonal (`descent`).
#[inline]
pub fn hessian_terms(
    model: &Model,
    y: &[Vec3],
    i: usize,
    hessian: &mut VertexHessian,
) -> (NeighborTerms, Sym3) {
    let t = evaluate::<false, true>(model, y, i, hessian);
    (t.neighbor, t.block)
}

/// Pass A of the projected Newton method: the gathered terms, the block `B_i`, the energy
/// `W_i` and what the Hessian product reads ([`VertexHessian`]).
#[inline]
pub fn newton_terms(
    model: &Model,
    y: &[Vec3],
    i: usize,
    hessian: &mut VertexHessian,
) -> (NeighborTerms, Sym3, Real) {
    let t = evaluate::<true, true>(model, y, i, hessian);
    (t.neighbor, t.block, t.energy)
}

/// The body of pass A; `ENERGY` adds `W_i` (one more loop over the bonds), `HESSIAN` fills
/// `hessian` ([`VertexHessian`]).
#[inline(always)]
fn evaluate<const ENERGY: bool, const HESSIAN: bool>(
    model: &Model,
    y: &[Vec3],
    i: usize,
    hessian: &mut VertexHessian,
) -> VertexTerms {
    let yi = y[i];
    let bonds = model.bonds(i);
    let neighbors = &model.bond_neighbor[bonds.clone()];
    let rest_bonds = &model.bond_rest[bonds.clone()];
    let weights = &model.bond_weight[bonds];
    // M̃ = Σ ω e ξᵀ, S = Σ ω e eᵀ, Σ ω e over the real bonds (e = y_j − y_i, ω = bond weight)
    let mut m_bonds = Mat3::ZERO;
    let mut s = Sym3::ZERO;
    let mut e_sum = Vec3::ZERO;
    for ((&j, &xi), &w) in neighbors.iter().zip(rest_bonds).zip(weights) {
        let e = y[j as usize] - yi;
        let we = e * w;
        m_bonds += outer(we, xi);
        s += Sym3::outer_self(e) * w;
        e_sum += we;
    }
    let mut normal_sum = Vec3::ZERO;
    let mut fan_difference = Vec3::ZERO;
    for &[a, b] in &model.fan_pairs[model.fans(i)] {
        let (ya, yb) = (y[a as usize], y[b as usize]);
        normal_sum += (ya - yi).cross(yb - yi);
        fan_difference += ya - yb;
    }
    let normal_length = normal_sum.length();
    let has_normal = normal_length > 1e-300;
    let inv_normal_length = 1.0 / normal_length;
    let rest_normal = model.rest_normals[i];
    let kinv = model.inverse_shape_tensor[i];
    let w_perp = model.normal_weight[i];
    // A collapsed 1-ring has no normal: use the in-plane fit's image of n̄ (not differentiated).
    let normal = if has_normal {
        normal_sum * inv_normal_length
    } else {
        (m_bonds * kinv * rest_normal).normalize_or(rest_normal)
    };
    let m = m_bonds + outer(normal, rest_normal * w_perp);
    let f = m * kinv;

    let mc = model.membrane(i);
    let svd = svd3(&f);
    let law = &mc.law();
    let clamped = law.clamp.apply(svd.sigma);
    let split = law.split_stress(clamped);
    let p_hat = split.total();
    let volume = model.volumes[i];
    let inv_sigma = clamped.recip();
    let v_scaled = Mat3::from_cols(
        svd.v.x_axis * inv_sigma.x,
        svd.v.y_axis * inv_sigma.y,
        svd.v.z_axis * inv_sigma.z,
    );
    let finv = v_scaled * svd.u.transpose();
    let finv_t = finv.transpose();

    let mut stress_m = svd.recompose_with(p_hat * volume);
    // The secant P̂⁺/λ of Eq. 20/43, raised to the tangent ∂P̂/∂λ where that is stiffer: the
    // force is the exact gradient, so the implicit block must bound its stiffness or the Jacobi
    // update overshoots (A₃ at rest: secant s₀/3, tangent 2s₀).
    let stiffness = (split.plus * inv_sigma).max(law.principal_stiffness(clamped));
    let mut block = Sym3::sandwich_diag(&svd.u, stiffness * model.preconditioner_scale[i]);
    let mut energy = if ENERGY {
        volume * stretch_energy(law, clamped, svd.sigma, p_hat)
    } else {
        0.0
    };
    let mut direct_self = Vec3::ZERO;
    let mut residual_matrix = Mat3::ZERO;
    let mut residual_block = Sym3::ZERO;

    let beta = model.bending_coefficient[i];
    let gamma = model.stabilization_coefficient[i];
    if beta > 0.0 || gamma > 0.0 {
        // D = 2 F⁻ᵀ W̄ = 2γ F⁻ᵀ + 2(β − γ) (F⁻ᵀ n̄) n̄ᵀ and C = D F⁻¹ (symmetric by construction)
        let (two_gamma, two_split) = (2.0 * gamma, 2.0 * (beta - gamma));
        let finv_t_n = finv_t * rest_normal;
        let d = finv_t * two_gamma + outer(finv_t_n, rest_normal * two_split);
        let c = Sym3::from_transpose_product(&finv, &finv) * two_gamma
            + Sym3::outer_self(finv_t_n) * two_split;
        // d(r̃ᵀW̄r̃) = 2 W̄r̃ · (F⁻¹ de − F⁻¹ dF F⁻¹ e): an extra stress
        // −2 Σ F⁻ᵀ W̄ r̃ (F⁻¹e)ᵀ = −D (F⁻¹ S − M̃ᵀ) F⁻ᵀ (module docs).
        let x = finv * s.to_mat3() - m_bonds.transpose();
        stress_m -= d * x * finv_t;
        // ∂/∂y_i directly: −2 F⁻ᵀ W̄ Σ r̃ = −D (F⁻¹ Σe − Σξ)
        direct_self = -(d * (finv * e_sum - model.bond_sum[i]));
        block += c;
        residual_matrix = d;
        residual_block = c;
        if ENERGY {
            let weight = residual_weight(rest_normal, beta, gamma);
            for ((&j, &xi), &w) in neighbors.iter().zip(rest_bonds).zip(weights) {
                let r = finv * (y[j as usize] - yi) - xi;
                energy += w * r.dot(weight * r);
            }
        }
    }
    if HESSIAN {
        *hessian = VertexHessian::new(law, &svd, clamped, p_hat, volume);
        hessian.normal = if has_normal { normal } else { Vec3::ZERO };
        hessian.inv_normal_length = if has_normal { inv_normal_length } else { 0.0 };
        hessian.inverse_deformation = if beta > 0.0 || gamma > 0.0 {
            finv
        } else {
            Mat3::ZERO
        };
        hessian.bond_moment = s;
        hessian.bond_sum = e_sum;
        hessian.fan_difference = fan_difference;
    }
    let stress = stress_m * kinv;
    // ∂W/∂n = w⊥ G n̄, then through n = N/|N|.
    let normal_stress = stress * (rest_normal * w_perp);
    let normal_gradient = if has_normal {
        (normal_stress - normal * normal.dot(normal_stress)) * inv_normal_length
    } else {
        Vec3::ZERO
    };
    if HESSIAN {
        hessian.normal_stress = if has_normal {
            normal_stress
        } else {
            Vec3::ZERO
        };
    }
    let self_gradient =
        -(stress * model.bond_sum[i]) + direct_self + fan_difference.cross(normal_gradient);
    VertexTerms {
        neighbor: NeighborTerms {
            bond_matrix: residual_matrix - stress,
            residual_block,
            normal_gradient,
            self_gradient,
        },
        block,
        stress,
        inverse_deformation: finv,
        energy,
        max_stretch: svd.sigma.x,
    }
}

/// Stretching energy density with the clamp's first-order continuation (`σ` beyond `clamped`).
#[inline]
fn stretch_energy(law: &Law, clamped: Vec3, sigma: Vec3, p_hat: Vec3) -> Real {
    law.energy_density(clamped) + p_hat.dot(sigma - clamped)
}

/// `W̄ = β n̄ n̄ᵀ + γ (I − n̄ n̄ᵀ)`.
#[inline]
pub fn residual_weight(rest_normal: Vec3, beta: Real, gamma: Real) -> Mat3 {
    Mat3::from_diagonal(Vec3::splat(gamma)) + outer(rest_normal, rest_normal) * (beta - gamma)
}

/// Pass B: `∂E/∂y_j` gathered over j's 1-ring, and the diagonal block `Σ_i (ω_ij B_i + ω_ji B_j)`.
pub fn gradient_and_diagonal(
    model: &Model,
    terms: &[VertexTerms],
    y: &[Vec3],
    j: usize,
) -> (Vec3, Mat3) {
    let (gradient, diagonal) =
        gather_gradient(model, y, j, |i| &terms[i].neighbor, |i| terms[i].block);
    (gradient, diagonal.to_mat3())
}

/// [`gradient_and_diagonal`] over the solver's split arrays (the gathered terms of every vertex
/// and their blocks `B_i`).
#[inline]
pub fn gradient_and_diagonal_split(
    model: &Model,
    neighbors: &[NeighborTerms],
    blocks: &[Sym3],
    y: &[Vec3],
    j: usize,
) -> (Vec3, Sym3) {
    gather_gradient(model, y, j, |i| &neighbors[i], |i| blocks[i])
}

#[inline(always)]
fn gather_gradient<'a>(
    model: &Model,
    y: &[Vec3],
    j: usize,
    neighbor: impl Fn(usize) -> &'a NeighborTerms,
    block: impl Fn(usize) -> Sym3,
) -> (Vec3, Sym3) {
    let gradient = gather_bonds(model, y, y, j, &neighbor);
    let bonds = model.bonds(j);
    // Eq. 43 with the influence function carried through: A_ij = h² (ω_ij B_i + ω_ji B_j)
    // (a loop of its own: fewer live accumulators in the bond loop)
    let weights = &model.bond_weight[bonds.clone()];
    let mut diagonal = block(j) * weights.iter().sum::<Real>();
    for (&i, &w) in model.bond_neighbor[bonds.clone()]
        .iter()
        .zip(&model.bond_weight_back[bonds])
    {
        diagonal += block(i as usize) * w;
    }
    (gradient, diagonal)
}

/// The gather of pass B: `Σ_i ∂W_i/∂y_j` from the terms of j's 1-ring, with the residual
/// differences taken of `x` and the normal's wings of `y` (`x = y` for the gradient, `x = v`
/// for the Hessian product of [`hessian_product_terms`]).
#[inline(always)]
pub(crate) fn gather_bonds<'a>(
    model: &Model,
    y: &[Vec3],
    x: &[Vec3],
    j: usize,
    neighbor: &impl Fn(usize) -> &'a NeighborTerms,
) -> Vec3 {
    let xj = x[j];
    let bonds = model.bonds(j);
    let neighbors = &model.bond_neighbor[bonds.clone()];
    let rest_bonds = &model.bond_rest[bonds.clone()];
    let wings = &model.bond_wings[bonds.clone()];
    let weights = &model.bond_weight_back[bonds];
    let mut gradient = neighbor(j).self_gradient;
    for (((&i, &xi_ji), &[plus, minus]), &w) in
        neighbors.iter().zip(rest_bonds).zip(wings).zip(weights)
    {
        let i = i as usize;
        let t = neighbor(i);
        gradient += through_bond(t, xi_ji, w, xj - x[i]);
        gradient += wing_difference(y, i, [plus, minus]).cross(t.normal_gradient);
    }
    gradient
}

/// `∂W_i/∂y_j` through `M_i` and through the residual `r̃_ij` (module docs), from i's gathered
/// terms, the bond j → i's rest vector and the weight `ω_ij` of its reverse, and `dx = x_j − x_i`.
#[inline(always)]
pub(crate) fn through_bond(t: &NeighborTerms, xi_ji: Vec3, w: Real, dx: Vec3) -> Vec3 {
    (t.bond_matrix * xi_ji + t.residual_block * dx) * w
}

/// `y_k₊ − y_k₋` for the wings of a bond j → i (triangles (i, j, k₊) and (i, k₋, j); a missing
/// wing is i): crossed with `∂W_i/∂N_i`, the bond's part of `∂W_i/∂y_j` through the normal.
#[inline(always)]
pub(crate) fn wing_difference(y: &[Vec3], i: usize, wings: [u32; 2]) -> Vec3 {
    wing_difference_of(|k| y[k as usize], i, wings)
}

/// [`wing_difference`] of the field `x` (a vertex index to its vector).
#[inline(always)]
pub(crate) fn wing_difference_of(
    x: impl Fn(u32) -> Vec3,
    i: usize,
    [plus, minus]: [u32; 2],
) -> Vec3 {
    let pick = |k: u32| if k == NO_VERTEX { x(i as u32) } else { x(k) };
    pick(plus) - pick(minus)
}

/// `(H Δ)_j = m_j Δ_j + h² Σ_i (ω_ij B_i + ω_ji B_j)(Δ_j − Δ_i)`: the linearised system of Eq. 24 applied
/// to a displacement, for extra Jacobi sweeps and the step length.
pub fn system_product(
    model: &Model,
    terms: &[VertexTerms],
    delta: &[Vec3],
    h2: Real,
    j: usize,
) -> Vec3 {
    system_product_with(model, &model.masses, |i| terms[i].block, delta, h2, j)
}

/// [`system_product`] over the solver's array of blocks `B_i`, with the step's inertia weights
/// `m_j` ([`super::attachment`]).
#[inline]
pub fn system_product_split(
    model: &Model,
    inertia: &[Real],
    blocks: &[Sym3],
    delta: &[Vec3],
    h2: Real,
    j: usize,
) -> Vec3 {
    system_product_with(model, inertia, |i| blocks[i], delta, h2, j)
}

#[inline(always)]
fn system_product_with(
    model: &Model,
    inertia: &[Real],
    block: impl Fn(usize) -> Sym3,
    delta: &[Vec3],
    h2: Real,
    j: usize,
) -> Vec3 {
    let dj = delta[j];
    let bonds = model.bonds(j);
    // Σ (ω_ij B_i + ω_ji B_j)(Δ_j − Δ_i) = Σ ω_ij B_i (Δ_j − Δ_i) + B_j Σ ω_ji (Δ_j − Δ_i)
    let mut sum = Vec3::ZERO;
    let mut own = Vec3::ZERO;
    for ((&i, &w_back), &w) in model.bond_neighbor[bonds.clone()]
        .iter()
        .zip(&model.bond_weight_back[bonds.clone()])
        .zip(&model.bond_weight[bonds])
    {
        let i = i as usize;
        let d = dj - delta[i];
        sum += block(i) * (d * w_back);
        own += d * w;
    }
    sum += block(j) * own;
    dj * inertia[j] + sum * h2
}
