//! A signed distance field sampled on a regular grid, built from a closed triangle mesh: the
//! shape of mesh obstacles (tracker issue #3, "obstacles as meshes").
//!
//! **Build** (every stage a per-node or per-line kernel over flat arrays, run with rayon; the
//! result does not depend on the thread count):
//!
//! 1. *Grid.* The mesh's box plus a padding of [`PAD_CELLS`] cells and the requested clearance,
//!    `resolution` cells along its longest axis (cubic cells of side `h`).
//! 2. *Narrow band, exact.* Every triangle lists the nodes inside its box grown by
//!    [`BAND_CELLS`]` · h`; each node takes the minimum of
//!    [`point_triangle_distance`] over its list. A node whose distance is below `BAND_CELLS · h`
//!    is exact there (its nearest triangle's grown box contains it).
//! 3. *Propagation.* The remaining nodes take, wave after wave from the band outwards, the
//!    nearest (evaluated exactly at the node) of their own candidate and the triangles nearest
//!    to their 6 face neighbours: the closest-triangle propagation of Bridson's `makelevelset3`,
//!    done as event-driven waves instead of sweeps so that each wave is one parallel kernel. A
//!    node is re-evaluated whenever a neighbour takes a new triangle (label-correcting: the
//!    first front to reach a node need not carry its nearest triangle), until nothing improves.
//!    Every value is the exact distance to *some* triangle, so an upper bound; far from the
//!    surface the propagation can miss the nearest triangle, near it (where contact happens)
//!    the values are exact or very close. Measured on `assets/meshes/spot.obj`: the
//!    interpolated field is within 0.15 cell of the exact distance within 3 cells of the
//!    surface (`tests/mesh_obstacle.rs`).
//! 4. *Sign.* Along every grid line of each axis the crossings of the line with the triangles
//!    are found with exact 2-D orientation predicates (`robust::orient2d`) and the top-left tie
//!    rule of rasterisers, so a line through an edge or a vertex of a closed mesh crosses it
//!    exactly once; the signed crossing count (±1 by the triangle's facing) below a node is its
//!    winding number along that axis. A node is inside when at least two of the three axes give
//!    a non-zero winding number (ray casting with three rays and a majority vote).
//!
//! **Query** ([`SignedDistanceGrid::signed_distance`]): trilinear interpolation of the node
//! values and the analytic gradient of the interpolant, normalised; where that gradient vanishes
//! (medial points) the direction to the exact closest point of the nearest node's triangle is
//! used instead. Outside the grid the value is `√(‖p − q‖² + φ(q)²)` with `q` the nearest point
//! of the grid box: a **lower bound** of the distance (the surface lies inside the convex box,
//! so `‖p − c‖² ≥ ‖p − q‖² + ‖q − c‖²` for every surface point `c`), which is what conservative
//! advancement needs.
//!
//! **Lipschitz bound.** Node values are (close to) exact distances, so neighbouring nodes differ
//! by at most `h`; each component of the interpolant's gradient is a convex combination of such
//! differences over `h`, hence `‖∇φ‖ ≤ √3` ([`SignedDistanceGrid::LIPSCHITZ`]). Swept contact
//! divides its steps by this bound.

use crate::contact::distance::point_triangle_distance;
use crate::math::{Real, Vec3};
use crate::mesh::{MeshError, TriMesh};
use rayon::prelude::*;
use robust::{orient2d, Coord};

/// Default resolution of mesh obstacles: cells along the longest axis of the mesh's box.
pub const DEFAULT_RESOLUTION: usize = 64;
/// The resolution for paper-quality runs.
pub const PAPER_RESOLUTION: usize = 128;
/// Smallest accepted resolution.
pub const MIN_RESOLUTION: usize = 4;
/// Largest accepted resolution.
pub const MAX_RESOLUTION: usize = 1024;
/// Cells of padding around the mesh's box, on top of the clearance.
pub const PAD_CELLS: usize = 4;
/// Half-width of the exact narrow band around each triangle, in cells.
pub const BAND_CELLS: Real = 1.5;
/// Refuse grids with more nodes than this (about 1.5 GB of node data).
const MAX_NODES: usize = 1 << 27;
const NONE: u32 = u32::MAX;

