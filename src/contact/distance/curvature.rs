//! The Hessian of a pair's distance, `∇²d`, applied to a displacement without forming it.
//!
//! The squared distance is `D(x) = min_t ‖r(x, t)‖²` with `r = Σ c_k(t) x_k` the closest-point
//! offset and `t` the free barycentric parameters of the closest features (two on a face or for
//! two edge interiors, one on an edge, none at a vertex), `c(t) = c⁰ + B t`. At a minimiser
//! with those features fixed (the region does not change under a small motion, true almost
//! everywhere), the Hessian of a partial minimum is
//!
//! `∇²D = g_xx − g_xt g_tt⁻¹ g_tx`, with `g = ‖r‖²`: `g_xx = 2 c cᵀ ⊗ I`,
//! `∂²g/∂x_k∂t_j = 2 (B_kj r + c_k e_j)`, `g_tt = 2 EᵀE`, `e_j = ∂r/∂t_j = Σ_k B_kj x_k`,
//!
//! and `∇²d = ∇²D / (2d) − ∇d ∇dᵀ / d` with `∇_k d = c_k n`. Applied to `δ` (`δr = Σ c_k δ_k`,
//! `δe_j = Σ_k B_kj δ_k`, `w = (EᵀE)⁻¹ (r·δe + Eᵀ δr)`):
//!
//! `(∇²d δ)_k = [c_k ((I − n nᵀ) δr − E w) − r (B w)_k] / d`.
//!
//! A point over a vertex gives `c_k c_l (I − n nᵀ)/d`; over a face the point's own block
//! vanishes (the plane is flat) and what is left couples it to the face (the closest point's
//! weights move with it) and the face's rotation. Tested against finite differences of the
//! distance gradient in every region.

use super::edge_edge::{edge_edge_distance, EdgeFeature};
use super::point_triangle::{point_triangle_distance, PointTriangleRegion};
use crate::math::{Real, Vec3};

/// What [`DistanceCurvature::product`] needs of a pair at its positions.
#[derive(Clone, Copy, Debug, Default)]
pub struct DistanceCurvature {
    /// `c_k`.
    coefficients: [Real; 4],
    /// `r = Σ c_k x_k`.
    offset: Vec3,
    /// `n = r / d`.
    normal: Vec3,
    /// `1 / d`.
    inverse_distance: Real,
    /// How many parameters are free (0–2).
    free: usize,
    /// The columns of `B`, `∂c/∂t_j`.
    directions: [[Real; 4]; 2],
    /// `e_j = Σ_k B_kj x_k`.
    edges: [Vec3; 2],
    /// `(EᵀE)⁻¹` as `[a, b, c]` for `[[a, b], [b, c]]`.
    inverse_gram: [Real; 3],
}

/// `∂c/∂t` for the weight moving from the triangle's vertex `i` to its vertex `j` (slots 1–3 of
/// a vertex–triangle pair, `c = [1, −w₀, −w₁, −w₂]`).
fn towards(i: usize, j: usize) -> [Real; 4] {
    let mut b = [0.0; 4];
    b[1 + i] = 1.0;
    b[1 + j] = -1.0;
    b
}

impl DistanceCurvature {
    /// A vertex–triangle pair at `x = [p, t0, t1, t2]`; None at distance 0.
    pub fn point_triangle(x: &[Vec3; 4]) -> Option<DistanceCurvature> {
        let r = point_triangle_distance(x[0], x[1], x[2], x[3]);
        let [w0, w1, w2] = r.weights;
        let (free, directions) = match r.region {
            PointTriangleRegion::Face => (2, [towards(0, 1), towards(0, 2)]),
            PointTriangleRegion::Edge(k) => {
                let (i, j) = (k as usize, (k as usize + 1) % 3);
                (1, [towards(i, j), [0.0; 4]])
            }
            PointTriangleRegion::Vertex(_) => (0, [[0.0; 4]; 2]),
        };
        Self::new(x, [1.0, -w0, -w1, -w2], r.offset, free, directions)
    }

