//! Triangle meshes: the [`TriMesh`] type, its checks ([`TriMesh::validate`]), file input
//! ([`load`], [`obj`], [`ply`]) and procedural meshes ([`generators`]).

mod error;
pub mod generators;
pub mod obj;
pub mod ply;

use std::path::Path;

pub use error::{Location, MeshError};

use crate::math::{Real, Vec3};

/// Relative area below which a triangle counts as degenerate, as a fraction of the squared
/// bounding-box diagonal.
const DEGENERATE_AREA_FRACTION: Real = 1e-12;

/// A triangle mesh: positions in metres, triangles as vertex indices, counter-clockwise = front.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions in metres.
    pub positions: Vec<Vec3>,
    /// Triangles as indices into `positions`; counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Number of vertices (including unreferenced ones).
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The three corner positions of triangle `t`.
    ///
    /// # Panics
    /// If `t` or one of its indices is out of range (call [`TriMesh::validate`] first).
    pub fn triangle_positions(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }

    /// Area of triangle `t` in m².
    ///
    /// # Panics
    /// If `t` or one of its indices is out of range.
    pub fn triangle_area(&self, t: usize) -> Real {
        let [a, b, c] = self.triangle_positions(t);
        0.5 * (b - a).cross(c - a).length()
    }

    /// Unit normal of the front face of triangle `t` (zero for a degenerate triangle).
    ///
    /// # Panics
    /// If `t` or one of its indices is out of range.
    pub fn triangle_normal(&self, t: usize) -> Vec3 {
        let [a, b, c] = self.triangle_positions(t);
        (b - a).cross(c - a).normalize_or_zero()
    }

    /// Total area of all triangles in m².
    pub fn total_area(&self) -> Real {
        (0..self.triangle_count())
            .map(|t| self.triangle_area(t))
            .sum()
    }

    /// Lumped area of each vertex: one third of the area of every incident triangle.
    ///
    /// # Panics
    /// If a triangle index is out of range.
    pub fn vertex_areas(&self) -> Vec<Real> {
        let mut areas = vec![0.0; self.vertex_count()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let third = self.triangle_area(t) / 3.0;
            for &i in tri {
                areas[i as usize] += third;
            }
        }
        areas
    }

    /// Appends `other`'s vertices and triangles, offsetting its indices.
    pub fn append(&mut self, other: &TriMesh) {
        let offset = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.triangles
            .extend(other.triangles.iter().map(|tri| tri.map(|i| i + offset)));
    }

    /// A copy with every vertex moved by `offset`.
    pub fn translated(&self, offset: Vec3) -> TriMesh {
        TriMesh {
            positions: self.positions.iter().map(|&p| p + offset).collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// Axis-aligned bounds `(min, max)` of all vertices; `(0, 0)` for a mesh without vertices.
    pub fn bounding_box(&self) -> (Vec3, Vec3) {
        let Some(&first) = self.positions.first() else {
            return (Vec3::ZERO, Vec3::ZERO);
        };
        self.positions
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)))
    }

    /// Removes vertices that no triangle refers to, renumbering the triangles.
    ///
    /// # Panics
    /// If a triangle index is out of range.
    pub fn remove_unreferenced_vertices(&mut self) {
        let mut referenced = vec![false; self.positions.len()];
        for &i in self.triangles.iter().flatten() {
            referenced[i as usize] = true;
        }
        let mut new_index = vec![u32::MAX; self.positions.len()];
        let mut kept = Vec::with_capacity(self.positions.len());
        for (old, _) in referenced.iter().enumerate().filter(|(_, &r)| r) {
            new_index[old] = kept.len() as u32;
            kept.push(self.positions[old]);
        }
        for tri in &mut self.triangles {
            *tri = tri.map(|i| new_index[i as usize]);
        }
        self.positions = kept;
    }

    /// Checks that the mesh can be simulated; `source` (a path or generator name) goes into
    /// the error message.
    ///
    /// Checks, in this order: the mesh has triangles; every coordinate is finite; every index
    /// is in range; no triangle is degenerate (repeated index, or area below 1e-12 × the
    /// squared bounding-box diagonal); no edge has more than two triangles; neighbouring
    /// triangles are oriented consistently. Unreferenced vertices are allowed.
    pub fn validate(&self, source: &str) -> Result<(), MeshError> {
        self.check_not_empty(source)?;
        self.check_finite(source)?;
        self.check_indices(source)?;
        self.check_degenerate(source)?;
        let edges = self.sorted_edges();
        check_manifold(&edges, source)?;
        check_orientation(&edges, source)
    }

    fn check_not_empty(&self, source: &str) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty {
                source: source.to_owned(),
                vertices: self.vertex_count(),
            });
        }
        Ok(())
    }

    fn check_finite(&self, source: &str) -> Result<(), MeshError> {
        match self.positions.iter().position(|p| !p.is_finite()) {
            None => Ok(()),
            Some(v) => {
                let p = self.positions[v];
                Err(MeshError::NonFinite {
                    source: source.to_owned(),
                    at: Location::element("vertex", v),
                    x: p.x,
                    y: p.y,
                    z: p.z,
                })
            }
        }
    }

    fn check_indices(&self, source: &str) -> Result<(), MeshError> {
        let count = self.vertex_count();
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&bad) = tri.iter().find(|&&i| i as usize >= count) {
                return Err(MeshError::IndexOutOfRange {
                    source: source.to_owned(),
                    at: Location::element("triangle", t),
                    index: i64::from(bad),
                    count,
                    one_based: false,
                });
            }
        }
        Ok(())
    }

    fn check_degenerate(&self, source: &str) -> Result<(), MeshError> {
        let (lo, hi) = self.bounding_box();
        let tolerance = DEGENERATE_AREA_FRACTION * (hi - lo).length_squared();
        for (t, &[a, b, c]) in self.triangles.iter().enumerate() {
            let reason = if a == b || b == c || a == c {
                "repeats a vertex".to_owned()
            } else {
                let area = self.triangle_area(t);
                if area > tolerance {
                    continue;
                }
                format!("has zero area ({area:.3e} m²)")
            };
            return Err(MeshError::Degenerate {
                source: source.to_owned(),
                triangle: t,
                vertices: [a, b, c],
                reason,
            });
        }
        Ok(())
    }

    /// Every directed edge of every triangle, sorted by undirected edge then triangle.
    fn sorted_edges(&self) -> Vec<EdgeUse> {
        let mut edges = Vec::with_capacity(3 * self.triangles.len());
        for (t, &[a, b, c]) in self.triangles.iter().enumerate() {
            for (from, to) in [(a, b), (b, c), (c, a)] {
                edges.push(EdgeUse {
                    lo: from.min(to),
                    hi: from.max(to),
                    triangle: t,
                    forward: from < to,
                });
            }
        }
        edges.sort_unstable_by_key(|e| (e.lo, e.hi, e.triangle));
        edges
    }
}

