//! Contact primitives and the solver's broad phase: deduplicated vertex–triangle and edge–edge
//! candidate pairs over trajectory boxes.
//!
//! Every pair appears once (the authors loop over triangle pairs and count each primitive pair
//! several times, method notes §4), pairs that share a vertex are excluded, and the pairs come
//! out sorted, so nothing depends on the thread count.
//!
//! **Margin and re-query.** The query takes one box per vertex, holding every position the
//! vertex will be tested at (step start, predictor, current iterate) grown by a margin. A
//! vertex–triangle pair is a candidate when the vertex's box, grown by the largest barrier
//! reach `R`, overlaps the union of the triangle's vertex boxes; edges likewise with `R/2` on
//! each side. If no vertex leaves its box, the primitives of a pair that is not a candidate
//! stay farther apart than `R` for every position inside the boxes — along every trajectory
//! between them too, since a box is convex. So the candidate list stays valid until a vertex
//! leaves its box ([`ContactTopology::boxes_hold`]), and only then is re-queried. (With a
//! uniform grid there is nothing to refit: keeping the list while the boxes hold is cheaper
//! than a refit would be.)

use crate::contact::barrier::Barrier;
use crate::contact::bvh::Bvh;
use crate::contact::ccd::{edge_edge_ccd, point_triangle_ccd, AccdOptions};
use crate::contact::certify::unique_edges;
use crate::contact::distance::{edge_edge_distance, point_triangle_distance, DistanceCurvature};
use crate::contact::grid::Aabb;
use crate::math::{Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;

/// Vertex–triangle or edge–edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairKind {
    /// `[p, t0, t1, t2]`.
    VertexTriangle,
    /// `[a0, a1, b0, b1]`.
    EdgeEdge,
}

impl PairKind {
    /// How many of the pair's four vertices belong to its first primitive.
    #[inline]
    pub fn first_len(self) -> usize {
        match self {
            PairKind::VertexTriangle => 1,
            PairKind::EdgeEdge => 2,
        }
    }
}

/// One candidate pair with its barrier constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPair {
    /// Which primitives.
    pub kind: PairKind,
    /// The four vertices (see [`PairKind`]).
    pub vertices: [u32; 4],
    /// The pair's barrier (thickness: mean of the two membranes', reduced for primitives of one
    /// membrane that are close at rest, see [`ContactTopology::candidates`]).
    pub barrier: Barrier,
    /// Coulomb friction coefficient (the larger of the two membranes').
    pub friction: Real,
    /// Weight of the pair's barrier in Eq. 47 (μ for this pair; 1 unless the solver sets it).
    pub weight: Real,
}

/// Distance, closest-point coefficients and normal of a pair at some positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairGeometry {
    /// Distance [m].
    pub distance: Real,
    /// `c_k` with `r = Σ c_k x_k` the offset between the closest points (`p − q`).
    pub coefficients: [Real; 4],
    /// `r / |r|` (zero at distance 0). `∂d/∂x_k = c_k n`.
    pub normal: Vec3,
}

impl PairGeometry {
    /// From the squared distance, the coefficients and the offset `r = Σ c_k x_k`.
    #[inline]
    fn new(sq_distance: Real, coefficients: [Real; 4], offset: Vec3) -> PairGeometry {
        let distance = sq_distance.sqrt();
        let normal = if distance > 0.0 {
            offset / distance
        } else {
            Vec3::ZERO
        };
        PairGeometry {
            distance,
            coefficients,
            normal,
        }
    }

    /// `∇d·δ = Σ c_k n·δ_k` for displacements `δ` of the pair's vertices.
    #[inline]
    pub fn along(&self, delta: &[Vec3; 4]) -> Real {
        (0..4)
            .map(|k| self.coefficients[k] * self.normal.dot(delta[k]))
            .sum()
    }

    /// `∇²d δ` ([`DistanceCurvature::product`] at this geometry).
    #[inline]
    pub fn curvature_product(&self, curvature: &DistanceCurvature, delta: &[Vec3; 4]) -> [Vec3; 4] {
        curvature.product(&self.coefficients, self.normal, self.distance, delta)
    }
}

impl ContactPair {
    /// The pair's four positions.
    #[inline]
    pub fn gather(&self, x: &[Vec3]) -> [Vec3; 4] {
        self.vertices.map(|v| x[v as usize])
    }

