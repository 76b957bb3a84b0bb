//! `pericloth check`: per frame file of a run, the intersecting non-adjacent triangle pairs
//! (exact test) and the minimum non-adjacent primitive distance.

use crate::contact::certify::{intersecting_pairs, min_distance};
use crate::mesh::{obj, ply, TriMesh};
use std::path::{Path, PathBuf};

/// What [`check_frame`] found in one frame file.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameCheck {
    /// The frame file.
    pub path: PathBuf,
    /// Intersecting pairs of triangles that share no vertex.
    pub intersections: usize,
    /// The smallest distance between primitives that share no vertex (infinite without any).
    pub min_distance: f64,
}

/// The frame files named by `paths`: files as given, directories as their `frame_*.ply` /
/// `frame_*.obj` files in name order (a directory without any is an error).
pub fn frame_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut files = Vec::new();
    for path in paths {
        if path.is_dir() {
            let mut frames: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| format!("{}: {e}", path.display()))?
                .filter_map(|entry| entry.ok().map(|e| e.path()))
                .filter(|p| {
                    let name = p.file_name().unwrap_or_default().to_string_lossy();
                    let ext = p
                        .extension()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .to_lowercase();
                    name.starts_with("frame_") && (ext == "ply" || ext == "obj")
                })
                .collect();
            if frames.is_empty() {
                return Err(format!(
                    "{}: no frame_*.ply or frame_*.obj files",
                    path.display()
                ));
            }
            frames.sort();
            files.extend(frames);
        } else {
            files.push(path.clone());
        }
    }
    Ok(files)
}

/// Reads a frame file (`.ply` or `.obj`), refusing triangles that refer past its vertices.
pub fn read_frame(path: &Path) -> Result<TriMesh, String> {
    let ext = path
        .extension()
        .unwrap_or_default()
        .to_string_lossy()
        .to_lowercase();
    let mesh = match ext.as_str() {
        "ply" => ply::read_ply(path),
        "obj" => obj::read_obj(path),
        _ => return Err(format!("{}: not a .ply or .obj file", path.display())),
    }
    .map_err(|e| e.to_string())?;
    let n = mesh.positions.len();
    if let Some((t, _)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&i| i as usize >= n))
    {
        return Err(format!(
            "{}: triangle {t} refers to a vertex beyond the {n} vertices",
            path.display()
        ));
    }
    Ok(mesh)
}

/// Checks one frame file.
pub fn check_frame(path: &Path) -> Result<FrameCheck, String> {
    let mesh = read_frame(path)?;
    Ok(FrameCheck {
        path: path.to_path_buf(),
        intersections: intersecting_pairs(&mesh.positions, &mesh.triangles).len(),
        min_distance: min_distance(&mesh.positions, &mesh.triangles),
    })
}