/// One triangle's use of an edge.
#[derive(Clone, Copy, Debug)]
struct EdgeUse {
    lo: u32,
    hi: u32,
    triangle: usize,
    /// Whether the triangle traverses the edge from `lo` to `hi`.
    forward: bool,
}

/// Groups of uses of the same undirected edge (input sorted by edge).
fn edge_groups(edges: &[EdgeUse]) -> impl Iterator<Item = &[EdgeUse]> {
    edges.chunk_by(|x, y| (x.lo, x.hi) == (y.lo, y.hi))
}

fn check_manifold(edges: &[EdgeUse], source: &str) -> Result<(), MeshError> {
    match edge_groups(edges).find(|g| g.len() > 2) {
        None => Ok(()),
        Some(group) => Err(MeshError::NonManifoldEdge {
            source: source.to_owned(),
            a: group[0].lo,
            b: group[0].hi,
            triangles: group.iter().map(|e| e.triangle).collect(),
        }),
    }
}

fn check_orientation(edges: &[EdgeUse], source: &str) -> Result<(), MeshError> {
    let bad = edge_groups(edges).find(|g| g.len() == 2 && g[0].forward == g[1].forward);
    match bad {
        None => Ok(()),
        Some(pair) => {
            let (a, b) = if pair[0].forward {
                (pair[0].lo, pair[0].hi)
            } else {
                (pair[0].hi, pair[0].lo)
            };
            Err(MeshError::InconsistentOrientation {
                source: source.to_owned(),
                first: pair[0].triangle,
                second: pair[1].triangle,
                a,
                b,
            })
        }
    }
}

