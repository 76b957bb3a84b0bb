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

use super::edge_edge::{EdgeEdgeDistance, EdgeFeature};
use super::point_triangle::{PointTriangleDistance, PointTriangleRegion};
use crate::math::{Real, Vec3};

/// What [`DistanceCurvature::product`] needs of a pair beyond its geometry (coefficients,
/// normal, distance): the free parameters' directions `B`, `E` and `(EᵀE)⁻¹`.
#[derive(Clone, Copy, Debug)]
pub struct DistanceCurvature {
    /// How many parameters are free (0–2).
    free: u8,
    /// The columns of `B`, `∂c/∂t_j`, as indices into [`DIRECTIONS`].
    directions: [u8; 2],
    /// `e_j = Σ_k B_kj x_k`.
    edges: [Vec3; 2],
    /// `(EᵀE)⁻¹` as `[a, b, c]` for `[[a, b], [b, c]]`.
    inverse_gram: [Real; 3],
}

/// The columns `∂c/∂t` that occur: a vertex–triangle pair's weight moving from the
/// triangle's vertex i to j (`c = [1, −w₀, −w₁, −w₂]`: 1 at slot 1 + i, −1 at 1 + j) for
/// (i, j) = (0, 1), (0, 2), (1, 2), (2, 0), and edge a's parameter of an edge–edge pair
/// (`c = [1 − s, s, t − 1, −t]`; edge b's, `[0, 0, 1, −1]`, is (1, 2)'s).
const DIRECTIONS: [[Real; 4]; 5] = [
    [0.0, 1.0, -1.0, 0.0],
    [0.0, 1.0, 0.0, -1.0],
    [0.0, 0.0, 1.0, -1.0],
    [0.0, -1.0, 0.0, 1.0],
    [-1.0, 1.0, 0.0, 0.0],
];
const EDGE_A: u8 = 4;
const EDGE_B: u8 = 2;

impl DistanceCurvature {
    /// A vertex–triangle pair at `x = [p, t0, t1, t2]`, its distance `r`.
    pub fn point_triangle(x: &[Vec3; 4], r: &PointTriangleDistance) -> DistanceCurvature {
        match r.region {
            PointTriangleRegion::Face => Self::new(x, &[0, 1]),
            PointTriangleRegion::Edge(k) => Self::new(x, &[[0, 2, 3][k as usize]]),
            PointTriangleRegion::Vertex(_) => Self::new(x, &[]),
        }
    }

    /// An edge–edge pair at `x = [a0, a1, b0, b1]`, its distance `r`.
    pub fn edge_edge(x: &[Vec3; 4], r: &EdgeEdgeDistance) -> DistanceCurvature {
        let interior = |f: EdgeFeature| f == EdgeFeature::Interior;
        match (interior(r.region.a), interior(r.region.b)) {
            (true, true) => Self::new(x, &[EDGE_A, EDGE_B]),
            (true, false) => Self::new(x, &[EDGE_A]),
            (false, true) => Self::new(x, &[EDGE_B]),
            (false, false) => Self::new(x, &[]),
        }
    }

    fn new(x: &[Vec3; 4], free: &[u8]) -> DistanceCurvature {
        let mut directions = [0; 2];
        directions[..free.len()].copy_from_slice(free);
        let edge = |j: usize| {
            let b = &DIRECTIONS[directions[j] as usize];
            (0..4).fold(Vec3::ZERO, |e, k| e + x[k] * b[k])
        };
        let mut out = DistanceCurvature {
            free: free.len() as u8,
            directions,
            edges: [Vec3::ZERO; 2],
            inverse_gram: [0.0; 3],
        };
        match free.len() {
            1 => {
                let e = edge(0);
                let g = e.length_squared();
                if g > 0.0 {
                    (out.edges[0], out.inverse_gram[0]) = (e, 1.0 / g);
                } else {
                    out.free = 0;
                }
            }
            2 => {
                let edges = [edge(0), edge(1)];
                let (a, b, c) = (
                    edges[0].length_squared(),
                    edges[0].dot(edges[1]),
                    edges[1].length_squared(),
                );
                let det = a * c - b * b;
                if det > 1e-12 * a * c {
                    (out.edges, out.inverse_gram) = (edges, [c / det, -b / det, a / det]);
                } else {
                    // (nearly) parallel: the mollifier fades such pairs out; keep only the
                    // curvature about the offset (no free parameter)
                    out.free = 0;
                }
            }
            _ => {}
        }
        out
    }