/// Why a signed distance grid could not be built; every message names the mesh's source.
#[derive(Debug, thiserror::Error)]
pub enum SdfError {
    /// The mesh fails the checks of [`TriMesh::validate`].
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// An edge belongs to one triangle only: the surface has a hole.
    #[error(
        "{file}: the mesh is not closed: edge {a}–{b} belongs to triangle {triangle} only \
         (a mesh obstacle needs a closed, watertight surface)"
    )]
    Open {
        /// The mesh's source (path or name).
        file: String,
        /// First vertex of the edge.
        a: u32,
        /// Second vertex of the edge.
        b: u32,
        /// The triangle that uses it.
        triangle: usize,
    },
    /// The resolution is out of range.
    #[error("{file}: resolution must be in {MIN_RESOLUTION}..={MAX_RESOLUTION}, got {resolution}")]
    Resolution {
        /// The mesh's source.
        file: String,
        /// The requested resolution.
        resolution: usize,
    },
    /// The grid would be too large, or the mesh has no extent, or the padding is bad.
    #[error("{file}: {message}")]
    Size {
        /// The mesh's source.
        file: String,
        /// What is wrong.
        message: String,
    },
}

/// The grid [`SignedDistanceGrid::build`] lays over a mesh whose box has `extent` (longest
/// side > 0): the cell size, the padding in cells, and the nodes along x, y, z (saturating, so
/// no input overflows).
pub fn grid_layout(extent: Vec3, resolution: usize, padding: Real) -> (Real, usize, [usize; 3]) {
    let cell = extent.max_element() / resolution.max(1) as Real;
    let pad = PAD_CELLS.saturating_add((padding / cell).ceil() as usize);
    let dims = [0, 1, 2].map(|a| {
        ((extent[a] / cell).ceil() as usize)
            .saturating_add(pad.saturating_mul(2))
            .saturating_add(1)
    });
    (cell, pad, dims)
}

/// Bytes a grid of `nodes` nodes over a mesh of `triangles` triangles takes while it is built
/// (the node values and nearest triangles it keeps, the distance, nearest, stamp and offset
/// arrays of the build, the sign pass's crossings), an upper estimate for
/// [`crate::scene::resources`].
pub fn build_bytes(nodes: u128, triangles: u128) -> u128 {
    const PER_NODE: u128 = 8 + 4 + 8 + 4 + 4 + 8 + 1 + 8;
    const PER_TRIANGLE: u128 = 512;
    nodes
        .saturating_mul(PER_NODE)
        .saturating_add(triangles.saturating_mul(PER_TRIANGLE))
}

/// The signed distance (negative inside) of a closed triangle mesh, sampled at the nodes of a
/// regular grid. See the module documentation for how it is built and queried.
#[derive(Clone, PartialEq)]
pub struct SignedDistanceGrid {
    origin: Vec3,
    cell: Real,
    dims: [usize; 3],
    /// Signed distance at each node, index `i + nx (j + ny k)`.
    values: Vec<Real>,
    /// The triangle nearest to each node (as found by the build).
    nearest: Vec<u32>,
    mesh: TriMesh,
}

impl std::fmt::Debug for SignedDistanceGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SignedDistanceGrid")
            .field("origin", &self.origin)
            .field("cell", &self.cell)
            .field("dims", &self.dims)
            .field("triangles", &self.mesh.triangle_count())
            .finish()
    }
}

impl SignedDistanceGrid {
    /// `‖∇φ‖ ≤ LIPSCHITZ` for the interpolated field (see the module documentation).
    pub const LIPSCHITZ: Real = 1.732_050_807_568_877_3;

