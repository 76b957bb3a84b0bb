//! Resource limits: the memory a scene will need, estimated from its description before
//! anything is allocated, against the memory the machine has.
//!
//! [`LoadedScene::build`](super::LoadedScene::build) calls [`check`] first, so a scene whose
//! meshes or grids cannot fit is refused with an error naming the scene key (e.g.
//! `membrane[0].mesh.resolution`), the estimate and the memory available, instead of dying
//! in a failed allocation. All counts are computed in saturating `u128` arithmetic: no
//! resolution, however large, overflows or panics.
//!
//! **The estimate.** Per membrane entry, the generator's vertex and triangle counts (from its
//! `resolution` or `subdivisions`) times its layers, times what the run keeps per vertex and per
//! triangle: the [`Model`](crate::model::Model) (per-vertex arrays, the CSR 1-ring bonds with
//! their wings, the triangle fans), the [`State`](crate::model::State), the
//! [`Solver`](crate::solver::Solver)'s per-vertex buffers, self-contact (query boxes, certified
//! positions, distance bounds, the candidate pairs, the BVHs) and the build's temporaries
//! (generated meshes, the bond-weight solve). [`BYTES_PER_VERTEX`] and [`BYTES_PER_TRIANGLE`]
//! are rounded up from the peak resident memory of `cloth-over-ball` with self-contact off
//! (65 MB at 40K vertices); with self-contact on, [`CONTACT_BYTES_PER_VERTEX`] is added. That
//! is a floor, not a bound: on fine flat meshes at a thickness small next to their spacing
//! the self-contact broad phase and the initial intersection check grow faster than linearly
//! (`cloth-over-ball` at ci thickness: 1.6 GB peak at 40K, 7.3 GB at 90K vertices), which
//! this estimate does not model. Per mesh obstacle, the nodes of its
//! signed distance grid (the mesh is read for its box) times the bytes of the grid's build
//! ([`sdf::build_bytes`]). Membranes read from files are not estimated (the file already bounds
//! them).
//!
//! **The limit.** `PERICLOTH_MEMORY_LIMIT` (bytes, or with a `K`, `M`, `G` or `T` suffix, powers
//! of 1024) when set; otherwise `MemAvailable` of `/proc/meminfo` (Linux); otherwise no limit
//! is applied. Independently of the limit, a model whose vertex count does not fit the `u32`
//! vertex indices of its triangles is refused.

use super::{MeshSource, Scene};
use crate::error::{Error, Result};
use crate::model::sdf;
use std::path::Path;

/// Bytes a run needs per membrane vertex (measured, rounded up; module docs).
pub const BYTES_PER_VERTEX: u128 = 3 * 1024;
/// Bytes a run needs per membrane triangle on top of its vertices' (module docs).
pub const BYTES_PER_TRIANGLE: u128 = 256;
/// Bytes self-contact needs per vertex when it is on (query boxes, certified positions,
/// distance bounds, BVHs and a few dozen candidate pairs per vertex; module docs).
pub const CONTACT_BYTES_PER_VERTEX: u128 = 8 * 1024;
/// The environment variable that overrides the memory limit (bytes, or `K`/`M`/`G`/`T`).
pub const MEMORY_LIMIT_VAR: &str = "PERICLOTH_MEMORY_LIMIT";

/// One part of a scene's memory estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryItem {
    /// The scene key that sets its size, e.g. `membrane[0].mesh.resolution`.
    pub key: String,
    /// The key's value and what it makes, e.g. `[300, 300] (× 2 layers) (180000 vertices, …)`.
    pub what: String,
    /// Vertices it adds to the model (0 for an obstacle grid).
    pub vertices: u128,
    /// Estimated bytes.
    pub bytes: u128,
}

/// The memory a scene needs, by part.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MemoryEstimate {
    /// The parts, in scene order (membranes, then obstacles).
    pub items: Vec<MemoryItem>,
}

impl MemoryEstimate {
    /// The estimated total [bytes].
    pub fn total(&self) -> u128 {
        self.items
            .iter()
            .fold(0u128, |t, i| t.saturating_add(i.bytes))
    }

    /// Vertices of the model.
    pub fn vertices(&self) -> u128 {
        self.items
            .iter()
            .fold(0u128, |t, i| t.saturating_add(i.vertices))
    }

    /// The part with the largest estimate.
    pub fn largest(&self) -> Option<&MemoryItem> {
        self.items.iter().max_by_key(|i| i.bytes)
    }
}

