//! Strict strain limits: an optional `[min, max]` on a membrane's principal stretches (issue
//! #14, item 7; the paper lists their absence as its limitation).
//!
//! Two layers, documented in docs/scenes.md ("Strain limits"):
//! - in the solve (`newton-pcg`), a C-IPC-style log barrier on each principal stretch of every
//!   triangle (`solver::strain_barrier`), `Ψ_L(λ) = κ [b(max − λ, d̂⁺) + b(λ − min, d̂⁻)]` with
//!   `b(d, d̂) = −(d − d̂)² ln(d / d̂)` for `d < d̂` (zero beyond, C² at `d̂`), `κ = s₀` and the
//!   reach `d̂ = min(0.1, (max − 1) / 4)` (and `(1 − min) / 4` below), singular at the limit
//!   itself; the line search keeps every triangle inside: it carries the load near the limit,
//!   so a cloth stretched to its limit has its steps solved;
//! - after the step, `solver::strain_limit` pulls back, along their step segments, the vertices
//!   of any triangle still outside the bounds (a safety net), so that no written triangle ever
//!   leaves them.
//!
//! Within `ε = 1e-3 d̂` of a bound (and past it) `b` continues as its second-order Taylor
//! expansion: a triangle that starts a step outside (a moving handle, the safety net's
//! bisection tolerance) meets a finite, still rising stress that pushes it back.
//!
//! Relation to [`super::StretchClamp`]: the clamp is the reference code's safety net on the
//! stretches the *material* sees (stress frozen beyond it; the mesh may stretch further); a
//! strain limit bounds the *mesh*. Both apply: the barrier is evaluated at the clamped
//! stretches like the law, so keep the limit inside the clamp.

use crate::math::Real;
use serde::{Deserialize, Serialize};

/// The bounds a scene asks for (`strain_limit = { min = …, max = … }`; either may be left out).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StrainLimit {
    /// Smallest principal stretch a triangle may take (`0 < min < 1`).
    pub min: Option<Real>,
    /// Largest principal stretch a triangle may take (`max > 1`).
    pub max: Option<Real>,
}

impl StrainLimit {
    /// Whether either bound is set.
    pub fn is_set(&self) -> bool {
        self.min.is_some() || self.max.is_some()
    }

    /// Checks the bounds; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(min) = self.min {
            if !(min.is_finite() && min > 0.0 && min < 1.0) {
                return Err(format!(
                    "strain_limit.min must satisfy 0 < min < 1, got {min}"
                ));
            }
        }
        if let Some(max) = self.max {
            if !(max.is_finite() && max > 1.0) {
                return Err(format!("strain_limit.max must be > 1, got {max}"));
            }
        }
        Ok(())
    }

    /// The lower and upper bound (`0` and `∞` where not set).
    pub fn bounds(&self) -> (Real, Real) {
        (self.min.unwrap_or(0.0), self.max.unwrap_or(Real::INFINITY))
    }

    /// Whether a principal stretch `s` is within the bounds.
    #[inline]
    pub fn admits(&self, s: Real) -> bool {
        let (lo, hi) = self.bounds();
        s >= lo && s <= hi
    }

    /// The solve's barrier for a membrane of modulus `s0` (`None` without bounds).
    pub fn barrier(&self, s0: Real) -> Option<StretchBarrier> {
        if !self.is_set() {
            return None;
        }
        // singular at the bounds themselves
        let reach = |gap: Real| (0.25 * gap).min(0.1);
        Some(StretchBarrier {
            min: self.min,
            max: self.max,
            reach_min: self.min.map_or(0.0, |m| reach(1.0 - m)),
            reach_max: self.max.map_or(0.0, |m| reach(m - 1.0)),
            kappa: s0,
        })
    }
}

/// The barrier `Ψ_L` of the module docs, per principal stretch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StretchBarrier {
    min: Option<Real>,
    max: Option<Real>,
    reach_min: Real,
    reach_max: Real,
    kappa: Real,
}

/// Fraction of the reach below which `b` continues as its second-order Taylor expansion (C²),
/// so that a stretch at or past a bound meets a finite, still rising stress.
const EVALUATION_MARGIN: Real = 1e-3;