    /// Exact distance and closest points (`contact::distance`).
    #[inline]
    pub fn geometry(&self, x: &[Vec3]) -> PairGeometry {
        let [a, b, c, d] = self.gather(x);
        match self.kind {
            PairKind::VertexTriangle => {
                let r = point_triangle_distance(a, b, c, d);
                PairGeometry::new(r.sq_distance, r.coefficients(), r.offset)
            }
            PairKind::EdgeEdge => {
                let r = edge_edge_distance(a, b, c, d);
                PairGeometry::new(r.sq_distance, r.coefficients(), r.offset)
            }
        }
    }

    /// [`ContactPair::geometry`] and the distance's Hessian at `x`, to apply to displacements
    /// (`contact::distance::curvature`), from one distance evaluation.
    pub fn geometry_and_curvature(&self, x: &[Vec3]) -> (PairGeometry, DistanceCurvature) {
        let p = self.gather(x);
        match self.kind {
            PairKind::VertexTriangle => {
                let r = point_triangle_distance(p[0], p[1], p[2], p[3]);
                let g = PairGeometry::new(r.sq_distance, r.coefficients(), r.offset);
                (g, DistanceCurvature::point_triangle(&p, &r))
            }
            PairKind::EdgeEdge => {
                let r = edge_edge_distance(p[0], p[1], p[2], p[3]);
                let g = PairGeometry::new(r.sq_distance, r.coefficients(), r.offset);
                (g, DistanceCurvature::edge_edge(&p, &r))
            }
        }
    }

    /// Distance only.
    #[inline]
    pub fn distance(&self, x: &[Vec3]) -> Real {
        let [a, b, c, d] = self.gather(x);
        match self.kind {
            PairKind::VertexTriangle => point_triangle_distance(a, b, c, d).sq_distance.sqrt(),
            PairKind::EdgeEdge => edge_edge_distance(a, b, c, d).sq_distance.sqrt(),
        }
    }

    /// Additive CCD from `start` to `end` with minimum separation `xi` (`None`: no contact on
    /// the whole of [0, 1]).
    #[inline]
    pub fn time_of_impact(
        &self,
        start: &[Vec3],
        end: &[Vec3],
        xi: Real,
        options: &AccdOptions,
    ) -> Option<Real> {
        let (s, e) = (self.gather(start), self.gather(end));
        match self.kind {
            PairKind::VertexTriangle => point_triangle_ccd(s, e, xi, options),
            PairKind::EdgeEdge => edge_edge_ccd(s, e, xi, options),
        }
    }

    /// The box of the pair's positions `x`, both primitives together.
    #[inline]
    pub fn boxes(&self, x: &[Vec3]) -> (Aabb, Aabb) {
        let p = self.gather(x);
        let (a, b) = p.split_at(self.kind.first_len());
        (Aabb::of_points(a), Aabb::of_points(b))
    }
}

/// The contact primitives of a model (all membranes together) and the barrier constants.
#[derive(Clone, Debug)]
pub struct ContactTopology {
    /// Triangles (global vertex ids).
    pub triangles: Vec<[u32; 3]>,
    /// Unique edges `[low, high]`.
    pub edges: Vec<[u32; 2]>,
    /// Vertices used by some triangle.
    pub vertices: Vec<u32>,
    /// Per membrane: thickness ξ, friction μ.
    membrane_thickness: Vec<Real>,
    membrane_friction: Vec<Real>,
    membrane_of: Vec<u32>,
    /// Barrier support as a multiple of ξ, and ε.
    support_factor: Real,
    separation: Real,
    /// The largest reach `ξ + d̂` of any pair [m].
    pub max_reach: Real,
    /// Hierarchies over the triangles, the edges and the vertices (built at rest, refitted
    /// per query; the vertex tree only serves incremental queries).
    triangle_tree: Bvh,
    edge_tree: Bvh,
    vertex_tree: Bvh,
}

