//! The contact barrier of the local step: Eq. 4's log barrier on the gap beyond the thickness,
//! with Eq. 51's distance rescaling.
//!
//! With ξ the thickness of a pair, `d̂` the barrier support beyond it and ε the minimal
//! separation multiplier:
//!
//! ```text
//! B(g)  = −(g − d̂)² ln(g / d̂)   for 0 < g < d̂, else 0                     (Eq. 4)
//! f(d)  = (1 + ε) ξ                         for d ≤ ξ                      (Eq. 51)
//!         (d − ξ)² / (4εξ) + (1 + ε) ξ      for ξ < d ≤ (1 + 2ε) ξ
//!         d                                 beyond
//! g(d)  = f(d) − ξ ≥ εξ                     the rescaled gap (Eq. 50)
//! ```
//!
//! The paper's descent direction (Eq. 49) pushes a pair apart with the magnitude `B′(g(d))`
//! along the distance gradient — without the chain factor `f′(d)`, which would vanish below ξ.
//! That direction is the exact negative gradient of the pair energy defined here,
//! `Ψ(d) = −∫_d^∞ B′(g(s)) ds` ([`pair_energy`]): `Ψ = B(d − ξ)` beyond `(1 + 2ε)ξ`, a
//! Gauss–Legendre integral over the blend, and linear (slope `B′(εξ)`, bounded) below ξ. So
//! Eq. 47 has a well-defined objective that the local step's line search can decrease, its
//! gradient is bounded (Fig. 8), and it still pushes pairs that are closer than ξ apart.

use crate::math::Real;

/// The constants of one pair's barrier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Barrier {
    /// Thickness ξ (minimum separation) [m].
    pub thickness: Real,
    /// Support `d̂` beyond the thickness [m].
    pub support: Real,
    /// Minimal separation multiplier ε.
    pub separation: Real,
}

/// Eq. 4, `B(g)`, for `g > 0`.
#[inline]
pub fn log_barrier(g: Real, support: Real) -> Real {
    if g >= support {
        0.0
    } else {
        -(g - support).powi(2) * (g / support).ln()
    }
}

/// `B′(g) ≤ 0`, for `g > 0`.
#[inline]
pub fn log_barrier_derivative(g: Real, support: Real) -> Real {
    if g >= support {
        0.0
    } else {
        let e = g - support;
        -2.0 * e * (g / support).ln() - e * e / g
    }
}