    /// Builds the grid of `mesh` with `resolution` cells along the longest axis of its box and
    /// at least `padding` [m] (plus [`PAD_CELLS`] cells) between the mesh's box and the grid's
    /// border. `source` names the mesh in errors. The mesh must pass [`TriMesh::validate`]
    /// and be closed (every edge shared by exactly two triangles).
    pub fn build(
        mesh: &TriMesh,
        resolution: usize,
        padding: Real,
        source: &str,
    ) -> Result<Self, SdfError> {
        mesh.validate(source)?;
        check_closed(mesh, source)?;
        if !(MIN_RESOLUTION..=MAX_RESOLUTION).contains(&resolution) {
            return Err(SdfError::Resolution {
                file: source.into(),
                resolution,
            });
        }
        let size_error = |message: String| SdfError::Size {
            file: source.into(),
            message,
        };
        if !(padding.is_finite() && padding >= 0.0) {
            return Err(size_error(format!("padding must be ≥ 0, got {padding}")));
        }
        let (lo, hi) = mesh.bounding_box();
        let extent = hi - lo;
        let longest = extent.max_element();
        if !(longest.is_finite() && longest > 0.0) {
            return Err(size_error("the mesh has no extent".into()));
        }
        let (cell, pad, dims) = grid_layout(extent, resolution, padding);
        let origin = lo - Vec3::splat(pad as Real * cell);
        let nodes = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
        if nodes > MAX_NODES {
            return Err(size_error(format!(
                "a grid of {}×{}×{} nodes is too large (the padding {padding} m is {pad} cells)",
                dims[0], dims[1], dims[2]
            )));
        }
        let mut grid = SignedDistanceGrid {
            origin,
            cell,
            dims,
            values: Vec::new(),
            nearest: Vec::new(),
            mesh: mesh.clone(),
        };
        let (mut distance, nearest) = grid.unsigned_distances();
        let inside = grid.inside_nodes();
        distance
            .par_iter_mut()
            .zip(inside.par_iter())
            .for_each(|(d, &inside)| {
                if inside {
                    *d = -*d;
                }
            });
        grid.values = distance;
        grid.nearest = nearest;
        Ok(grid)
    }

    /// Nodes per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Edge length of the cubic cells [m].
    pub fn cell_size(&self) -> Real {
        self.cell
    }