impl ContactTopology {
    /// The primitives of `model`, with `d̂ = support_factor × ξ` and Eq. 51's ε.
    pub fn new(model: &Model, support_factor: Real, separation: Real) -> Self {
        let triangles = model.triangles.clone();
        let edges = unique_edges(&triangles);
        fn centroids<const N: usize>(x: &[Vec3], prims: &[[u32; N]]) -> Vec<Vec3> {
            prims
                .iter()
                .map(|p| p.iter().map(|&v| x[v as usize]).sum::<Vec3>() / N as Real)
                .collect()
        }
        let mut vertices: Vec<u32> = triangles.iter().flatten().copied().collect();
        vertices.sort_unstable();
        vertices.dedup();
        let membrane_thickness: Vec<Real> = model.membranes.iter().map(|m| m.thickness).collect();
        let max_thickness = membrane_thickness.iter().copied().fold(0.0, Real::max);
        let vertex_points: Vec<Vec3> = vertices
            .iter()
            .map(|&v| model.rest_positions[v as usize])
            .collect();
        // rest boxes and membranes per tree node: the pruning of rest neighbours (candidates_in)
        fn tree<const N: usize>(model: &Model, prims: &[[u32; N]]) -> Bvh {
            let mut tree = Bvh::build(&centroids(&model.rest_positions, prims));
            let rest: Vec<Aabb> = prims
                .iter()
                .map(|p| Aabb::of_points(&p.map(|v| model.rest_positions[v as usize])))
                .collect();
            let group: Vec<u32> = prims
                .iter()
                .map(|p| model.membrane_of[p[0] as usize])
                .collect();
            tree.set_rest(&rest, &group);
            tree
        }
        let (triangle_tree, edge_tree) = (tree(model, &triangles), tree(model, &edges));
        ContactTopology {
            vertices,
            membrane_friction: model.membranes.iter().map(|m| m.friction).collect(),
            membrane_thickness,
            membrane_of: model.membrane_of.clone(),
            support_factor,
            separation,
            max_reach: max_thickness * (1.0 + support_factor),
            triangle_tree,
            edge_tree,
            vertex_tree: Bvh::build(&vertex_points),
            triangles,
            edges,
        }
    }

    /// The barrier of a pair of primitives of membranes `a` and `b`.
    fn barrier(&self, a: u32, b: u32) -> Barrier {
        let xi = 0.5 * (self.membrane_thickness[a as usize] + self.membrane_thickness[b as usize]);
        Barrier {
            thickness: xi,
            support: self.support_factor * xi,
            separation: self.separation,
        }
    }

    /// Whether every vertex position of `x` lies in its query box.
    ///
    /// `shifts[m]` is subtracted from the positions of membrane `m` first (the boxes may
    /// follow each membrane's translation: it changes no distance within it).
    pub fn boxes_hold(&self, boxes: &[Aabb], x: &[Vec3], shifts: &[Vec3]) -> bool {
        let membrane_of = &self.membrane_of;
        self.vertices.par_iter().all(|&v| {
            let v = v as usize;
            boxes[v].contains(x[v] - shifts[membrane_of[v] as usize])
        })
    }

    /// The candidate pairs for the per-vertex boxes `boxes` (indexed by vertex id; see the
    /// module docs), sorted: vertex–triangle pairs, then edge–edge pairs.
    ///
    /// Two primitives of one membrane closer at rest than twice their reach would feel the
    /// barrier in the rest state (a fine mesh with a large d̂); their barrier is fitted within
    /// half the rest distance ([`Barrier::fitted_within`]: the support gives way first, so the
    /// thickness stays where the mesh leaves room for it).
    pub fn candidates(&mut self, boxes: &[Aabb], rest: &[Vec3]) -> Vec<ContactPair> {
        self.candidates_where(boxes, rest, 0.0, |_| (0.0, Real::NEG_INFINITY))
            .into_iter()
            .map(|(p, _)| p)
            .collect()
    }

    /// [`ContactTopology::candidates`], pruned: `keep(pair)` gives a value to store with the
    /// pair and a lower bound of the pair's distance wherever its vertices can be; a pair whose
    /// bound is beyond its barrier's reach is dropped. The bound is tested against the unscaled
    /// barrier first (its reach is the larger), so the rest distance of the scaling is only
    /// measured for the pairs that pass, and then against the scaled one.
    ///
    /// `cross_slack`: how far the boxes of two different membranes can move relative to each
    /// other on top of what the boxes hold (their frames follow each membrane's own mean
    /// motion, see `solver::self_contact`); pairs of two membranes are kept within the reach
    /// plus it.
    pub fn candidates_where(
        &mut self,
        boxes: &[Aabb],
        rest: &[Vec3],
        cross_slack: Real,
        keep: impl Fn(&ContactPair) -> (Real, Real) + Sync,
    ) -> Vec<(ContactPair, Real)> {
        self.candidates_in(boxes, rest, None, cross_slack, keep)
    }