/// `B″(g) ≥ 0`, for `g > 0`.
#[inline]
pub fn log_barrier_second_derivative(g: Real, support: Real) -> Real {
    if g >= support {
        0.0
    } else {
        let e = g - support;
        -2.0 * (g / support).ln() - 4.0 * e / g + e * e / (g * g)
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1] (8 points; exact for degree 15).
const GAUSS_NODES: [Real; 4] = [
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_2,
];
const GAUSS_WEIGHTS: [Real; 4] = [
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_5,
    0.101_228_536_290_376_3,
];

impl Barrier {
    /// The barrier shrunk to reach no farther than `reach` (a pair of one membrane that is
    /// close at rest, [`crate::contact::pairs`]): the support gives way first, down to ξ, so
    /// the thickness — the minimum separation a user set — is kept wherever the rest distance
    /// leaves room for it (`reach ≥ 2ξ`); below that, thickness and support are `reach / 2`
    /// each.
    pub fn fitted_within(self, reach: Real) -> Barrier {
        if self.reach() <= reach {
            return self;
        }
        let (thickness, support) = if reach >= 2.0 * self.thickness {
            (self.thickness, reach - self.thickness)
        } else {
            (0.5 * reach, 0.5 * reach)
        };
        Barrier {
            thickness,
            support,
            ..self
        }
    }

    /// The gap at which Eq. 47's pair weight is set ([`crate::contact::ContactParams`]'s
    /// `stiffness`): ξ beyond the thickness, or half the support where the support is
    /// shorter than 2ξ (a fitted barrier, or `barrier_support < 2`), where `B′(ξ)` would be
    /// small or zero.
    #[inline]
    pub fn reference_gap(&self) -> Real {
        self.thickness.min(0.5 * self.support)
    }

    /// Distance at which the barrier stops acting: `ξ + d̂` [m].
    #[inline]
    pub fn reach(&self) -> Real {
        self.thickness + self.support
    }

    /// Eq. 51, `f(d)`.
    #[inline]
    pub fn rescaled_distance(&self, d: Real) -> Real {
        let (xi, eps) = (self.thickness, self.separation);
        if d <= xi {
            (1.0 + eps) * xi
        } else if d <= (1.0 + 2.0 * eps) * xi {
            (d - xi).powi(2) / (4.0 * eps * xi) + (1.0 + eps) * xi
        } else {
            d
        }
    }

    /// `Ψ′(d) = B′(f(d) − ξ) ≤ 0`: the magnitude of Eq. 49's push (negated) at distance `d`.
    #[inline]
    pub fn derivative(&self, d: Real) -> Real {
        if d >= self.reach() {
            return 0.0;
        }
        log_barrier_derivative(self.rescaled_distance(d) - self.thickness, self.support)
    }

    /// `Ψ″(d) = B″(f(d) − ξ) f′(d) ≥ 0`: the curvature of the pair energy (zero below ξ, where
    /// Ψ is linear, and beyond the reach).
    #[inline]
    pub fn second_derivative(&self, d: Real) -> Real {
        let (xi, eps) = (self.thickness, self.separation);
        if d >= self.reach() || d <= xi {
            return 0.0;
        }
        let slope = if d <= (1.0 + 2.0 * eps) * xi {
            (d - xi) / (2.0 * eps * xi)
        } else {
            1.0
        };
        log_barrier_second_derivative(self.rescaled_distance(d) - xi, self.support) * slope
    }

    /// The largest push `|Ψ′|` (at and below ξ): `|B′(εξ)|`.
    #[inline]
    pub fn max_derivative(&self) -> Real {
        -log_barrier_derivative(self.separation * self.thickness, self.support)
    }

    /// `Ψ(d) ≥ 0`, the pair energy whose derivative is [`Barrier::derivative`] (module docs).
    pub fn pair_energy(&self, d: Real) -> Real {
        let (xi, eps) = (self.thickness, self.separation);
        let blend_end = (1.0 + 2.0 * eps) * xi;
        if d >= self.reach() {
            return 0.0;
        }
        if d >= blend_end {
            return log_barrier(d - xi, self.support);
        }
        // Ψ(d) = Ψ(d₁) − ∫_d^{d₁} Ψ′(s) ds over the blend (smooth integrand)
        let from = d.max(xi);
        let at_blend_end = log_barrier(blend_end - xi, self.support);
        let (mid, half) = (0.5 * (from + blend_end), 0.5 * (blend_end - from));
        let integral: Real = GAUSS_NODES
            .iter()
            .zip(GAUSS_WEIGHTS)
            .map(|(&x, w)| w * (self.derivative(mid - half * x) + self.derivative(mid + half * x)))
            .sum::<Real>()
            * half;
        let at_from = at_blend_end - integral;
        if d >= xi {
            at_from
        } else {
            // linear below ξ with the bounded slope B′(εξ)
            at_from - self.derivative(xi) * (xi - d)
        }
    }
}

/// The barrier of a 1.5 mm thick pair with the default support and separation (tests).
#[cfg(test)]
pub(crate) fn test_barrier() -> Barrier {
    Barrier {
        thickness: 1.5e-3,
        support: 6e-3,
        separation: 0.1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn barrier() -> Barrier {
        test_barrier()
    }

    #[test]
    fn rescaling_is_c1_and_keeps_the_gap_above_eps_xi() {
        let b = barrier();
        let xi = b.thickness;
        for &d in &[0.0, 0.5 * xi, xi, 1.1 * xi, 1.2 * xi, 2.0 * xi] {
            assert!(b.rescaled_distance(d) - xi >= b.separation * xi * (1.0 - 1e-12));
        }
        // continuity of f and f′ at both joints
        let h = 1e-12;
        for joint in [xi, (1.0 + 2.0 * b.separation) * xi] {
            let (l, r) = (
                b.rescaled_distance(joint - h),
                b.rescaled_distance(joint + h),
            );
            assert!((l - r).abs() < 1e-10, "f jumps at {joint}");
            let dl = (b.rescaled_distance(joint) - b.rescaled_distance(joint - 1e-8)) / 1e-8;
            let dr = (b.rescaled_distance(joint + 1e-8) - b.rescaled_distance(joint)) / 1e-8;
            assert!((dl - dr).abs() < 1e-4, "f′ jumps at {joint}: {dl} vs {dr}");
        }
    }

    #[test]
    fn barrier_derivative_matches_finite_differences() {
        let d_hat = 6e-3;
        for &g in &[1e-4, 1e-3, 3e-3, 5.9e-3] {
            let h = 1e-9;
            let fd = (log_barrier(g + h, d_hat) - log_barrier(g - h, d_hat)) / (2.0 * h);
            let exact = log_barrier_derivative(g, d_hat);
            assert!(
                (fd - exact).abs() < 1e-6 * exact.abs().max(1e-6),
                "{g}: {fd} vs {exact}"
            );
        }
        assert_eq!(log_barrier(d_hat, d_hat), 0.0);
        assert_eq!(log_barrier_derivative(d_hat, d_hat), 0.0);
    }

    #[test]
    fn barrier_second_derivative_matches_finite_differences_and_is_positive() {
        let d_hat = 6e-3;
        for &g in &[1e-4, 1e-3, 3e-3, 5.9e-3] {
            let h = 1e-9;
            let fd = (log_barrier_derivative(g + h, d_hat) - log_barrier_derivative(g - h, d_hat))
                / (2.0 * h);
            let exact = log_barrier_second_derivative(g, d_hat);
            assert!(exact > 0.0, "{g}: {exact}");
            assert!((fd - exact).abs() < 1e-5 * exact, "{g}: {fd} vs {exact}");
        }
        assert_eq!(log_barrier_second_derivative(d_hat, d_hat), 0.0);
    }

    #[test]
    fn pair_curvature_matches_finite_differences_of_the_push_in_every_region() {
        let b = barrier();
        let xi = b.thickness;
        for &d in &[
            0.5 * xi,
            1.05 * xi,
            1.15 * xi,
            1.5 * xi,
            3.0 * xi,
            4.9 * xi,
            6.0 * xi,
        ] {
            let h = 1e-10;
            let fd = (b.derivative(d + h) - b.derivative(d - h)) / (2.0 * h);
            let exact = b.second_derivative(d);
            assert!(exact >= 0.0, "{d}: {exact}");
            assert!(
                (fd - exact).abs() <= 1e-5 * exact.abs().max(1.0),
                "{d}: {fd} vs {exact}"
            );
        }
    }

    #[test]
    fn pair_energy_is_the_antiderivative_of_the_push_in_every_region() {
        let b = barrier();
        let xi = b.thickness;
        let blend_end = (1.0 + 2.0 * b.separation) * xi;
        for &d in &[
            0.2 * xi,
            0.99 * xi,
            1.01 * xi,
            1.1 * xi,
            0.999 * blend_end,
            1.001 * blend_end,
            2.0 * xi,
            4.0 * xi,
            0.999 * b.reach(),
        ] {
            let h = 1e-9;
            let fd = (b.pair_energy(d + h) - b.pair_energy(d - h)) / (2.0 * h);
            let exact = b.derivative(d);
            let scale = b.max_derivative();
            assert!(
                (fd - exact).abs() < 1e-6 * scale,
                "d = {d}: {fd} vs {exact}"
            );
        }
        // continuous at the joints, zero beyond the reach, decreasing in d
        for joint in [xi, blend_end] {
            let (l, r) = (b.pair_energy(joint - 1e-13), b.pair_energy(joint + 1e-13));
            let slope_bound = 2.0 * 1e-13 * b.max_derivative();
            assert!((l - r).abs() <= slope_bound + 1e-12 * b.pair_energy(joint));
        }
        assert_eq!(b.pair_energy(b.reach()), 0.0);
        let mut previous = Real::INFINITY;
        for k in 0..100 {
            let e = b.pair_energy(k as Real * b.reach() / 99.0);
            assert!(e <= previous);
            previous = e;
        }
    }

    #[test]
    fn push_is_bounded_by_its_value_at_eps_xi() {
        let b = barrier();
        let max = b.max_derivative();
        assert!(max > 0.0 && max.is_finite());
        for k in 0..200 {
            let d = k as Real * b.reach() / 199.0;
            assert!(-b.derivative(d) <= max * (1.0 + 1e-12));
        }
        assert!((-b.derivative(0.0) - max).abs() < 1e-12 * max);
    }

    #[test]
    fn a_fitted_barrier_keeps_its_thickness_where_there_is_room_and_stays_continuous() {
        let b = barrier(); // ξ = 1.5 mm, reach 7.5 mm
        assert_eq!(b.fitted_within(8e-3), b);
        // room for ξ: the support gives way
        let f = b.fitted_within(5e-3);
        assert_eq!(f.thickness, b.thickness);
        assert!((f.reach() - 5e-3).abs() < 1e-15);
        // below 2ξ both are halved, continuous at 2ξ
        let at = b.fitted_within(2.0 * b.thickness);
        let below = b.fitted_within(2.0 * b.thickness * (1.0 - 1e-9));
        assert!((at.thickness - below.thickness).abs() < 1e-11);
        assert!((at.support - below.support).abs() < 1e-11);
        let small = b.fitted_within(1e-3);
        assert_eq!((small.thickness, small.support), (5e-4, 5e-4));
        // the weight's reference gap pushes for every fitted barrier (B′ < 0 there)
        for r in [8e-3, 5e-3, 3e-3, 2e-3, 1e-3, 1e-5] {
            let f = b.fitted_within(r);
            let g = f.reference_gap();
            assert!(g > 0.0 && g < f.support, "{r}: {f:?}");
            assert!(log_barrier_derivative(g, f.support) < 0.0);
        }
        assert_eq!(b.reference_gap(), b.thickness);
    }
}
