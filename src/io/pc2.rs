//! The `POINTCACHE2` (`.pc2`) point cache of 3ds Max, read by Blender's Mesh Cache modifier
//! and by Houdini.
//!
//! Layout (all little-endian):
//!
//! | offset | type      | field                                             |
//! |--------|-----------|---------------------------------------------------|
//! | 0      | `[u8;12]` | signature `POINTCACHE2\0`                         |
//! | 12     | `i32`     | version, always 1                                 |
//! | 16     | `i32`     | number of points                                  |
//! | 20     | `f32`     | start frame                                       |
//! | 24     | `f32`     | sample rate (frames between two samples)          |
//! | 28     | `i32`     | number of samples                                 |
//! | 32     | `f32`     | samples × points × (x, y, z)                      |
//!
//! [`Pc2Writer`] keeps the file valid at every moment: the header is written with zero samples
//! through a temporary file renamed into place, and each [`Pc2Writer::append`] writes the sample
//! data first, syncs it, and only then updates the sample count. A process killed at any point
//! leaves a file whose header describes complete samples only; at most one partial or uncounted
//! sample follows them, and [`read_pc2`] ignores it.

use std::fs::{File, OpenOptions};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::atomic::{with_path, write_atomic};
use crate::math::Vec3;

/// The 12-byte signature at the start of every PC2 file.
pub const PC2_SIGNATURE: &[u8; 12] = b"POINTCACHE2\0";
/// The only PC2 version there is.
pub const PC2_VERSION: i32 = 1;
/// Size of the header in bytes; sample data starts here.
pub const PC2_HEADER_LEN: u64 = 32;
/// Byte offset of the `numSamples` field in the header.
const NUM_SAMPLES_OFFSET: u64 = 28;

fn header_bytes(num_points: i32, start_frame: f32, sample_rate: f32, num_samples: i32) -> [u8; 32] {
    let mut h = [0u8; 32];
    h[0..12].copy_from_slice(PC2_SIGNATURE);
    h[12..16].copy_from_slice(&PC2_VERSION.to_le_bytes());
    h[16..20].copy_from_slice(&num_points.to_le_bytes());
    h[20..24].copy_from_slice(&start_frame.to_le_bytes());
    h[24..28].copy_from_slice(&sample_rate.to_le_bytes());
    h[28..32].copy_from_slice(&num_samples.to_le_bytes());
    h
}

fn invalid_input(path: &Path, msg: String) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("{}: {msg}", path.display()),
    )
}

fn invalid_data(path: &Path, msg: String) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: {msg}", path.display()),
    )
}

/// Appends samples to a PC2 file, keeping it valid after every call.
#[derive(Debug)]
pub struct Pc2Writer {
    path: PathBuf,
    file: File,
    num_points: usize,
    num_samples: usize,
    start_frame: f32,
    sample_rate: f32,
}