    /// Lower and upper corner of the grid.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let n = Vec3::new(
            (self.dims[0] - 1) as Real,
            (self.dims[1] - 1) as Real,
            (self.dims[2] - 1) as Real,
        );
        (self.origin, self.origin + n * self.cell)
    }

    /// The surface the grid was built from.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// Position of node `(i, j, k)`.
    pub fn node_position(&self, i: usize, j: usize, k: usize) -> Vec3 {
        self.origin + Vec3::new(i as Real, j as Real, k as Real) * self.cell
    }

    /// Signed distance stored at node `(i, j, k)`.
    pub fn node_value(&self, i: usize, j: usize, k: usize) -> Real {
        self.values[self.index(i, j, k)]
    }

    /// Bytes held by the node arrays and the mesh.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of_val(self.values.as_slice())
            + std::mem::size_of_val(self.nearest.as_slice())
            + std::mem::size_of_val(self.mesh.positions.as_slice())
            + std::mem::size_of_val(self.mesh.triangles.as_slice())
    }

    #[inline]
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    fn triangle(&self, t: u32) -> [Vec3; 3] {
        self.mesh.triangle_positions(t as usize)
    }

    /// Interpolated signed distance (negative inside) and outward unit normal at `p`.
    pub fn signed_distance(&self, p: Vec3) -> (Real, Vec3) {
        let (lo, hi) = self.bounds();
        let q = p.clamp(lo, hi);
        if q == p {
            return self.interpolate(p);
        }
        // outside the grid: the lower bound √(‖p − q‖² + φ(q)²) (module documentation)
        let (dq, nq) = self.interpolate(q);
        let dq = dq.max(0.0);
        let e = p - q;
        let d = (e.length_squared() + dq * dq).sqrt();
        let n = (e + nq * dq).try_normalize().unwrap_or(nq);
        (d, n)
    }

    /// Trilinear interpolation inside the grid, with the gradient fallback.
    fn interpolate(&self, p: Vec3) -> (Real, Vec3) {
        let local = (p - self.origin) / self.cell;
        let mut cell = [0usize; 3];
        let mut f = [0.0; 3];
        for a in 0..3 {
            let top = self.dims[a] - 2;
            let c = (local[a].floor().max(0.0) as usize).min(top);
            cell[a] = c;
            f[a] = (local[a] - c as Real).clamp(0.0, 1.0);
        }
        let [i, j, k] = cell;
        let v = |di: usize, dj: usize, dk: usize| self.values[self.index(i + di, j + dj, k + dk)];
        let (c000, c100, c010, c110) = (v(0, 0, 0), v(1, 0, 0), v(0, 1, 0), v(1, 1, 0));
        let (c001, c101, c011, c111) = (v(0, 0, 1), v(1, 0, 1), v(0, 1, 1), v(1, 1, 1));
        let [x, y, z] = f;
        let lerp = |a: Real, b: Real, t: Real| a + (b - a) * t;
        let c00 = lerp(c000, c100, x);
        let c10 = lerp(c010, c110, x);
        let c01 = lerp(c001, c101, x);
        let c11 = lerp(c011, c111, x);
        let c0 = lerp(c00, c10, y);
        let c1 = lerp(c01, c11, y);
        let d = lerp(c0, c1, z);
        let gx = lerp(
            lerp(c100 - c000, c110 - c010, y),
            lerp(c101 - c001, c111 - c011, y),
            z,
        );
        let gy = lerp(
            lerp(c010 - c000, c110 - c100, x),
            lerp(c011 - c001, c111 - c101, x),
            z,
        );
        let gz = c1 - c0;
        let g = Vec3::new(gx, gy, gz) / self.cell;
        if let Some(n) = g.try_normalize().filter(|_| g.length() > 1e-6) {
            return (d, n);
        }
        // a medial point of the field: the exact closest-point direction instead
        let node = [0, 1, 2].map(|a| cell[a] + (f[a] > 0.5) as usize);
        let t = self.nearest[self.index(node[0], node[1], node[2])];
        (d, self.closest_direction(p, t, d))
    }

    /// Outward direction at `p` from the closest point of triangle `t` (`d`: signed distance).
    fn closest_direction(&self, p: Vec3, t: u32, d: Real) -> Vec3 {
        if t == NONE {
            return Vec3::Y;
        }
        let [a, b, c] = self.triangle(t);
        let r = point_triangle_distance(p, a, b, c);
        let away = if d < 0.0 { -r.offset } else { r.offset };
        away.try_normalize()
            .or_else(|| (b - a).cross(c - a).try_normalize())
            .unwrap_or(Vec3::Y)
    }

    /// Stages 2–3 of the build: unsigned distances and nearest triangles at every node.
    fn unsigned_distances(&self) -> (Vec<Real>, Vec<u32>) {
        let [nx, ny, nz] = self.dims;
        let nodes = nx * ny * nz;
        let band = BAND_CELLS * self.cell;
        let node_range = |lo: Real, hi: Real, a: usize| {
            let o = self.origin[a];
            let first = ((lo - o) / self.cell).ceil().max(0.0) as usize;
            let last = (((hi - o) / self.cell).floor().max(0.0) as usize).min(self.dims[a] - 1);
            first..=last
        };
        // (node, triangle) for every node in every triangle's grown box, sorted: the band lists
        let mut pairs: Vec<(u32, u32)> = (0..self.mesh.triangle_count())
            .into_par_iter()
            .flat_map_iter(|t| {
                let [a, b, c] = self.mesh.triangle_positions(t);
                let lo = a.min(b).min(c) - Vec3::splat(band);
                let hi = a.max(b).max(c) + Vec3::splat(band);
                let (ri, rj, rk) = (node_range(lo.x, hi.x, 0), node_range(lo.y, hi.y, 1), {
                    node_range(lo.z, hi.z, 2)
                });
                let mut out = Vec::new();
                for k in rk {
                    for j in rj.clone() {
                        for i in ri.clone() {
                            out.push((self.index(i, j, k) as u32, t as u32));
                        }
                    }
                }
                out
            })
            .collect();
        pairs.par_sort_unstable();
        let mut offsets = vec![0u32; nodes + 1];
        for &(n, _) in &pairs {
            offsets[n as usize + 1] += 1;
        }
        for n in 0..nodes {
            offsets[n + 1] += offsets[n];
        }
        let mut sq = vec![Real::INFINITY; nodes];
        let mut nearest = vec![NONE; nodes];
        sq.par_iter_mut()
            .zip(nearest.par_iter_mut())
            .enumerate()
            .for_each(|(n, (s, near))| {
                let p = self.position_of(n);
                for &(_, t) in &pairs[offsets[n] as usize..offsets[n + 1] as usize] {
                    let [a, b, c] = self.triangle(t);
                    let d = point_triangle_distance(p, a, b, c).sq_distance;
                    if d < *s {
                        *s = d;
                        *near = t;
                    }
                }
            });
        drop(pairs);
        // only values below the band's half-width are exact (the nearest triangle's grown box
        // holds the node); the others keep their triangle as a candidate and are recomputed
        let mut known: Vec<bool> = sq.par_iter().map(|&s| s < band * band).collect();
        // Waves from the band outwards, label-correcting: a node is re-evaluated whenever a
        // neighbour took a new triangle, until nothing improves (a front that reached a node
        // first along a diagonal need not carry its nearest triangle).
        let exact = known.clone();
        let mut front: Vec<u32> = (0..nodes as u32)
            .into_par_iter()
            .filter(|&n| !known[n as usize] && self.has_known_neighbor(n, &known))
            .collect();
        // the wave in which each node last took a new triangle (band nodes: wave 0); a node of
        // wave w's front only needs the triangles of the neighbours that changed in wave w − 1
        let mut stamp = vec![0u32; nodes];
        let mut wave = 1u32;
        while !front.is_empty() {
            let updates: Vec<(Real, u32)> = front
                .par_iter()
                .map(|&n| self.best_of_neighbors(n, &known, &nearest, &stamp, wave - 1, &sq))
                .collect();
            let mut changed = Vec::new();
            for (&n, &(d, t)) in front.iter().zip(&updates) {
                let n = n as usize;
                if t != NONE && (!known[n] || d < sq[n]) {
                    sq[n] = d;
                    nearest[n] = t;
                    known[n] = true;
                    stamp[n] = wave;
                    changed.push(n as u32);
                }
            }
            let mut next: Vec<u32> = changed
                .par_iter()
                .flat_map_iter(|&n| {
                    let mut out = Vec::new();
                    self.for_neighbors(n, |m| {
                        if !exact[m] {
                            out.push(m as u32);
                        }
                    });
                    out
                })
                .collect();
            next.par_sort_unstable();
            next.dedup();
            front = next;
            wave += 1;
        }
        let distance = sq.par_iter().map(|s| s.sqrt()).collect();
        (distance, nearest)
    }

    fn position_of(&self, n: usize) -> Vec3 {
        let i = n % self.dims[0];
        let j = (n / self.dims[0]) % self.dims[1];
        let k = n / (self.dims[0] * self.dims[1]);
        self.node_position(i, j, k)
    }

    /// Calls `f` with the index of each of the (up to 6) face neighbours of node `n`.
    #[inline]
    fn for_neighbors(&self, n: u32, mut f: impl FnMut(usize)) {
        let n = n as usize;
        let [nx, ny, nz] = self.dims;
        let (i, j, k) = (n % nx, (n / nx) % ny, n / (nx * ny));
        let plane = nx * ny;
        if i > 0 {
            f(n - 1);
        }
        if i + 1 < nx {
            f(n + 1);
        }
        if j > 0 {
            f(n - nx);
        }
        if j + 1 < ny {
            f(n + nx);
        }
        if k > 0 {
            f(n - plane);
        }
        if k + 1 < nz {
            f(n + plane);
        }
    }

    fn has_known_neighbor(&self, n: u32, known: &[bool]) -> bool {
        let mut any = false;
        self.for_neighbors(n, |m| any |= known[m]);
        any
    }

    /// The nearest, at node `n`, of its own candidate and the triangles of its known neighbours
    /// that changed in wave `previous` (squared distance, id).
    fn best_of_neighbors(
        &self,
        n: u32,
        known: &[bool],
        nearest: &[u32],
        stamp: &[u32],
        previous: u32,
        sq: &[Real],
    ) -> (Real, u32) {
        let p = self.position_of(n as usize);
        let own = nearest[n as usize];
        let mut best = (sq[n as usize], own);
        let mut seen = [own; 7];
        let mut count = 1;
        self.for_neighbors(n, |m| {
            let t = nearest[m];
            if !known[m] || stamp[m] != previous || t == NONE || seen[..count].contains(&t) {
                return;
            }
            seen[count] = t;
            count += 1;
            let [a, b, c] = self.triangle(t);
            let d = point_triangle_distance(p, a, b, c).sq_distance;
            if d < best.0 || (d == best.0 && t < best.1) {
                best = (d, t);
            }
        });
        best
    }

    /// Stage 4 of the build: whether each node is inside (majority of three axis rays).
    fn inside_nodes(&self) -> Vec<bool> {
        let windings: Vec<Vec<i32>> = (0..3).map(|axis| self.axis_windings(axis)).collect();
        (0..windings[0].len())
            .into_par_iter()
            .map(|n| windings.iter().filter(|w| w[n] != 0).count() >= 2)
            .collect()
    }

    /// Winding number of every node along rays parallel to `axis` (from −∞ to the node).
    fn axis_windings(&self, axis: usize) -> Vec<i32> {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        let (nb, nc) = (self.dims[b], self.dims[c]);
        let coord = |a: usize, idx: usize| self.origin[a] + idx as Real * self.cell;
        let line_range = |lo: Real, hi: Real, a: usize| {
            let o = self.origin[a];
            let first = ((lo - o) / self.cell).ceil().max(0.0) as usize;
            let last = ((hi - o) / self.cell).floor();
            if last < 0.0 {
                return 0..0;
            }
            first..(last as usize + 1).min(self.dims[a])
        };
        // (line, triangle) pairs: line `ib + nb ic` meets the triangle's projected box
        let mut pairs: Vec<(u32, u32)> = (0..self.mesh.triangle_count())
            .into_par_iter()
            .flat_map_iter(|t| {
                let [p0, p1, p2] = self.mesh.triangle_positions(t);
                let lo = p0.min(p1).min(p2);
                let hi = p0.max(p1).max(p2);
                let mut out = Vec::new();
                for ic in line_range(lo[c], hi[c], c) {
                    for ib in line_range(lo[b], hi[b], b) {
                        out.push(((ib + nb * ic) as u32, t as u32));
                    }
                }
                out
            })
            .collect();
        pairs.par_sort_unstable();
        let lines = nb * nc;
        let mut offsets = vec![0usize; lines + 1];
        for &(l, _) in &pairs {
            offsets[l as usize + 1] += 1;
        }
        for l in 0..lines {
            offsets[l + 1] += offsets[l];
        }
        // per line: crossings sorted along the axis, as (coordinate, ±1)
        let crossings: Vec<Vec<(Real, i32)>> = (0..lines)
            .into_par_iter()
            .map(|l| {
                let q = [coord(b, l % nb), coord(c, l / nb)];
                let mut out: Vec<(Real, i32)> = pairs[offsets[l]..offsets[l + 1]]
                    .iter()
                    .filter_map(|&(_, t)| line_crossing(self.triangle(t), q, axis))
                    .collect();
                out.sort_unstable_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                out
            })
            .collect();
        let na = self.dims[axis];
        (0..self.values_len())
            .into_par_iter()
            .map(|n| {
                let ijk = [
                    n % self.dims[0],
                    (n / self.dims[0]) % self.dims[1],
                    n / (self.dims[0] * self.dims[1]),
                ];
                debug_assert!(ijk[axis] < na);
                let x = coord(axis, ijk[axis]);
                let line = &crossings[ijk[b] + nb * ijk[c]];
                line.iter()
                    .take_while(|(s, _)| *s < x)
                    .map(|(_, w)| w)
                    .sum()
            })
            .collect()
    }

    fn values_len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }
}

