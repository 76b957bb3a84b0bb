//! Geometry of self-contact (tracker issue #3): exact distances between mesh primitives,
//! continuous collision detection, and an exact intersection certificate for whole meshes.
//!
//! - [`distance`] — squared distance, closest points, barycentric weights, region and gradient
//!   for point–point, point–edge, point–triangle and edge–edge, one file per pair.
//! - [`ccd`] — Additive CCD (Li, Kaufman, Jiang 2021) for vertex–triangle and edge–edge over
//!   linear trajectories, and the reader/runner of the CCD benchmark of Wang et al. 2021.
//! - [`certify`] — exact triangle–triangle intersection (robust `orient3d`), the intersecting
//!   non-adjacent triangle pairs of a mesh and its minimum non-adjacent primitive distance.
//! - [`grid`] — the uniform-grid box-overlap broad phase that `certify` uses.
//!
//! Everything here is a plain function over slices or small arrays: no allocation in the
//! per-pair functions, no IO, no printing.

pub mod barrier;
pub mod bvh;
pub mod ccd;
pub mod certify;
pub mod clamp;
pub mod distance;
pub mod grid;
pub mod local_step;
pub mod pairs;
pub mod params;

pub use params::{ContactParams, InitialIntersections};
