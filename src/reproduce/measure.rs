//! What the experiments measure on a configuration, and the tests of trends they report.

use super::Check;
use crate::contact::distance::point_triangle::point_triangle_distance;
use crate::math::{Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;
use std::collections::HashMap;

/// The direction of a trend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trend {
    /// Each value above the one before.
    Increasing,
    /// Each value below the one before.
    Decreasing,
}

/// Whether `values` follow `trend` strictly (NaN anywhere: no).
pub fn monotone(values: &[Real], trend: Trend) -> bool {
    values.iter().all(|v| v.is_finite())
        && values.windows(2).all(|w| match trend {
            Trend::Increasing => w[1] > w[0],
            Trend::Decreasing => w[1] < w[0],
        })
}

/// Whether `values` follow `trend` up to noise: no step goes against it by more than
/// `tolerance` × the largest magnitude, and the last value is past the first by more than twice
/// that (a trend clearly above the noise).
pub fn monotone_within(values: &[Real], trend: Trend, tolerance: Real) -> bool {
    let scale = values.iter().fold(0.0 as Real, |m, v| m.max(v.abs()));
    let slack = tolerance * scale;
    let sign = match trend {
        Trend::Increasing => 1.0,
        Trend::Decreasing => -1.0,
    };
    values.iter().all(|v| v.is_finite())
        && values.windows(2).all(|w| sign * (w[1] - w[0]) >= -slack)
        && values.len() >= 2
        && sign * (values[values.len() - 1] - values[0]) > 2.0 * slack
}

/// `a < b < c` style text of a sequence (`>` for decreasing), with `format` per value.
pub fn chain(values: &[Real], format: impl Fn(Real) -> String) -> String {
    let mut s = String::new();
    for (k, &v) in values.iter().enumerate() {
        if k > 0 {
            let prev = values[k - 1];
            s.push_str(if v > prev {
                " < "
            } else if v < prev {
                " > "
            } else {
                " = "
            });
        }
        s.push_str(&format(v));
    }
    s
}

/// Mean and largest dihedral angle [rad] over the interior edges of `triangles` (the angle
/// between the normals of the two triangles sharing the edge: 0 where the surface is flat).
/// Degenerate triangles are skipped. `(0, 0)` when there is no interior edge.
pub fn dihedral_angles(positions: &[Vec3], triangles: &[[u32; 3]]) -> (Real, Real) {
    let normal = |t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        (b - a).cross(c - a).normalize_or_zero()
    };
    let mut edges: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (k, t) in triangles.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            edges.entry((a.min(b), a.max(b))).or_default().push(k);
        }
    }
    let normals: Vec<Vec3> = triangles.iter().map(normal).collect();
    let (mut sum, mut max, mut count) = (0.0, 0.0 as Real, 0usize);
    let mut keys: Vec<_> = edges.into_iter().filter(|(_, t)| t.len() == 2).collect();
    keys.sort_unstable_by_key(|(e, _)| *e);
    for (_, t) in keys {
        let (n0, n1) = (normals[t[0]], normals[t[1]]);
        if n0 == Vec3::ZERO || n1 == Vec3::ZERO {
            continue;
        }
        // atan2 of |sin| and cos: accurate near 0, where acos of the dot product is not
        let angle = n0.cross(n1).length().atan2(n0.dot(n1));
        sum += angle;
        max = max.max(angle);
        count += 1;
    }
    if count == 0 {
        (0.0, 0.0)
    } else {
        (sum / count as Real, max)
    }
}

/// Mass-weighted mean position and velocity of the vertices `range`.
pub fn centre_of_mass(
    model: &Model,
    positions: &[Vec3],
    velocities: &[Vec3],
    range: std::ops::Range<usize>,
) -> (Vec3, Vec3) {
    let (mut m, mut x, mut v) = (0.0, Vec3::ZERO, Vec3::ZERO);
    for i in range {
        let mi = model.masses[i];
        m += mi;
        x += positions[i] * mi;
        v += velocities[i] * mi;
    }
    if m > 0.0 {
        (x / m, v / m)
    } else {
        (Vec3::ZERO, Vec3::ZERO)
    }
}

/// Vertices of membrane `k` of the model.
pub fn membrane_vertices(model: &Model, k: usize) -> std::ops::Range<usize> {
    model.membrane_offsets[k] as usize..model.membrane_offsets[k + 1] as usize
}

/// Triangles of membrane `k` of the model.
pub fn membrane_triangles(model: &Model, k: usize) -> &[[u32; 3]] {
    let r = model.membrane_triangle_offsets[k] as usize
        ..model.membrane_triangle_offsets[k + 1] as usize;
    &model.triangles[r]
}