    /// `∇²d δ` at the pair's four vertices (module docs), for the pair's coefficients `c`,
    /// normal `n` and distance `d` (zero at distance 0).
    pub fn product(&self, c: &[Real; 4], n: Vec3, d: Real, delta: &[Vec3; 4]) -> [Vec3; 4] {
        if d <= 0.0 || d.is_nan() {
            return [Vec3::ZERO; 4];
        }
        let offset = n * d;
        let dr = (0..4).fold(Vec3::ZERO, |s, k| s + delta[k] * c[k]);
        let direction = |j: usize| &DIRECTIONS[self.directions[j] as usize];
        let mut w = [0.0; 2];
        let free = self.free as usize;
        if free > 0 {
            let mut rhs = [0.0; 2];
            for (j, rhs) in rhs.iter_mut().enumerate().take(free) {
                let b = direction(j);
                let de = (0..4).fold(Vec3::ZERO, |s, k| s + delta[k] * b[k]);
                *rhs = offset.dot(de) + self.edges[j].dot(dr);
            }
            let [a, b, cc] = self.inverse_gram;
            w = if free == 2 {
                [a * rhs[0] + b * rhs[1], b * rhs[0] + cc * rhs[1]]
            } else {
                [a * rhs[0], 0.0]
            };
        }
        let tangential = dr - n * n.dot(dr) - self.edges[0] * w[0] - self.edges[1] * w[1];
        let along: [Real; 4] =
            [0, 1, 2, 3].map(|k| (0..free).map(|j| direction(j)[k] * w[j]).sum::<Real>());
        [0, 1, 2, 3].map(|k| (tangential * c[k] - offset * along[k]) / d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::test_support::Rng;
    use crate::contact::distance::{edge_edge_distance, point_triangle_distance};

    /// `(∇d, ∇²d δ)` at `x` along `delta` (the closest-point formula `c_k n` for `∇d`), the
    /// closest features' region and its kind (`vt edge` for every edge).
    fn measure(edge_edge: bool, x: &[Vec3; 4], delta: &[Vec3; 4]) -> Measured {
        let (sq, c, offset, curvature, region, gradient) = if edge_edge {
            let r = edge_edge_distance(x[0], x[1], x[2], x[3]);
            let region = format!("ee {:?} {:?}", r.region.a, r.region.b);
            let curvature = DistanceCurvature::edge_edge(x, &r);
            let kind = region.clone();
            let (sq, c, offset) = (r.sq_distance, r.coefficients(), r.offset);
            (
                sq,
                c,
                offset,
                curvature,
                (region, kind),
                r.distance_gradient(),
            )
        } else {
            let r = point_triangle_distance(x[0], x[1], x[2], x[3]);
            let kind = match r.region {
                PointTriangleRegion::Face => "vt face",
                PointTriangleRegion::Edge(_) => "vt edge",
                PointTriangleRegion::Vertex(_) => "vt vertex",
            };
            let region = format!("vt {:?}", r.region);
            let curvature = DistanceCurvature::point_triangle(x, &r);
            let (sq, c, offset) = (r.sq_distance, r.coefficients(), r.offset);
            let regions = (region, kind.to_string());
            (sq, c, offset, curvature, regions, r.distance_gradient())
        };
        let d = sq.sqrt();
        Measured {
            gradient,
            product: curvature.product(&c, offset / d, d, delta),
            region: region.0,
            kind: region.1,
        }
    }

    struct Measured {
        gradient: [Vec3; 4],
        product: [Vec3; 4],
        region: String,
        kind: String,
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
            if edge_edge && edge_edge_distance(x[0], x[1], x[2], x[3]).parallel {
                continue;
            }
            let delta = [rng.vec(), rng.vec(), rng.vec(), rng.vec()];
            let step = 1e-6;
            let moved = |t: Real| [0, 1, 2, 3].map(|k| x[k] + delta[k] * t);
            let at = measure(edge_edge, &x, &delta);
            let (plus, minus) = (
                measure(edge_edge, &moved(step), &delta),
                measure(edge_edge, &moved(-step), &delta),
            );
            // skip the rare cases whose region changes within the difference
            if plus.region != at.region || minus.region != at.region {
                continue;
            }
            let expected =
                [0, 1, 2, 3].map(|k| (plus.gradient[k] - minus.gradient[k]) * (0.5 / step));
            let got = at.product;
            let scale = expected.iter().map(|e| e.length()).fold(1.0, Real::max);
            let error = (0..4)
                .map(|k| (got[k] - expected[k]).length())
                .fold(0.0, Real::max);
            let region = at.kind;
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
        let product = |x: &[Vec3; 4], delta: &[Vec3; 4]| measure(false, x, delta).product;
        let over_face = [Vec3::new(0.2, 0.3, 0.5), t[0], t[1], t[2]];
        let moved = product(
            &over_face,
            &[
                Vec3::new(0.3, -0.7, 0.4),
                Vec3::ZERO,
                Vec3::ZERO,
                Vec3::ZERO,
            ],
        );
        assert!(moved[0].length() < 1e-14, "{moved:?}");
        // (the face's vertices do feel it: the closest point's weights move)
        let total = moved.iter().fold(Vec3::ZERO, |s, m| s + *m);
        assert!(total.length() < 1e-14, "{moved:?}");
        let shift = Vec3::new(0.1, 0.2, -0.3);
        let translated = product(&over_face, &[shift; 4]);
        assert!(
            translated.iter().all(|m| m.length() < 1e-14),
            "{translated:?}"
        );
        let over_vertex = [Vec3::new(-1.0, -1.0, 2.0), t[0], t[1], t[2]];
        let delta = Vec3::new(0.3, -0.7, 0.4);
        let h = product(&over_vertex, &[delta, Vec3::ZERO, Vec3::ZERO, Vec3::ZERO]);
        let n = over_vertex[0] / over_vertex[0].length();
        let expected = (delta - n * n.dot(delta)) / over_vertex[0].length();
        assert!((h[0] - expected).length() < 1e-14, "{h:?} vs {expected:?}");
        assert!((h[1] + expected).length() < 1e-14 && h[2] == Vec3::ZERO);
    }
}
