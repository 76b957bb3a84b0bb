//! Point–triangle distance.

use crate::math::{Real, Vec3};

use super::cross_accurate;
use super::point_edge::{point_edge_distance, PointEdgeRegion};

/// Below this value of `‖n‖² / (max edge length²)²` (squared sine of the sharpest angle, up
/// to a constant) a triangle is treated as degenerate: the union of its three edges.
const DEGENERATE_TRIANGLE: Real = 1e-20;

/// Which feature of the triangle `t0 t1 t2` is closest to the point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointTriangleRegion {
    /// The triangle's interior (the point projects inside it).
    Face,
    /// The open edge `k → k+1 (mod 3)`: 0 = `t0 t1`, 1 = `t1 t2`, 2 = `t2 t0`.
    Edge(u8),
    /// The vertex `t_k`.
    Vertex(u8),
}

/// The result of [`point_triangle_distance`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointTriangleDistance {
    /// Squared distance.
    pub sq_distance: Real,
    /// Barycentric weights of the closest point on the triangle: `c = Σ w_k t_k`, `w_k ≥ 0`,
    /// `Σ w_k = 1`.
    pub weights: [Real; 3],
    /// `p − c`, the offset from the closest point to the point.
    pub offset: Vec3,
    /// The closest feature.
    pub region: PointTriangleRegion,
}

impl PointTriangleDistance {
    /// `c_k` with `offset = Σ c_k x_k` over `[p, t0, t1, t2]`: `[1, −w₀, −w₁, −w₂]`.
    pub fn coefficients(&self) -> [Real; 4] {
        let [w0, w1, w2] = self.weights;
        [1.0, -w0, -w1, -w2]
    }

    /// Gradient of the squared distance with respect to `[p, t0, t1, t2]` (12 coordinates).
    pub fn gradient(&self) -> [Vec3; 4] {
        let r = 2.0 * self.offset;
        let [w0, w1, w2] = self.weights;
        [r, -w0 * r, -w1 * r, -w2 * r]
    }

    /// Gradient of the distance (not squared) with respect to `[p, t0, t1, t2]`; zero at
    /// distance 0.
    pub fn distance_gradient(&self) -> [Vec3; 4] {
        super::distance_gradient_from_squared(self.sq_distance, self.gradient())
    }

    /// The closest point on the triangle.
    pub fn closest_point(&self, t: [Vec3; 3]) -> Vec3 {
        self.weights[0] * t[0] + self.weights[1] * t[1] + self.weights[2] * t[2]
    }
}

