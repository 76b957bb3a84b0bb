//! St. Venant–Kirchhoff: `Ψ = μ‖E‖² + (λ/2) tr(E)²`, `E = (FᵀF − I)/2`, in principal stretches.

use super::SplitStress;
use crate::math::{Real, Vec3};
use serde::{Deserialize, Serialize};

/// St. Venant–Kirchhoff with `s₀ = μ`, `s₁ = λ` (Lamé parameters) [N/m].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StVenantKirchhoff {
    /// Shear modulus μ.
    pub s0: Real,
    /// First Lamé parameter λ.
    #[serde(default)]
    pub s1: Real,
}

impl StVenantKirchhoff {
    /// Ψ with principal Green strains `E_m = (λ_m² − 1)/2`.
    pub fn energy_density(&self, s: Vec3) -> Real {
        let e = (s * s - Vec3::ONE) * 0.5;
        self.s0 * e.length_squared() + 0.5 * self.s1 * e.element_sum().powi(2)
    }

    /// `∂Ψ/∂λ = μ(λ³ − λ) + λ_L tr(E) λ`, split as
    /// `P̂⁺ = μλ³ + λ_L λ Σλ²/2`, `P̂⁻ = −μλ − (3/2) λ_L λ`.
    pub fn split_stress(&self, s: Vec3) -> SplitStress {
        let sum_sq = s.length_squared();
        SplitStress {
            plus: self.s0 * s * s * s + 0.5 * self.s1 * sum_sq * s,
            minus: -self.s0 * s - 1.5 * self.s1 * s,
        }
    }

    /// `∂P̂_m/∂λ_m = μ(3λ² − 1) + λ_L (tr E + λ²)`.
    pub fn principal_stiffness(&self, s: Vec3) -> Vec3 {
        let tr_e = 0.5 * (s.length_squared() - 3.0);
        let sq = s * s;
        self.s0 * (3.0 * sq - Vec3::ONE) + self.s1 * (Vec3::splat(tr_e) + sq)
    }

    /// `∂²Ψ/∂λ_a∂λ_b = λ_L λ_a λ_b` for `a ≠ b`, as (12, 13, 23).
    pub fn principal_cross_stiffness(&self, s: Vec3) -> Vec3 {
        self.s1 * Vec3::new(s.x * s.y, s.x * s.z, s.y * s.z)
    }
}