/// Where the line `{x : x_b = q₀, x_c = q₁}` (`b, c` the axes after `axis`) crosses triangle
/// `t`, and its facing (+1 when the triangle is counter-clockwise seen from +axis). Exact
/// orientation signs; a point on an edge or vertex counts for exactly one of the triangles
/// sharing it (top-left rule on the counter-clockwise projection).
fn line_crossing(t: [Vec3; 3], q: [Real; 2], axis: usize) -> Option<(Real, i32)> {
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    let p = |v: Vec3| Coord { x: v[b], y: v[c] };
    let qc = Coord { x: q[0], y: q[1] };
    let area = orient2d(p(t[0]), p(t[1]), p(t[2]));
    if area == 0.0 {
        return None; // seen edge-on: its neighbours carry the crossing
    }
    let facing = if area > 0.0 { 1 } else { -1 };
    // counter-clockwise order in the projection
    let v = if area > 0.0 { t } else { [t[0], t[2], t[1]] };
    let mut w = [0.0; 3];
    for k in 0..3 {
        let (from, to) = (v[(k + 1) % 3], v[(k + 2) % 3]);
        // w[k]: opposite vertex k, over the edge from → to
        let e = orient2d(p(from), p(to), qc);
        if e < 0.0 {
            return None;
        }
        if e == 0.0 {
            let (dx, dy) = (to[b] - from[b], to[c] - from[c]);
            // an antisymmetric choice of the edge's two directions
            let included = dy > 0.0 || (dy == 0.0 && dx < 0.0);
            if !included {
                return None;
            }
        }
        w[k] = e;
    }
    let sum = w[0] + w[1] + w[2];
    let s = if sum > 0.0 {
        (w[0] * v[0][axis] + w[1] * v[1][axis] + w[2] * v[2][axis]) / sum
    } else {
        (v[0][axis] + v[1][axis] + v[2][axis]) / 3.0
    };
    Some((s, facing))
}

