//! [`FrameWriter`]: the per-frame output of a run into one directory.
//!
//! For every frame it writes `DIR/frame_NNNNN.EXT` atomically (see [`super::atomic`]) and
//! appends the positions to `DIR/animation.pc2` (see [`super::pc2`]). Before writing anything it
//! checks that the slice has one position per point and that every coordinate is finite (also
//! once rounded to `f32`), so a diverging simulation never leaves NaN on disk: the output
//! directory always holds the last good frames.

use std::fs;
use std::path::{Path, PathBuf};

use super::atomic::{os_message, write_atomic};
use super::mesh_out::{encode, MeshFormat};
use super::pc2::Pc2Writer;
use crate::math::Vec3;

/// File name of the point cache inside the output directory.
pub const PC2_FILE_NAME: &str = "animation.pc2";

/// Errors of the output module. Each one names the file concerned in its `Display`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IoError {
    /// The output directory could not be created.
    #[error("cannot create output directory {path}: {message}")]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The operating system's error message.
        message: String,
    },
    /// A file could not be written (or replaced).
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's error message.
        message: String,
    },
    /// A file could not be read or parsed.
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A coordinate is NaN or infinite (or too large for `f32`); nothing was written.
    #[error(
        "refusing to write {path}: frame {frame}, vertex {vertex}: coordinate {} is {value}, \
         not a finite f32; nothing was written for this frame",
        axis_name(*.coordinate)
    )]
    NonFinite {
        /// The mesh file that was not written.
        path: PathBuf,
        /// The frame.
        frame: usize,
        /// Index of the first offending vertex.
        vertex: usize,
        /// Which coordinate: 0 = x, 1 = y, 2 = z.
        coordinate: usize,
        /// The offending value.
        value: f64,
    },
    /// The positions slice does not have one entry per point; nothing was written.
    #[error(
        "refusing to write {path}: frame {frame} has {got} positions, the output has {expected} \
         points"
    )]
    WrongLength {
        /// The mesh file that was not written.
        path: PathBuf,
        /// The frame.
        frame: usize,
        /// Points per frame given at creation.
        expected: usize,
        /// Length of the slice passed.
        got: usize,
    },
    /// Frames must be consecutive (the point cache has one sample per frame); nothing was
    /// written.
    #[error(
        "refusing to write {path}: frame {got} is out of order, the point cache expects frame \
         {expected} next"
    )]
    FrameOrder {
        /// The mesh file that was not written.
        path: PathBuf,
        /// The frame the point cache needs next.
        expected: usize,
        /// The frame passed.
        got: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "cannot write meshes into {path}: triangle {triangle} uses vertex {index}, but there are \
         only {num_points} points"
    )]
    BadTriangle {
        /// The output directory.
        path: PathBuf,
        /// Index of the triangle.
        triangle: usize,
        /// The out-of-range vertex index.
        index: u32,
        /// Points per frame.
        num_points: usize,
    },
    /// A statistics field is NaN or infinite; nothing was written.
    #[error("refusing to write {path}: frame {frame}: statistic `{field}` is {value}")]
    NonFiniteStat {
        /// The statistics file.
        path: PathBuf,
        /// The frame.
        frame: usize,
        /// Name of the field (a path such as `contacts.depth[2]` inside `extra`).
        field: String,
        /// The offending value.
        value: f64,
    },
    /// An `extra` statistics key repeats the name of a fixed field; nothing was written.
    #[error("refusing to write {path}: frame {frame}: extra statistic `{key}` shadows a field")]
    ReservedStatsKey {
        /// The statistics file.
        path: PathBuf,
        /// The frame.
        frame: usize,
        /// The key.
        key: String,
    },
}

fn axis_name(coordinate: usize) -> &'static str {
    match coordinate {
        0 => "x",
        1 => "y",
        2 => "z",
        _ => "?",
    }
}