/// The smallest distance between membranes `a` and `b` (every vertex of each against every
/// triangle of the other), or `None` when nothing is within `cutoff`.
pub fn membrane_gap(
    model: &Model,
    positions: &[Vec3],
    a: usize,
    b: usize,
    cutoff: Real,
) -> Option<Real> {
    let one_way = |from: usize, to: usize| -> Real {
        let tris = membrane_triangles(model, to);
        let boxes: Vec<(Vec3, Vec3)> = tris
            .iter()
            .map(|t| {
                let c = t.map(|i| positions[i as usize]);
                let lo = c[0].min(c[1]).min(c[2]) - Vec3::splat(cutoff);
                let hi = c[0].max(c[1]).max(c[2]) + Vec3::splat(cutoff);
                (lo, hi)
            })
            .collect();
        membrane_vertices(model, from)
            .into_par_iter()
            .map(|v| {
                let p = positions[v];
                let mut best = Real::INFINITY;
                for (t, (lo, hi)) in tris.iter().zip(&boxes) {
                    if p.cmplt(*lo).any() || p.cmpgt(*hi).any() {
                        continue;
                    }
                    let c = t.map(|i| positions[i as usize]);
                    best = best.min(point_triangle_distance(p, c[0], c[1], c[2]).sq_distance);
                }
                best
            })
            .reduce(|| Real::INFINITY, Real::min)
    };
    let d = one_way(a, b).min(one_way(b, a)).sqrt();
    (d <= cutoff).then_some(d)
}