/// Checks that every edge of `mesh` has exactly two triangles (after [`TriMesh::validate`],
/// which rules out more than two).
fn check_closed(mesh: &TriMesh, source: &str) -> Result<(), SdfError> {
    let mut edges: Vec<(u32, u32, usize)> = Vec::with_capacity(3 * mesh.triangle_count());
    for (t, &[a, b, c]) in mesh.triangles.iter().enumerate() {
        for (x, y) in [(a, b), (b, c), (c, a)] {
            edges.push((x.min(y), x.max(y), t));
        }
    }
    edges.sort_unstable();
    for group in edges.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
        if group.len() == 1 {
            let (a, b, triangle) = group[0];
            return Err(SdfError::Open {
                file: source.into(),
                a,
                b,
                triangle,
            });
        }
    }
    Ok(())
}

/// Generalised winding number of a closed triangle mesh at `p` (Jacobson et al. 2013: the sum
/// of the triangles' signed solid angles over 4π, by the formula of Van Oosterom and Strackee
/// 1983): ≈ ±1 inside, ≈ 0 outside. `O(triangles)` per point; the tests use it as ground truth
/// for the grid's sign.
pub fn winding_number(mesh: &TriMesh, p: Vec3) -> Real {
    let mut total = 0.0;
    for t in 0..mesh.triangle_count() {
        let [a, b, c] = mesh.triangle_positions(t).map(|v| v - p);
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let num = a.dot(b.cross(c));
        let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
        total += 2.0 * num.atan2(den);
    }
    total / (4.0 * std::f64::consts::PI)
}

