//! Edge–edge (segment–segment) distance.

use crate::math::{Real, Vec3};

use super::cross_accurate;
use super::point_edge::{point_edge_distance, PointEdgeDistance, PointEdgeRegion};

/// Below this value of `‖ea × eb‖² / (‖ea‖² ‖eb‖²)` (the squared sine of the angle between
/// the edges) the edges count as parallel and only the boundary candidates are measured. With
/// the compensated cross product the interior solution stays accurate well below this; above
/// it the boundary-only answer overestimates by at most `1e-10 × edge length`.
pub const PARALLEL_SIN2: Real = 1e-20;

/// A feature of one edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeFeature {
    /// The first endpoint (also every zero-length edge).
    V0,
    /// The second endpoint.
    V1,
    /// The open segment.
    Interior,
}

/// Which features of the two edges are closest (ipc-toolkit's nine edge–edge types).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeEdgeRegion {
    /// Closest feature of edge a.
    pub a: EdgeFeature,
    /// Closest feature of edge b.
    pub b: EdgeFeature,
}

/// The result of [`edge_edge_distance`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeEdgeDistance {
    /// Squared distance.
    pub sq_distance: Real,
    /// Parameters of the closest points: `pa = a0 + s (a1 − a0)`, `pb = b0 + t (b1 − b0)`,
    /// as `[s, t]`, both in `[0, 1]`.
    pub params: [Real; 2],
    /// `pa − pb`.
    pub offset: Vec3,
    /// The closest features.
    pub region: EdgeEdgeRegion,
    /// Whether the edges were treated as parallel (see [`PARALLEL_SIN2`]); always true when an
    /// edge has zero length.
    pub parallel: bool,
}

impl EdgeEdgeDistance {
    /// `c_k` with `offset = Σ c_k x_k` over `[a0, a1, b0, b1]`: `[1 − s, s, t − 1, −t]`.
    pub fn coefficients(&self) -> [Real; 4] {
        let [s, t] = self.params;
        [1.0 - s, s, t - 1.0, -t]
    }

    /// Gradient of the squared distance with respect to `[a0, a1, b0, b1]` (12 coordinates).
    pub fn gradient(&self) -> [Vec3; 4] {
        let r = 2.0 * self.offset;
        let [s, t] = self.params;
        [(1.0 - s) * r, s * r, -(1.0 - t) * r, -t * r]
    }

    /// Gradient of the distance (not squared) with respect to `[a0, a1, b0, b1]`; zero at
    /// distance 0.
    pub fn distance_gradient(&self) -> [Vec3; 4] {
        super::distance_gradient_from_squared(self.sq_distance, self.gradient())
    }
}

fn feature(region: PointEdgeRegion) -> EdgeFeature {
    match region {
        PointEdgeRegion::E0 => EdgeFeature::V0,
        PointEdgeRegion::E1 => EdgeFeature::V1,
        PointEdgeRegion::Interior => EdgeFeature::Interior,
    }
}