    /// The candidate pairs that have a vertex `v` with `renewed[v]` (indexed by vertex id),
    /// filtered by `keep` as in [`ContactTopology::candidates_where`]: an incremental
    /// re-query after only those vertices got new boxes. Every other pair's boxes are
    /// unchanged, so the earlier list's pairs without a renewed vertex, together with these,
    /// are exactly the candidates of the new boxes. Vertex–triangle pairs, then edge–edge
    /// pairs, in a fixed order.
    pub fn candidates_touching(
        &mut self,
        boxes: &[Aabb],
        rest: &[Vec3],
        renewed: &[bool],
        cross_slack: Real,
        keep: impl Fn(&ContactPair) -> (Real, Real) + Sync,
    ) -> Vec<(ContactPair, Real)> {
        self.candidates_in(boxes, rest, Some(renewed), cross_slack, keep)
    }

    /// Candidates among all pairs (`renewed` = None) or those touching a renewed vertex.
    fn candidates_in(
        &mut self,
        boxes: &[Aabb],
        rest: &[Vec3],
        renewed: Option<&[bool]>,
        cross_slack: Real,
        keep: impl Fn(&ContactPair) -> (Real, Real) + Sync,
    ) -> Vec<(ContactPair, Real)> {
        // the trees look as far as a pair of two membranes can need
        let r = self.max_reach + cross_slack;
        let union = |vs: &[u32]| {
            vs.iter()
                .fold(boxes[vs[0] as usize], |b, &v| b.union(boxes[v as usize]))
        };
        let tri_boxes: Vec<Aabb> = self.triangles.par_iter().map(|t| union(t)).collect();
        let edge_boxes: Vec<Aabb> = self.edges.par_iter().map(|e| union(e)).collect();
        self.triangle_tree.refit(&tri_boxes);
        self.edge_tree.refit(&edge_boxes);
        // the vertex tree serves only the incremental query
        let vertex_boxes: Vec<Aabb> = if renewed.is_some() {
            let b: Vec<Aabb> = self
                .vertices
                .par_iter()
                .map(|&v| boxes[v as usize].inflated(r))
                .collect();
            self.vertex_tree.refit(&b);
            b
        } else {
            Vec::new()
        };
        let is_renewed = |v: u32| renewed.is_none_or(|d| d[v as usize]);
        let touches = |vs: &[u32]| vs.iter().any(|&v| is_renewed(v));
        let membrane = |v: u32| self.membrane_of[v as usize];
        // `box_a`, `box_b`: the unions of the two primitives' vertex boxes
        let make = |kind: PairKind,
                    vertices: [u32; 4],
                    box_a: &Aabb,
                    box_b: &Aabb|
         -> Option<(ContactPair, Real)> {
            let (ma, mb) = (membrane(vertices[0]), membrane(vertices[3]));
            let mut barrier = self.barrier(ma, mb);
            // cheap tests first: the primitives' boxes bound their distance from below while
            // every vertex stays in its box, and for one membrane the closest rest vertices
            // bound the rest distance (hence the scaled reach) from above
            let apart = box_a.distance(box_b) - if ma == mb { 0.0 } else { cross_slack };
            if apart > barrier.reach() {
                return None;
            }
            if ma == mb {
                let (a, b) = vertices.split_at(kind.first_len());
                // apart > nearest / 2, squared (apart ≥ 0 here)
                let nearest_squared = a
                    .iter()
                    .flat_map(|&p| {
                        b.iter()
                            .map(move |&q| (rest[p as usize] - rest[q as usize]).length_squared())
                    })
                    .fold(Real::INFINITY, Real::min);
                if 4.0 * apart * apart > nearest_squared {
                    return None;
                }
            }
            let friction =
                self.membrane_friction[ma as usize].max(self.membrane_friction[mb as usize]);
            let mut pair = ContactPair {
                kind,
                vertices,
                barrier,
                friction,
                weight: 1.0,
            };
            let (value, closest) = keep(&pair);
            let closest = closest.max(apart);
            if closest > barrier.reach() {
                return None;
            }
            if ma == mb {
                let limit = 0.5 * pair.distance(rest);
                if barrier.reach() > limit {
                    barrier = barrier.fitted_within(limit);
                    pair.barrier = barrier;
                    if closest > barrier.reach() {
                        return None;
                    }
                }
            }
            Some((pair, value))
        };
        // the pairs are made (and pruned) as the trees report them: the raw overlaps of a fine
        // mesh are many times the candidates and are never stored
        let (vertices, triangles, edges) = (&self.vertices, &self.triangles, &self.edges);
        let vertex_triangle = |k: u32, t: u32| {
            let (v, tri) = (vertices[k as usize], triangles[t as usize]);
            if tri.contains(&v) {
                return None;
            }
            let vertices = [v, tri[0], tri[1], tri[2]];
            let (box_a, box_b) = (&boxes[v as usize], &tri_boxes[t as usize]);
            make(PairKind::VertexTriangle, vertices, box_a, box_b)
        };
        let edge_edge = |i: u32, j: u32| {
            let (a, b) = (edges[i as usize], edges[j as usize]);
            if a.iter().any(|v| b.contains(v)) {
                return None;
            }
            let (box_a, box_b) = (&edge_boxes[i as usize], &edge_boxes[j as usize]);
            make(PairKind::EdgeEdge, [a[0], a[1], b[0], b[1]], box_a, box_b)
        };
        let (triangle_tree, edge_tree) = (&self.triangle_tree, &self.edge_tree);
        // a subtree of the querying primitive's own membrane whose boxes stay farther away
        // than half the largest rest distance to it holds only pairs whose (scaled) reach is
        // below their distance: `make` would drop each of them, so the subtree is skipped —
        // the traversal visits the rest neighbourhood of a few edges, not all within the reach;
        // a single primitive's rest distance is bounded more tightly: two edges' by the
        // distance of their midpoints (their rest boxes' centres), a vertex's to a triangle by
        // its distance to a vertex of the triangle on the nearest face of the triangle's
        // (tight) rest box ([`nearest_face_bound`]) (the paper-size skirt: 2.6M → 1.1M pairs
        // made in a full query, the same candidates)
        let rest_neighbours = |own: u32, now: Aabb, at_rest: Aabb, query: Query| {
            let at_rest_centre = at_rest.centre();
            move |bounds: &Aabb, rest_bounds: &Aabb, group: u32, single: bool| {
                if group != own {
                    return false;
                }
                let farthest = match (single, query) {
                    (false, _) => at_rest.farthest(rest_bounds),
                    (true, Query::Edge) => (at_rest_centre - rest_bounds.centre()).length(),
                    (true, Query::Vertex) => nearest_face_bound(at_rest.min, rest_bounds),
                };
                now.distance(bounds) > 0.5 * farthest
            }
        };
        // vertex–triangle: each (renewed) vertex's box grown by the reach against the
        // triangle tree
        // (the renewed primitives listed first, so that the threads share out those alone)
        let queried: Vec<u32> = (0..vertices.len() as u32)
            .filter(|&k| is_renewed(vertices[k as usize]))
            .collect();
        let mut pairs: Vec<(ContactPair, Real)> = queried
            .par_iter()
            .flat_map_iter(|&k| {
                let v = vertices[k as usize];
                let query = boxes[v as usize].inflated(r);
                let p = rest[v as usize];
                let prune = rest_neighbours(
                    membrane(v),
                    boxes[v as usize],
                    Aabb { min: p, max: p },
                    Query::Vertex,
                );
                let mut found = Vec::new();
                triangle_tree.query_pruned(&query, &tri_boxes, prune, |t| {
                    found.extend(vertex_triangle(k, t));
                });
                found
            })
            .collect();
        if let Some(renewed) = renewed {
            // triangles with a renewed vertex against the vertices that were not renewed
            let (vertex_tree, vertex_boxes) = (&self.vertex_tree, &vertex_boxes);
            let touching: Vec<usize> = (0..triangles.len())
                .filter(|&t| touches(&triangles[t][..]))
                .collect();
            let from_triangles: Vec<(ContactPair, Real)> = touching
                .par_iter()
                .flat_map_iter(|&t| {
                    let mut found = Vec::new();
                    vertex_tree.query(&tri_boxes[t], vertex_boxes, |k| {
                        if !renewed[vertices[k as usize] as usize] {
                            found.extend(vertex_triangle(k, t as u32));
                        }
                    });
                    found
                })
                .collect();
            pairs.extend(from_triangles);
        }
        // edge–edge: each (touching) edge against the edge tree, each pair once — a full
        // query from the edge that comes first in the tree's leaf order (the subtrees before
        // it skipped), an incremental one from the touching side (both sides where both
        // touch, kept from the one with i < j) — and made with i < j
        let full = renewed.is_none();
        let touching: Vec<u32> = (0..edges.len() as u32)
            .filter(|&i| touches(&edges[i as usize][..]))
            .collect();
        let from_edges: Vec<(ContactPair, Real)> = touching
            .par_iter()
            .flat_map_iter(|&i| {
                let e = edges[i as usize];
                let at_rest = Aabb::of_points(&[rest[e[0] as usize], rest[e[1] as usize]]);
                let prune =
                    rest_neighbours(membrane(e[0]), edge_boxes[i as usize], at_rest, Query::Edge);
                let query = edge_boxes[i as usize].inflated(r);
                let mut found = Vec::new();
                let after = full.then_some(i);
                // (j = i shares its vertices: never made)
                edge_tree.query_pruned_after(after, &query, &edge_boxes, prune, |j| {
                    if full || j > i || !touches(&edges[j as usize][..]) {
                        found.extend(edge_edge(i.min(j), i.max(j)));
                    }
                });
                found
            })
            .collect();
        pairs.extend(from_edges);
        // a primitive pair that is degenerate at rest (zero rest distance) gets no barrier
        pairs.retain(|(p, _)| p.barrier.thickness > 0.0);
        pairs
    }
}