/// Vertices and triangles of one layer of a generated membrane, with the key that sets them
/// and its value; `None` for a file.
fn generated_size(source: &MeshSource) -> Option<(&'static str, String, u128, u128)> {
    let at_least = |v: usize, min: usize| v.max(min) as u128;
    Some(match source {
        MeshSource::File { .. } => return None,
        MeshSource::Grid { resolution, .. } => {
            let (nx, nz) = (at_least(resolution[0], 2), at_least(resolution[1], 2));
            let triangles = 2u128.saturating_mul((nx - 1).saturating_mul(nz - 1));
            (
                "resolution",
                format!("{resolution:?}"),
                nx.saturating_mul(nz),
                triangles,
            )
        }
        MeshSource::Annulus { resolution, .. } => {
            let (rings, around) = (at_least(resolution[0], 2), at_least(resolution[1], 3));
            (
                "resolution",
                format!("{resolution:?}"),
                rings.saturating_mul(around),
                2u128.saturating_mul(around.saturating_mul(rings - 1)),
            )
        }
        MeshSource::Tube { resolution, .. } | MeshSource::Cone { resolution, .. } => {
            let (around, rings) = (at_least(resolution[0], 3), at_least(resolution[1], 2));
            (
                "resolution",
                format!("{resolution:?}"),
                around.saturating_mul(rings),
                2u128.saturating_mul(around.saturating_mul(rings - 1)),
            )
        }
        MeshSource::Sphere { subdivisions, .. } => {
            let s = (*subdivisions).min(crate::mesh::generators::MAX_SPHERE_SUBDIVISIONS);
            let four_s = 1u128 << (2 * s);
            (
                "subdivisions",
                subdivisions.to_string(),
                10 * four_s + 2,
                20 * four_s,
            )
        }
    })
}

/// The memory estimate of `scene` (module docs); mesh obstacles are read from `base_dir`.
pub fn estimate(scene: &Scene, base_dir: &Path) -> MemoryEstimate {
    let mut items = Vec::new();
    for (m, spec) in scene.membranes.iter().enumerate() {
        let Some((field, value, vertices, triangles)) = generated_size(&spec.mesh) else {
            continue;
        };
        let layers = scene.layers.unwrap_or(spec.layers).max(1) as u128;
        let (vertices, triangles) = (
            vertices.saturating_mul(layers),
            triangles.saturating_mul(layers),
        );
        let bytes = vertices
            .saturating_mul(BYTES_PER_VERTEX)
            .saturating_add(triangles.saturating_mul(BYTES_PER_TRIANGLE));
        let layers_note = if layers > 1 {
            format!(" (× {layers} layers)")
        } else {
            String::new()
        };
        items.push(MemoryItem {
            key: format!("membrane[{m}].mesh.{field}"),
            what: format!("{value}{layers_note} ({vertices} vertices, {triangles} triangles)"),
            vertices,
            bytes,
        });
    }
    if scene.solver.contact.enabled {
        for item in &mut items {
            let contact = item.vertices.saturating_mul(CONTACT_BYTES_PER_VERTEX);
            item.bytes = item.bytes.saturating_add(contact);
        }
    }
    for (k, o) in scene.obstacles.iter().enumerate() {
        let Some((nodes, triangles)) = o.sdf_size(base_dir) else {
            continue;
        };
        let resolution = o.resolution.unwrap_or(sdf::DEFAULT_RESOLUTION);
        items.push(MemoryItem {
            key: format!("obstacle[{k}].resolution"),
            what: format!("{resolution} (a signed distance grid of {nodes} nodes)"),
            vertices: 0,
            bytes: sdf::build_bytes(nodes, triangles),
        });
    }
    MemoryEstimate { items }
}

/// The memory limit and where it comes from: [`MEMORY_LIMIT_VAR`], else `MemAvailable` of
/// `/proc/meminfo`, else `None` (no limit). A malformed variable is an error naming it.
pub fn memory_limit() -> Result<Option<(u128, String)>> {
    if let Some(value) = std::env::var_os(MEMORY_LIMIT_VAR) {
        let text = value.to_string_lossy();
        return parse_bytes(&text)
            .map(|b| Some((b, format!("{MEMORY_LIMIT_VAR}={text}"))))
            .ok_or_else(|| {
                Error::Scene(format!(
                    "{MEMORY_LIMIT_VAR}={text:?} is not a byte count (e.g. 8000000000, 512M, 16G)"
                ))
            });
    }
    Ok(mem_available().map(|b| (b, "MemAvailable in /proc/meminfo".to_string())))
}

