//! Hyperelastic laws in principal stretches (paper §5) and the split of their principal stress
//! `P̂ = ∂Ψ/∂λ` into `P̂⁺ ≥ 0` (treated implicitly, Eq. 20) and `P̂⁻ ≤ 0` (explicit, Eq. 21).
//!
//! Every law is a pure function of the three (clamped, positive) principal stretches; the
//! [`Material`] enum dispatches without virtual calls so the kernels stay data-parallel.

mod neo_hookean;
mod strain_limit;
mod stretching;
mod stvk;

pub use neo_hookean::NeoHookean;
pub use strain_limit::{StrainLimit, StretchBarrier};
pub use stretching::Stretching;
pub use stvk::StVenantKirchhoff;

use crate::math::{Real, Vec3};
use serde::{Deserialize, Serialize};

/// A principal stress split into its non-negative and non-positive parts (Eq. 19).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitStress {
    /// `P̂⁺ ≥ 0`, per principal direction.
    pub plus: Vec3,
    /// `P̂⁻ ≤ 0`, per principal direction.
    pub minus: Vec3,
}

impl SplitStress {
    /// The full principal stress `P̂ = P̂⁺ + P̂⁻`.
    pub fn total(&self) -> Vec3 {
        self.plus + self.minus
    }
}

/// The stretching law of a membrane, with its parameters in the paper's units (Table 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Material {
    /// Compressible neo-Hookean, Eq. 35.
    NeoHookean(NeoHookean),
    /// The stretching model `s₀ Σ A_n(λ)` of Xu et al. (Eq. 38–39); `n = 3` is the paper's A₃.
    Stretching(Stretching),
    /// St. Venant–Kirchhoff with Lamé parameters `s₀ = μ`, `s₁ = λ`.
    Stvk(StVenantKirchhoff),
}

impl Default for Material {
    fn default() -> Self {
        Material::Stretching(Stretching { s0: 500.0, n: 3 })
    }
}

impl Material {
    /// Strain-energy density Ψ(λ₁, λ₂, λ₃) [J/m²].
    pub fn energy_density(&self, s: Vec3) -> Real {
        match self {
            Material::NeoHookean(m) => m.energy_density(s),
            Material::Stretching(m) => m.energy_density(s),
            Material::Stvk(m) => m.energy_density(s),
        }
    }

    /// Principal stress `P̂ = ∂Ψ/∂λ` split as in Eq. 37 / 40.
    pub fn split_stress(&self, s: Vec3) -> SplitStress {
        match self {
            Material::NeoHookean(m) => m.split_stress(s),
            Material::Stretching(m) => m.split_stress(s),
            Material::Stvk(m) => m.split_stress(s),
        }
    }

    /// Diagonal of the principal tangent `∂P̂_m/∂λ_m` (used by the preconditioner).
    pub fn principal_stiffness(&self, s: Vec3) -> Vec3 {
        match self {
            Material::NeoHookean(m) => m.principal_stiffness(s),
            Material::Stretching(m) => m.principal_stiffness(s),
            Material::Stvk(m) => m.principal_stiffness(s),
        }
    }

    /// Off-diagonal second derivatives `(∂²Ψ/∂λ₁∂λ₂, ∂²Ψ/∂λ₁∂λ₃, ∂²Ψ/∂λ₂∂λ₃)`; with
    /// [`Material::principal_stiffness`] on the diagonal they make the principal Hessian that the
    /// projected Newton method uses (`solver::hessian`).
    pub fn principal_cross_stiffness(&self, s: Vec3) -> Vec3 {
        match self {
            Material::NeoHookean(m) => m.principal_cross_stiffness(s),
            Material::Stretching(_) => Vec3::ZERO,
            Material::Stvk(m) => m.principal_cross_stiffness(s),
        }
    }

    /// Principal stress `P̂ = ∂Ψ/∂λ`.
    pub fn principal_stress(&self, s: Vec3) -> Vec3 {
        self.split_stress(s).total()
    }

