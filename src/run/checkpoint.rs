//! Checkpoints of a run (`DIR/checkpoint.bin`), written atomically after every written frame,
//! so that `pericloth run --resume DIR` continues a stopped run from its last frame with
//! everything the next step needs: the [`State`](crate::model::State) (positions, velocities,
//! time), the frame index, and the solver's [`PersistentState`] (descent α, Chebyshev ρ,
//! `newton-pcg`'s previous velocities, BDF2's previous positions,
//! self-contact's broad phase, certified configuration and distance bounds). All floats are
//! stored as their IEEE-754 bits, so the resumed frames match an uninterrupted run bit for bit.
//!
//! **Format** (little-endian):
//!
//! | bytes | field |
//! | --- | --- |
//! | 8 | magic `PERICKPT` |
//! | 4 | format version ([`FORMAT_VERSION`]) |
//! | 8 | payload length |
//! | … | payload |
//! | 8 | FNV-1a 64 of the payload |
//!
//! Payload: scene hash (u64, [`scene_hash`] of the resolved scene), frame, target frames,
//! mesh format (u8), certify (u8), strings (u64 length + UTF-8) for the scene's base
//! directory, the pericloth version and git commit that wrote it; time (f64); vertex count,
//! positions and velocities (3 × f64 each); descent α, Chebyshev ρ; previous-velocities flag
//! (u8: 0 none, 1 velocities, 2 velocities and positions) and when set `newton-pcg`'s
//! velocities at the last step's start (3 × f64 per vertex), then with 2 BDF2's positions
//! there and that step's correction `y − ỹ` (3 × f64 per vertex each);
//! self-contact flag (u8) and
//! when set: query boxes (6 × f64 per vertex), the membrane count and per membrane the mean
//! its boxes are relative to (3 × f64), the frame budget (f64), pair count and per pair
//! kind (u8), 4 vertices (u32), thickness, support, separation, friction, weight (f64),
//! clearance and drift at clearance per pair (f64), drift per vertex (f64), certified
//! positions (3 × f64 per vertex), `G` and the drift since it (f64), and the inner barrier's
//! continuation gap (f64; version 4).
//!
//! Reading never panics: a missing file, a wrong magic or version, a truncated or altered
//! payload (checksum), impossible counts or non-finite positions are errors naming the file
//! and what is wrong.

use crate::contact::barrier::Barrier;
use crate::contact::grid::Aabb;
use crate::contact::pairs::{ContactPair, PairKind};
use crate::error::{Error, Result};
use crate::io::{write_atomic, IoError, MeshFormat};
use crate::math::{Real, Vec3};
use crate::solver::self_contact::SelfContactState;
use crate::solver::PersistentState;
use std::path::{Path, PathBuf};

/// File name of the checkpoint inside an output directory.
pub const CHECKPOINT_FILE_NAME: &str = "checkpoint.bin";
/// The checkpoint format this program writes and reads.
pub const FORMAT_VERSION: u32 = 4;
const MAGIC: &[u8; 8] = b"PERICKPT";
const HEADER_LEN: usize = 8 + 4 + 8;

/// Everything a run needs to continue after `frame` (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// [`scene_hash`] of the resolved scene the run simulates.
    pub scene_hash: u64,
    /// The last frame written (its mesh, point cache sample and stats line are on disk).
    pub frame: usize,
    /// The frame count the run was asked for (what `--resume` continues to by default).
    pub target_frames: usize,
    /// Mesh format of the frame files.
    pub format: MeshFormat,
    /// Whether stats lines carry the certificate (`run --certify`).
    pub certify: bool,
    /// Where the scene's relative mesh paths are looked up.
    pub base_dir: PathBuf,
    /// The pericloth version and git commit that wrote the checkpoint.
    pub version: String,
    /// See `version`.
    pub commit: String,
    /// Simulated time after `frame` [s].
    pub time: Real,
    /// Positions after `frame`.
    pub positions: Vec<Vec3>,
    /// Velocities after `frame`.
    pub velocities: Vec<Vec3>,
    /// The solver's state across steps.
    pub solver: PersistentState,
}

