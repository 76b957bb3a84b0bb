//! A bounding volume hierarchy over a fixed set of primitives, built once and refitted.
//!
//! The tree's structure comes from the primitives' positions at build time (median splits
//! along the longest axis of the centroids); afterwards only the boxes change: [`Bvh::refit`]
//! recomputes every node's box bottom-up from new primitive boxes in O(n). For a membrane
//! whose topology never changes this keeps the tree spatially coherent (it follows the
//! material), so the solver never rebuilds it. Nodes are stored parents before children, so a
//! reverse sweep is a valid bottom-up order; queries walk the tree with a small stack and
//! report primitives in a fixed order (deterministic whatever the thread count).

use crate::contact::grid::Aabb;
use crate::math::{Real, Vec3};

/// Primitives per leaf (8 against 4: 7.6M against 11.8M nodes visited in a full query of the
/// paper-size skirt, the same primitives tested; docs/scenes.md).
const LEAF_SIZE: usize = 8;

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first index into `order`; inner: index of the left child (right = `child + 1`
    /// is not guaranteed, see `right`).
    first: u32,
    /// Leaf: primitive count; inner: 0.
    count: u32,
    /// Inner: index of the right child.
    right: u32,
    /// One past the last leaf position (into `order`) of the subtree: a subtree holds the
    /// positions `..end` of a contiguous range.
    end: u32,
}

/// The hierarchy (module docs).
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Primitive ids in leaf order.
    order: Vec<u32>,
    /// Each primitive's position in `order`.
    position: Vec<u32>,
    /// Per node: the box of its primitives at rest and their group (a membrane), or
    /// [`MIXED`] (see [`Bvh::set_rest`]; empty until set).
    rest: Vec<(Aabb, u32)>,
    /// The same per primitive, in leaf order (`order`), for the test inside a leaf.
    leaf_rest: Vec<(Aabb, u32)>,
}

/// The group of a node whose primitives belong to more than one group.
pub const MIXED: u32 = u32::MAX;

const EMPTY: Aabb = Aabb {
    min: Vec3::splat(Real::INFINITY),
    max: Vec3::splat(Real::NEG_INFINITY),
};