    /// Checks the parameters; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: Real| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "material parameter {name} must be a positive number, got {v}"
                ))
            }
        };
        let non_negative = |name: &str, v: Real| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("material parameter {name} must be ≥ 0, got {v}"))
            }
        };
        match self {
            Material::NeoHookean(m) => {
                positive("s0", m.s0)?;
                non_negative("s1", m.s1)
            }
            Material::Stretching(m) => {
                positive("s0", m.s0)?;
                if m.n < 2 {
                    return Err(format!(
                        "stretching model exponent n must be ≥ 2, got {}",
                        m.n
                    ));
                }
                Ok(())
            }
            Material::Stvk(m) => {
                positive("s0", m.s0)?;
                non_negative("s1", m.s1)
            }
        }
    }

    /// The stretch modulus `s₀` used to scale bending (`k_b` is a multiple of it).
    pub fn s0(&self) -> Real {
        match self {
            Material::NeoHookean(m) => m.s0,
            Material::Stretching(m) => m.s0,
            Material::Stvk(m) => m.s0,
        }
    }
}

/// A membrane's law as the kernels evaluate it: the stretching law at stretches inside
/// `clamp` (a strain limit's barrier acts on the triangles instead, in `newton-pcg`'s potential:
/// `solver::strain_barrier`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Law {
    /// The stretching law.
    pub material: Material,
    /// The stretches the law is evaluated at.
    pub clamp: StretchClamp,
}

impl Law {
    /// Strain-energy density [J/m²].
    #[inline]
    pub fn energy_density(&self, s: Vec3) -> Real {
        self.material.energy_density(s)
    }

    /// Principal stress, split.
    #[inline]
    pub fn split_stress(&self, s: Vec3) -> SplitStress {
        self.material.split_stress(s)
    }

    /// Diagonal of the principal tangent.
    #[inline]
    pub fn principal_stiffness(&self, s: Vec3) -> Vec3 {
        self.material.principal_stiffness(s)
    }

    /// Off-diagonal second derivatives.
    #[inline]
    pub fn principal_cross_stiffness(&self, s: Vec3) -> Vec3 {
        self.material.principal_cross_stiffness(s)
    }
}

/// The strain limiter of the reference code, made explicit: singular values are clamped to
/// `[min, max]` before stresses are evaluated (method notes §2). Beyond the clamp the stress is
/// frozen at its clamp value and the energy continues to first order, so force and energy stay
/// consistent. It also keeps `F⁻¹` (bending) finite for collapsed or inverted vertices.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StretchClamp {
    /// Smallest principal stretch seen by the material (default 0.3, as the authors' code).
    pub min: Real,
    /// Largest principal stretch seen by the material (default 3.33).
    pub max: Real,
}

impl Default for StretchClamp {
    fn default() -> Self {
        StretchClamp {
            min: 0.3,
            max: 1.0 / 0.3,
        }
    }
}

