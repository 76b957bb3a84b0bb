//! Compressible neo-Hookean, Eq. 35–37: `Ψ = s₀(I₁ − 3 − ln I₃) + s₁(J − 1)²`.

use super::SplitStress;
use crate::math::{Real, Vec3};
use serde::{Deserialize, Serialize};

/// Compressible neo-Hookean parameters (Eq. 35).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeoHookean {
    /// Shear-like modulus `s₀` [N/m].
    pub s0: Real,
    /// Volumetric modulus `s₁` [N/m].
    #[serde(default)]
    pub s1: Real,
}

impl NeoHookean {
    /// Ψ in principal stretches, with `I₁ = Σλ²`, `I₃ = J²`, `J = λ₁λ₂λ₃`.
    pub fn energy_density(&self, s: Vec3) -> Real {
        let i1 = s.length_squared();
        let j = s.x * s.y * s.z;
        self.s0 * (i1 - 3.0 - (j * j).ln()) + self.s1 * (j - 1.0).powi(2)
    }

    /// Eq. 37 (with the negative part divided by λ, not λ² as in the reference code):
    /// `P̂⁺ = 2s₀λ + 2s₁J²/λ`, `P̂⁻ = −2(s₀ + s₁J)/λ`.
    pub fn split_stress(&self, s: Vec3) -> SplitStress {
        let j = s.x * s.y * s.z;
        let inv = s.recip();
        SplitStress {
            plus: 2.0 * self.s0 * s + 2.0 * self.s1 * j * j * inv,
            minus: -2.0 * (self.s0 + self.s1 * j) * inv,
        }
    }

    /// `∂P̂_m/∂λ_m = 2s₀ + 2s₀/λ² + 2s₁J²/λ²`.
    pub fn principal_stiffness(&self, s: Vec3) -> Vec3 {
        let j = s.x * s.y * s.z;
        let inv2 = (s * s).recip();
        Vec3::splat(2.0 * self.s0) + (2.0 * self.s0 + 2.0 * self.s1 * j * j) * inv2
    }

    /// `∂²Ψ/∂λ_a∂λ_b = 2s₁ J (2J − 1)/(λ_a λ_b)` for `a ≠ b`, as (12, 13, 23).
    pub fn principal_cross_stiffness(&self, s: Vec3) -> Vec3 {
        let j = s.x * s.y * s.z;
        let c = 2.0 * self.s1 * j * (2.0 * j - 1.0);
        Vec3::new(c / (s.x * s.y), c / (s.x * s.z), c / (s.y * s.z))
    }
}