impl Pc2Writer {
    /// Creates (or replaces) the PC2 file at `path` with a header for `num_points` points and
    /// zero samples.
    ///
    /// `start_frame` is the frame of the first sample and `sample_rate` the number of frames
    /// between two samples (1.0: one sample per frame), as Blender's Mesh Cache modifier reads
    /// them. The header is written through a temporary file that is renamed into place, so the
    /// path never holds a partial header. Fails with [`io::ErrorKind::InvalidInput`] if
    /// `num_points` does not fit the format's `i32` or a header value is not finite.
    pub fn create(
        path: &Path,
        num_points: usize,
        start_frame: f32,
        sample_rate: f32,
    ) -> io::Result<Self> {
        let np = i32::try_from(num_points).map_err(|_| {
            invalid_input(path, format!("{num_points} points do not fit a PC2 file"))
        })?;
        if !start_frame.is_finite() || !sample_rate.is_finite() {
            return Err(invalid_input(
                path,
                format!("non-finite start frame {start_frame} or sample rate {sample_rate}"),
            ));
        }
        write_atomic(path, &header_bytes(np, start_frame, sample_rate, 0))?;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| with_path(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            num_points,
            num_samples: 0,
            start_frame,
            sample_rate,
        })
    }

    /// Reopens the PC2 file at `path` to append after its first `keep` samples (resuming a
    /// run): the header must describe `num_points` points, one sample per frame from frame 0,
    /// and at least `keep` complete samples. The count is set to `keep` (and synced) before the
    /// file is cut after them, so the file stays valid at every moment.
    pub fn resume(path: &Path, num_points: usize, keep: usize) -> io::Result<Self> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| with_path(path, e))?;
        let mut header = [0u8; PC2_HEADER_LEN as usize];
        std::io::Read::read_exact(&mut file, &mut header)
            .map_err(|_| invalid_data(path, "shorter than a PC2 header".into()))?;
        let int =
            |o: usize| i32::from_le_bytes([header[o], header[o + 1], header[o + 2], header[o + 3]]);
        let float =
            |o: usize| f32::from_le_bytes([header[o], header[o + 1], header[o + 2], header[o + 3]]);
        if &header[0..12] != PC2_SIGNATURE || int(12) != PC2_VERSION {
            return Err(invalid_data(path, "not a POINTCACHE2 file".into()));
        }
        let (points, start_frame, sample_rate, samples) = (int(16), float(20), float(24), int(28));
        if points as i64 != num_points as i64 || start_frame != 0.0 || sample_rate != 1.0 {
            return Err(invalid_data(
                path,
                format!(
                    "the cache has {points} points from frame {start_frame} every                      {sample_rate} frames; the run has {num_points} points from frame 0"
                ),
            ));
        }
        let sample_len = num_points as u64 * 12;
        let length = file.metadata().map_err(|e| with_path(path, e))?.len();
        let complete =
            (length.saturating_sub(PC2_HEADER_LEN) / sample_len.max(1)).min(samples.max(0) as u64);
        if (complete as usize) < keep {
            return Err(invalid_data(
                path,
                format!("the cache holds {complete} complete samples, {keep} are needed"),
            ));
        }
        let count = i32::try_from(keep)
            .map_err(|_| invalid_input(path, "too many samples for a PC2 file".into()))?;
        let mut cut = || -> io::Result<()> {
            file.seek(SeekFrom::Start(NUM_SAMPLES_OFFSET))?;
            file.write_all(&count.to_le_bytes())?;
            file.sync_data()?;
            file.set_len(PC2_HEADER_LEN + keep as u64 * sample_len)?;
            file.sync_all()
        };
        cut().map_err(|e| with_path(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            num_points,
            num_samples: keep,
            start_frame: 0.0,
            sample_rate: 1.0,
        })
    }

    /// Appends one sample and then updates the sample count in the header.
    ///
    /// The sample is written at the end of the counted samples, synced to disk, and only then
    /// counted, so the file is valid up to the last complete sample whenever the process dies.
    /// After a failed call the count is unchanged and the next call overwrites the partial data.
    ///
    /// Fails with [`io::ErrorKind::InvalidInput`], writing nothing, if `positions.len()` is not
    /// the number of points, or if a coordinate is not finite as `f32` (NaN, infinite, or beyond
    /// `f32::MAX`).
    pub fn append(&mut self, positions: &[Vec3]) -> io::Result<()> {
        if positions.len() != self.num_points {
            return Err(invalid_input(
                &self.path,
                format!(
                    "sample has {} positions, the cache has {} points",
                    positions.len(),
                    self.num_points
                ),
            ));
        }
        let count = i32::try_from(self.num_samples + 1).map_err(|_| {
            invalid_input(&self.path, "too many samples for a PC2 file".to_string())
        })?;
        let mut data = Vec::with_capacity(positions.len() * 12);
        for (vertex, p) in positions.iter().enumerate() {
            for (axis, c) in [p.x, p.y, p.z].into_iter().enumerate() {
                let v = c as f32;
                if !v.is_finite() {
                    return Err(invalid_input(
                        &self.path,
                        format!(
                            "vertex {vertex} coordinate {} is {c}, not a finite f32",
                            ["x", "y", "z"][axis]
                        ),
                    ));
                }
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.write_sample(&data, count)
            .map_err(|e| with_path(&self.path, e))?;
        self.num_samples += 1;
        Ok(())
    }

    fn write_sample(&mut self, data: &[u8], count: i32) -> io::Result<()> {
        let sample_len = self.num_points as u64 * 12;
        let offset = PC2_HEADER_LEN + self.num_samples as u64 * sample_len;
        self.file.seek(SeekFrom::Start(offset))?;
        self.file.write_all(data)?;
        // Barrier: the data must be on disk before the header says it is there.
        self.file.sync_data()?;
        self.file.seek(SeekFrom::Start(NUM_SAMPLES_OFFSET))?;
        self.file.write_all(&count.to_le_bytes())?;
        self.file.flush()
    }

    /// Syncs the file to disk and closes it. Dropping the writer also leaves a valid file (every
    /// append is already written); `finish` additionally reports a failing final sync.
    pub fn finish(self) -> io::Result<()> {
        self.file.sync_all().map_err(|e| with_path(&self.path, e))
    }

    /// Path of the PC2 file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of points per sample.
    pub fn num_points(&self) -> usize {
        self.num_points
    }

    /// Number of samples written (and counted in the header) so far.
    pub fn num_samples(&self) -> usize {
        self.num_samples
    }

    /// Start frame stored in the header.
    pub fn start_frame(&self) -> f32 {
        self.start_frame
    }

    /// Sample rate (frames between samples) stored in the header.
    pub fn sample_rate(&self) -> f32 {
        self.sample_rate
    }
}

/// The content of a PC2 file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pc2 {
    /// Points per sample.
    pub num_points: usize,
    /// Frame of the first sample.
    pub start_frame: f32,
    /// Frames between two samples.
    pub sample_rate: f32,
    /// `samples[s][p]` is the position of point `p` in sample `s`.
    pub samples: Vec<Vec<[f32; 3]>>,
}

