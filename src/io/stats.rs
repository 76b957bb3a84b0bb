//! Per-frame statistics, one JSON object per line in `stats.jsonl`.
//!
//! [`StatsLog`] keeps every line in memory and rewrites the whole file atomically on each
//! [`StatsLog::push`], so the file on disk is always a complete JSON-lines document (never a
//! half-written last line). Rewriting costs O(frames) per push, which is negligible next to a
//! simulation frame for the few thousand frames of a typical run.
//!
//! Non-finite numbers (NaN, ±∞) are refused with an error naming the field: JSON cannot hold
//! them, and a NaN in the stats means the simulation has already gone wrong.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use super::atomic::{os_message, write_atomic};
use super::frames::IoError;

/// Conventional file name of the statistics log inside an output directory.
pub const STATS_FILE_NAME: &str = "stats.jsonl";

/// Statistics of one output frame. Serialized as one flat JSON object.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct FrameStats {
    /// Output frame index.
    pub frame: usize,
    /// Simulated time at the end of the frame, in seconds.
    pub time: f64,
    /// Wall-clock time spent computing the frame, in milliseconds.
    pub wall_ms: f64,
    /// Time steps taken during the frame.
    pub steps: usize,
    /// Solver iterations summed over the frame's steps.
    pub iterations: usize,
    /// Solver residual at the end of the frame's last step.
    pub residual: f64,
    /// Kinetic energy at the end of the frame.
    pub kinetic_energy: f64,
    /// Elastic energy at the end of the frame.
    pub elastic_energy: f64,
    /// Lowest vertex height (z) at the end of the frame.
    pub min_height: f64,
    /// Largest edge stretch ratio at the end of the frame.
    pub max_stretch: f64,
    /// Additional keys (for example contact counters), written at the top level of the line.
    /// They must not reuse the name of a field above.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl FrameStats {
    /// Names of the fixed fields, as they appear in the JSON line.
    pub const FIELD_NAMES: [&'static str; 10] = [
        "frame",
        "time",
        "wall_ms",
        "steps",
        "iterations",
        "residual",
        "kinetic_energy",
        "elastic_energy",
        "min_height",
        "max_stretch",
    ];

    /// The first non-finite number in the stats, as `(field name, value)`. Numbers nested in
    /// `extra` are named by their path, e.g. `contacts.depth[2]`.
    pub fn first_non_finite(&self) -> Option<(String, f64)> {
        let fixed = [
            ("time", self.time),
            ("wall_ms", self.wall_ms),
            ("residual", self.residual),
            ("kinetic_energy", self.kinetic_energy),
            ("elastic_energy", self.elastic_energy),
            ("min_height", self.min_height),
            ("max_stretch", self.max_stretch),
        ];
        if let Some((name, v)) = fixed.into_iter().find(|(_, v)| !v.is_finite()) {
            return Some((name.to_string(), v));
        }
        self.extra
            .iter()
            .find_map(|(k, v)| non_finite_in(v, k.clone()))
    }

    /// Serializes to one JSON line (without the newline), after checking that every number is
    /// finite and that no `extra` key shadows a fixed field. `path` names the log in errors.
    pub fn to_json_line(&self, path: &Path) -> Result<String, IoError> {
        if let Some((field, value)) = self.first_non_finite() {
            return Err(IoError::NonFiniteStat {
                path: path.to_path_buf(),
                frame: self.frame,
                field,
                value,
            });
        }
        if let Some(key) = self
            .extra
            .keys()
            .find(|k| Self::FIELD_NAMES.contains(&k.as_str()))
        {
            return Err(IoError::ReservedStatsKey {
                path: path.to_path_buf(),
                frame: self.frame,
                key: key.clone(),
            });
        }
        serde_json::to_string(self).map_err(|e| IoError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}

/// serde_json numbers are finite (it turns NaN and infinities into `null` when a `Value` is
/// built), unless it is built with unusual features; check anyway so the guarantee does not
/// depend on that.
fn non_finite_in(v: &Value, name: String) -> Option<(String, f64)> {
    match v {
        Value::Number(n) => n
            .as_f64()
            .filter(|x| !x.is_finite())
            .map(|x| (name.clone(), x)),
        Value::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, item)| non_finite_in(item, format!("{name}[{i}]"))),
        Value::Object(map) => map
            .iter()
            .find_map(|(k, item)| non_finite_in(item, format!("{name}.{k}"))),
        _ => None,
    }
}