/// The primitive a tree is queried with (for the rest-neighbour pruning of a single
/// primitive against it: a vertex against triangles, an edge against edges).
#[derive(Clone, Copy)]
enum Query {
    Vertex,
    Edge,
}

/// An upper bound of the distance from `p` to the nearest corner of a primitive whose tight
/// box is `b`: each face of `b` holds one of its corners, so `p`'s largest distance to the
/// points of a face bounds its distance to that corner; the smallest over the six faces.
fn nearest_face_bound(p: Vec3, b: &Aabb) -> Real {
    let (low, high) = ((p - b.min).abs(), (b.max - p).abs());
    let (far, near) = (low.max(high), low.min(high));
    let total = far.length_squared();
    let best = (0..3)
        .map(|a| total - far[a] * far[a] + near[a] * near[a])
        .fold(Real::INFINITY, Real::min);
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{MembraneParams, ModelBuilder};

    fn two_sheets(gap: Real) -> Model {
        let mut b = ModelBuilder::default();
        let sheet = crate::mesh::generators::rectangle_grid(0.1, 0.1, 5, 5);
        let params = MembraneParams::default();
        b.add_membrane(&sheet, &params).unwrap();
        b.add_membrane(&sheet.translated(Vec3::new(0.0, gap, 0.0)), &params)
            .unwrap();
        b.build().unwrap()
    }

    /// Two sheets 4 mm apart meshed finer than the barrier's reach (5 mm spacing, reach
    /// 7.5 mm).
    fn fine_sheets() -> Model {
        let mut b = ModelBuilder::default();
        let sheet = crate::mesh::generators::rectangle_grid(0.05, 0.05, 11, 11);
        let params = MembraneParams::default();
        b.add_membrane(&sheet, &params).unwrap();
        b.add_membrane(&sheet.translated(Vec3::new(0.0, 0.004, 0.0)), &params)
            .unwrap();
        b.build().unwrap()
    }

    /// Brute force: every non-adjacent pair whose primitive boxes come within the reach.
    fn brute(topo: &ContactTopology, boxes: &[Aabb]) -> usize {
        let r = topo.max_reach;
        let union = |vs: &[u32]| {
            let pts: Vec<Vec3> = vs
                .iter()
                .flat_map(|&v| [boxes[v as usize].min, boxes[v as usize].max])
                .collect();
            Aabb::of_points(&pts)
        };
        let mut n = 0;
        for &v in &topo.vertices {
            for t in &topo.triangles {
                if !t.contains(&v) && union(&[v]).inflated(r).overlaps(&union(t)) {
                    n += 1;
                }
            }
        }
        for (i, a) in topo.edges.iter().enumerate() {
            for b in &topo.edges[i + 1..] {
                if !a.iter().any(|v| b.contains(v))
                    && union(a)
                        .inflated(0.5 * r)
                        .overlaps(&union(b).inflated(0.5 * r))
                {
                    n += 1;
                }
            }
        }
        n
    }

    #[test]
    fn candidates_are_unique_non_adjacent_and_match_brute_force() {
        let model = two_sheets(0.004);
        let mut topo = ContactTopology::new(&model, 4.0, 0.1);
        let boxes: Vec<Aabb> = model
            .rest_positions
            .iter()
            .map(|&p| Aabb::of_points(&[p]).inflated(1e-3))
            .collect();
        let pairs = topo.candidates(&boxes, &model.rest_positions);
        assert_eq!(pairs.len(), brute(&topo, &boxes));
        let mut keys: Vec<_> = pairs.iter().map(|p| (p.kind as u8, p.vertices)).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), pairs.len(), "a pair is listed twice");
        for p in &pairs {
            let v = p.vertices;
            let shared = match p.kind {
                PairKind::VertexTriangle => v[1..].contains(&v[0]),
                PairKind::EdgeEdge => v[..2].iter().any(|a| v[2..].contains(a)),
            };
            assert!(!shared, "{p:?}");
            // within one sheet, nothing feels the barrier at rest
            if (v[0] < 25) == (v[3] < 25) {
                assert!(p.distance(&model.rest_positions) >= p.barrier.reach() * (1.0 - 1e-12));
            }
        }
        // the two sheets (4 mm apart, reach 7.5 mm) see each other
        assert!(pairs
            .iter()
            .any(|p| p.vertices[0] < 25 && p.vertices[3] >= 25));
    }

    #[test]
    fn every_pair_that_can_come_within_its_reach_inside_the_boxes_is_a_candidate() {
        // a mesh finer than the reach: the pruning by box distance and rest neighbours
        // matters, and must stay conservative
        let model = fine_sheets();
        let rest = &model.rest_positions;
        let mut topo = ContactTopology::new(&model, 4.0, 0.1);
        let mut seed = 7u64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as Real / (1u64 << 53) as Real
        };
        // boxes around a moved copy of the rest state, 1.5 mm margin
        let boxes: Vec<Aabb> = rest
            .iter()
            .map(|&p| {
                let moved = p + Vec3::new(uniform(), uniform(), uniform()) * 0.002;
                Aabb::of_points(&[p, moved]).inflated(1.5e-3)
            })
            .collect();
        let pairs = topo.candidates(&boxes, rest);
        let listed: std::collections::HashSet<(u8, [u32; 4])> =
            pairs.iter().map(|p| (p.kind as u8, p.vertices)).collect();
        // every non-adjacent primitive pair, with its (rest-scaled) reach
        let mut all = Vec::new();
        for &v in &topo.vertices {
            for t in &topo.triangles {
                if !t.contains(&v) {
                    all.push((PairKind::VertexTriangle, [v, t[0], t[1], t[2]]));
                }
            }
        }
        for (i, a) in topo.edges.iter().enumerate() {
            for b in &topo.edges[i + 1..] {
                if !a.iter().any(|v| b.contains(v)) {
                    all.push((PairKind::EdgeEdge, [a[0], a[1], b[0], b[1]]));
                }
            }
        }
        let reach = |kind: PairKind, vertices: [u32; 4]| {
            let (ma, mb) = (
                model.membrane_of[vertices[0] as usize],
                model.membrane_of[vertices[3] as usize],
            );
            let mut barrier = topo.barrier(ma, mb);
            let pair = ContactPair {
                kind,
                vertices,
                barrier,
                friction: 0.0,
                weight: 1.0,
            };
            if ma == mb {
                barrier = barrier.fitted_within(0.5 * pair.distance(rest));
            }
            (pair, barrier.reach())
        };
        let mut within = 0;
        for _ in 0..6 {
            let x: Vec<Vec3> = boxes
                .iter()
                .map(|b| b.min + (b.max - b.min) * Vec3::new(uniform(), uniform(), uniform()))
                .collect();
            for &(kind, vertices) in &all {
                let (pair, r) = reach(kind, vertices);
                if pair.distance(&x) < r {
                    within += 1;
                    assert!(
                        listed.contains(&(kind as u8, vertices)),
                        "{kind:?} {vertices:?} missed"
                    );
                }
            }
        }
        assert!(within > 100, "the test sees pairs within reach: {within}");
        // exactly the pairs whose primitive boxes come within their (rest-fitted) reach: the
        // trees' pruning (subtrees and single primitives by rest distance, the leaf-order
        // half of the edge self-join) drops none of them
        let union = |vs: &[u32]| {
            vs.iter()
                .fold(boxes[vs[0] as usize], |b, &v| b.union(boxes[v as usize]))
        };
        let expected: std::collections::HashSet<(u8, [u32; 4])> = all
            .iter()
            .filter(|&&(kind, vertices)| {
                let (a, b) = vertices.split_at(kind.first_len());
                let apart = union(a).distance(&union(b));
                let (_, r) = reach(kind, vertices);
                apart <= r
            })
            .map(|&(kind, vertices)| (kind as u8, vertices))
            .collect();
        assert_eq!(listed, expected);
        // and the pruning keeps fewer than the box overlaps
        assert!(
            pairs.len() < brute(&topo, &boxes),
            "{} of {}",
            pairs.len(),
            brute(&topo, &boxes)
        );
    }

    #[test]
    fn moving_outside_a_box_is_noticed() {
        let model = two_sheets(0.02);
        let topo = ContactTopology::new(&model, 4.0, 0.1);
        let boxes: Vec<Aabb> = model
            .rest_positions
            .iter()
            .map(|&p| Aabb::of_points(&[p]).inflated(1e-3))
            .collect();
        let mut x = model.rest_positions.clone();
        assert!(topo.boxes_hold(&boxes, &x, &[Vec3::ZERO; 2]));
        x[7].y += 0.9e-3;
        assert!(topo.boxes_hold(&boxes, &x, &[Vec3::ZERO; 2]));
        x[7].y += 0.2e-3;
        assert!(!topo.boxes_hold(&boxes, &x, &[Vec3::ZERO; 2]));
    }

    #[test]
    fn the_nearest_face_bound_is_not_below_the_nearest_corner() {
        let mut rng = crate::contact::distance::test_support::Rng(11);
        for _ in 0..2000 {
            let corners = [rng.vec(), rng.vec(), rng.vec()];
            let p = 2.0 * rng.vec();
            let bound = nearest_face_bound(p, &Aabb::of_points(&corners));
            let nearest = corners
                .iter()
                .map(|&c| (p - c).length())
                .fold(Real::INFINITY, Real::min);
            assert!(bound >= nearest * (1.0 - 1e-12), "{bound} < {nearest}");
            // and never looser than the farthest point of the box
            let farthest = Aabb { min: p, max: p }.farthest(&Aabb::of_points(&corners));
            assert!(bound <= farthest * (1.0 + 1e-12));
        }
    }

    #[test]
    fn an_incremental_query_gives_the_full_query_of_the_new_boxes() {
        incremental_matches_full(&two_sheets(0.004), 0.01, 30);
    }

    #[test]
    fn an_incremental_query_on_a_mesh_finer_than_the_reach_gives_the_full_query() {
        // the rest-neighbour pruning of both trees acts
        incremental_matches_full(&fine_sheets(), 0.003, 60);
    }

    /// Renews the boxes of some vertices (moved by up to `moved`, and vertex `one`) and checks
    /// that the kept pairs with the incremental query's are the full query's.
    fn incremental_matches_full(model: &Model, moved: Real, one: usize) {
        let mut topo = ContactTopology::new(model, 4.0, 0.1);
        let rest = &model.rest_positions;
        let mut boxes: Vec<Aabb> = rest
            .iter()
            .map(|&p| Aabb::of_points(&[p]).inflated(1e-3))
            .collect();
        let before = topo.candidates(&boxes, rest);
        // some vertices of both sheets get new boxes (moved, larger)
        let renewed: Vec<bool> = (0..rest.len()).map(|v| v % 7 == 3 || v == one).collect();
        for (v, b) in boxes.iter_mut().enumerate() {
            if renewed[v] {
                let d = Vec3::new(1.0, -0.2 * (v % 3) as Real, 0.4) * moved;
                *b = Aabb::of_points(&[rest[v], rest[v] + d]).inflated(2e-3);
            }
        }
        let key = |p: &ContactPair| (p.kind as u8, p.vertices);
        let mut incremental: Vec<_> = before
            .iter()
            .filter(|p| !p.vertices.iter().any(|&v| renewed[v as usize]))
            .map(key)
            .collect();
        let touching =
            topo.candidates_touching(&boxes, rest, &renewed, 0.0, |_| (0.0, Real::NEG_INFINITY));
        assert!(touching
            .iter()
            .all(|(p, _)| p.vertices.iter().any(|&v| renewed[v as usize])));
        incremental.extend(touching.iter().map(|(p, _)| key(p)));
        let n = incremental.len();
        incremental.sort_unstable();
        incremental.dedup();
        assert_eq!(incremental.len(), n, "a pair is found twice");
        let mut full: Vec<_> = topo.candidates(&boxes, rest).iter().map(key).collect();
        full.sort_unstable();
        assert_eq!(incremental, full);
        assert!(!touching.is_empty());
    }
}