/// `123`, `512K`, `64M`, `16G`, `1T` (powers of 1024; a trailing `B` or `iB` is allowed).
pub fn parse_bytes(text: &str) -> Option<u128> {
    let t = text.trim();
    let t = t
        .strip_suffix("iB")
        .or_else(|| t.strip_suffix('B'))
        .unwrap_or(t);
    let (digits, shift) = match t.chars().last()? {
        'K' | 'k' => (&t[..t.len() - 1], 10),
        'M' | 'm' => (&t[..t.len() - 1], 20),
        'G' | 'g' => (&t[..t.len() - 1], 30),
        'T' | 't' => (&t[..t.len() - 1], 40),
        _ => (t, 0),
    };
    let n: u128 = digits.trim().parse().ok()?;
    n.checked_mul(1u128 << shift)
}

/// `MemAvailable` of `/proc/meminfo` in bytes (Linux; `None` elsewhere or when unreadable).
fn mem_available() -> Option<u128> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u128 = line
        .trim_start_matches("MemAvailable:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    kb.checked_mul(1024)
}

/// Bytes as GB with 1 decimal (powers of 10, as memory is usually quoted).
pub fn format_gb(bytes: u128) -> String {
    let gb = bytes as f64 / 1e9;
    if gb >= 1e6 {
        format!("{gb:.3e} GB")
    } else if gb >= 0.1 {
        format!("{gb:.1} GB")
    } else {
        format!("{:.1} MB", bytes as f64 / 1e6)
    }
}

/// Refuses `scene` (an error naming `label`, the key of the largest part, the estimate and
/// the limit) when its estimate exceeds the memory limit, or (whatever the limit) when its
/// vertex count does not fit `u32` indices. Nothing is allocated before.
pub fn check(scene: &Scene, base_dir: &Path, label: &str) -> Result<()> {
    let estimate = estimate(scene, base_dir);
    if let Some((limit, source)) = memory_limit()? {
        let total = estimate.total();
        if total > limit {
            let largest = estimate
                .largest()
                .map(|i| {
                    format!(
                        "{} = {} needs about {} of memory",
                        i.key,
                        i.what,
                        format_gb(i.bytes)
                    )
                })
                .unwrap_or_default();
            return Err(Error::Scene(format!(
                "{label}: {largest}; the scene needs about {} in all, more than the {} \
                 available ({source}); lower the resolution, or set {MEMORY_LIMIT_VAR}=BYTES \
                 to change the limit",
                format_gb(total),
                format_gb(limit)
            )));
        }
    }
    let vertices = estimate.vertices();
    if vertices > u32::MAX as u128 {
        let largest = estimate
            .items
            .iter()
            .max_by_key(|i| i.vertices)
            .map(|i| format!("{} = {}", i.key, i.what))
            .unwrap_or_default();
        return Err(Error::Scene(format!(
            "{label}: {largest}: {vertices} vertices in all, more than the {} that triangle \
             vertex indices (u32) can address; lower the resolution",
            u32::MAX
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts_parse() {
        assert_eq!(parse_bytes("123"), Some(123));
        assert_eq!(parse_bytes("4K"), Some(4096));
        assert_eq!(parse_bytes("2 G"), Some(2 << 30));
        assert_eq!(parse_bytes("16GiB"), Some(16 << 30));
        assert_eq!(parse_bytes("1t"), Some(1 << 40));
        assert_eq!(parse_bytes("lots"), None);
        assert_eq!(parse_bytes(""), None);
        assert_eq!(parse_bytes("-5"), None);
    }

    #[test]
    fn huge_resolutions_saturate_without_overflow() {
        let grid = MeshSource::Grid {
            size: [1.0, 1.0],
            resolution: [usize::MAX, usize::MAX],
            jitter: 0.0,
            seed: 0,
        };
        let (_, _, v, t) = generated_size(&grid).unwrap();
        assert_eq!(v, (usize::MAX as u128) * (usize::MAX as u128));
        assert!(t == u128::MAX || t > v);
        let sphere = MeshSource::Sphere {
            radius: 1.0,
            subdivisions: u32::MAX,
        };
        let (_, _, v, _) = generated_size(&sphere).unwrap();
        assert_eq!(v, 10 * (1u128 << 24) + 2);
        assert!(format_gb(u128::MAX).contains("e"));
    }
}
