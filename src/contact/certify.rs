//! Certificates for a mesh frame: exact triangle–triangle intersection, the intersecting
//! non-adjacent triangle pairs of a mesh, and its minimum non-adjacent primitive distance.
//!
//! The intersection tests use only Shewchuk's adaptive exact predicates (`robust::orient3d`,
//! `robust::orient2d`), so their answers are those of exact arithmetic on the given `f64`
//! coordinates (barring overflow or underflow of the predicates). Triangles are closed sets:
//! touching at a point counts as intersecting. Degenerate (collinear) triangles are treated as
//! the union of their edges.

use rayon::prelude::*;
use robust::{orient2d, orient3d, Coord, Coord3D};

use super::distance::{edge_edge_distance, point_triangle_distance};
use super::grid::{default_cell_size, overlapping_pairs, overlapping_pairs_between, Aabb};
use crate::math::{Real, Vec3};

fn c3(p: Vec3) -> Coord3D<Real> {
    Coord3D {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// Exact sign of the orientation of `d` relative to the plane through `a`, `b`, `c`.
fn o3(a: Vec3, b: Vec3, c: Vec3, d: Vec3) -> i8 {
    sign(orient3d(c3(a), c3(b), c3(c), c3(d)))
}

/// Exact sign of the 2-D orientation of `a`, `b`, `c` projected along coordinate `axis`.
fn o2(a: Vec3, b: Vec3, c: Vec3, axis: usize) -> i8 {
    let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
    let p = |v: Vec3| Coord { x: v[i], y: v[j] };
    sign(orient2d(p(a), p(b), p(c)))
}

fn sign(x: Real) -> i8 {
    (x > 0.0) as i8 - (x < 0.0) as i8
}

/// The projection axis along which triangle `t` keeps a non-zero area, if any (`None`: the
/// corners are collinear or coincide, exactly).
fn projection_axis(t: &[Vec3; 3]) -> Option<usize> {
    (0..3).find(|&axis| o2(t[0], t[1], t[2], axis) != 0)
}

/// Whether the point `p` lies in the closed segment `a b`, given that the three are collinear.
fn in_box(a: Vec3, b: Vec3, p: Vec3) -> bool {
    a.min(b).cmple(p).all() && p.cmple(a.max(b)).all()
}

/// Closed 2-D segments `a b` and `c d` (projected along `axis`) intersect.
fn segments_intersect_2d(a: Vec3, b: Vec3, c: Vec3, d: Vec3, axis: usize) -> bool {
    let (d1, d2) = (o2(c, d, a, axis), o2(c, d, b, axis));
    let (d3, d4) = (o2(a, b, c, axis), o2(a, b, d, axis));
    if d1 * d2 < 0 && d3 * d4 < 0 {
        return true;
    }
    (d1 == 0 && in_box(c, d, a))
        || (d2 == 0 && in_box(c, d, b))
        || (d3 == 0 && in_box(a, b, c))
        || (d4 == 0 && in_box(a, b, d))
}

/// Whether the closed segments `p0 p1` and `q0 q1` in 3-D share a point (exact).
///
/// # Arguments
/// The endpoints; either segment may have zero length.
pub fn segments_intersect(p0: Vec3, p1: Vec3, q0: Vec3, q1: Vec3) -> bool {
    if o3(p0, p1, q0, q1) != 0 {
        return false;
    }
    // Coplanar: use a projection that keeps the common plane (one with a non-zero turn).
    for axis in 0..3 {
        if o2(p0, p1, q0, axis) != 0
            || o2(p0, p1, q1, axis) != 0
            || o2(q0, q1, p0, axis) != 0
            || o2(q0, q1, p1, axis) != 0
        {
            return segments_intersect_2d(p0, p1, q0, q1, axis);
        }
    }
    // All four points on one line (or coincident): overlap of their boxes.
    p0.min(p1).cmple(q0.max(q1)).all() && q0.min(q1).cmple(p0.max(p1)).all()
}

/// Whether the closed segment `p q` and the closed triangle `t` share a point (exact).
///
/// # Arguments
/// `p`, `q` — the segment (may have zero length); `t` — the triangle (may be degenerate).
pub fn segment_triangle_intersect(p: Vec3, q: Vec3, t: &[Vec3; 3]) -> bool {
    let Some(axis) = projection_axis(t) else {
        return (0..3).any(|k| segments_intersect(p, q, t[k], t[(k + 1) % 3]));
    };
    let (op, oq) = (o3(t[0], t[1], t[2], p), o3(t[0], t[1], t[2], q));
    if op * oq > 0 {
        return false;
    }
    if op == 0 && oq == 0 {
        let inside = |x: Vec3| {
            let s = [
                o2(t[0], t[1], x, axis),
                o2(t[1], t[2], x, axis),
                o2(t[2], t[0], x, axis),
            ];
            s.iter().all(|&v| v >= 0) || s.iter().all(|&v| v <= 0)
        };
        return inside(p)
            || inside(q)
            || (0..3).any(|k| segments_intersect_2d(p, q, t[k], t[(k + 1) % 3], axis));
    }
    // The segment meets the plane at one point: is it inside the triangle?
    let s = [
        o3(p, q, t[0], t[1]),
        o3(p, q, t[1], t[2]),
        o3(p, q, t[2], t[0]),
    ];
    s.iter().all(|&v| v >= 0) || s.iter().all(|&v| v <= 0)
}

/// Whether two closed triangles share a point (exact).
///
/// # Arguments
/// `a`, `b` — the corners of each triangle (either may be degenerate).
///
/// # Returns
/// `true` when they intersect or touch. Shared vertices count: callers that want only
/// non-adjacent pairs must filter them (as [`intersecting_pairs`] does).
pub fn triangles_intersect(a: &[Vec3; 3], b: &[Vec3; 3]) -> bool {
    let flat_a = projection_axis(a).is_none();
    let flat_b = projection_axis(b).is_none();
    if !flat_a && !flat_b {
        let side = |t: &[Vec3; 3], u: &[Vec3; 3]| u.map(|x| o3(t[0], t[1], t[2], x));
        let (sb, sa) = (side(a, b), side(b, a));
        if sb.iter().all(|&s| s == sb[0] && s != 0) || sa.iter().all(|&s| s == sa[0] && s != 0) {
            return false;
        }
    }
    // The intersection of two triangles, if not empty, contains a point of the boundary of
    // one of them; a degenerate triangle is its boundary.
    let edges_of_a = || (0..3).any(|k| segment_triangle_intersect(a[k], a[(k + 1) % 3], b));
    let edges_of_b = || (0..3).any(|k| segment_triangle_intersect(b[k], b[(k + 1) % 3], a));
    match (flat_a, flat_b) {
        (true, _) => edges_of_a(),
        (false, true) => edges_of_b(),
        (false, false) => edges_of_a() || edges_of_b(),
    }
}

fn corners(positions: &[Vec3], t: [u32; 3]) -> [Vec3; 3] {
    t.map(|i| positions[i as usize])
}

fn shares_vertex(a: [u32; 3], b: [u32; 3]) -> bool {
    a.iter().any(|i| b.contains(i))
}

/// The pairs of triangles that intersect, among those sharing no vertex.
///
/// # Arguments
/// `positions` — vertex positions; `triangles` — vertex indices (in range).
///
/// # Returns
/// `(i, j)` with `i < j` triangle indices, sorted. Uses a uniform grid on the triangles' boxes
/// (cell = their mean size), then [`triangles_intersect`] in parallel.
///
/// # Panics
/// If an index is out of range.
pub fn intersecting_pairs(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let boxes: Vec<Aabb> = triangles
        .iter()
        .map(|&t| Aabb::of_points(&corners(positions, t)))
        .collect();
    overlapping_pairs(&boxes, default_cell_size(&boxes))
        .into_par_iter()
        .filter(|&(i, j)| {
            let (a, b) = (triangles[i as usize], triangles[j as usize]);
            !shares_vertex(a, b)
                && triangles_intersect(&corners(positions, a), &corners(positions, b))
        })
        .collect()
}

/// The unique edges of `triangles`, each as `[low, high]` vertex indices, sorted.
pub fn unique_edges(triangles: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let mut edges: Vec<[u32; 2]> = triangles
        .iter()
        .flat_map(|t| (0..3).map(move |k| [t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3])]))
        .filter(|e| e[0] != e[1])
        .collect();
    edges.sort_unstable();
    edges.dedup();
    edges
}

