//! `pericloth reproduce`: the paper's experiments run with this crate, each written up beside
//! the paper's claim in `DIR/REPORT.md`, with its figures (PNG) and the data behind them (CSV,
//! JSON) in `DIR/<experiment>/`.
//!
//! Every experiment is a module with an [`Info`] and a `run(&Context) -> Result<Section>`,
//! listed once in [`EXPERIMENTS`] (the `experiments!` list below). A [`Section`] carries the
//! paper's claim, what we ran, the figures and data files it wrote and the [`Check`]s: each
//! claim tested on our numbers (computed, never written in by hand). [`run_all`] runs a
//! selection, keeps going past a failed experiment (its section says what failed) and writes
//! the report ([`report`]).
//!
//! Fig. 12 (`fig12`) compares the solver methods of `solver::method`; the reference solution
//! of the relative error of Fig. 4 and 5 is [`reference::reference_potential`] (Newton).
//!
//! Sizes: [`Scale::Quick`] (the whole list in about 12 minutes on two cores), [`Scale::Full`]
//! (the scenes' default quality, hours), [`Scale::Tiny`] (seconds; for the tests).
//!
//! The library prints nothing: progress goes to the context's [`Progress`].

pub mod data;
pub mod measure;
pub mod plot;
pub mod reference;
pub mod report;
pub mod sim;

use crate::error::{Error, Result};
use crate::math::Real;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Declares the experiment modules and [`EXPERIMENTS`] in one list: adding an experiment is
/// one name here (its module defines `INFO` and `run`).
macro_rules! experiments {
    ($($module:ident),* $(,)?) => {
        $(pub mod $module;)*
        /// Every experiment, in report order.
        pub const EXPERIMENTS: &[Experiment] = &[
            $(Experiment { info: $module::INFO, run: $module::run },)*
        ];
    };
}

experiments! {
    fig3,
    fig4,
    fig5,
    fig6,
    fig7,
    fig9,
    fig10,
    fig12,
    perf,
}

/// How large the experiments are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    /// Seconds in all: the tests' size (numbers too coarse to show much).
    Tiny,
    /// `--quick`: about 12 minutes in all on two cores (release build).
    Quick,
    /// The scenes' default quality and longer runs: hours.
    Full,
}

impl Scale {
    /// The name shown in the report.
    pub fn name(self) -> &'static str {
        match self {
            Scale::Tiny => "tiny",
            Scale::Quick => "quick",
            Scale::Full => "full",
        }
    }

    /// One of three values by scale.
    pub fn pick<T>(self, tiny: T, quick: T, full: T) -> T {
        match self {
            Scale::Tiny => tiny,
            Scale::Quick => quick,
            Scale::Full => full,
        }
    }
}

/// Progress of a reproduction, as the caller shows it (the CLI: one bar per experiment).
pub trait Progress: Sync {
    /// Experiment `id` starts.
    fn start(&self, id: &str, title: &str);
    /// The experiment's total work in units (frames, iterations): may be called again.
    fn length(&self, total: u64);
    /// `n` more units done.
    fn advance(&self, n: u64);
    /// What it is doing now.
    fn message(&self, text: &str);
    /// The experiment ended after `seconds`; `outcome` is one line (claims shown, or the error).
    fn finish(&self, id: &str, seconds: Real, outcome: &str);
}

/// A [`Progress`] that shows nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _: &str, _: &str) {}
    fn length(&self, _: u64) {}
    fn advance(&self, _: u64) {}
    fn message(&self, _: &str) {}
    fn finish(&self, _: &str, _: Real, _: &str) {}
}

/// What an experiment gets.
pub struct Context<'a> {
    /// The report directory (`DIR`); an experiment writes into [`Context::dir`].
    pub out_dir: PathBuf,
    /// The size of the runs.
    pub scale: Scale,
    /// Worker threads of the pool the experiments run on.
    pub threads: usize,
    /// Where progress goes.
    pub progress: &'a dyn Progress,
    /// The experiment being run (its id names its directory).
    pub id: &'static str,
}

impl Context<'_> {
    /// `--quick` (or smaller).
    pub fn quick(&self) -> bool {
        self.scale != Scale::Full
    }

    /// The experiment's own directory `DIR/<id>` (created).
    pub fn dir(&self) -> Result<PathBuf> {
        let dir = self.out_dir.join(self.id);
        std::fs::create_dir_all(&dir).map_err(|e| io_error(&dir, e))?;
        Ok(dir)
    }

    /// `DIR/<id>/<name>`, and its path relative to `DIR` (for links in the report).
    pub fn file(&self, name: &str) -> Result<(PathBuf, String)> {
        Ok((self.dir()?.join(name), format!("{}/{name}", self.id)))
    }
}

/// One experiment of the list.
#[derive(Clone, Copy)]
pub struct Experiment {
    /// What it is.
    pub info: Info,
    /// Runs it.
    pub run: fn(&Context) -> Result<Section>,
}

/// The constant description of an experiment.
#[derive(Clone, Copy, Debug)]
pub struct Info {
    /// Short id (`fig5`): `--only`, the directory name.
    pub id: &'static str,
    /// Heading in the report.
    pub title: &'static str,
    /// Rough wall time on two cores at [`Scale::Quick`] and [`Scale::Full`], for the plan the
    /// CLI prints before starting.
    pub estimate: (&'static str, &'static str),
}