/// The `stats.jsonl` log of a run: every pushed line kept in memory, the file rewritten
/// atomically on each push.
#[derive(Debug)]
pub struct StatsLog {
    path: PathBuf,
    lines: Vec<String>,
}

impl StatsLog {
    /// Starts a new, empty log at `path` (typically `DIR/stats.jsonl`), replacing any file there.
    /// The parent directory must exist.
    pub fn create(path: &Path) -> Result<Self, IoError> {
        let log = Self {
            path: path.to_path_buf(),
            lines: Vec::new(),
        };
        log.rewrite()?;
        Ok(log)
    }

    /// Starts a new log at `dir/stats.jsonl`.
    pub fn create_in(dir: &Path) -> Result<Self, IoError> {
        Self::create(&dir.join(STATS_FILE_NAME))
    }

    /// Continues the log at `path` after frame `last_frame` (`run --resume`): keeps its lines of
    /// frames `0..=last_frame`, which must be there in order, drops the later ones and rewrites
    /// the file. Fails, naming the file, when a line is not JSON or a frame is missing.
    pub fn resume(path: &Path, last_frame: usize) -> Result<Self, IoError> {
        let read_error = |message: String| IoError::Read {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| read_error(e.to_string()))?;
        let mut lines = Vec::with_capacity(last_frame + 1);
        for (i, line) in text.lines().filter(|l| !l.trim().is_empty()).enumerate() {
            if lines.len() == last_frame + 1 {
                break;
            }
            let frame = serde_json::from_str::<Value>(line)
                .ok()
                .and_then(|v| v.get("frame").and_then(Value::as_u64));
            if frame != Some(i as u64) {
                return Err(read_error(format!(
                    "line {} is not the statistics of frame {i}",
                    i + 1
                )));
            }
            lines.push(line.to_string());
        }
        if lines.len() != last_frame + 1 {
            return Err(read_error(format!(
                "has the statistics of {} frames, the checkpoint is at frame {last_frame}",
                lines.len()
            )));
        }
        let log = Self {
            path: path.to_path_buf(),
            lines,
        };
        log.rewrite()?;
        Ok(log)
    }

    /// Appends the line for `stats` and rewrites the file.
    ///
    /// Refuses, writing nothing and keeping nothing, stats with a non-finite number
    /// ([`IoError::NonFiniteStat`], naming the field) or an `extra` key that shadows a fixed
    /// field ([`IoError::ReservedStatsKey`]). If only the write fails ([`IoError::Write`]), the
    /// line is kept and will be in the file after the next successful push.
    pub fn push(&mut self, stats: &FrameStats) -> Result<(), IoError> {
        let line = stats.to_json_line(&self.path)?;
        self.lines.push(line);
        self.rewrite()
    }

    fn rewrite(&self) -> Result<(), IoError> {
        let len: usize = self.lines.iter().map(|l| l.len() + 1).sum();
        let mut bytes = Vec::with_capacity(len);
        for line in &self.lines {
            bytes.extend_from_slice(line.as_bytes());
            bytes.push(b'\n');
        }
        write_atomic(&self.path, &bytes).map_err(|e| IoError::Write {
            path: self.path.clone(),
            message: os_message(&e),
        })
    }

    /// Path of the log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The JSON lines pushed so far, without newlines.
    pub fn lines(&self) -> &[String] {
        &self.lines
    }

    /// Number of lines pushed so far.
    pub fn len(&self) -> usize {
        self.lines.len()
    }

    /// Whether nothing has been pushed yet.
    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }
}