/// FNV-1a 64 of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The hash of a resolved scene that a checkpoint records: FNV-1a 64 of its TOML once parsed
/// and written again without the `[provenance]` table (so a scene file's provenance, formatting
/// and comments do not change it; any value does).
pub fn scene_hash(resolved: &str) -> u64 {
    match resolved.parse::<toml::Table>() {
        Ok(mut table) => {
            table.remove(crate::scene::PROVENANCE_KEY);
            match toml::to_string(&table) {
                Ok(text) => fnv1a(text.as_bytes()),
                Err(_) => fnv1a(resolved.as_bytes()),
            }
        }
        Err(_) => fnv1a(resolved.as_bytes()),
    }
}

fn format_code(f: MeshFormat) -> u8 {
    match f {
        MeshFormat::Ply => 0,
        MeshFormat::PlyAscii => 1,
        MeshFormat::Obj => 2,
    }
}

struct Out(Vec<u8>);

impl Out {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: Real) {
        self.0.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    fn vec3(&mut self, v: Vec3) {
        self.f64(v.x);
        self.f64(v.y);
        self.f64(v.z);
    }
    fn vec3s(&mut self, v: &[Vec3]) {
        v.iter().for_each(|&p| self.vec3(p));
    }
    fn f64s(&mut self, v: &[Real]) {
        v.iter().for_each(|&x| self.f64(x));
    }
    fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.0.extend_from_slice(s.as_bytes());
    }
}

/// The bytes of `checkpoint` (module docs).
pub fn encode(c: &Checkpoint) -> Vec<u8> {
    let mut p = Out(Vec::new());
    p.u64(c.scene_hash);
    p.u64(c.frame as u64);
    p.u64(c.target_frames as u64);
    p.u8(format_code(c.format));
    p.u8(u8::from(c.certify));
    p.str(&c.base_dir.to_string_lossy());
    p.str(&c.version);
    p.str(&c.commit);
    p.f64(c.time);
    p.u64(c.positions.len() as u64);
    p.vec3s(&c.positions);
    p.vec3s(&c.velocities);
    p.f64(c.solver.descent_step);
    p.f64(c.solver.chebyshev_rho);
    let history = &c.solver;
    let flag = match (
        history.previous_velocities.is_empty(),
        history.previous_positions.is_empty(),
    ) {
        (true, _) => 0,
        (false, true) => 1,
        (false, false) => 2,
    };
    p.u8(flag);
    if flag > 0 {
        p.vec3s(&history.previous_velocities);
    }
    if flag == 2 {
        p.vec3s(&history.previous_positions);
        p.vec3s(&history.previous_correction);
    }
    match &c.solver.self_contact {
        None => p.u8(0),
        Some(s) => {
            p.u8(1);
            for b in &s.boxes {
                p.vec3(b.min);
                p.vec3(b.max);
            }
            p.u64(s.query_mean.len() as u64);
            p.vec3s(&s.query_mean);
            p.f64(s.frame_budget);
            p.u64(s.pairs.len() as u64);
            for pair in &s.pairs {
                p.u8(match pair.kind {
                    PairKind::VertexTriangle => 0,
                    PairKind::EdgeEdge => 1,
                });
                pair.vertices.iter().for_each(|&v| p.u32(v));
                p.f64(pair.barrier.thickness);
                p.f64(pair.barrier.support);
                p.f64(pair.barrier.separation);
                p.f64(pair.friction);
                p.f64(pair.weight);
            }
            p.f64s(&s.clearance);
            p.f64s(&s.drift_at_clearance);
            p.f64s(&s.drift);
            p.vec3s(&s.safe);
            p.f64(s.global_slack);
            p.f64(s.drift_since_slack);
            p.f64(s.inner_gap);
        }
    }
    let payload = p.0;
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&fnv1a(&payload).to_le_bytes());
    out
}