/// Meshes shipped inside the binary, loadable as `builtin:NAME` (see [`load`]).
/// Provenance: `assets/meshes/README.md`.
pub const BUILTIN_MESHES: &[(&str, &str)] =
    &[("spot", include_str!("../../assets/meshes/spot.obj"))];

/// The prefix of a built-in mesh name in a scene's `path` (`builtin:spot`).
pub const BUILTIN_PREFIX: &str = "builtin:";

/// Reads a mesh file, choosing the format by extension (`.obj` or `.ply`, any case), and
/// validates it with the path as source. A path `builtin:NAME` names a mesh shipped in the
/// binary ([`BUILTIN_MESHES`]), so built-in scenes work from an installed binary.
pub fn load(path: &Path) -> Result<TriMesh, MeshError> {
    let text = path.to_string_lossy();
    if let Some(name) = text.strip_prefix(BUILTIN_PREFIX) {
        let source = text.to_string();
        let Some((_, obj)) = BUILTIN_MESHES.iter().find(|(n, _)| *n == name) else {
            let known: Vec<&str> = BUILTIN_MESHES.iter().map(|(n, _)| *n).collect();
            return Err(MeshError::Io {
                source,
                error: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "no built-in mesh named {name:?} (known: {})",
                        known.join(", ")
                    ),
                ),
            });
        };
        let mesh = obj::parse_obj(obj, &source)?;
        mesh.validate(&source)?;
        return Ok(mesh);
    }
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let mesh = match extension.as_str() {
        "obj" => obj::read_obj(path)?,
        "ply" => ply::read_ply(path)?,
        _ => {
            return Err(MeshError::UnknownFormat {
                source: path.display().to_string(),
                extension,
            })
        }
    };
    mesh.validate(&path.display().to_string())?;
    Ok(mesh)
}