/// `b(d, d̂) = −(d − d̂)² ln(d/d̂)` and its first two derivatives in `d` (zero for `d ≥ d̂`),
/// continued below `d = ε d̂` by its Taylor expansion there.
#[inline]
fn log_barrier(d: Real, reach: Real) -> (Real, Real, Real) {
    if d >= reach {
        return (0.0, 0.0, 0.0);
    }
    let floor = EVALUATION_MARGIN * reach;
    let exact = |d: Real| {
        let (g, l) = (d - reach, (d / reach).ln());
        (
            -g * g * l,
            -2.0 * g * l - g * g / d,
            -2.0 * l - 4.0 * g / d + g * g / (d * d),
        )
    };
    if d >= floor {
        return exact(d);
    }
    let (b, db, ddb) = exact(floor);
    let x = d - floor;
    (b + db * x + 0.5 * ddb * x * x, db + ddb * x, ddb)
}

impl StretchBarrier {
    /// `(Ψ_L, ∂Ψ_L/∂λ, ∂²Ψ_L/∂λ²)` of one stretch.
    #[inline]
    pub fn terms(&self, s: Real) -> (Real, Real, Real) {
        let (mut e, mut de, mut dde) = (0.0, 0.0, 0.0);
        if let Some(max) = self.max {
            let (b, db, ddb) = log_barrier(max - s, self.reach_max);
            e += b;
            de -= db;
            dde += ddb;
        }
        if let Some(min) = self.min {
            let (b, db, ddb) = log_barrier(s - min, self.reach_min);
            e += b;
            de += db;
            dde += ddb;
        }
        (self.kappa * e, self.kappa * de, self.kappa * dde)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn barrier() -> StretchBarrier {
        StrainLimit {
            min: Some(0.9),
            max: Some(1.05),
        }
        .barrier(500.0)
        .unwrap()
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let b = barrier();
        // the barrier's bounds: 0.9 and 1.05 (the limit itself)
        for s in [
            0.88, 0.9, 0.90001, 0.91, 0.93, 0.97, 1.0, 1.04, 1.045, 1.0499, 1.04999, 1.05, 1.06_f64,
        ] {
            let h = 1e-4 * (1.05 - s).abs().min((s - 0.9).abs()).max(1e-4);
            let (e, de, dde) = b.terms(s);
            let fd = (b.terms(s + h).0 - b.terms(s - h).0) / (2.0 * h);
            let fdd = (b.terms(s + h).1 - b.terms(s - h).1) / (2.0 * h);
            assert!(
                (fd - de).abs() <= 1e-5 * de.abs().max(1.0),
                "{s}: {fd} vs {de}"
            );
            assert!(
                (fdd - dde).abs() <= 1e-4 * dde.abs().max(1.0),
                "{s}: {fdd} vs {dde}"
            );
            assert!(e >= 0.0 && dde >= 0.0);
        }
    }

    #[test]
    fn zero_inside_the_reach_and_unbounded_at_the_limit() {
        let b = barrier();
        // bounds 0.9 and 1.05; reach 0.0125 below the upper, 0.025 above the lower
        for s in [0.93, 1.0, 1.037] {
            assert_eq!(b.terms(s), (0.0, 0.0, 0.0));
        }
        assert!(b.terms(1.05).1 > 1e2 * b.terms(1.045).1);
        assert!(b.terms(0.9).1 < 1e2 * b.terms(0.905).1);
        assert!(b.terms(1.045).1 > 0.0 && b.terms(0.91).1 < 0.0);
        // past a bound the stress keeps rising, C¹ with the expansion
        assert!(b.terms(1.06).1 > b.terms(1.05).1 && b.terms(0.89).1 < b.terms(0.9).1);
    }

    #[test]
    fn bounds_are_validated() {
        for (min, max) in [
            (Some(1.2), None),
            (None, Some(0.99)),
            (Some(Real::NAN), None),
        ] {
            assert!(StrainLimit { min, max }.validate().is_err());
        }
        assert!(StrainLimit::default().barrier(1.0).is_none());
    }
}