/// A strip of reference length `length` hanging under its own weight: its static hanging length
/// for a principal stress `stress(λ)` [N/m] (uniaxial, no lateral coupling: the A_n laws of the
/// stretching model are a sum over principal stretches). The material point at reference
/// distance `s` above the free end carries the weight below it, `ρ g s` per unit width, so its
/// stretch solves `stress(λ) = ρ g s`; the hanging length is `∫₀ᴸ λ(s) ds` (Simpson, 200
/// panels; λ by bisection on `[1, max_stretch]`).
pub fn hanging_length(
    length: Real,
    areal_density: Real,
    gravity: Real,
    max_stretch: Real,
    stress: impl Fn(Real) -> Real,
) -> Real {
    let stretch = |tension: Real| {
        let (mut lo, mut hi) = (1.0, max_stretch);
        if stress(hi) <= tension {
            return hi;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if stress(mid) < tension {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let n = 200;
    let ds = length / n as Real;
    let mut sum = 0.0;
    for k in 0..=n {
        let s = k as Real * ds;
        let w = if k == 0 || k == n {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        sum += w * stretch(areal_density * gravity * s);
    }
    sum * ds / 3.0
}

/// Radius of a tube around the Y axis: per slab of height along Y, the mean distance of its
/// vertices from the axis; returns the smallest slab mean (the "neck") and the mean over all
/// slabs. `slabs` slabs between the lowest and highest vertex; empty slabs are skipped.
pub fn neck_radius(positions: &[Vec3], slabs: usize) -> (Real, Real) {
    let (lo, hi) = positions
        .iter()
        .fold((Real::INFINITY, Real::NEG_INFINITY), |(l, h), p| {
            (l.min(p.y), h.max(p.y))
        });
    let slabs = slabs.max(1);
    let mut sum = vec![0.0; slabs];
    let mut count = vec![0usize; slabs];
    let span = (hi - lo).max(1e-12);
    for p in positions {
        let k = (((p.y - lo) / span * slabs as Real) as usize).min(slabs - 1);
        sum[k] += (p.x * p.x + p.z * p.z).sqrt();
        count[k] += 1;
    }
    let means: Vec<Real> = sum
        .iter()
        .zip(&count)
        .filter(|(_, &c)| c > 0)
        .map(|(s, &c)| s / c as Real)
        .collect();
    let neck = means.iter().copied().fold(Real::INFINITY, Real::min);
    let mean = means.iter().sum::<Real>() / means.len().max(1) as Real;
    (neck, mean)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generators::rectangle_grid;

    #[test]
    fn trends_and_chains() {
        assert!(monotone(&[1.0, 2.0, 3.0], Trend::Increasing));
        assert!(!monotone(&[1.0, 2.0, 2.0], Trend::Increasing));
        assert!(monotone(&[3.0, 1.0], Trend::Decreasing));
        assert!(!monotone(&[3.0, Real::NAN], Trend::Decreasing));
        assert!(monotone_within(
            &[4.89, 4.91, 4.81, 4.22],
            Trend::Decreasing,
            0.01
        ));
        assert!(!monotone_within(
            &[4.89, 4.89, 4.89, 4.88],
            Trend::Decreasing,
            0.01
        ));
        assert!(!monotone_within(&[4.0, 4.5, 3.0], Trend::Decreasing, 0.01));
        assert_eq!(chain(&[1.0, 2.0, 0.5], |v| format!("{v}")), "1 < 2 > 0.5");
    }

    #[test]
    fn a_flat_grid_has_no_dihedral_angle_and_a_fold_has_one() {
        let g = rectangle_grid(1.0, 1.0, 6, 6);
        let (mean, max) = dihedral_angles(&g.positions, &g.triangles);
        assert!(mean.abs() < 1e-12 && max.abs() < 1e-12);
        // a hinge of two triangles folded to a right angle
        let p = [
            Vec3::ZERO,
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let (mean, max) = dihedral_angles(&p, &[[0, 1, 2], [1, 0, 3]]);
        assert!((max - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{max}");
        assert_eq!(mean, max);
    }

    #[test]
    fn a_linear_strip_hangs_by_the_small_strain_estimate() {
        // stress = 2 s0 (λ − 1): ΔL = ρ g L² / (4 s0)
        let (s0, rho, g, l) = (5000.0, 0.2, 196.0, 1.0);
        let h = hanging_length(l, rho, g, 3.0, |lam| 2.0 * s0 * (lam - 1.0));
        let expected = l + rho * g * l * l / (4.0 * s0);
        assert!((h - expected).abs() < 1e-9, "{h} vs {expected}");
    }

    #[test]
    fn neck_of_a_cylinder_is_its_radius() {
        let pts: Vec<Vec3> = (0..400)
            .map(|k| {
                let a = k as Real * 0.7;
                Vec3::new(0.3 * a.cos(), (k % 20) as Real * 0.05, 0.3 * a.sin())
            })
            .collect();
        let (neck, mean) = neck_radius(&pts, 10);
        assert!((neck - 0.3).abs() < 1e-9 && (mean - 0.3).abs() < 1e-9);
    }
}

/// Repeated wall times [s] of one measurement (interleaved with those it is compared with),
/// over `iterations` iterations; `reached`: whether they got to the target they time.
#[derive(Clone, Debug)]
pub struct Timing {
    /// One sample per repeat.
    pub samples: Vec<Real>,
    /// Iterations each sample covers.
    pub iterations: usize,
    /// Whether the runs reached the target they were timed to.
    pub reached: bool,
}

impl Timing {
    /// Samples over `iterations` iterations.
    pub fn new(samples: Vec<Real>, iterations: usize, reached: bool) -> Timing {
        Timing {
            samples,
            iterations,
            reached,
        }
    }

    /// The median sample.
    pub fn median(&self) -> Real {
        let mut s = self.samples.clone();
        s.sort_by(Real::total_cmp);
        s.get(s.len() / 2).copied().unwrap_or(Real::NAN)
    }

    /// The smallest sample.
    pub fn min(&self) -> Real {
        self.samples.iter().copied().fold(Real::INFINITY, Real::min)
    }

    /// The largest sample.
    pub fn max(&self) -> Real {
        self.samples
            .iter()
            .copied()
            .fold(Real::NEG_INFINITY, Real::max)
    }

    /// The same per iteration.
    pub fn per_iteration(&self) -> Timing {
        let k = self.iterations.max(1) as Real;
        Timing {
            samples: self.samples.iter().map(|t| t / k).collect(),
            ..self.clone()
        }
    }

    /// `median [min–max] ms` with `decimals` decimals.
    pub fn text_with(&self, decimals: usize) -> String {
        format!(
            "{:.d$} [{:.d$}–{:.d$}] ms",
            self.median() * 1e3,
            self.min() * 1e3,
            self.max() * 1e3,
            d = decimals
        )
    }

    /// `median [min–max] ms`, one decimal.
    pub fn text(&self) -> String {
        self.text_with(1)
    }

    /// `median [min–max] ms`, three decimals.
    pub fn text_fine(&self) -> String {
        self.text_with(3)
    }
}

/// `a < b` from repeated timings: shown when every sample of `a` is below every sample of `b`,
/// not shown when every sample of `a` is above every one of `b`, undecided when the spreads
/// overlap (a difference inside the machine's noise).
pub fn faster(a: &Timing, b: &Timing) -> Option<bool> {
    if a.max() < b.min() {
        Some(true)
    } else if a.min() > b.max() {
        Some(false)
    } else {
        None
    }
}

/// Several [`faster`] comparisons together: shown when every one is, not shown when any one
/// is decided against, else undecided.
pub fn all_shown(comparisons: &[Option<bool>]) -> Option<bool> {
    if comparisons.iter().all(|c| *c == Some(true)) {
        Some(true)
    } else if comparisons.contains(&Some(false)) {
        Some(false)
    } else {
        None
    }
}

/// A timing claim decided by [`faster`] (or [`all_shown`] of several), with its evidence; `repeats`
/// names how many interleaved runs each side had.
pub fn timing_check(claim: String, shown: Option<bool>, evidence: String, repeats: usize) -> Check {
    match shown {
        Some(shown) => Check::new(claim, shown, evidence),
        None => Check::undecided(
            claim,
            format!("{evidence}: the spreads of the {repeats} interleaved runs overlap"),
        ),
    }
}