    /// An edge–edge pair at `x = [a0, a1, b0, b1]`; None at distance 0.
    pub fn edge_edge(x: &[Vec3; 4]) -> Option<DistanceCurvature> {
        let r = edge_edge_distance(x[0], x[1], x[2], x[3]);
        let [s, t] = r.params;
        let mut directions = [[0.0; 4]; 2];
        let mut free = 0;
        // c = [1 − s, s, t − 1, −t]
        if r.region.a == EdgeFeature::Interior {
            directions[free] = [-1.0, 1.0, 0.0, 0.0];
            free += 1;
        }
        if r.region.b == EdgeFeature::Interior {
            directions[free] = [0.0, 0.0, 1.0, -1.0];
            free += 1;
        }
        Self::new(x, [1.0 - s, s, t - 1.0, -t], r.offset, free, directions)
    }

    fn new(
        x: &[Vec3; 4],
        coefficients: [Real; 4],
        offset: Vec3,
        mut free: usize,
        directions: [[Real; 4]; 2],
    ) -> Option<DistanceCurvature> {
        let d = offset.length();
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let edge = |b: &[Real; 4]| (0..4).fold(Vec3::ZERO, |e, k| e + x[k] * b[k]);
        let edges = [edge(&directions[0]), edge(&directions[1])];
        let mut inverse_gram = [0.0; 3];
        match free {
            1 => {
                let g = edges[0].length_squared();
                if g > 0.0 {
                    inverse_gram[0] = 1.0 / g;
                } else {
                    free = 0;
                }
            }
            2 => {
                let (a, b, c) = (
                    edges[0].length_squared(),
                    edges[0].dot(edges[1]),
                    edges[1].length_squared(),
                );
                let det = a * c - b * b;
                if det > 1e-12 * a * c {
                    inverse_gram = [c / det, -b / det, a / det];
                } else {
                    // (nearly) parallel: the mollifier fades such pairs out; keep only the
                    // curvature about the offset (no free parameter)
                    free = 0;
                }
            }
            _ => {}
        }
        Some(DistanceCurvature {
            coefficients,
            offset,
            normal: offset / d,
            inverse_distance: 1.0 / d,
            free,
            directions,
            edges,
            inverse_gram,
        })
    }

