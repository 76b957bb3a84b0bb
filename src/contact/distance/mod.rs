//! Exact distances between the primitives of a triangle mesh, in the style of ipc-toolkit:
//! one file per pair, each giving the squared distance, the closest points with their
//! barycentric weights, the region (which features of the two primitives are closest) and the
//! gradient with respect to every vertex coordinate.
//!
//! The gradient of the squared distance `D(x) = min ‖p(α) − q(β)‖²` over the barycentric
//! coordinates is, by the envelope theorem, the partial derivative at the optimal weights:
//! `∂D/∂x_k = ±2 w_k r` with `r = p − q` the closest-point offset and `w_k` the weight of vertex
//! k on its primitive. That one formula holds in every region (interior, edge, vertex), so the
//! gradients here are exact wherever `D` is differentiable, and each file's tests check them by
//! finite differences.
//!
//! Accuracy: the face and edge–edge interior distances are computed from normals obtained with
//! an FMA-compensated cross product ([`cross_accurate`]), so they stay accurate to a few ulps of
//! the coordinates even for nearly parallel edges and slivers. No input (zero-length edges,
//! degenerate triangles, coincident points) produces NaN.

pub mod curvature;
pub mod edge_edge;
pub mod point_edge;
pub mod point_point;
pub mod point_triangle;

pub use curvature::DistanceCurvature;
pub use edge_edge::{edge_edge_distance, EdgeEdgeDistance, EdgeEdgeRegion, EdgeFeature};
pub use point_edge::{point_edge_distance, PointEdgeDistance, PointEdgeRegion};
pub use point_point::{point_point_distance, point_point_gradient};
pub use point_triangle::{point_triangle_distance, PointTriangleDistance, PointTriangleRegion};

use crate::math::{Real, Vec3};

/// `a·b − c·d` accurate to about 1.5 ulp of the exact value for any finite inputs (no
/// catastrophic cancellation): Kahan's FMA algorithm where the target has FMA, otherwise the
/// same error-free transformation with Dekker's two-product (a software `fma` call costs more
/// than the whole distance it serves).
#[inline]
pub fn diff_of_products(a: Real, b: Real, c: Real, d: Real) -> Real {
    #[cfg(target_feature = "fma")]
    {
        let cd = c * d;
        let rounding = (-c).mul_add(d, cd);
        a.mul_add(b, -cd) + rounding
    }
    #[cfg(not(target_feature = "fma"))]
    {
        let (ab, ab_error) = two_product(a, b);
        let (cd, cd_error) = two_product(c, d);
        (ab - cd) + (ab_error - cd_error)
    }
}

/// Dekker's two-product: `(p, e)` with `p = fl(a·b)` and `p + e = a·b` exactly (barring
/// overflow and underflow), by Veltkamp splitting.
#[cfg(not(target_feature = "fma"))]
#[inline]
fn two_product(a: Real, b: Real) -> (Real, Real) {
    #[inline]
    fn split(x: Real) -> (Real, Real) {
        const FACTOR: Real = 134_217_729.0; // 2²⁷ + 1
        let c = FACTOR * x;
        let high = c - (c - x);
        (high, x - high)
    }
    let p = a * b;
    let (ah, al) = split(a);
    let (bh, bl) = split(b);
    let e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
    (p, e)
}

/// Cross product `u × v` whose every component is accurate to about 1.5 ulp of its own
/// magnitude (see [`diff_of_products`]), also when `u` and `v` are nearly parallel.
#[inline]
pub fn cross_accurate(u: Vec3, v: Vec3) -> Vec3 {
    Vec3::new(
        diff_of_products(u.y, v.z, u.z, v.y),
        diff_of_products(u.z, v.x, u.x, v.z),
        diff_of_products(u.x, v.y, u.y, v.x),
    )
}

/// Gradient of the distance `d = √D` from the gradient of the squared distance `D`:
/// `∇d = ∇D / (2d)`; zero where `d = 0` (where `d` is not differentiable).
#[inline]
pub fn distance_gradient_from_squared<const N: usize>(
    sq_distance: Real,
    sq_gradient: [Vec3; N],
) -> [Vec3; N] {
    let d = sq_distance.sqrt();
    if d > 0.0 {
        sq_gradient.map(|g| g / (2.0 * d))
    } else {
        [Vec3::ZERO; N]
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Finite differences and a deterministic random generator for the distance tests.
    use crate::math::{Real, Vec3};

    /// Deterministic splitmix64 generator.
    pub struct Rng(pub u64);

    impl Rng {
        pub fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        /// Uniform in [-1, 1).
        pub fn sym(&mut self) -> Real {
            2.0 * ((self.next_u64() >> 11) as Real / (1u64 << 53) as Real) - 1.0
        }
        pub fn vec(&mut self) -> Vec3 {
            Vec3::new(self.sym(), self.sym(), self.sym())
        }
    }

    /// Central finite-difference gradient of `f` over the 3N coordinates of `x`.
    pub fn fd_gradient<const N: usize>(
        x: [Vec3; N],
        h: Real,
        f: impl Fn(&[Vec3; N]) -> Real,
    ) -> [Vec3; N] {
        let mut g = [Vec3::ZERO; N];
        for k in 0..N {
            for c in 0..3 {
                let mut plus = x;
                let mut minus = x;
                plus[k][c] += h;
                minus[k][c] -= h;
                g[k][c] = (f(&plus) - f(&minus)) / (2.0 * h);
            }
        }
        g
    }

    /// Largest component-wise difference.
    pub fn max_diff<const N: usize>(a: &[Vec3; N], b: &[Vec3; N]) -> Real {
        a.iter()
            .zip(b)
            .map(|(x, y)| (*x - *y).abs().max_element())
            .fold(0.0, Real::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diff_of_products_is_exact_on_cancellation() {
        // (1 + 2⁻³⁰)² − 1 computed naively loses the 2⁻⁶⁰ term.
        let a = 1.0 + 2f64.powi(-30);
        let exact = 2f64.powi(-29) + 2f64.powi(-60);
        assert_eq!(diff_of_products(a, a, 1.0, 1.0), exact);
    }

    #[test]
    fn accurate_cross_of_nearly_parallel_vectors() {
        let u = Vec3::new(1.0, 1e-9, 0.0);
        let v = Vec3::new(1.0, 0.0, 0.0);
        let n = cross_accurate(u, v);
        assert_eq!(n, Vec3::new(0.0, 0.0, -1e-9));
    }
}