/// The smallest distance between non-adjacent primitives that is at most `cutoff`.
///
/// Non-adjacent: a vertex and a triangle it is not a corner of; two edges sharing no vertex.
/// Only vertices used by some triangle take part.
///
/// # Returns
/// `Some(d)` with `d ≤ cutoff` the minimum over all such pairs, or `None` when no pair is
/// within `cutoff`.
pub fn min_distance_within(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    cutoff: Real,
) -> Option<Real> {
    let tri_boxes: Vec<Aabb> = triangles
        .iter()
        .map(|&t| Aabb::of_points(&corners(positions, t)))
        .collect();
    let mut used: Vec<u32> = triangles.iter().flatten().copied().collect();
    used.sort_unstable();
    used.dedup();
    let vertex_boxes: Vec<Aabb> = used
        .iter()
        .map(|&v| Aabb::of_points(&[positions[v as usize]]).inflated(cutoff))
        .collect();
    let cell = default_cell_size(&tri_boxes).max(cutoff);
    let vt = overlapping_pairs_between(&vertex_boxes, &tri_boxes, cell)
        .into_par_iter()
        .filter_map(|(v, t)| {
            let (v, t) = (used[v as usize], triangles[t as usize]);
            if t.contains(&v) {
                return None;
            }
            let c = corners(positions, t);
            Some(point_triangle_distance(positions[v as usize], c[0], c[1], c[2]).sq_distance)
        })
        .reduce(|| Real::INFINITY, Real::min);
    let edges = unique_edges(triangles);
    let edge_boxes: Vec<Aabb> = edges
        .iter()
        .map(|e| Aabb::of_points(&e.map(|i| positions[i as usize])).inflated(0.5 * cutoff))
        .collect();
    let ee = overlapping_pairs(&edge_boxes, cell)
        .into_par_iter()
        .filter_map(|(i, j)| {
            let (a, b) = (edges[i as usize], edges[j as usize]);
            if a.iter().any(|v| b.contains(v)) {
                return None;
            }
            let p = |k: u32| positions[k as usize];
            Some(edge_edge_distance(p(a[0]), p(a[1]), p(b[0]), p(b[1])).sq_distance)
        })
        .reduce(|| Real::INFINITY, Real::min);
    let d = vt.min(ee).sqrt();
    (d <= cutoff).then_some(d)
}