/// The first coordinate that is not finite once stored as `f32`: `(vertex, coordinate, value)`.
fn first_non_finite(positions: &[Vec3]) -> Option<(usize, usize, f64)> {
    positions.iter().enumerate().find_map(|(vertex, p)| {
        [p.x, p.y, p.z]
            .into_iter()
            .enumerate()
            .find(|(_, c)| !(*c as f32).is_finite())
            .map(|(coordinate, value)| (vertex, coordinate, value))
    })
}

/// The frame number of a frame file name, `frame_NNNNN.ply` or `.obj`.
fn frame_number(name: &str) -> Option<usize> {
    let stem = name
        .strip_prefix("frame_")?
        .strip_suffix(".ply")
        .or_else(|| name.strip_prefix("frame_")?.strip_suffix(".obj"))?;
    if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    stem.parse().ok()
}

/// Removes the frame files of `dir` numbered after `last` (all of them for `None`).
fn remove_frames_after(dir: &Path, last: Option<usize>) -> Result<(), IoError> {
    let entries = fs::read_dir(dir).map_err(|e| IoError::Read {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(frame) = name.to_str().and_then(frame_number) else {
            continue;
        };
        if last.is_none_or(|last| frame > last) {
            fs::remove_file(entry.path()).map_err(|e| IoError::Write {
                path: entry.path(),
                message: e.to_string(),
            })?;
        }
    }
    Ok(())
}

/// Writes the frames of one run into an output directory.
///
/// Frames must be written in order with consecutive numbers; the first frame written may have
/// any number and becomes the start frame of the point cache.
#[derive(Debug)]
pub struct FrameWriter {
    dir: PathBuf,
    format: MeshFormat,
    triangles: Vec<[u32; 3]>,
    num_points: usize,
    frame_rate: f64,
    pc2: Pc2Writer,
    start_frame: usize,
}

impl FrameWriter {
    /// Prepares output into `dir`, creating it (and its parents) if needed. Frame files of an
    /// earlier run there (`frame_NNNNN.ply|obj`) are removed, so that readers of the directory
    /// see only this run's frames, and `animation.pc2` is replaced by an empty cache for
    /// `num_points` points; other files are kept.
    ///
    /// `frame_rate` is the number of output frames per simulated second; it is not stored in
    /// the files (the PC2 sample rate counts frames between samples, which is always 1 here)
    /// and is available to callers through [`FrameWriter::frame_time`].
    ///
    /// Fails if the directory or the point cache cannot be created, or if a triangle index is
    /// not below `num_points` ([`IoError::BadTriangle`]).
    pub fn create(
        dir: &Path,
        format: MeshFormat,
        triangles: Vec<[u32; 3]>,
        num_points: usize,
        frame_rate: f64,
    ) -> Result<Self, IoError> {
        fs::create_dir_all(dir).map_err(|e| IoError::CreateDir {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
        for (triangle, t) in triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= num_points) {
                return Err(IoError::BadTriangle {
                    path: dir.to_path_buf(),
                    triangle,
                    index,
                    num_points,
                });
            }
        }
        remove_frames_after(dir, None)?;
        let pc2 = Self::open_pc2(dir, num_points, 0)?;
        Ok(Self::with_cache(
            dir, format, triangles, num_points, frame_rate, pc2,
        ))
    }

    /// Reopens the output of a run in `dir` to continue after `last_frame` (`run --resume`):
    /// `animation.pc2` keeps its samples of frames `0..=last_frame` and loses the rest
    /// ([`Pc2Writer::resume`]), and frame files (`frame_NNNNN.ply|obj`) numbered after
    /// `last_frame` are removed. Fails, naming the file, when the point cache does not hold
    /// those frames for `num_points` points.
    pub fn resume(
        dir: &Path,
        format: MeshFormat,
        triangles: Vec<[u32; 3]>,
        num_points: usize,
        frame_rate: f64,
        last_frame: usize,
    ) -> Result<Self, IoError> {
        let path = dir.join(PC2_FILE_NAME);
        let pc2 =
            Pc2Writer::resume(&path, num_points, last_frame + 1).map_err(|e| IoError::Read {
                path: path.clone(),
                message: os_message(&e),
            })?;
        remove_frames_after(dir, Some(last_frame))?;
        Ok(Self::with_cache(
            dir, format, triangles, num_points, frame_rate, pc2,
        ))
    }

    /// The writer over `dir` once its point cache is open.
    fn with_cache(
        dir: &Path,
        format: MeshFormat,
        triangles: Vec<[u32; 3]>,
        num_points: usize,
        frame_rate: f64,
        pc2: Pc2Writer,
    ) -> Self {
        Self {
            dir: dir.to_path_buf(),
            format,
            triangles,
            num_points,
            frame_rate,
            pc2,
            start_frame: 0,
        }
    }

    fn open_pc2(dir: &Path, num_points: usize, start_frame: usize) -> Result<Pc2Writer, IoError> {
        let path = dir.join(PC2_FILE_NAME);
        Pc2Writer::create(&path, num_points, start_frame as f32, 1.0).map_err(|e| IoError::Write {
            path,
            message: os_message(&e),
        })
    }

    /// The path `write_frame` uses for `frame`: `DIR/frame_{frame:05}.{ext}`.
    pub fn frame_path(&self, frame: usize) -> PathBuf {
        self.dir
            .join(format!("frame_{frame:05}.{}", self.format.extension()))
    }

    /// Writes the mesh file of `frame` atomically and appends its positions to the point cache.
    /// Returns the mesh file's path.
    ///
    /// Nothing at all is written, and the error says why, if `positions` does not have one
    /// entry per point ([`IoError::WrongLength`]), if a coordinate is NaN, infinite or beyond
    /// the `f32` range ([`IoError::NonFinite`], with the first offending vertex), or if `frame`
    /// does not follow the previous frame ([`IoError::FrameOrder`]). After an
    /// [`IoError::Write`] the same frame may be written again.
    pub fn write_frame(&mut self, frame: usize, positions: &[Vec3]) -> Result<PathBuf, IoError> {
        let path = self.frame_path(frame);
        if positions.len() != self.num_points {
            return Err(IoError::WrongLength {
                path,
                frame,
                expected: self.num_points,
                got: positions.len(),
            });
        }
        if let Some((vertex, coordinate, value)) = first_non_finite(positions) {
            return Err(IoError::NonFinite {
                path,
                frame,
                vertex,
                coordinate,
                value,
            });
        }
        if self.pc2.num_samples() == 0 {
            if frame != self.start_frame {
                // Nothing cached yet: restart the (empty) cache at this frame.
                self.pc2 = Self::open_pc2(&self.dir, self.num_points, frame)?;
                self.start_frame = frame;
            }
        } else {
            let expected = self.start_frame + self.pc2.num_samples();
            if frame != expected {
                return Err(IoError::FrameOrder {
                    path,
                    expected,
                    got: frame,
                });
            }
        }
        let bytes = encode(self.format, positions, &self.triangles);
        write_atomic(&path, &bytes).map_err(|e| IoError::Write {
            path: path.clone(),
            message: os_message(&e),
        })?;
        self.pc2.append(positions).map_err(|e| IoError::Write {
            path: self.pc2.path().to_path_buf(),
            message: os_message(&e),
        })?;
        Ok(path)
    }

    /// Syncs and closes the point cache.
    pub fn finish(self) -> Result<(), IoError> {
        let path = self.pc2.path().to_path_buf();
        self.pc2.finish().map_err(|e| IoError::Write {
            path,
            message: os_message(&e),
        })
    }

    /// The output directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Path of the point cache, `DIR/animation.pc2`.
    pub fn pc2_path(&self) -> &Path {
        self.pc2.path()
    }

    /// The mesh format of the frame files.
    pub fn format(&self) -> MeshFormat {
        self.format
    }

    /// Points per frame.
    pub fn num_points(&self) -> usize {
        self.num_points
    }

    /// Output frames per simulated second, as given at creation.
    pub fn frame_rate(&self) -> f64 {
        self.frame_rate
    }

    /// Simulated time of `frame`, `frame / frame_rate` seconds.
    pub fn frame_time(&self, frame: usize) -> f64 {
        frame as f64 / self.frame_rate
    }

    /// Number of frames written so far.
    pub fn frames_written(&self) -> usize {
        self.pc2.num_samples()
    }

    /// The frame the next `write_frame` call must use, once a first frame has been written.
    pub fn next_frame(&self) -> Option<usize> {
        (self.pc2.num_samples() > 0).then(|| self.start_frame + self.pc2.num_samples())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::pc2::read_pc2;

    fn scratch_dir(name: &str) -> PathBuf {
        crate::io::scratch_dir("frames", name)
    }

    fn tri(k: f64) -> Vec<Vec3> {
        vec![
            Vec3::new(0.0, 0.0, k),
            Vec3::new(1.0, 0.0, k),
            Vec3::new(0.0, 1.0, k),
        ]
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// A new run in a directory leaves no frame of an earlier, longer run behind (readers
    /// of the directory would take them for its own), and keeps other files.
    #[test]
    fn a_new_run_removes_the_frames_of_an_earlier_one() {
        let dir = scratch_dir("rerun");
        let mut w = FrameWriter::create(&dir, MeshFormat::Ply, vec![[0, 1, 2]], 3, 30.0).unwrap();
        for f in 0..3 {
            w.write_frame(f, &tri(0.1 * f as f64)).unwrap();
        }
        w.finish().unwrap();
        fs::write(dir.join("frame_00002.obj"), "not ours either").unwrap();
        fs::write(dir.join("notes.txt"), "mine").unwrap();
        let mut w = FrameWriter::create(&dir, MeshFormat::Ply, vec![[0, 1, 2]], 3, 30.0).unwrap();
        w.write_frame(0, &tri(0.0)).unwrap();
        w.finish().unwrap();
        assert_eq!(
            names(&dir),
            vec!["animation.pc2", "frame_00000.ply", "notes.txt"]
        );
    }

    #[test]
    fn creates_nested_dir_and_writes_frames() {
        let root = scratch_dir("basic");
        let dir = root.join("a").join("b");
        let mut w = FrameWriter::create(&dir, MeshFormat::Obj, vec![[0, 1, 2]], 3, 30.0).unwrap();
        let p0 = w.write_frame(0, &tri(0.0)).unwrap();
        let p1 = w.write_frame(1, &tri(0.5)).unwrap();
        assert_eq!(p0, dir.join("frame_00000.obj"));
        assert_eq!(p1, dir.join("frame_00001.obj"));
        assert_eq!(w.frames_written(), 2);
        assert_eq!(w.next_frame(), Some(2));
        assert_eq!(w.frame_time(15), 0.5);
        w.finish().unwrap();
        assert_eq!(
            names(&dir),
            vec!["animation.pc2", "frame_00000.obj", "frame_00001.obj"]
        );
        let obj = fs::read_to_string(&p1).unwrap();
        assert!(obj.contains("v 1 0 0.5\n"), "{obj}");
        let pc2 = read_pc2(&dir.join(PC2_FILE_NAME)).unwrap();
        assert_eq!(pc2.samples.len(), 2);
        assert_eq!(pc2.start_frame, 0.0);
        assert_eq!(pc2.sample_rate, 1.0);
        fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn first_frame_sets_start_and_order_is_enforced() {
        let dir = scratch_dir("order");
        let mut w = FrameWriter::create(&dir, MeshFormat::Ply, vec![[0, 1, 2]], 3, 24.0).unwrap();
        assert_eq!(w.next_frame(), None);
        w.write_frame(10, &tri(0.0)).unwrap();
        w.write_frame(11, &tri(0.1)).unwrap();
        let err = w.write_frame(13, &tri(0.2)).unwrap_err();
        assert_eq!(
            err,
            IoError::FrameOrder {
                path: dir.join("frame_00013.ply"),
                expected: 12,
                got: 13
            }
        );
        assert!(w.write_frame(11, &tri(0.2)).is_err());
        assert!(!dir.join("frame_00013.ply").exists());
        w.write_frame(12, &tri(0.2)).unwrap();
        let pc2 = read_pc2(w.pc2_path()).unwrap();
        assert_eq!(pc2.start_frame, 10.0);
        assert_eq!(pc2.samples.len(), 3);
        assert_eq!(pc2.samples[2][0], [0.0, 0.0, 0.2f32]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn non_finite_and_wrong_length_write_nothing() {
        let dir = scratch_dir("nan");
        let mut w = FrameWriter::create(&dir, MeshFormat::Ply, vec![[0, 1, 2]], 3, 30.0).unwrap();
        w.write_frame(0, &tri(0.0)).unwrap();
        let pc2_before = fs::read(w.pc2_path()).unwrap();

        let mut bad = tri(1.0);
        bad[2].z = f64::INFINITY;
        match w.write_frame(1, &bad).unwrap_err() {
            IoError::NonFinite {
                frame,
                vertex,
                coordinate,
                ..
            } => assert_eq!((frame, vertex, coordinate), (1, 2, 2)),
            e => panic!("unexpected {e:?}"),
        }
        bad[2].z = 0.0;
        bad[1].x = -1e40; // finite f64, -inf as f32
        let err = w.write_frame(1, &bad).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("frame_00001.ply") && msg.contains("vertex 1"),
            "{msg}"
        );
        assert!(msg.contains("coordinate x"), "{msg}");

        let err = w.write_frame(1, &tri(1.0)[..2]).unwrap_err();
        assert!(matches!(
            err,
            IoError::WrongLength {
                expected: 3,
                got: 2,
                ..
            }
        ));
        assert_eq!(fs::read(w.pc2_path()).unwrap(), pc2_before);
        assert_eq!(names(&dir), vec!["animation.pc2", "frame_00000.ply"]);
        w.write_frame(1, &tri(1.0)).unwrap();
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_triangle_is_refused() {
        let dir = scratch_dir("badtri");
        let err = FrameWriter::create(&dir, MeshFormat::Obj, vec![[0, 1, 3]], 3, 30.0).unwrap_err();
        assert!(matches!(
            err,
            IoError::BadTriangle {
                triangle: 0,
                index: 3,
                ..
            }
        ));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn uncreatable_dir_names_it() {
        let root = scratch_dir("blocked");
        fs::create_dir_all(&root).unwrap();
        let file = root.join("not_a_dir");
        fs::write(&file, b"x").unwrap();
        let dir = file.join("out");
        let err = FrameWriter::create(&dir, MeshFormat::Obj, vec![], 0, 30.0).unwrap_err();
        assert!(matches!(err, IoError::CreateDir { .. }));
        assert!(err.to_string().contains("not_a_dir"), "{err}");
        fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn write_error_names_the_file_once() {
        let dir = scratch_dir("writeerr");
        let mut w = FrameWriter::create(&dir, MeshFormat::Obj, vec![], 3, 30.0).unwrap();
        // A directory where the frame file should go makes the rename fail.
        fs::create_dir_all(dir.join("frame_00000.obj")).unwrap();
        let err = w.write_frame(0, &tri(0.0)).unwrap_err();
        match &err {
            IoError::Write { path, message } => {
                assert_eq!(path, &dir.join("frame_00000.obj"));
                assert!(!message.contains("frame_00000"), "{message}");
            }
            e => panic!("unexpected {e:?}"),
        }
        assert!(err.to_string().contains("frame_00000.obj"));
        assert_eq!(w.frames_written(), 0);
        assert!(!dir.join(".frame_00000.obj.tmp").exists());
        fs::remove_dir_all(&dir).unwrap();
    }
}