/// Distance between the segments `a0 a1` and `b0 b1`.
///
/// # Arguments
/// `a0`, `a1` — edge a; `b0`, `b1` — edge b (either may have zero length).
///
/// # Returns
/// Squared distance, the closest points' parameters, offset, region and whether the edges were
/// treated as parallel. When the closest points of the two lines lie inside both segments, the
/// value is the line–line distance `(w·n)² / ‖n‖²` with a compensated `n = ea × eb`; otherwise
/// (and for parallel edges) it is the smallest of the four endpoint–edge distances, which is
/// exact: the minimum of the convex distance over the parameter square then lies on the
/// square's boundary.
pub fn edge_edge_distance(a0: Vec3, a1: Vec3, b0: Vec3, b1: Vec3) -> EdgeEdgeDistance {
    let u = a1 - a0;
    let v = b1 - b0;
    let w = a0 - b0;
    let n = cross_accurate(u, v);
    let n2 = n.length_squared();
    let parallel =
        !(n2 > PARALLEL_SIN2 * u.length_squared() * v.length_squared() && n2.is_finite());
    if !parallel {
        let s = cross_accurate(n, v).dot(w) / n2;
        let t = cross_accurate(n, u).dot(w) / n2;
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t) {
            let h = w.dot(n);
            return EdgeEdgeDistance {
                sq_distance: h * h / n2,
                params: [s, t],
                offset: (h / n2) * n,
                region: EdgeEdgeRegion {
                    a: EdgeFeature::Interior,
                    b: EdgeFeature::Interior,
                },
                parallel,
            };
        }
    }
    // Boundary of the parameter square: each endpoint against the other edge.
    let on_b = |p: Vec3, s: Real, fa: EdgeFeature| {
        let d: PointEdgeDistance = point_edge_distance(p, b0, b1);
        EdgeEdgeDistance {
            sq_distance: d.sq_distance,
            params: [s, d.t],
            offset: d.offset,
            region: EdgeEdgeRegion {
                a: fa,
                b: feature(d.region),
            },
            parallel,
        }
    };
    let on_a = |p: Vec3, t: Real, fb: EdgeFeature| {
        let d = point_edge_distance(p, a0, a1);
        EdgeEdgeDistance {
            sq_distance: d.sq_distance,
            params: [d.t, t],
            offset: -d.offset,
            region: EdgeEdgeRegion {
                a: feature(d.region),
                b: fb,
            },
            parallel,
        }
    };
    let candidates = [
        on_b(a0, 0.0, EdgeFeature::V0),
        on_b(a1, 1.0, EdgeFeature::V1),
        on_a(b0, 0.0, EdgeFeature::V0),
        on_a(b1, 1.0, EdgeFeature::V1),
    ];
    let mut best = candidates[0];
    for c in &candidates[1..] {
        if c.sq_distance < best.sq_distance {
            best = *c;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::test_support::{fd_gradient, max_diff, Rng};
    use EdgeFeature::{Interior, V0, V1};

    fn dist(x: &[Vec3; 4]) -> EdgeEdgeDistance {
        edge_edge_distance(x[0], x[1], x[2], x[3])
    }

    fn v(x: Real, y: Real, z: Real) -> Vec3 {
        Vec3::new(x, y, z)
    }

    fn brute_force(x: &[Vec3; 4], n: usize) -> Real {
        let mut best = Real::INFINITY;
        for i in 0..=n {
            let pa = x[0] + (i as Real / n as Real) * (x[1] - x[0]);
            for j in 0..=n {
                let pb = x[2] + (j as Real / n as Real) * (x[3] - x[2]);
                best = best.min((pa - pb).length());
            }
        }
        best
    }

    #[test]
    fn known_answers() {
        let cases: [([Vec3; 4], Real, EdgeFeature, EdgeFeature); 7] = [
            // Skew, crossing above each other's middle.
            (
                [v(-1., 0., 0.), v(1., 0., 0.), v(0., -1., 2.), v(0., 1., 2.)],
                4.0,
                Interior,
                Interior,
            ),
            // Endpoint of b above the middle of a (T shape).
            (
                [v(-1., 0., 0.), v(1., 0., 0.), v(0., 0., 1.), v(0., 0., 3.)],
                1.0,
                Interior,
                V0,
            ),
            // Endpoint to endpoint.
            (
                [v(0., 0., 0.), v(1., 0., 0.), v(2., 0., 1.), v(3., 0., 1.)],
                2.0,
                V1,
                V0,
            ),
            // Parallel, overlapping in projection.
            (
                [v(0., 0., 0.), v(2., 0., 0.), v(1., 3., 0.), v(3., 3., 0.)],
                9.0,
                Interior,
                V0,
            ),
            // Collinear, disjoint.
            (
                [v(0., 0., 0.), v(1., 0., 0.), v(3., 0., 0.), v(5., 0., 0.)],
                4.0,
                V1,
                V0,
            ),
            // Crossing (intersecting) edges.
            (
                [v(-1., 0., 0.), v(1., 0., 0.), v(0., -1., 0.), v(0., 1., 0.)],
                0.0,
                Interior,
                Interior,
            ),
            // b's endpoint exactly on a.
            (
                [
                    v(-1., 0., 0.),
                    v(1., 0., 0.),
                    v(0.5, 0., 0.),
                    v(0.5, 1., 1.),
                ],
                0.0,
                Interior,
                V0,
            ),
        ];
        for (x, d2, fa, fb) in cases {
            let d = dist(&x);
            assert!((d.sq_distance - d2).abs() < 1e-12, "{x:?}: {d:?}");
            // (At distance 0 on a region boundary either neighbouring region is right.)
            let region_ok = d.parallel || d2 == 0.0 || d.region == EdgeEdgeRegion { a: fa, b: fb };
            assert!(region_ok, "{x:?}: {d:?}");
            let pa = x[0] + d.params[0] * (x[1] - x[0]);
            let pb = x[2] + d.params[1] * (x[3] - x[2]);
            assert!((pa - pb - d.offset).length() < 1e-12, "{x:?}: {d:?}");
        }
    }

    #[test]
    fn parallel_and_zero_length_edges() {
        // Exactly parallel at distance 1, every overlap.
        for shift in [-3.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0] {
            let x = [
                v(0., 0., 0.),
                v(1., 0., 0.),
                v(shift, 1., 0.),
                v(shift + 1., 1., 0.),
            ];
            let d = dist(&x);
            let gap = (shift.abs() - 1.0).max(0.0);
            assert!(d.parallel);
            assert!(
                (d.sq_distance - (1.0 + gap * gap)).abs() < 1e-12,
                "{shift}: {d:?}"
            );
        }
        // Zero-length edges: point–edge and point–point.
        let p = v(0.5, 2.0, 0.0);
        let d = dist(&[p, p, v(0., 0., 0.), v(1., 0., 0.)]);
        assert!((d.sq_distance - 4.0).abs() < 1e-12 && d.params.iter().all(|t| t.is_finite()));
        let d = dist(&[p, p, v(0.5, 0., 0.), v(0.5, 0., 0.)]);
        assert_eq!(d.sq_distance, 4.0);
        let d = dist(&[p, p, p, p]);
        assert_eq!(d.sq_distance, 0.0);
        assert!(d.distance_gradient().iter().all(|g| *g == Vec3::ZERO));
    }

    #[test]
    fn nearly_parallel_edges_stay_accurate() {
        // Crossing at the origin at an angle of 1e-9, separated by 1e-6 along z.
        for angle in [1e-3, 1e-6, 1e-9] {
            let x = [
                v(-1., -angle, 0.),
                v(1., angle, 0.),
                v(-1., 0., 1e-6),
                v(1., 0., 1e-6),
            ];
            let d = dist(&x);
            assert!(
                (d.sq_distance.sqrt() - 1e-6).abs() < 1e-15,
                "{angle}: {d:?}"
            );
        }
        // Very nearly parallel (treated as parallel): the overestimate stays below 1e-10 L.
        let x = [
            v(-1., -1e-11, 0.),
            v(1., 1e-11, 0.),
            v(-1., 0., 0.),
            v(1., 0., 0.),
        ];
        let d = dist(&x);
        assert!(d.parallel && d.sq_distance.sqrt() < 1e-10, "{d:?}");
    }

    #[test]
    fn degenerate_sweep_is_finite_and_continuous() {
        let base = [v(0., 0., 0.), v(1., 0., 0.), v(0.5, 0., 0.), v(0.5, 1., 0.)];
        let eps = [-1e-12, 0.0, 1e-12];
        for k in 0..4 {
            for c in 0..3 {
                for &e in &eps {
                    for scale_b in [1.0, 1e-12, 0.0] {
                        let mut x = base;
                        x[3] = x[2] + scale_b * (base[3] - base[2]);
                        x[k][c] += e;
                        let d = dist(&x);
                        assert!(
                            d.sq_distance.is_finite() && d.sq_distance <= 4e-24,
                            "{x:?} {d:?}"
                        );
                        assert!(d.gradient().iter().all(|g| g.is_finite()));
                        assert!(d.params.iter().all(|t| (0.0..=1.0).contains(t)));
                    }
                }
            }
        }
    }

    #[test]
    fn random_cases_match_brute_force() {
        let mut rng = Rng(5);
        for _ in 0..200 {
            let x = [rng.vec(), rng.vec(), rng.vec(), rng.vec()];
            let d = dist(&x).sq_distance.sqrt();
            let sampled = brute_force(&x, 300);
            let spacing = 2.0 * 3f64.sqrt() / 300.0;
            assert!(d <= sampled + 1e-12, "{d} > {sampled}");
            assert!(d >= sampled - spacing, "{d} << {sampled}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Rng(9);
        let mut interior = 0;
        let mut other = 0;
        for _ in 0..2000 {
            let x = [rng.vec(), rng.vec(), rng.vec(), rng.vec()];
            let d = dist(&x);
            let h = 1e-6;
            let stable = (0..4).all(|k| {
                (0..3).all(|c| {
                    let mut y = x;
                    y[k][c] += 4.0 * h;
                    let mut z = x;
                    z[k][c] -= 4.0 * h;
                    dist(&y).region == d.region && dist(&z).region == d.region
                })
            });
            if !stable {
                continue;
            }
            let fd = fd_gradient(x, h, |y| dist(y).sq_distance);
            assert!(max_diff(&d.gradient(), &fd) < 1e-6, "{x:?} {d:?}");
            let fd = fd_gradient(x, h, |y| dist(y).sq_distance.sqrt());
            assert!(max_diff(&d.distance_gradient(), &fd) < 1e-5, "{x:?} {d:?}");
            if d.region.a == Interior && d.region.b == Interior {
                interior += 1;
            } else {
                other += 1;
            }
        }
        assert!(interior > 50 && other > 50, "{interior} {other}");
    }
}