impl Bvh {
    /// A tree over primitives whose representative points are `centroids` (boxes are set by
    /// the first [`Bvh::refit`]).
    pub fn build(centroids: &[Vec3]) -> Self {
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * centroids.len() / LEAF_SIZE + 1),
            order: (0..centroids.len() as u32).collect(),
            position: Vec::new(),
            rest: Vec::new(),
            leaf_rest: Vec::new(),
        };
        if !centroids.is_empty() {
            bvh.split(centroids, 0, centroids.len());
        }
        bvh.position = vec![0; centroids.len()];
        for (k, &p) in bvh.order.iter().enumerate() {
            bvh.position[p as usize] = k as u32;
        }
        bvh
    }

    /// Appends the node for `order[start..end]` and its subtree; returns its index.
    fn split(&mut self, centroids: &[Vec3], start: usize, end: usize) -> u32 {
        let index = self.nodes.len() as u32;
        self.nodes.push(Node {
            bounds: EMPTY,
            first: start as u32,
            count: (end - start) as u32,
            right: 0,
            end: end as u32,
        });
        if end - start <= LEAF_SIZE {
            return index;
        }
        let range = &mut self.order[start..end];
        let (lo, hi) = range.iter().fold(
            (Vec3::splat(Real::INFINITY), Vec3::splat(Real::NEG_INFINITY)),
            |(lo, hi), &p| (lo.min(centroids[p as usize]), hi.max(centroids[p as usize])),
        );
        let extent = hi - lo;
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        let mid = (end - start) / 2;
        range.select_nth_unstable_by(mid, |&a, &b| {
            centroids[a as usize][axis]
                .total_cmp(&centroids[b as usize][axis])
                .then(a.cmp(&b))
        });
        let left = self.split(centroids, start, start + mid);
        let right = self.split(centroids, start + mid, end);
        let node = &mut self.nodes[index as usize];
        node.first = left;
        node.count = 0;
        node.right = right;
        index
    }

    /// Recomputes every node's box from the primitives' boxes `boxes` (indexed by primitive).
    pub fn refit(&mut self, boxes: &[Aabb]) {
        for k in (0..self.nodes.len()).rev() {
            let node = self.nodes[k];
            let bounds = if node.count > 0 {
                let leaf = &self.order[node.first as usize..(node.first + node.count) as usize];
                leaf.iter().fold(EMPTY, |b, &p| b.union(boxes[p as usize]))
            } else {
                self.nodes[node.first as usize]
                    .bounds
                    .union(self.nodes[node.right as usize].bounds)
            };
            self.nodes[k].bounds = bounds;
        }
    }

    /// Stores per node the box of its primitives' rest boxes and their common group (or
    /// [`MIXED`]), and per primitive its own, for [`Bvh::query_pruned`]. The tree's shape
    /// does not change.
    pub fn set_rest(&mut self, rest: &[Aabb], group: &[u32]) {
        self.leaf_rest = self
            .order
            .iter()
            .map(|&p| (rest[p as usize], group[p as usize]))
            .collect();
        self.rest = vec![(EMPTY, MIXED); self.nodes.len()];
        for k in (0..self.nodes.len()).rev() {
            let node = self.nodes[k];
            self.rest[k] = if node.count > 0 {
                let leaf = &self.order[node.first as usize..(node.first + node.count) as usize];
                let g = group[leaf[0] as usize];
                let same = leaf.iter().all(|&p| group[p as usize] == g);
                let b = leaf.iter().fold(EMPTY, |b, &p| b.union(rest[p as usize]));
                (b, if same { g } else { MIXED })
            } else {
                let (l, r) = (
                    self.rest[node.first as usize],
                    self.rest[node.right as usize],
                );
                (l.0.union(r.0), if l.1 == r.1 { l.1 } else { MIXED })
            };
        }
    }

    /// [`Bvh::query`], skipping every subtree, and every primitive of a leaf, for which
    /// `prune(current bounds, rest bounds, group, single)` holds, `single` where the boxes are
    /// one primitive's (requires [`Bvh::set_rest`]; without it nothing is pruned). A leaf's
    /// primitives are tested one by one: on a mesh finer than the query's reach most of the
    /// rest neighbours that a leaf's union keeps are pruned there (docs/scenes.md, "The
    /// broad phase of a fine mesh").
    pub fn query_pruned(
        &self,
        query: &Aabb,
        boxes: &[Aabb],
        prune: impl Fn(&Aabb, &Aabb, u32, bool) -> bool,
        visit: impl FnMut(u32),
    ) {
        self.query_pruned_after(None, query, boxes, prune, visit);
    }

    /// [`Bvh::query_pruned`] over the primitives that come after primitive `after` in the
    /// tree's leaf order (all with `None`): a self-join of the tree's primitives that queries
    /// each one with this finds every pair once, from one side, and skips the subtrees that
    /// lie wholly before it (about half the tree).
    pub fn query_pruned_after(
        &self,
        after: Option<u32>,
        query: &Aabb,
        boxes: &[Aabb],
        prune: impl Fn(&Aabb, &Aabb, u32, bool) -> bool,
        mut visit: impl FnMut(u32),
    ) {
        let from = after.map_or(0, |p| self.position[p as usize] + 1);
        if self.nodes.is_empty() {
            return;
        }
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(k) = stack.pop() {
            let node = &self.nodes[k as usize];
            if node.end <= from || !node.bounds.overlaps(query) {
                continue;
            }
            if let Some((rest, group)) = self.rest.get(k as usize) {
                if prune(&node.bounds, rest, *group, false) {
                    continue;
                }
            }
            if node.count > 0 {
                let first = node.first.max(from) as usize;
                let range = first..(node.first + node.count) as usize;
                for (k, &p) in range.clone().zip(&self.order[range]) {
                    let b = &boxes[p as usize];
                    if !b.overlaps(query) {
                        continue;
                    }
                    if let Some((rest, group)) = self.leaf_rest.get(k) {
                        if prune(b, rest, *group, true) {
                            continue;
                        }
                    }
                    visit(p);
                }
            } else {
                stack.push(node.right);
                stack.push(node.first);
            }
        }
    }

    /// Calls `visit(p)` for every primitive whose (refitted) box overlaps `query`.
    pub fn query(&self, query: &Aabb, boxes: &[Aabb], visit: impl FnMut(u32)) {
        self.query_pruned(query, boxes, |_, _, _, _| false, visit);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::test_support::Rng;

    #[test]
    fn queries_after_refit_match_brute_force() {
        let mut rng = Rng(3);
        let centroids: Vec<Vec3> = (0..500).map(|_| 3.0 * rng.vec()).collect();
        let mut bvh = Bvh::build(&centroids);
        // move everything (the tree keeps its structure) and refit
        let boxes: Vec<Aabb> = centroids
            .iter()
            .map(|&c| {
                let c = Vec3::new(c.z, -c.x, 0.5 * c.y) + 0.3 * rng.vec();
                Aabb::of_points(&[c, c + 0.2 * rng.vec()])
            })
            .collect();
        bvh.refit(&boxes);
        for _ in 0..100 {
            let c = 3.0 * rng.vec();
            let q = Aabb::of_points(&[c, c + 0.5 * rng.vec()]);
            let mut found = Vec::new();
            bvh.query(&q, &boxes, |p| found.push(p));
            found.sort_unstable();
            let expected: Vec<u32> = (0..boxes.len() as u32)
                .filter(|&p| boxes[p as usize].overlaps(&q))
                .collect();
            assert_eq!(found, expected);
        }
    }

    #[test]
    fn pruned_queries_skip_exactly_the_pruned_groups() {
        let mut rng = Rng(5);
        let centroids: Vec<Vec3> = (0..300).map(|_| 2.0 * rng.vec()).collect();
        let mut bvh = Bvh::build(&centroids);
        let boxes: Vec<Aabb> = centroids
            .iter()
            .map(|&c| Aabb::of_points(&[c, c + 0.1 * rng.vec()]))
            .collect();
        bvh.refit(&boxes);
        // two groups split by a plane: most nodes are single-group
        let group: Vec<u32> = centroids.iter().map(|c| (c.x > 0.0) as u32).collect();
        bvh.set_rest(&boxes, &group);
        let q = Aabb::of_points(&[Vec3::splat(-1.0), Vec3::splat(1.0)]);
        let mut all = Vec::new();
        bvh.query(&q, &boxes, |p| all.push(p));
        let mut unpruned = Vec::new();
        bvh.query_pruned(&q, &boxes, |_, _, _, _| false, |p| unpruned.push(p));
        assert_eq!(all, unpruned);
        // pruning group 1 keeps every group-0 primitive and no group-1 one (a mixed leaf's
        // are tested one by one)
        let mut pruned = Vec::new();
        bvh.query_pruned(&q, &boxes, |_, _, g, _| g == 1, |p| pruned.push(p));
        let zeros = |v: &[u32]| v.iter().filter(|&&p| group[p as usize] == 0).count();
        assert_eq!(zeros(&pruned), zeros(&all));
        assert!(
            all.len() > zeros(&all),
            "the query holds group-1 primitives"
        );
        assert_eq!(pruned.len(), zeros(&pruned));
    }
}