/// Reads a `stats.jsonl` file back, one [`FrameStats`] per non-empty line.
pub fn read_stats(path: &Path) -> Result<Vec<FrameStats>, IoError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| IoError::Read {
                path: path.to_path_buf(),
                message: format!("line {}: {e}", i + 1),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    fn scratch_dir(name: &str) -> PathBuf {
        crate::io::scratch_dir("stats", name)
    }

    fn stats(frame: usize) -> FrameStats {
        FrameStats {
            frame,
            time: frame as f64 / 30.0,
            wall_ms: 12.5,
            steps: 4,
            iterations: 40,
            residual: 1e-7,
            kinetic_energy: 0.5,
            elastic_energy: 0.25,
            min_height: -0.01,
            max_stretch: 1.05,
            extra: Map::new(),
        }
    }

    #[test]
    fn field_names_match_serialization() {
        let v = serde_json::to_value(stats(0)).unwrap();
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        keys.sort();
        let mut names = FrameStats::FIELD_NAMES.to_vec();
        names.sort();
        assert_eq!(keys, names);
    }

    #[test]
    fn every_float_field_is_checked() {
        type Setter = fn(&mut FrameStats);
        let setters: [(&str, Setter); 7] = [
            ("time", |s| s.time = f64::NAN),
            ("wall_ms", |s| s.wall_ms = f64::INFINITY),
            ("residual", |s| s.residual = f64::NAN),
            ("kinetic_energy", |s| s.kinetic_energy = f64::NEG_INFINITY),
            ("elastic_energy", |s| s.elastic_energy = f64::NAN),
            ("min_height", |s| s.min_height = f64::NAN),
            ("max_stretch", |s| s.max_stretch = f64::INFINITY),
        ];
        for (name, set) in setters {
            let mut s = stats(3);
            set(&mut s);
            let (field, _) = s.first_non_finite().unwrap();
            assert_eq!(field, name);
            let err = s.to_json_line(Path::new("out/stats.jsonl")).unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains(name) && msg.contains("stats.jsonl"), "{msg}");
        }
        assert!(stats(3).first_non_finite().is_none());
    }

    #[test]
    fn push_rejects_nan_and_keeps_file() {
        let dir = scratch_dir("nan");
        let mut log = StatsLog::create_in(&dir).unwrap();
        assert_eq!(fs::read(log.path()).unwrap(), b"");
        log.push(&stats(0)).unwrap();
        let before = fs::read(log.path()).unwrap();
        let mut bad = stats(1);
        bad.residual = f64::NAN;
        match log.push(&bad) {
            Err(IoError::NonFiniteStat { field, frame, .. }) => {
                assert_eq!(field, "residual");
                assert_eq!(frame, 1);
            }
            other => panic!("expected NonFiniteStat, got {other:?}"),
        }
        assert_eq!(log.len(), 1);
        assert_eq!(fs::read(log.path()).unwrap(), before);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn reserved_extra_key_is_refused() {
        let mut s = stats(2);
        s.extra.insert("frame".into(), Value::from(9));
        match s.to_json_line(Path::new("s.jsonl")) {
            Err(IoError::ReservedStatsKey { key, .. }) => assert_eq!(key, "frame"),
            other => panic!("expected ReservedStatsKey, got {other:?}"),
        }
    }

    #[test]
    fn nested_extra_values_pass_and_nan_cannot_enter_extra() {
        let mut s = stats(0);
        s.extra.insert(
            "contacts".into(),
            serde_json::json!({"count": 3, "depth": [0.5, 1e-3]}),
        );
        assert!(s.first_non_finite().is_none());
        // serde_json has no NaN: converting one gives null, which is what would be written.
        s.extra.insert("nan".into(), Value::from(f64::NAN));
        let line = s.to_json_line(Path::new("s.jsonl")).unwrap();
        assert!(line.contains("\"nan\":null"), "{line}");
        assert!(!line.contains("NaN"));
    }

    #[test]
    fn lines_are_json_objects_with_flattened_extra() {
        let dir = scratch_dir("lines");
        let mut log = StatsLog::create(&dir.join("stats.jsonl")).unwrap();
        for f in 0..3 {
            let mut s = stats(f);
            s.extra.insert("contacts".into(), Value::from(f * 10));
            log.push(&s).unwrap();
        }
        let text = fs::read_to_string(log.path()).unwrap();
        assert_eq!(text.lines().count(), 3);
        assert!(text.ends_with('\n'));
        for (f, line) in text.lines().enumerate() {
            let v: Value = serde_json::from_str(line).unwrap();
            assert_eq!(v["frame"], Value::from(f));
            assert_eq!(v["contacts"], Value::from(f * 10));
            assert!(v.get("extra").is_none());
        }
        let back = read_stats(log.path()).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back[2].extra["contacts"], Value::from(20));
        assert_eq!(back[1].time, 1.0 / 30.0);
        let mut want = stats(1);
        want.extra.insert("contacts".into(), Value::from(10));
        assert_eq!(back[1], want);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn create_replaces_old_log() {
        let dir = scratch_dir("replace");
        let path = dir.join("stats.jsonl");
        fs::write(&path, "old junk\n").unwrap();
        let log = StatsLog::create(&path).unwrap();
        assert!(log.is_empty());
        assert_eq!(fs::read_to_string(&path).unwrap(), "");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn read_stats_reports_bad_line() {
        let dir = scratch_dir("bad");
        let path = dir.join("stats.jsonl");
        fs::write(&path, "{\"frame\": 1}\n").unwrap();
        let err = read_stats(&path).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("stats.jsonl") && msg.contains("line 1"),
            "{msg}"
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}