struct In<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> In<'a> {
    fn take(&mut self, n: usize, what: &str) -> std::result::Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| format!("ends inside the {what} (payload byte {})", self.at))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self, what: &str) -> std::result::Result<u8, String> {
        Ok(self.take(1, what)?[0])
    }
    fn u32(&mut self, what: &str) -> std::result::Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self, what: &str) -> std::result::Result<u64, String> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn f64(&mut self, what: &str) -> std::result::Result<Real, String> {
        Ok(Real::from_bits(self.u64(what)?))
    }
    fn vec3(&mut self, what: &str) -> std::result::Result<Vec3, String> {
        Ok(Vec3::new(self.f64(what)?, self.f64(what)?, self.f64(what)?))
    }
    /// A count of items of `size` bytes each that must fit in what is left.
    fn count(&mut self, size: usize, what: &str) -> std::result::Result<usize, String> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.checked_mul(size as u64).is_none_or(|b| b > left) {
            return Err(format!("claims {n} {what}, more than the file holds"));
        }
        Ok(n as usize)
    }
    fn vec3s(&mut self, n: usize, what: &str) -> std::result::Result<Vec<Vec3>, String> {
        (0..n).map(|_| self.vec3(what)).collect()
    }
    fn f64s(&mut self, n: usize, what: &str) -> std::result::Result<Vec<Real>, String> {
        (0..n).map(|_| self.f64(what)).collect()
    }
    fn str(&mut self, what: &str) -> std::result::Result<String, String> {
        let n = self.count(1, what)?;
        String::from_utf8(self.take(n, what)?.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }
}