/// One claim of the paper tested on our data.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// The claim, in a few words.
    pub claim: String,
    /// Whether our data shows it (`None`: could not be decided, e.g. no data).
    pub shown: Option<bool>,
    /// The numbers that decided it.
    pub evidence: String,
}

impl Check {
    /// A decided check.
    pub fn new(claim: impl Into<String>, shown: bool, evidence: impl Into<String>) -> Check {
        Check {
            claim: claim.into(),
            shown: Some(shown),
            evidence: evidence.into(),
        }
    }

    /// A check that could not be decided.
    pub fn undecided(claim: impl Into<String>, why: impl Into<String>) -> Check {
        Check {
            claim: claim.into(),
            shown: None,
            evidence: why.into(),
        }
    }
}

/// A figure written by an experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// The PNG, relative to the report directory.
    pub image: String,
    /// One line under it.
    pub caption: String,
    /// The data behind it (CSV, JSON), relative to the report directory.
    pub data: Vec<String>,
}

/// What an experiment reports: one section of `REPORT.md`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Section {
    /// The experiment's id.
    pub id: String,
    /// Heading.
    pub title: String,
    /// What the paper shows and claims (Markdown).
    pub paper: String,
    /// What we ran (Markdown).
    pub setup: String,
    /// Results beyond the figures: tables, numbers (Markdown).
    pub body: String,
    /// Figures with their data.
    pub figures: Vec<Figure>,
    /// Data files not behind a figure (relative to the report directory).
    pub data: Vec<String>,
    /// The claims tested.
    pub checks: Vec<Check>,
    /// Wall time of the experiment [s] (set by [`run_all`]).
    pub seconds: Real,
    /// Set when the experiment failed: the error (its other fields may be empty).
    pub error: Option<String>,
}

impl Section {
    /// An empty section for `info`.
    pub fn new(info: &Info) -> Section {
        Section {
            id: info.id.to_string(),
            title: info.title.to_string(),
            ..Default::default()
        }
    }

    /// One line: how many claims are shown.
    pub fn outcome(&self) -> String {
        if let Some(e) = &self.error {
            return format!("failed: {e}");
        }
        let shown = self.checks.iter().filter(|c| c.shown == Some(true)).count();
        let undecided = self.checks.iter().filter(|c| c.shown.is_none()).count();
        let mut s = format!("{shown}/{} claims shown", self.checks.len());
        if undecided > 0 {
            s.push_str(&format!(" ({undecided} undecided)"));
        }
        s
    }
}

/// What [`run_all`] ran.
#[derive(Clone, Debug)]
pub struct Reproduction {
    /// The sections, in the order of [`EXPERIMENTS`].
    pub sections: Vec<Section>,
    /// Total wall time [s].
    pub seconds: Real,
    /// `DIR/REPORT.md`.
    pub report: PathBuf,
}

/// The experiments named in `only` (all when empty), in list order; an unknown id is an error
/// naming the known ones.
pub fn select(only: &[String]) -> Result<Vec<Experiment>> {
    for id in only {
        if !EXPERIMENTS.iter().any(|e| e.info.id == id) {
            return Err(Error::Scene(format!(
                "unknown experiment `{id}` (known: {})",
                EXPERIMENTS
                    .iter()
                    .map(|e| e.info.id)
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    Ok(EXPERIMENTS
        .iter()
        .filter(|e| only.is_empty() || only.iter().any(|o| o == e.info.id))
        .copied()
        .collect())
}

/// Runs `experiments` into `out_dir` on the current rayon pool and writes `REPORT.md`
/// (after every experiment, so that an interrupted full run leaves a report of what ran).
pub fn run_all(
    experiments: &[Experiment],
    out_dir: &Path,
    scale: Scale,
    progress: &dyn Progress,
) -> Result<Reproduction> {
    let started = Instant::now();
    std::fs::create_dir_all(out_dir).map_err(|e| io_error(out_dir, e))?;
    let threads = rayon::current_num_threads();
    let mut sections = Vec::new();
    let mut report_path = out_dir.join(report::FILE_NAME);
    for e in experiments {
        let ctx = Context {
            out_dir: out_dir.to_path_buf(),
            scale,
            threads,
            progress,
            id: e.info.id,
        };
        progress.start(e.info.id, e.info.title);
        let clock = Instant::now();
        let mut section = match (e.run)(&ctx) {
            Ok(s) => s,
            Err(err) => Section {
                error: Some(err.to_string()),
                ..Section::new(&e.info)
            },
        };
        section.seconds = clock.elapsed().as_secs_f64();
        progress.finish(e.info.id, section.seconds, &section.outcome());
        sections.push(section);
        let meta = report::Meta {
            scale,
            threads,
            seconds: started.elapsed().as_secs_f64(),
            complete: sections.len() == experiments.len(),
        };
        report_path = report::write(out_dir, &sections, &meta)?;
    }
    if experiments.is_empty() {
        let meta = report::Meta {
            scale,
            threads,
            seconds: 0.0,
            complete: true,
        };
        report_path = report::write(out_dir, &sections, &meta)?;
    }
    Ok(Reproduction {
        sections,
        seconds: started.elapsed().as_secs_f64(),
        report: report_path,
    })
}

/// An output error on `path`.
pub(crate) fn io_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output(crate::io::IoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