/// Exact unsigned distance from `p` to the mesh (brute force over all triangles; for tests).
pub fn exact_distance(mesh: &TriMesh, p: Vec3) -> Real {
    (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle_positions(t);
            point_triangle_distance(p, a, b, c).sq_distance
        })
        .fold(Real::INFINITY, Real::min)
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generators;

    fn rng(state: &mut u64) -> Real {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
    }

    #[test]
    fn sphere_grid_matches_the_analytic_distance() {
        let mesh = generators::sphere_shell(0.5, 4);
        let g = SignedDistanceGrid::build(&mesh, 40, 0.05, "sphere").unwrap();
        let h = g.cell_size();
        let mut s = 7u64;
        let mut worst: Real = 0.0;
        for _ in 0..400 {
            // near the surface (|p| in [0.3, 0.62]), inside the grid
            let dir = Vec3::new(rng(&mut s), rng(&mut s), rng(&mut s)).normalize();
            let p = dir * (0.46 + 0.16 * rng(&mut s));
            let (d, n) = g.signed_distance(p);
            // the icosphere's faceting is far below a cell; compare with the mesh itself
            let unsigned = exact_distance(&mesh, p);
            let exact = if winding_number(&mesh, p).abs() < 0.5 {
                unsigned
            } else {
                -unsigned
            };
            worst = worst.max((d - exact).abs());
            assert!((d - exact).abs() < h * 3f64.sqrt(), "{p}: {d} vs {exact}");
            assert!(d.signum() == exact.signum() || exact.abs() < h, "{p}");
            if p.length() > 0.1 {
                assert!(n.dot(p.normalize()) > 0.95, "{p}: n {n}");
            }
        }
        assert!(worst < 0.25 * h, "worst {worst} (cell {h})");
    }

    #[test]
    fn outside_the_grid_the_value_is_a_lower_bound() {
        let mesh = generators::sphere_shell(0.5, 3);
        let g = SignedDistanceGrid::build(&mesh, 16, 0.0, "sphere").unwrap();
        for p in [Vec3::new(3.0, 0.1, 0.0), Vec3::new(-2.0, 2.0, 1.0)] {
            let (d, n) = g.signed_distance(p);
            let exact = exact_distance(&mesh, p);
            assert!(d <= exact + 1e-9 && d > 0.7 * exact, "{p}: {d} vs {exact}");
            assert!(n.dot(p.normalize()) > 0.9);
        }
    }

    #[test]
    fn open_meshes_and_bad_resolutions_are_refused_with_the_source() {
        let grid = generators::rectangle_grid(1.0, 1.0, 4, 4);
        let e = SignedDistanceGrid::build(&grid, 32, 0.0, "sheet.obj").unwrap_err();
        assert!(e.to_string().contains("sheet.obj") && e.to_string().contains("not closed"));
        let sphere = generators::sphere_shell(1.0, 1);
        let e = SignedDistanceGrid::build(&sphere, 2, 0.0, "s.obj").unwrap_err();
        assert!(e.to_string().contains("resolution"), "{e}");
    }

    #[test]
    fn build_is_deterministic_across_thread_counts() {
        let mesh = generators::sphere_shell(0.5, 2);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| SignedDistanceGrid::build(&mesh, 24, 0.01, "s").unwrap());
        let many = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap()
            .install(|| SignedDistanceGrid::build(&mesh, 24, 0.01, "s").unwrap());
        assert!(one == many);
    }

    #[test]
    fn crossings_through_shared_edges_count_once() {
        // a unit octahedron: lines through its vertices and edges along every axis
        let mesh = TriMesh {
            positions: vec![Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z],
            triangles: vec![
                [0, 2, 4],
                [2, 1, 4],
                [1, 3, 4],
                [3, 0, 4],
                [2, 0, 5],
                [1, 2, 5],
                [3, 1, 5],
                [0, 3, 5],
            ],
        };
        mesh.validate("octahedron").unwrap();
        for axis in 0..3 {
            for q in [
                [0.0, 0.0],
                [0.5, 0.0],
                [0.0, 0.5],
                [0.25, 0.75],
                [-0.25, 0.5],
            ] {
                let hits: Vec<_> = (0..8)
                    .filter_map(|t| line_crossing(mesh.triangle_positions(t), q, axis))
                    .collect();
                assert_eq!(hits.len(), 2, "axis {axis} line {q:?}: {hits:?}");
                assert_eq!(hits[0].1 + hits[1].1, 0);
            }
        }
    }
}