/// Reads a whole file, turning an I/O failure into [`MeshError::Io`].
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, MeshError> {
    std::fs::read(path).map_err(|error| MeshError::Io {
        source: path.display().to_string(),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> TriMesh {
        TriMesh {
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn builtin_spot_loads_and_unknown_names_are_errors() {
        let spot = load(Path::new("builtin:spot")).unwrap();
        assert_eq!((spot.vertex_count(), spot.triangle_count()), (2930, 5856));
        let e = load(Path::new("builtin:nope")).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("spot"), "{e}");
    }

    #[test]
    fn counts_areas_normals() {
        let m = square();
        assert_eq!(m.vertex_count(), 4);
        assert_eq!(m.triangle_count(), 2);
        assert_eq!(m.triangle_area(0), 0.5);
        assert_eq!(m.total_area(), 1.0);
        assert_eq!(m.triangle_normal(1), Vec3::Z);
        let areas = m.vertex_areas();
        assert_eq!(areas.len(), 4);
        assert!((areas.iter().sum::<Real>() - 1.0).abs() < 1e-15);
        assert!((areas[0] - 1.0 / 3.0).abs() < 1e-15);
        assert!((areas[1] - 1.0 / 6.0).abs() < 1e-15);
    }

    #[test]
    fn degenerate_normal_is_zero() {
        let mut m = square();
        m.positions[2] = Vec3::new(0.5, 0.0, 0.0);
        assert_eq!(m.triangle_normal(0), Vec3::ZERO);
    }

    #[test]
    fn append_offsets_indices() {
        let mut m = square();
        m.append(&square().translated(Vec3::X * 5.0));
        assert_eq!(m.vertex_count(), 8);
        assert_eq!(m.triangles[2], [4, 5, 6]);
        assert_eq!(m.positions[5], Vec3::new(6.0, 0.0, 0.0));
        assert_eq!(m.bounding_box(), (Vec3::ZERO, Vec3::new(6.0, 1.0, 0.0)));
        assert!(m.validate("test").is_ok());
    }

    #[test]
    fn bounding_box_of_empty_mesh_is_zero() {
        assert_eq!(TriMesh::default().bounding_box(), (Vec3::ZERO, Vec3::ZERO));
    }

    #[test]
    fn remove_unreferenced_renumbers() {
        let mut m = square();
        m.positions.insert(0, Vec3::splat(9.0));
        m.positions.push(Vec3::splat(7.0));
        m.triangles = vec![[1, 2, 3], [1, 3, 4]];
        m.remove_unreferenced_vertices();
        assert_eq!(m, square());
    }

    #[test]
    fn validate_accepts_square_with_unused_vertex() {
        let mut m = square();
        m.positions.push(Vec3::splat(3.0));
        assert!(m.validate("sq").is_ok());
    }

    #[test]
    fn validate_order_empty_first() {
        let m = TriMesh {
            positions: vec![Vec3::NAN],
            triangles: vec![],
        };
        assert!(matches!(
            m.validate("e"),
            Err(MeshError::Empty { vertices: 1, .. })
        ));
    }

    #[test]
    fn validate_order_non_finite_before_index() {
        let mut m = square();
        m.positions[3].y = Real::INFINITY;
        m.triangles.push([0, 1, 9]);
        let err = m.validate("sq").unwrap_err();
        assert!(matches!(err, MeshError::NonFinite { .. }), "{err}");
        assert!(err.to_string().contains("vertex 3"), "{err}");
    }

    #[test]
    fn validate_reports_index_out_of_range() {
        let mut m = square();
        m.triangles.push([0, 1, 9]);
        let err = m.validate("sq").unwrap_err();
        assert!(
            matches!(
                err,
                MeshError::IndexOutOfRange {
                    index: 9,
                    count: 4,
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string().starts_with("sq: triangle 2: vertex 9"),
            "{err}"
        );
    }

    #[test]
    fn validate_reports_repeated_and_zero_area() {
        let mut m = square();
        m.triangles[1] = [0, 2, 0];
        let err = m.validate("sq").unwrap_err();
        assert!(
            matches!(err, MeshError::Degenerate { triangle: 1, .. }),
            "{err}"
        );
        let mut m = square();
        m.positions.push(Vec3::new(0.5, 0.0, 0.0));
        m.triangles.push([0, 4, 1]);
        let err = m.validate("sq").unwrap_err();
        assert!(
            matches!(err, MeshError::Degenerate { triangle: 2, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("zero area"), "{err}");
    }

    #[test]
    fn tiny_but_valid_triangle_passes() {
        // A 1 µm mesh is fine: the tolerance is relative to the mesh size.
        let mut m = square();
        m.positions.iter_mut().for_each(|p| *p *= 1e-6);
        assert!(m.validate("small").is_ok());
    }

    #[test]
    fn all_coincident_vertices_are_degenerate() {
        let m = TriMesh {
            positions: vec![Vec3::ONE; 3],
            triangles: vec![[0, 1, 2]],
        };
        assert!(matches!(m.validate("p"), Err(MeshError::Degenerate { .. })));
    }

    #[test]
    fn validate_reports_non_manifold_before_orientation() {
        let mut m = square();
        m.positions.push(Vec3::new(0.5, 0.5, 1.0));
        m.triangles[1] = [0, 3, 2]; // flipped: inconsistent with triangle 0
        m.triangles.push([0, 2, 4]); // third triangle on edge 0-2
        let err = m.validate("sq").unwrap_err();
        match &err {
            MeshError::NonManifoldEdge {
                a, b, triangles, ..
            } => {
                assert_eq!((*a, *b), (0, 2));
                assert_eq!(triangles, &vec![0, 1, 2]);
            }
            other => panic!("wrong error {other}"),
        }
    }

    #[test]
    fn validate_reports_inconsistent_orientation() {
        let mut m = square();
        m.triangles[1] = [0, 3, 2];
        let err = m.validate("sq").unwrap_err();
        match err {
            MeshError::InconsistentOrientation {
                first,
                second,
                a,
                b,
                ..
            } => {
                assert_eq!((first, second), (0, 1));
                assert_eq!((a, b), (2, 0));
            }
            other => panic!("wrong error {other}"),
        }
    }

    #[test]
    fn load_rejects_unknown_extension_without_reading() {
        let err = load(Path::new("/nonexistent/dir/cloth.stl")).unwrap_err();
        assert!(
            matches!(&err, MeshError::UnknownFormat { extension, .. } if extension == "stl"),
            "{err}"
        );
        let err = load(Path::new("noext")).unwrap_err();
        assert!(matches!(err, MeshError::UnknownFormat { .. }));
    }
}