/// Distance between the point `p` and the (closed, solid) triangle `t0 t1 t2`.
///
/// # Arguments
/// `p` — the point; `t0`, `t1`, `t2` — the triangle's corners (any orientation; may be
/// degenerate: collinear or coincident corners make the triangle the union of its edges).
///
/// # Returns
/// Squared distance, barycentric weights of the closest point, offset and region. When the
/// point projects inside the triangle, the value is `((p − t0)·n)² / ‖n‖²` with a compensated
/// normal `n`; otherwise it is the smallest of the three point–edge distances (exact: the
/// closest point of a triangle to a point projecting outside it lies on its boundary).
pub fn point_triangle_distance(p: Vec3, t0: Vec3, t1: Vec3, t2: Vec3) -> PointTriangleDistance {
    let t = [t0, t1, t2];
    let e0 = t1 - t0;
    let e1 = t2 - t0;
    let n = cross_accurate(e0, e1);
    let n2 = n.length_squared();
    let longest = e0
        .length_squared()
        .max(e1.length_squared())
        .max((t2 - t1).length_squared());
    if n2 > DEGENERATE_TRIANGLE * longest * longest && n2.is_finite() {
        // Signed sub-areas (times ‖n‖²) of the point's projection; the component of p along n
        // cancels out of each triple product.
        let a = [t0 - p, t1 - p, t2 - p];
        let area = |i: usize, j: usize| cross_accurate(a[i], a[j]).dot(n);
        let (b0, b1, b2) = (area(1, 2), area(2, 0), area(0, 1));
        if b0 >= 0.0 && b1 >= 0.0 && b2 >= 0.0 {
            let h = (p - t0).dot(n);
            let sum = b0 + b1 + b2;
            let weights = if sum > 0.0 {
                [b0 / sum, b1 / sum, b2 / sum]
            } else {
                [1.0 / 3.0; 3]
            };
            return PointTriangleDistance {
                sq_distance: h * h / n2,
                weights,
                offset: (h / n2) * n,
                region: PointTriangleRegion::Face,
            };
        }
    }
    let mut best: Option<PointTriangleDistance> = None;
    for k in 0..3 {
        let (i, j) = (k, (k + 1) % 3);
        let d = point_edge_distance(p, t[i], t[j]);
        if best.is_some_and(|b| b.sq_distance <= d.sq_distance) {
            continue;
        }
        let mut weights = [0.0; 3];
        weights[i] = 1.0 - d.t;
        weights[j] = d.t;
        let region = match d.region {
            PointEdgeRegion::Interior => PointTriangleRegion::Edge(k as u8),
            PointEdgeRegion::E0 => PointTriangleRegion::Vertex(i as u8),
            PointEdgeRegion::E1 => PointTriangleRegion::Vertex(j as u8),
        };
        best = Some(PointTriangleDistance {
            sq_distance: d.sq_distance,
            weights,
            offset: d.offset,
            region,
        });
    }
    best.expect("three edges were measured")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::test_support::{fd_gradient, max_diff, Rng};

    fn unit() -> [Vec3; 3] {
        [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ]
    }

    fn dist(p: Vec3, t: [Vec3; 3]) -> PointTriangleDistance {
        point_triangle_distance(p, t[0], t[1], t[2])
    }

    /// Smallest distance from `p` to a dense barycentric sampling of the triangle.
    fn brute_force(p: Vec3, t: [Vec3; 3], n: usize) -> Real {
        let mut best = Real::INFINITY;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (a, b) = (i as Real / n as Real, j as Real / n as Real);
                let q = t[0] + a * (t[1] - t[0]) + b * (t[2] - t[0]);
                best = best.min((p - q).length());
            }
        }
        best
    }

    #[test]
    fn known_answers_in_every_region() {
        let t = unit();
        let cases = [
            (Vec3::new(0.25, 0.25, 2.0), 4.0, PointTriangleRegion::Face),
            (Vec3::new(0.5, -1.0, 0.0), 1.0, PointTriangleRegion::Edge(0)),
            (Vec3::new(1.0, 1.0, 0.0), 0.5, PointTriangleRegion::Edge(1)),
            (
                Vec3::new(-3.0, 0.5, 4.0),
                25.0,
                PointTriangleRegion::Edge(2),
            ),
            (
                Vec3::new(-1.0, -1.0, 1.0),
                3.0,
                PointTriangleRegion::Vertex(0),
            ),
            (
                Vec3::new(2.0, -1.0, 0.0),
                2.0,
                PointTriangleRegion::Vertex(1),
            ),
            (
                Vec3::new(0.0, 3.0, 0.0),
                4.0,
                PointTriangleRegion::Vertex(2),
            ),
        ];
        for (p, d2, region) in cases {
            let d = dist(p, t);
            assert!((d.sq_distance - d2).abs() < 1e-12, "{p}: {d:?}");
            assert_eq!(d.region, region, "{p}");
            let c = d.closest_point(t);
            assert!((p - c - d.offset).length() < 1e-12);
            assert!((d.weights.iter().sum::<Real>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn point_exactly_on_the_triangle() {
        let t = unit();
        for p in [
            Vec3::new(0.2, 0.3, 0.0),
            Vec3::new(0.5, 0.0, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::ZERO,
            Vec3::new(0.0, 1.0, 0.0),
        ] {
            let d = dist(p, t);
            assert_eq!(d.sq_distance, 0.0, "{p}");
            assert!(d.distance_gradient().iter().all(|g| g.is_finite()));
        }
    }

    #[test]
    fn degenerate_triangles_are_their_edges() {
        let p = Vec3::new(0.5, 1.0, 0.0);
        // Collinear corners: the segment from 0 to 2 along x.
        let line = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
        ];
        assert!((dist(p, line).sq_distance - 1.0).abs() < 1e-15);
        // All corners equal.
        let point = [Vec3::ONE; 3];
        let d = dist(Vec3::new(1.0, 1.0, 3.0), point);
        assert_eq!(d.sq_distance, 4.0);
        assert!(d.weights.iter().all(|w| w.is_finite()));
        // Tiny and sliver triangles.
        for scale in [1e-8, 1e-150, 1e-300] {
            let tiny = unit().map(|v| v * scale);
            let d = dist(Vec3::new(0.0, 0.0, 1.0), tiny);
            assert!((d.sq_distance - 1.0).abs() < 1e-12 && d.offset.is_finite());
        }
        let sliver = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.5, 1e-12, 0.0),
        ];
        let d = dist(Vec3::new(0.5, 0.5, 0.0), sliver);
        assert!((d.sq_distance - 0.25).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn degenerate_sweep_near_features() {
        let t = unit();
        let eps = [-1e-12, 0.0, 1e-12];
        let anchors = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.5, 0.0, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(0.3, 0.3, 0.0),
        ];
        for a in anchors {
            for &dx in &eps {
                for &dy in &eps {
                    for &dz in &eps {
                        let p = a + Vec3::new(dx, dy, dz);
                        let d = dist(p, t);
                        assert!(d.sq_distance.is_finite() && d.sq_distance <= 4e-24, "{p}");
                        assert!(d.gradient().iter().all(|g| g.is_finite()));
                        assert!(d.weights.iter().all(|w| (0.0..=1.0).contains(w)));
                    }
                }
            }
        }
    }

    #[test]
    fn random_cases_match_brute_force() {
        let mut rng = Rng(11);
        for _ in 0..200 {
            let t = [rng.vec(), rng.vec(), rng.vec()];
            let p = 1.5 * rng.vec();
            let d = dist(p, t).sq_distance.sqrt();
            let sampled = brute_force(p, t, 200);
            let spacing = 2.0 * 3f64.sqrt() / 200.0;
            assert!(d <= sampled + 1e-12, "{d} > {sampled}");
            assert!(d >= sampled - spacing, "{d} << {sampled}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Rng(3);
        let mut per_region = [0usize; 3];
        for _ in 0..2000 {
            let x = [1.5 * rng.vec(), rng.vec(), rng.vec(), rng.vec()];
            let f = |y: &[Vec3; 4]| point_triangle_distance(y[0], y[1], y[2], y[3]);
            let d = f(&x);
            // Stay away from region boundaries: every perturbed evaluation in the same region.
            let h = 1e-6;
            let stable = (0..4).all(|k| {
                (0..3).all(|c| {
                    let mut y = x;
                    y[k][c] += 4.0 * h;
                    let mut z = x;
                    z[k][c] -= 4.0 * h;
                    f(&y).region == d.region && f(&z).region == d.region
                })
            });
            if !stable {
                continue;
            }
            let fd = fd_gradient(x, h, |y| f(y).sq_distance);
            assert!(max_diff(&d.gradient(), &fd) < 1e-6, "{x:?} {d:?}");
            let fd = fd_gradient(x, h, |y| f(y).sq_distance.sqrt());
            assert!(max_diff(&d.distance_gradient(), &fd) < 1e-5, "{x:?} {d:?}");
            per_region[match d.region {
                PointTriangleRegion::Face => 0,
                PointTriangleRegion::Edge(_) => 1,
                PointTriangleRegion::Vertex(_) => 2,
            }] += 1;
        }
        assert!(per_region.iter().all(|&n| n > 50), "{per_region:?}");
    }

    #[test]
    fn accurate_close_to_a_large_triangle() {
        // 1e-9 above a triangle of size 1 placed at 1e3 from the origin.
        let o = Vec3::splat(1e3);
        let t = unit().map(|v| v + o);
        let d = dist(o + Vec3::new(0.25, 0.25, 1e-9), t);
        assert!((d.sq_distance.sqrt() - 1e-9).abs() < 1e-12, "{d:?}");
    }
}