    /// `∇²d δ` at the pair's four vertices (module docs).
    pub fn product(&self, delta: &[Vec3; 4]) -> [Vec3; 4] {
        let c = self.coefficients;
        let dr = (0..4).fold(Vec3::ZERO, |s, k| s + delta[k] * c[k]);
        let mut w = [0.0; 2];
        if self.free > 0 {
            let mut rhs = [0.0; 2];
            for (j, rhs) in rhs.iter_mut().enumerate().take(self.free) {
                let b = &self.directions[j];
                let de = (0..4).fold(Vec3::ZERO, |s, k| s + delta[k] * b[k]);
                *rhs = self.offset.dot(de) + self.edges[j].dot(dr);
            }
            let [a, b, cc] = self.inverse_gram;
            w = if self.free == 2 {
                [a * rhs[0] + b * rhs[1], b * rhs[0] + cc * rhs[1]]
            } else {
                [a * rhs[0], 0.0]
            };
        }
        let n = self.normal;
        let tangential = dr - n * n.dot(dr) - self.edges[0] * w[0] - self.edges[1] * w[1];
        let along: [Real; 4] =
            [0, 1, 2, 3].map(|k| self.directions[0][k] * w[0] + self.directions[1][k] * w[1]);
        [0, 1, 2, 3].map(|k| (tangential * c[k] - self.offset * along[k]) * self.inverse_distance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::test_support::Rng;
    use crate::contact::distance::{edge_edge_distance, point_triangle_distance};

    /// `∇d` at `x` (the closest-point formula, `c_k n`).
    fn gradient(edge_edge: bool, x: &[Vec3; 4]) -> [Vec3; 4] {
        if edge_edge {
            edge_edge_distance(x[0], x[1], x[2], x[3]).distance_gradient()
        } else {
            point_triangle_distance(x[0], x[1], x[2], x[3]).distance_gradient()
        }
    }

    fn curvature(edge_edge: bool, x: &[Vec3; 4]) -> DistanceCurvature {
        if edge_edge {
            DistanceCurvature::edge_edge(x).unwrap()
        } else {
            DistanceCurvature::point_triangle(x).unwrap()
        }
    }

    /// The product against central differences of `∇d` along random directions, in every
    /// region of both pair kinds (each region must be met).
    #[test]
    fn the_product_is_the_derivative_of_the_distance_gradient() {
        let mut rng = Rng(31);
        let mut met = std::collections::BTreeSet::new();
        for case in 0..4000 {
            let edge_edge = case % 2 == 1;
            let x = [rng.vec(), rng.vec(), rng.vec(), rng.vec()];
            let region = if edge_edge {
                let r = edge_edge_distance(x[0], x[1], x[2], x[3]);
                if r.parallel {
                    continue;
                }
                format!("ee {:?} {:?}", r.region.a, r.region.b)
            } else {
                let r = point_triangle_distance(x[0], x[1], x[2], x[3]);
                format!(
                    "vt {}",
                    match r.region {
                        PointTriangleRegion::Face => "face",
                        PointTriangleRegion::Edge(_) => "edge",
                        PointTriangleRegion::Vertex(_) => "vertex",
                    }
                )
            };
            let delta = [rng.vec(), rng.vec(), rng.vec(), rng.vec()];
            let step = 1e-6;
            let moved = |t: Real| [0, 1, 2, 3].map(|k| x[k] + delta[k] * t);
            let (gp, gm) = (
                gradient(edge_edge, &moved(step)),
                gradient(edge_edge, &moved(-step)),
            );
            // skip the rare cases whose region changes within the difference
            let same = |y: &[Vec3; 4]| {
                let a = curvature(edge_edge, y);
                let b = curvature(edge_edge, &x);
                a.free == b.free
                    && (0..4).all(|k| (a.coefficients[k] == 0.0) == (b.coefficients[k] == 0.0))
            };
            if !same(&moved(step)) || !same(&moved(-step)) {
                continue;
            }
            let expected = [0, 1, 2, 3].map(|k| (gp[k] - gm[k]) * (0.5 / step));
            let got = curvature(edge_edge, &x).product(&delta);
            let scale = expected.iter().map(|e| e.length()).fold(1.0, Real::max);
            let error = (0..4)
                .map(|k| (got[k] - expected[k]).length())
                .fold(0.0, Real::max);
            assert!(
                error <= 1e-6 * scale,
                "{region} at {x:?} along {delta:?}: {got:?} vs {expected:?}"
            );
            met.insert(region);
        }
        for region in [
            "vt face",
            "vt edge",
            "vt vertex",
            "ee Interior Interior",
            "ee Interior V0",
            "ee V1 Interior",
            "ee V0 V1",
        ] {
            assert!(met.contains(region), "{region} never met: {met:?}");
        }
    }

    /// A point over a face: the plane is flat, so the point's own block vanishes, the forces
    /// stay balanced and a translation changes nothing; a point over a vertex: `(I − n nᵀ)/d`
    /// on the point.
    #[test]
    fn known_curvatures() {
        let t = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let over_face = [Vec3::new(0.2, 0.3, 0.5), t[0], t[1], t[2]];
        let d = DistanceCurvature::point_triangle(&over_face).unwrap();
        let moved = d.product(&[
            Vec3::new(0.3, -0.7, 0.4),
            Vec3::ZERO,
            Vec3::ZERO,
            Vec3::ZERO,
        ]);
        assert!(moved[0].length() < 1e-14, "{moved:?}");
        // (the face's vertices do feel it: the closest point's weights move)
        let total = moved.iter().fold(Vec3::ZERO, |s, m| s + *m);
        assert!(total.length() < 1e-14, "{moved:?}");
        let shift = Vec3::new(0.1, 0.2, -0.3);
        let translated = d.product(&[shift; 4]);
        assert!(
            translated.iter().all(|m| m.length() < 1e-14),
            "{translated:?}"
        );
        let over_vertex = [Vec3::new(-1.0, -1.0, 2.0), t[0], t[1], t[2]];
        let d = DistanceCurvature::point_triangle(&over_vertex).unwrap();
        let delta = Vec3::new(0.3, -0.7, 0.4);
        let h = d.product(&[delta, Vec3::ZERO, Vec3::ZERO, Vec3::ZERO]);
        let n = over_vertex[0] / over_vertex[0].length();
        let expected = (delta - n * n.dot(delta)) / over_vertex[0].length();
        assert!((h[0] - expected).length() < 1e-14, "{h:?} vs {expected:?}");
        assert!((h[1] + expected).length() < 1e-14 && h[2] == Vec3::ZERO);
    }
}