impl StretchClamp {
    /// Clamps each singular value into `[min, max]`.
    #[inline]
    pub fn apply(&self, s: Vec3) -> Vec3 {
        s.clamp(Vec3::splat(self.min), Vec3::splat(self.max))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Every law in the crate, with representative parameters.
    pub fn all_materials() -> Vec<Material> {
        vec![
            Material::NeoHookean(NeoHookean {
                s0: 1200.0,
                s1: 800.0,
            }),
            Material::Stretching(Stretching { s0: 500.0, n: 3 }),
            Material::Stretching(Stretching { s0: 500.0, n: 2 }),
            Material::Stretching(Stretching { s0: 500.0, n: 5 }),
            Material::Stvk(StVenantKirchhoff {
                s0: 1000.0,
                s1: 400.0,
            }),
        ]
    }

    fn stretch_samples() -> Vec<Vec3> {
        let vals = [0.35, 0.6, 0.9, 1.0, 1.1, 1.5, 2.2, 3.0];
        let mut out = Vec::new();
        for &a in &vals {
            for &b in &vals {
                for &c in &[0.5, 1.0, 1.7] {
                    out.push(Vec3::new(a, b, c));
                }
            }
        }
        out
    }

    #[test]
    fn principal_stress_is_energy_derivative() {
        for m in all_materials() {
            for s in stretch_samples() {
                let p = m.principal_stress(s);
                for k in 0..3 {
                    let h = 1e-6 * s[k];
                    let mut sp = s;
                    let mut sm = s;
                    sp[k] += h;
                    sm[k] -= h;
                    let fd = (m.energy_density(sp) - m.energy_density(sm)) / (2.0 * h);
                    let tol = 1e-6 * (1.0 + p[k].abs() + fd.abs());
                    assert!(
                        (fd - p[k]).abs() < tol,
                        "{m:?} at {s}: P̂[{k}] = {} vs FD {fd}",
                        p[k]
                    );
                }
            }
        }
    }

    #[test]
    fn principal_stiffness_is_stress_derivative() {
        for m in all_materials() {
            for s in stretch_samples() {
                let k = m.principal_stiffness(s);
                for a in 0..3 {
                    let h = 1e-6 * s[a];
                    let (mut sp, mut sm) = (s, s);
                    sp[a] += h;
                    sm[a] -= h;
                    let fd = (m.principal_stress(sp)[a] - m.principal_stress(sm)[a]) / (2.0 * h);
                    assert!(
                        (fd - k[a]).abs() < 1e-6 * (1.0 + fd.abs()),
                        "{m:?} at {s}: {} vs {fd}",
                        k[a]
                    );
                }
            }
        }
    }

    #[test]
    fn principal_cross_stiffness_is_stress_derivative() {
        for m in all_materials() {
            for s in stretch_samples() {
                let k = m.principal_cross_stiffness(s);
                for (slot, (a, b)) in [(0, 1), (0, 2), (1, 2)].into_iter().enumerate() {
                    let h = 1e-6 * s[b];
                    let (mut sp, mut sm) = (s, s);
                    sp[b] += h;
                    sm[b] -= h;
                    let fd = (m.principal_stress(sp)[a] - m.principal_stress(sm)[a]) / (2.0 * h);
                    assert!(
                        (fd - k[slot]).abs() < 1e-6 * (1.0 + fd.abs()),
                        "{m:?} at {s}: d2/d{a}d{b} {} vs {fd}",
                        k[slot]
                    );
                }
            }
        }
    }

    #[test]
    fn split_has_the_right_signs() {
        for m in all_materials() {
            for s in stretch_samples() {
                let sp = m.split_stress(s);
                assert!(
                    sp.plus.min_element() >= 0.0,
                    "{m:?} at {s}: P̂⁺ = {}",
                    sp.plus
                );
                assert!(
                    sp.minus.max_element() <= 0.0,
                    "{m:?} at {s}: P̂⁻ = {}",
                    sp.minus
                );
            }
        }
    }

    #[test]
    fn rest_state_is_stress_and_energy_free() {
        for m in all_materials() {
            let p = m.principal_stress(Vec3::ONE);
            assert!(p.abs().max_element() < 1e-9 * m.s0(), "{m:?}: P̂(1) = {p}");
            assert!(m.energy_density(Vec3::ONE).abs() < 1e-9 * m.s0());
            // and the rest state is a minimum: energy grows in every direction
            for k in 0..3 {
                let mut s = Vec3::ONE;
                s[k] = 1.05;
                assert!(m.energy_density(s) > 0.0);
                s[k] = 0.95;
                assert!(m.energy_density(s) > 0.0);
            }
        }
    }

    #[test]
    fn a3_matches_the_paper_formula() {
        // Eq. 40 with the method notes' correction: P̂⁺ = s₀λ³/3, P̂⁻ = −s₀λ⁻³/3.
        let m = Stretching { s0: 3.0, n: 3 };
        let s = Vec3::new(1.7, 0.8, 1.0);
        let sp = m.split_stress(s);
        assert!((sp.plus.x - 1.7f64.powi(3)).abs() < 1e-12);
        assert!((sp.minus.y + 0.8f64.powi(-3)).abs() < 1e-12);
    }
}