/// The smallest distance between non-adjacent primitives of the mesh (vertex–triangle and
/// edge–edge, see [`min_distance_within`]).
///
/// Starts from a cutoff of the mean triangle size and grows it until a pair is found.
///
/// # Returns
/// The distance, or `Real::INFINITY` when the mesh has no non-adjacent pair at all.
pub fn min_distance(positions: &[Vec3], triangles: &[[u32; 3]]) -> Real {
    if triangles.is_empty() {
        return Real::INFINITY;
    }
    let boxes: Vec<Aabb> = triangles
        .iter()
        .map(|&t| Aabb::of_points(&corners(positions, t)))
        .collect();
    let world = boxes.iter().fold(boxes[0], |w, b| w.union(*b));
    let diagonal = (world.max - world.min).length();
    let mut cutoff = default_cell_size(&boxes);
    loop {
        if let Some(d) = min_distance_within(positions, triangles, cutoff) {
            return d;
        }
        if !diagonal.is_finite() || cutoff > diagonal {
            return Real::INFINITY; // every pair was a candidate: there are none
        }
        cutoff *= 4.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generators::rectangle_grid;

    fn v(x: Real, y: Real, z: Real) -> Vec3 {
        Vec3::new(x, y, z)
    }

    fn unit() -> [Vec3; 3] {
        [v(0., 0., 0.), v(1., 0., 0.), v(0., 1., 0.)]
    }

    #[test]
    fn pairwise_cases() {
        let a = unit();
        // Crossing: a vertical triangle piercing a.
        let crossing = [v(0.2, 0.2, -1.), v(0.2, 0.2, 1.), v(0.3, 0.3, 1.)];
        assert!(triangles_intersect(&a, &crossing));
        // Touching at a point: a vertex of b on a's face.
        let touching = [v(0.2, 0.2, 0.), v(0.2, 0.2, 1.), v(0.5, 0.3, 1.)];
        assert!(triangles_intersect(&a, &touching));
        // Coplanar, overlapping and disjoint.
        let overlap = [v(0.5, 0.5, 0.), v(-0.5, 0.2, 0.), v(0.2, -0.5, 0.)];
        assert!(triangles_intersect(&a, &overlap));
        let inside = [v(0.1, 0.1, 0.), v(0.2, 0.1, 0.), v(0.1, 0.2, 0.)];
        assert!(triangles_intersect(&a, &inside) && triangles_intersect(&inside, &a));
        let disjoint = [v(2., 2., 0.), v(3., 2., 0.), v(2., 3., 0.)];
        assert!(!triangles_intersect(&a, &disjoint));
        let beside = [v(0.6, 0.6, 0.), v(2., 0.6, 0.), v(0.6, 2., 0.)];
        assert!(!triangles_intersect(&a, &beside));
        // Parallel, separate.
        let above = a.map(|p| p + v(0., 0., 1e-12));
        assert!(!triangles_intersect(&a, &above));
        // Just missing an edge by one ulp-ish, then just touching it.
        let near = [v(0.5, -1e-300, -1.), v(0.5, -1e-300, 1.), v(0.5, -1., 0.)];
        assert!(!triangles_intersect(&a, &near));
        let on_edge = [v(0.5, 0., -1.), v(0.5, 0., 1.), v(0.5, -1., 0.)];
        assert!(triangles_intersect(&a, &on_edge));
        // Degenerate (collinear) triangle through a, and beside it.
        let needle = [v(0.2, 0.2, -1.), v(0.2, 0.2, 0.5), v(0.2, 0.2, 1.)];
        assert!(triangles_intersect(&a, &needle) && triangles_intersect(&needle, &a));
        let needle_out = needle.map(|p| p + v(2., 0., 0.));
        assert!(!triangles_intersect(&a, &needle_out));
        let dot = [v(0.2, 0.2, 0.); 3];
        assert!(triangles_intersect(&dot, &a) && triangles_intersect(&dot, &dot));
    }

    #[test]
    fn segment_cases() {
        let (a, b) = (v(0., 0., 0.), v(1., 0., 0.));
        assert!(segments_intersect(a, b, v(0.5, -1., 0.), v(0.5, 1., 0.)));
        assert!(!segments_intersect(
            a,
            b,
            v(0.5, -1., 1e-9),
            v(0.5, 1., 1e-9)
        ));
        assert!(segments_intersect(a, b, v(1., 0., 0.), v(2., 0., 0.)));
        assert!(!segments_intersect(a, b, v(1.5, 0., 0.), v(2., 0., 0.)));
        assert!(segments_intersect(a, b, v(0.5, 0., 0.), v(0.5, 0., 0.)));
        assert!(!segments_intersect(a, a, b, b));
    }

    #[test]
    fn adjacent_triangles_are_excluded() {
        // Two triangles sharing an edge (and folded onto each other): not reported.
        let positions = vec![v(0., 0., 0.), v(1., 0., 0.), v(0., 1., 0.), v(0.5, 0.5, 0.)];
        assert!(triangles_intersect(
            &unit(),
            &[v(0., 0., 0.), v(1., 0., 0.), v(0.5, 0.5, 0.)]
        ));
        assert!(intersecting_pairs(&positions, &[[0, 1, 2], [0, 1, 3]]).is_empty());
        // The same two, separated by index (no shared vertex): reported.
        let positions = vec![
            v(0., 0., 0.),
            v(1., 0., 0.),
            v(0., 1., 0.),
            v(0., 0., 0.),
            v(1., 0., 0.),
            v(0.5, 0.5, 0.),
        ];
        assert_eq!(
            intersecting_pairs(&positions, &[[0, 1, 2], [3, 4, 5]]),
            vec![(0, 1)]
        );
    }

    #[test]
    fn flat_grid_has_none_and_a_fold_through_itself_has_some() {
        let grid = rectangle_grid(1.0, 1.0, 20, 20);
        assert!(intersecting_pairs(&grid.positions, &grid.triangles).is_empty());
        let d = min_distance(&grid.positions, &grid.triangles);
        assert!(d > 0.0 && d < 0.06, "{d}");
        // Fold: mirror x > 0 across the plane x = 0 and lift it, then push it down through the
        // other half: the halves cross along a line.
        let mut folded = grid.clone();
        for p in &mut folded.positions {
            if p.x > 0.0 {
                *p = v(-p.x, 0.3 - 0.6 * p.z.abs() - p.x, p.z);
            }
        }
        let pairs = intersecting_pairs(&folded.positions, &folded.triangles);
        assert!(!pairs.is_empty());
        assert_eq!(min_distance(&folded.positions, &folded.triangles), 0.0);
        // Brute force agrees.
        let t = &folded.triangles;
        let mut brute = Vec::new();
        for i in 0..t.len() {
            for j in i + 1..t.len() {
                let (a, b) = (
                    corners(&folded.positions, t[i]),
                    corners(&folded.positions, t[j]),
                );
                if !shares_vertex(t[i], t[j]) && triangles_intersect(&a, &b) {
                    brute.push((i as u32, j as u32));
                }
            }
        }
        assert_eq!(pairs, brute);
    }

    #[test]
    fn min_distance_of_two_separate_layers() {
        let layer = rectangle_grid(1.0, 1.0, 6, 6);
        let mut two = layer.clone();
        let offset = layer.positions.len() as u32;
        two.positions
            .extend(layer.positions.iter().map(|p| *p + v(0.0, 0.01, 0.0)));
        two.triangles
            .extend(layer.triangles.iter().map(|t| t.map(|i| i + offset)));
        assert!((min_distance(&two.positions, &two.triangles) - 0.01).abs() < 1e-12);
        assert!(intersecting_pairs(&two.positions, &two.triangles).is_empty());
        assert_eq!(min_distance(&[], &[]), Real::INFINITY);
        // A single triangle has no non-adjacent pair.
        assert_eq!(min_distance(&unit(), &[[0, 1, 2]]), Real::INFINITY);
    }
}
