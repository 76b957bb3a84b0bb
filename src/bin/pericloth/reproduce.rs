//! `pericloth reproduce`: runs the paper's experiments (`pericloth::reproduce`) and writes
//! DIR/REPORT.md; a progress bar per experiment.

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use pericloth::reproduce::{self, Progress, Scale};
use std::path::PathBuf;
use std::sync::Mutex;

#[derive(Args)]
pub struct ReproduceArgs {
    /// Output directory: REPORT.md, and one folder per experiment with its PNG figures and
    /// their data (CSV, JSON).
    #[arg(long, value_name = "DIR", required_unless_present = "list")]
    out: Option<PathBuf>,
    /// Small meshes and short runs: all experiments in about 12 minutes on two cores
    /// (release build). Without it the scenes run at their default quality: hours.
    #[arg(long)]
    quick: bool,
    /// Test size: seconds, numbers too coarse to show much (for the test suite).
    #[arg(long, hide = true, conflicts_with = "quick")]
    tiny: bool,
    /// Run only these experiments, e.g. `--only fig5,fig7` (see --list).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    only: Vec<String>,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
    /// List the experiments with their expected wall time, and exit.
    #[arg(long)]
    list: bool,
}

/// One bar per experiment, left on screen with its outcome when it ends.
struct Bars {
    current: Mutex<Option<ProgressBar>>,
    quiet: bool,
}

impl Progress for Bars {
    fn start(&self, id: &str, title: &str) {
        let bar = if self.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(1)
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>6} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.set_prefix(id.to_string());
        bar.set_message(title.to_string());
        *self.lock() = Some(bar);
    }

    fn length(&self, total: u64) {
        if let Some(b) = self.lock().as_ref() {
            b.set_length(total);
        }
    }

    fn advance(&self, n: u64) {
        if let Some(b) = self.lock().as_ref() {
            b.inc(n);
        }
    }

    fn message(&self, text: &str) {
        if let Some(b) = self.lock().as_ref() {
            b.set_message(text.to_string());
        }
    }

    fn finish(&self, id: &str, seconds: f64, outcome: &str) {
        if let Some(b) = self.lock().take() {
            b.finish_and_clear();
        }
        if !self.quiet {
            println!("{id:>6}  {seconds:7.1} s  {outcome}");
        }
    }
}

impl Bars {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<ProgressBar>> {
        self.current
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

pub fn run(args: ReproduceArgs) -> Result<(), String> {
    let scale = if args.tiny {
        Scale::Tiny
    } else if args.quick {
        Scale::Quick
    } else {
        Scale::Full
    };
    let selected = reproduce::select(&args.only).map_err(|e| e.to_string())?;
    if args.list {
        println!("{:<7} {:<12} {:<12} title", "id", "--quick", "full");
        for e in reproduce::EXPERIMENTS {
            println!(
                "{:<7} {:<12} {:<12} {}",
                e.info.id, e.info.estimate.0, e.info.estimate.1, e.info.title
            );
        }
        return Ok(());
    }
    let Some(out) = args.out else {
        return Err("--out DIR is required".into());
    };
    let threads = match args.threads {
        Some(0) => return Err("--threads must be ≥ 1".into()),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| format!("cannot start {threads} threads: {e}"))?;
    if !args.quiet {
        println!(
            "pericloth reproduce ({} size, {threads} thread{}) -> {}",
            scale.name(),
            if threads == 1 { "" } else { "s" },
            out.display()
        );
        if scale == Scale::Full {
            println!(
                "full size: the scenes at their default quality; this takes HOURS on two \
                 cores (use --quick for a run of about 12 minutes). Expected per experiment:"
            );
            for e in &selected {
                println!("  {:<7} {}", e.info.id, e.info.estimate.1);
            }
            println!("REPORT.md is rewritten after every experiment, so an interrupted run keeps what finished.");
        }
    }
    let bars = Bars {
        current: Mutex::new(None),
        quiet: args.quiet,
    };
    let done = pool
        .install(|| reproduce::run_all(&selected, &out, scale, &bars))
        .map_err(|e| e.to_string())?;
    let failed: Vec<&str> = done
        .sections
        .iter()
        .filter(|s| s.error.is_some())
        .map(|s| s.id.as_str())
        .collect();
    println!(
        "{} experiment{} in {:.1} s -> {}",
        done.sections.len(),
        if done.sections.len() == 1 { "" } else { "s" },
        done.seconds,
        done.report.display()
    );
    if failed.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "failed: {} (see {})",
            failed.join(", "),
            done.report.display()
        ))
    }
}