/// Parses checkpoint bytes (module docs); the message says what is wrong.
pub fn decode(bytes: &[u8]) -> std::result::Result<Checkpoint, String> {
    if bytes.len() < HEADER_LEN + 8 {
        return Err(format!(
            "{} bytes, too short for a checkpoint (is it truncated?)",
            bytes.len()
        ));
    }
    if &bytes[..8] != MAGIC {
        return Err("not a pericloth checkpoint (wrong signature)".into());
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != FORMAT_VERSION {
        return Err(format!(
            "checkpoint format version {version}; this pericloth reads version {FORMAT_VERSION}"
        ));
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[12..20]);
    let len = u64::from_le_bytes(len);
    let expected = (bytes.len() - HEADER_LEN - 8) as u64;
    if len != expected {
        return Err(format!(
            "the header announces {len} payload bytes, the file has {expected} (truncated or \
             appended to)"
        ));
    }
    let payload = &bytes[HEADER_LEN..bytes.len() - 8];
    let mut sum = [0u8; 8];
    sum.copy_from_slice(&bytes[bytes.len() - 8..]);
    if u64::from_le_bytes(sum) != fnv1a(payload) {
        return Err("checksum mismatch: the file is corrupt".into());
    }
    let mut r = In {
        bytes: payload,
        at: 0,
    };
    let scene_hash = r.u64("scene hash")?;
    let frame = r.u64("frame")? as usize;
    let target_frames = r.u64("target frames")? as usize;
    let format = match r.u8("mesh format")? {
        0 => MeshFormat::Ply,
        1 => MeshFormat::PlyAscii,
        2 => MeshFormat::Obj,
        other => return Err(format!("unknown mesh format code {other}")),
    };
    let certify = r.u8("certify flag")? != 0;
    let base_dir = PathBuf::from(r.str("base directory")?);
    let version = r.str("version")?;
    let commit = r.str("commit")?;
    let time = r.f64("time")?;
    let n = r.count(48, "vertices")?;
    let positions = r.vec3s(n, "positions")?;
    let velocities = r.vec3s(n, "velocities")?;
    if let Some(v) = positions
        .iter()
        .chain(&velocities)
        .position(|p| !p.is_finite())
    {
        return Err(format!(
            "{} of vertex {} is not finite",
            if v < n {
                "the position"
            } else {
                "the velocity"
            },
            v % n.max(1)
        ));
    }
    if !time.is_finite() {
        return Err(format!("time {time} is not finite"));
    }
    let descent_step = r.f64("descent step")?;
    let chebyshev_rho = r.f64("Chebyshev rho")?;
    let flag = r.u8("previous-velocities flag")?;
    let (previous_velocities, previous_positions, previous_correction) = match flag {
        0 => (Vec::new(), Vec::new(), Vec::new()),
        1 => (r.vec3s(n, "previous velocities")?, Vec::new(), Vec::new()),
        2 => (
            r.vec3s(n, "previous velocities")?,
            r.vec3s(n, "previous positions")?,
            r.vec3s(n, "previous corrections")?,
        ),
        other => return Err(format!("unknown previous-velocities flag {other}")),
    };
    if let Some(j) = previous_velocities.iter().position(|v| !v.is_finite()) {
        return Err(format!("the previous velocity of vertex {j} is not finite"));
    }
    for (what, values) in [
        ("previous position", &previous_positions),
        ("previous correction", &previous_correction),
    ] {
        if let Some(j) = values.iter().position(|v| !v.is_finite()) {
            return Err(format!("the {what} of vertex {j} is not finite"));
        }
    }
    let self_contact = match r.u8("self-contact flag")? {
        0 => None,
        1 => {
            let mut boxes = Vec::with_capacity(n);
            for _ in 0..n {
                let min = r.vec3("query boxes")?;
                let max = r.vec3("query boxes")?;
                boxes.push(Aabb { min, max });
            }
            let frames = r.count(24, "query means")?;
            let query_mean = r.vec3s(frames, "query means")?;
            let frame_budget = r.f64("frame budget")?;
            let count = r.count(1 + 16 + 40, "contact pairs")?;
            let mut pairs = Vec::with_capacity(count);
            for _ in 0..count {
                let kind = match r.u8("contact pairs")? {
                    0 => PairKind::VertexTriangle,
                    1 => PairKind::EdgeEdge,
                    other => return Err(format!("unknown contact pair kind {other}")),
                };
                let mut vertices = [0u32; 4];
                for v in &mut vertices {
                    *v = r.u32("contact pairs")?;
                }
                let barrier = Barrier {
                    thickness: r.f64("contact pairs")?,
                    support: r.f64("contact pairs")?,
                    separation: r.f64("contact pairs")?,
                };
                pairs.push(ContactPair {
                    kind,
                    vertices,
                    barrier,
                    friction: r.f64("contact pairs")?,
                    weight: r.f64("contact pairs")?,
                });
            }
            Some(SelfContactState {
                boxes,
                query_mean,
                frame_budget,
                clearance: r.f64s(count, "pair clearances")?,
                drift_at_clearance: r.f64s(count, "pair drifts")?,
                drift: r.f64s(n, "vertex drifts")?,
                safe: r.vec3s(n, "certified positions")?,
                global_slack: r.f64("global slack")?,
                drift_since_slack: r.f64("drift since slack")?,
                inner_gap: r.f64("inner barrier gap")?,
                pairs,
            })
        }
        other => return Err(format!("unknown self-contact flag {other}")),
    };
    if r.at != payload.len() {
        return Err(format!(
            "{} bytes left over after the checkpoint's data",
            payload.len() - r.at
        ));
    }
    Ok(Checkpoint {
        scene_hash,
        frame,
        target_frames,
        format,
        certify,
        base_dir,
        version,
        commit,
        time,
        positions,
        velocities,
        solver: PersistentState {
            descent_step,
            chebyshev_rho,
            previous_velocities,
            previous_positions,
            previous_correction,
            self_contact,
        },
    })
}

/// Writes `checkpoint` to `dir/checkpoint.bin` atomically.
pub fn write(dir: &Path, checkpoint: &Checkpoint) -> Result<(), IoError> {
    let path = dir.join(CHECKPOINT_FILE_NAME);
    write_atomic(&path, &encode(checkpoint)).map_err(|e| IoError::Write {
        path,
        message: crate::io::atomic::os_message(&e),
    })
}

/// Reads `dir/checkpoint.bin`; the error names the file and what is wrong.
pub fn read(dir: &Path) -> Result<Checkpoint> {
    let path = dir.join(CHECKPOINT_FILE_NAME);
    let bytes = std::fs::read(&path).map_err(|e| {
        let why = if e.kind() == std::io::ErrorKind::NotFound {
            format!(
                "no checkpoint: {} is not the output directory of a pericloth run (or the \
                 run was made by a version without checkpoints)",
                dir.display()
            )
        } else {
            e.to_string()
        };
        Error::Output(IoError::Read {
            path: path.clone(),
            message: why,
        })
    })?;
    decode(&bytes).map_err(|message| Error::Output(IoError::Read { path, message }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(self_contact: bool) -> Checkpoint {
        let n = 3;
        let positions: Vec<Vec3> = (0..n).map(|i| Vec3::new(i as Real, 0.1, -0.3)).collect();
        Checkpoint {
            scene_hash: 0x1234_5678_9abc_def0,
            frame: 7,
            target_frames: 20,
            format: MeshFormat::PlyAscii,
            certify: true,
            base_dir: PathBuf::from("/some/dir"),
            version: "0.1.0".into(),
            commit: "abc".into(),
            time: 7.0 / 30.0,
            velocities: positions.iter().map(|p| *p * 1e-17).collect(),
            positions: positions.clone(),
            solver: PersistentState {
                descent_step: 0.7,
                chebyshev_rho: 0.95,
                previous_velocities: positions.iter().map(|p| *p * 0.5).collect(),
                previous_positions: positions.iter().map(|p| *p * 0.25).collect(),
                previous_correction: positions.iter().map(|p| *p * 1e-7).collect(),
                self_contact: self_contact.then(|| SelfContactState {
                    boxes: positions
                        .iter()
                        .map(|&p| Aabb {
                            min: p - Vec3::ONE,
                            max: p + Vec3::ONE,
                        })
                        .collect(),
                    query_mean: vec![Vec3::new(1.0, 0.1, -0.3), Vec3::new(0.0, 2.0, 0.5)],
                    frame_budget: 0.01,
                    pairs: vec![ContactPair {
                        kind: PairKind::EdgeEdge,
                        vertices: [0, 1, 2, 0],
                        barrier: Barrier {
                            thickness: 1e-3,
                            support: 2e-3,
                            separation: 0.1,
                        },
                        friction: 0.3,
                        weight: 12.5,
                    }],
                    safe: positions.clone(),
                    clearance: vec![0.25],
                    drift_at_clearance: vec![1e-9],
                    drift: vec![0.0, 1e-300, 3.0],
                    global_slack: Real::NEG_INFINITY,
                    drift_since_slack: 0.5,
                    inner_gap: 0.005,
                }),
            },
        }
    }

    #[test]
    fn round_trip_is_exact() {
        for contact in [false, true] {
            let c = sample(contact);
            let back = decode(&encode(&c)).unwrap();
            assert_eq!(back, c);
            assert_eq!(back.time.to_bits(), c.time.to_bits());
        }
    }

    #[test]
    fn damaged_files_are_errors_not_panics() {
        let bytes = encode(&sample(true));
        // every truncation
        for len in 0..bytes.len() {
            assert!(decode(&bytes[..len]).is_err(), "truncated to {len}");
        }
        // every single flipped byte
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            assert!(decode(&b).is_err(), "byte {i} altered");
        }
        // another format version (version 1 had one query mean for all membranes, version 2
        // no previous velocities, version 3 no inner barrier gap)
        for version in [1u8, 2, 3, 5] {
            let mut other = bytes.clone();
            other[8] = version;
            assert!(decode(&other)
                .unwrap_err()
                .contains(&format!("version {version}")));
        }
        assert!(decode(b"PERICKPT garbage garbage").is_err());
        let mut long = bytes.clone();
        long.push(0);
        assert!(decode(&long).unwrap_err().contains("announces"));
    }

    #[test]
    fn scene_hash_ignores_provenance_and_formatting() {
        let a = "name = \"x\"\n[solver]\ntime_step = 0.001\n";
        let b =
            "name = \"x\"\n\n[solver]\ntime_step = 1e-3 # comment\n\n[provenance]\nthreads = 2\n";
        let c = "name = \"x\"\n[solver]\ntime_step = 0.002\n";
        assert_eq!(scene_hash(a), scene_hash(b));
        assert_ne!(scene_hash(a), scene_hash(c));
    }
}