/// Reads and validates the PC2 file at `path`. See [`parse_pc2`].
pub fn read_pc2(path: &Path) -> io::Result<Pc2> {
    let bytes = std::fs::read(path).map_err(|e| with_path(path, e))?;
    parse_pc2(&bytes, path)
}

/// Parses the bytes of a PC2 file; `path` is only used to name the file in errors.
///
/// Fails with [`io::ErrorKind::InvalidData`] on a wrong signature or version, negative counts,
/// or data shorter than the header's sample count says. Data beyond the counted samples is
/// accepted only if it is shorter than one sample (what a writer killed during
/// [`Pc2Writer::append`] leaves) and is ignored; more than that is reported as trailing garbage.
pub fn parse_pc2(bytes: &[u8], path: &Path) -> io::Result<Pc2> {
    let len = bytes.len() as u64;
    if len < PC2_HEADER_LEN {
        return Err(invalid_data(
            path,
            format!("truncated PC2 file: {len} bytes, the header alone needs {PC2_HEADER_LEN}"),
        ));
    }
    if &bytes[0..12] != PC2_SIGNATURE {
        return Err(invalid_data(
            path,
            "not a PC2 file (no POINTCACHE2 signature)".to_string(),
        ));
    }
    let word = |at: usize| [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]];
    let version = i32::from_le_bytes(word(12));
    if version != PC2_VERSION {
        return Err(invalid_data(
            path,
            format!("unsupported PC2 version {version} (expected {PC2_VERSION})"),
        ));
    }
    let num_points = i32::from_le_bytes(word(16));
    let start_frame = f32::from_le_bytes(word(20));
    let sample_rate = f32::from_le_bytes(word(24));
    let num_samples = i32::from_le_bytes(word(28));
    if num_points < 0 || num_samples < 0 {
        return Err(invalid_data(
            path,
            format!("negative count in PC2 header: {num_points} points, {num_samples} samples"),
        ));
    }
    let (num_points, num_samples) = (num_points as usize, num_samples as usize);
    let sample_len = num_points as u64 * 12;
    let data_len = len - PC2_HEADER_LEN;
    let needed = num_samples as u64 * sample_len;
    if data_len < needed {
        return Err(invalid_data(
            path,
            format!(
                "truncated PC2 file: header says {num_samples} samples of {num_points} points \
                 ({needed} bytes of data), only {data_len} bytes present"
            ),
        ));
    }
    let extra = data_len - needed;
    if extra > 0 && extra >= sample_len {
        return Err(invalid_data(
            path,
            format!(
                "trailing garbage in PC2 file: {extra} bytes after the {num_samples} samples \
                 the header counts (at most one partial sample of {sample_len} bytes may follow)"
            ),
        ));
    }
    let data = &bytes[PC2_HEADER_LEN as usize..];
    let samples = (0..num_samples)
        .map(|s| {
            (0..num_points)
                .map(|p| {
                    let at = (s * num_points + p) * 12;
                    let f = |k: usize| {
                        let i = at + 4 * k;
                        f32::from_le_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]])
                    };
                    [f(0), f(1), f(2)]
                })
                .collect()
        })
        .collect();
    Ok(Pc2 {
        num_points,
        start_frame,
        sample_rate,
        samples,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    fn scratch_file(name: &str) -> PathBuf {
        crate::io::scratch_dir("pc2", name).join("cache.pc2")
    }

    fn sample(k: usize, n: usize) -> Vec<Vec3> {
        (0..n)
            .map(|i| Vec3::new(i as f64 * 0.5, k as f64 + 0.125, -(i as f64) / 3.0))
            .collect()
    }

    fn cleanup(path: &Path) {
        if let Some(dir) = path.parent() {
            let _ = fs::remove_dir_all(dir);
        }
    }

    #[test]
    fn header_layout() {
        let path = scratch_file("header");
        let w = Pc2Writer::create(&path, 7, 3.0, 0.5).unwrap();
        let bytes = fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 32);
        assert_eq!(&bytes[..12], b"POINTCACHE2\0");
        assert_eq!(&bytes[12..16], &1i32.to_le_bytes());
        assert_eq!(&bytes[16..20], &7i32.to_le_bytes());
        assert_eq!(&bytes[20..24], &3.0f32.to_le_bytes());
        assert_eq!(&bytes[24..28], &0.5f32.to_le_bytes());
        assert_eq!(&bytes[28..32], &0i32.to_le_bytes());
        w.finish().unwrap();
        cleanup(&path);
    }

    #[test]
    fn append_layout_and_count() {
        let path = scratch_file("append");
        let mut w = Pc2Writer::create(&path, 2, 0.0, 1.0).unwrap();
        w.append(&[Vec3::new(1.0, 2.0, 3.0), Vec3::new(4.0, 5.0, 6.0)])
            .unwrap();
        w.append(&[Vec3::new(-1.0, -2.0, -3.0), Vec3::new(0.25, 0.5, 0.75)])
            .unwrap();
        assert_eq!(w.num_samples(), 2);
        let bytes = fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 32 + 2 * 2 * 12);
        assert_eq!(&bytes[28..32], &2i32.to_le_bytes());
        assert_eq!(&bytes[32..36], &1.0f32.to_le_bytes());
        assert_eq!(&bytes[32 + 12 + 8..32 + 12 + 12], &6.0f32.to_le_bytes());
        assert_eq!(&bytes[32 + 24..32 + 28], &(-1.0f32).to_le_bytes());
        w.finish().unwrap();
        cleanup(&path);
    }

    #[test]
    fn round_trip() {
        let path = scratch_file("roundtrip");
        let mut w = Pc2Writer::create(&path, 5, 10.0, 1.0).unwrap();
        for k in 0..4 {
            w.append(&sample(k, 5)).unwrap();
        }
        w.finish().unwrap();
        let pc2 = read_pc2(&path).unwrap();
        assert_eq!(pc2.num_points, 5);
        assert_eq!(pc2.start_frame, 10.0);
        assert_eq!(pc2.sample_rate, 1.0);
        assert_eq!(pc2.samples.len(), 4);
        for (k, s) in pc2.samples.iter().enumerate() {
            let want: Vec<[f32; 3]> = sample(k, 5)
                .iter()
                .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect();
            assert_eq!(s, &want);
        }
        cleanup(&path);
    }

    #[test]
    fn wrong_length_and_non_finite_are_refused() {
        let path = scratch_file("refuse");
        let mut w = Pc2Writer::create(&path, 3, 0.0, 1.0).unwrap();
        let err = w.append(&sample(0, 2)).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("cache.pc2"), "{err}");
        let mut bad = sample(0, 3);
        bad[1].y = f64::NAN;
        assert_eq!(
            w.append(&bad).unwrap_err().kind(),
            io::ErrorKind::InvalidInput
        );
        bad[1].y = 1e300; // finite f64, infinite as f32
        assert!(w.append(&bad).is_err());
        assert_eq!(w.num_samples(), 0);
        assert_eq!(fs::read(&path).unwrap().len(), 32);
        w.append(&sample(0, 3)).unwrap();
        assert_eq!(read_pc2(&path).unwrap().samples.len(), 1);
        cleanup(&path);
    }

    #[test]
    fn create_replaces_existing_file() {
        let path = scratch_file("replace");
        let mut w = Pc2Writer::create(&path, 1, 0.0, 1.0).unwrap();
        w.append(&sample(0, 1)).unwrap();
        w.finish().unwrap();
        let w = Pc2Writer::create(&path, 4, 2.0, 1.0).unwrap();
        let pc2 = read_pc2(&path).unwrap();
        assert_eq!(pc2.num_points, 4);
        assert!(pc2.samples.is_empty());
        drop(w);
        cleanup(&path);
    }

    #[test]
    fn zero_points() {
        let path = scratch_file("zero");
        let mut w = Pc2Writer::create(&path, 0, 0.0, 1.0).unwrap();
        w.append(&[]).unwrap();
        w.append(&[]).unwrap();
        let pc2 = read_pc2(&path).unwrap();
        assert_eq!(pc2.samples, vec![Vec::<[f32; 3]>::new(); 2]);
        cleanup(&path);
    }

    fn valid_bytes(points: usize, samples: usize) -> Vec<u8> {
        let mut b = header_bytes(points as i32, 0.0, 1.0, samples as i32).to_vec();
        b.extend(std::iter::repeat_n(0u8, points * samples * 12));
        b
    }

    fn parse_err(bytes: &[u8]) -> io::Error {
        parse_pc2(bytes, Path::new("some/anim.pc2")).unwrap_err()
    }

    #[test]
    fn parse_rejects_bad_files() {
        let p = Path::new("some/anim.pc2");
        assert!(parse_pc2(&valid_bytes(3, 2), p).is_ok());

        let e = parse_err(&valid_bytes(3, 2)[..20]);
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("some/anim.pc2"), "{e}");
        assert!(e.to_string().contains("truncated"), "{e}");

        let mut b = valid_bytes(3, 2);
        b[0] = b'X';
        assert!(parse_err(&b).to_string().contains("signature"));

        let mut b = valid_bytes(3, 2);
        b[12..16].copy_from_slice(&2i32.to_le_bytes());
        assert!(parse_err(&b).to_string().contains("version 2"));

        let mut b = valid_bytes(3, 2);
        b[16..20].copy_from_slice(&(-1i32).to_le_bytes());
        assert!(parse_err(&b).to_string().contains("negative"));

        let b = valid_bytes(3, 2);
        let e = parse_err(&b[..b.len() - 1]);
        assert!(e.to_string().contains("truncated"), "{e}");
        assert!(e.to_string().contains("some/anim.pc2"), "{e}");

        let mut b = valid_bytes(3, 2);
        b.extend(std::iter::repeat_n(0u8, 36));
        let e = parse_err(&b);
        assert!(e.to_string().contains("trailing garbage"), "{e}");

        let mut b = valid_bytes(0, 2);
        b.push(1);
        assert!(parse_err(&b).to_string().contains("trailing garbage"));
    }

    #[test]
    fn partial_sample_after_kill_is_ignored() {
        // A writer killed after writing part of sample 3: count still says 2.
        let mut b = valid_bytes(3, 2);
        b.extend(std::iter::repeat_n(7u8, 35));
        let pc2 = parse_pc2(&b, Path::new("x.pc2")).unwrap();
        assert_eq!(pc2.samples.len(), 2);
        assert_eq!(pc2.samples[1], vec![[0.0; 3]; 3]);
    }

    #[test]
    fn read_missing_file_names_it() {
        let path = scratch_file("missing").with_file_name("absent.pc2");
        let e = read_pc2(&path).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound);
        assert!(e.to_string().contains("absent.pc2"));
        cleanup(&path);
    }
}
