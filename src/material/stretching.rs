//! The stretching model of Xu et al. 2015 used by the paper (Eq. 38–40):
//! `Ψ = s₀ Σ_m A_n(λ_m)`, `A_n(s) = (1/n) ((s^{n+1} − 1)/(n+1) + (s^{1−n} − 1)/(n−1))`.

use super::SplitStress;
use crate::math::{Real, Vec3};
use serde::{Deserialize, Serialize};

/// `s₀ Σ A_n(λ)`; `n = 3` is the paper's A₃.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stretching {
    /// Stretch modulus `s₀` [N/m]; the small-strain Young's modulus is `2 s₀`.
    pub s0: Real,
    /// Exponent `n ≥ 2` (default 3).
    #[serde(default = "default_n")]
    pub n: i32,
}

fn default_n() -> i32 {
    3
}

/// `x^e` for the exponents of A₃ as plain products, the same roundings as `powi`'s
/// square-and-multiply (`x·x²`, `1/x²`, …; tested bit for bit), so the paper's `n = 3` costs no
/// runtime-exponent call; other exponents through `powi`.
#[inline(always)]
fn power(x: Real, e: i32) -> Real {
    match e {
        2 => x * x,
        3 => x * (x * x),
        4 => (x * x) * (x * x),
        -2 => 1.0 / (x * x),
        -3 => 1.0 / (x * (x * x)),
        -4 => 1.0 / ((x * x) * (x * x)),
        _ => x.powi(e),
    }
}

impl Stretching {
    #[inline]
    fn a_n(&self, s: Real) -> Real {
        let n = self.n as Real;
        ((power(s, self.n + 1) - 1.0) / (n + 1.0) + (power(s, 1 - self.n) - 1.0) / (n - 1.0)) / n
    }

    /// Ψ = s₀ Σ A_n(λ_m), Eq. 38.
    pub fn energy_density(&self, s: Vec3) -> Real {
        self.s0 * (self.a_n(s.x) + self.a_n(s.y) + self.a_n(s.z))
    }

    /// `A_n'(λ) = (λⁿ − λ⁻ⁿ)/n`, split as `P̂⁺ = s₀λⁿ/n`, `P̂⁻ = −s₀λ⁻ⁿ/n` (Eq. 40, whose
    /// printed `λ⁻³` in the positive part is a typo for `λ³`).
    pub fn split_stress(&self, s: Vec3) -> SplitStress {
        let n = self.n as Real;
        let pow = |v: Vec3, e: i32| Vec3::new(power(v.x, e), power(v.y, e), power(v.z, e));
        SplitStress {
            plus: self.s0 / n * pow(s, self.n),
            minus: -self.s0 / n * pow(s, -self.n),
        }
    }

    /// `∂P̂/∂λ = s₀ (λⁿ⁻¹ + λ⁻ⁿ⁻¹)`.
    pub fn principal_stiffness(&self, s: Vec3) -> Vec3 {
        let f = |l: Real| self.s0 * (power(l, self.n - 1) + power(l, -self.n - 1));
        Vec3::new(f(s.x), f(s.y), f(s.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The products give `powi`'s results bit for bit (so frames do not change with them).
    #[test]
    fn power_is_powi_bit_for_bit() {
        let mut seed = 7_u64;
        for _ in 0..200_000 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // stretches 0.05–20 and arbitrary bit patterns of positive doubles
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let x = if seed & 1 == 0 {
                0.05 * 400f64.powf(u)
            } else {
                f64::from_bits((seed >> 2) & 0x7fef_ffff_ffff_ffff)
            };
            for e in -6..=6 {
                let (a, b) = (power(x, e), x.powi(std::hint::black_box(e)));
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "{x}^{e}: {a} vs {b}"
                );
            }
        }
    }
}
