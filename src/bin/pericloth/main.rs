//! The `pericloth` command line: parses, calls the library, prints. No physics here.

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use pericloth::io::MeshFormat;
use pericloth::run::{self as run_module, run_scene_with_warnings, RunOptions};
use pericloth::scene::{self, builtin};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

mod bench;
mod ccd;
mod check;
mod export;
mod live;
mod render;
mod reproduce;

/// `pericloth --version`: the version and the commit it was built from (the Python package's
/// tests check that the CLI they compare with is the same build).
const VERSION_LINE: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("PERICLOTH_GIT_COMMIT"),
    ")"
);

/// Projective peridynamic simulation of hyperelastic membranes (cloth, thin shells).
#[derive(Parser)]
#[command(name = "pericloth", version = VERSION_LINE, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scene and write its frames, point cache and statistics.
    ///
    /// Writes into DIR: scene.toml (the resolved scene, re-runnable as is), frame_NNNNN.ply (or
    /// .obj) per frame, animation.pc2 (Blender's Mesh Cache modifier reads it; apply it to
    /// frame_00000), stats.jsonl (one JSON object per frame) and checkpoint.bin (what
    /// `--resume DIR` continues from). Ctrl-C finishes the current frame and leaves valid
    /// outputs.
    Run {
        /// A built-in scene name (see `pericloth scenes`) or the path of a scene TOML file.
        #[arg(required_unless_present_any = ["resume", "replay"])]
        scene: Option<String>,
        /// Continue the stopped run in DIR from its last written frame (DIR/checkpoint.bin,
        /// DIR/scene.toml) up to --frames (default: the frame count it was started with);
        /// later stats lines and point cache samples are dropped first.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "out", "set", "replay", "backend"])]
        resume: Option<PathBuf>,
        /// Run the live session recorded in DIR (`pericloth live --out DIR`) again, applying
        /// its inputs at the same steps: the frames are the session's (into --out, default
        /// DIR/replay).
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "set", "frames", "certify", "preview", "format", "backend"])]
        replay: Option<PathBuf>,
        /// Output directory (default: out/<scene name>).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Number of frames to simulate (default: the scene's output.frames).
        #[arg(long, value_name = "N")]
        frames: Option<usize>,
        /// Worker threads (default: all cores).
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Override a scene value, e.g. `--set quality=ci`, `--set solver.time_step=5e-4`,
        /// `--set membrane.0.material.s0=800` (a list index may be omitted to set every entry).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Mesh format of the frames: ply (binary), ply-ascii or obj.
        #[arg(long, value_name = "FORMAT", value_parser = parse_format)]
        format: Option<MeshFormat>,
        /// No progress bar (for scripts and logs).
        #[arg(long)]
        quiet: bool,
        /// Render a preview PNG every N frames (default 10) while simulating: DIR/preview/
        /// frame_NNNNN.png, DIR/preview/latest.png (always the newest) and, at the end,
        /// DIR/preview/contact_sheet.png.
        #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "10")]
        preview: Option<usize>,
        /// Certify every frame: add `intersections` (intersecting non-adjacent triangle pairs,
        /// exact test) and `min_distance` (between non-adjacent primitives) to stats.jsonl.
        #[arg(long)]
        certify: bool,
        #[command(flatten)]
        backend: BackendArgs,
    },
    /// Run a scene continuously and show it in a browser page where the mouse drags the cloth.
    ///
    /// Serves one page on 127.0.0.1 (the printed address carries a token the page needs):
    /// orbit/zoom camera, status line, play/pause, single step, reset, live gravity, s0,
    /// bending and friction, and grab-and-drag (a stiff spring the solver treats as any other
    /// force, so contact and the no-intersection guarantee still hold). With --out the session
    /// is written as a run directory plus inputs.jsonl (`pericloth run --replay DIR`).
    Live(live::LiveArgs),
    /// Render a run's frames: PNG per frame, animated GIF, MP4 (with ffmpeg), contact sheet.
    ///
    /// Headless (no GPU, no display). Membranes are two-sided (front orange, back blue) or
    /// coloured by a quantity with --color; obstacles are drawn at each frame's time, planes as
    /// a ground with a grid. Writes into DIR/render unless --out says otherwise.
    Render(render::RenderArgs),
    /// Export a run for other tools: glTF binary (.glb) of the whole animation, a
    /// self-contained HTML viewer, an OBJ sequence, a .pc2 point cache.
    ///
    /// With no format option, writes DIR/animation.glb and DIR/view.html.
    Export(export::ExportArgs),
    /// Run the paper's experiments and write DIR/REPORT.md with figures (PNG) and their data.
    ///
    /// Each experiment (Fig. 3, 4, 5, 6, 7, 9, 10 and a performance table of every built-in
    /// scene) is set beside the paper's claim, with whether our data shows it (decided from the
    /// data). --quick: about 12 minutes on two cores; without it: hours. --only picks
    /// experiments (--list shows them).
    Reproduce(reproduce::ReproduceArgs),
    /// Replay CCD benchmark query files through Additive CCD (minimum separation 0).
    ///
    /// The files are those of Wang et al. 2021's CCD benchmark (8 rows per query, exact
    /// rationals, ground truth in the last column) and must lie in a folder named vertex-face
    /// or edge-edge. Prints one JSON object: queries, positives, reported, false_negatives,
    /// false_positives, ns_per_query.
    Ccd {
        /// Query files (.csv).
        #[arg(required = true, value_name = "FILE")]
        files: Vec<PathBuf>,
    },
    /// Check frames for self-intersection: per frame, the number of intersecting triangle pairs
    /// that share no vertex (exact predicates) and the minimum distance between non-adjacent
    /// primitives. Exits with status 1 if any frame has an intersection.
    Check {
        /// Frame files (.ply, .obj) or output directories (their frame_* files).
        #[arg(required = true, value_name = "PATH")]
        paths: Vec<PathBuf>,
    },
    /// List the built-in scenes.
    Scenes,
    /// Print a built-in scene's TOML (to copy and edit), with overrides applied.
    Show {
        /// Scene name or file.
        scene: String,
        /// Overrides as for `run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Measure the solver: time per vertex of one global iteration on hanging cloths, or,
    /// with --scene, ms per simulated frame of a scene by phase.
    ///
    /// Without --scene: one global iteration (F, SVD, stresses, 1 Jacobi sweep, step length)
    /// on hanging cloths of the given sizes and thread counts. With --scene NAME: runs the
    /// scene for --frames frames (no output) and prints wall time per 1/60 s of simulated time
    /// split into global step, broad phase, CCD, local step and the rest, with iterations per
    /// step, contact pairs and the thread count (--json: one JSON object per thread count).
    Bench {
        /// Vertex counts (square grids) to measure: `--vertices 3600,14400` or
        /// `--vertices 3600 14400`.
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = vec![14_400, 40_000])]
        vertices: Vec<usize>,
        /// Thread counts to measure (default: 1,2 for the iteration benchmark, all cores for
        /// --scene): `--threads 1,2` or `--threads 1 2`.
        #[arg(long, value_delimiter = ',', num_args = 1..)]
        threads: Option<Vec<usize>>,
        /// Global iterations timed per measurement.
        #[arg(long, default_value_t = 200)]
        iterations: usize,
        /// Repeats per measurement (the fastest is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Benchmark a scene (built-in name or file) instead of the global iteration.
        #[arg(long, value_name = "SCENE")]
        scene: Option<String>,
        /// With --scene: the quality preset (same as --set quality=Q).
        #[arg(long, value_name = "Q")]
        quality: Option<String>,
        /// With --scene: overrides as for `run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// With --scene: output frames to simulate (default: 30).
        #[arg(long, value_name = "N", default_value_t = 30)]
        frames: usize,
        /// With --scene: print JSON instead of a table.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        backend: BackendArgs,
    },
}

/// Where the steps run (`run`, `bench --scene`).
#[derive(clap::Args, Debug)]
struct BackendArgs {
    /// Where the steps run: cpu, gpu (a hardware GPU adapter, or the one --gpu-adapter names;
    /// needs a build with `--features gpu`) or auto (the GPU where there is one and it runs the
    /// scene, else the CPU); the same as --set solver.backend=B.
    #[arg(long, value_name = "B", value_parser = ["cpu", "gpu", "auto"])]
    backend: Option<String>,
    /// The GPU adapter to take, by (part of) its name, CPU adapters included (e.g. llvmpipe,
    /// Mesa's lavapipe); the same as PERICLOTH_GPU_ADAPTER=NAME.
    #[arg(long, value_name = "NAME")]
    gpu_adapter: Option<String>,
}

impl BackendArgs {
    /// Appends `--backend` to the overrides and passes `--gpu-adapter` on (before any thread
    /// starts: the environment is read when the GPU is opened).
    fn apply(self, set: &mut Vec<String>) {
        if let Some(b) = self.backend {
            set.push(format!("solver.backend={b}"));
        }
        if let Some(name) = self.gpu_adapter {
            std::env::set_var("PERICLOTH_GPU_ADAPTER", name);
        }
    }
}

fn parse_format(s: &str) -> Result<MeshFormat, String> {
    match s {
        "ply" => Ok(MeshFormat::Ply),
        "ply-ascii" | "ply_ascii" => Ok(MeshFormat::PlyAscii),
        "obj" => Ok(MeshFormat::Obj),
        other => Err(format!("unknown format `{other}` (ply, ply-ascii, obj)")),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            replay: Some(dir),
            out,
            threads,
            ..
        } => live::replay(&dir, out, threads),
        Command::Live(args) => live::run(args),
        Command::Run {
            scene,
            resume,
            replay: None,
            out,
            frames,
            threads,
            set,
            format,
            quiet,
            preview,
            certify,
            backend,
        } => run(
            scene.as_deref(),
            resume,
            out,
            frames,
            threads,
            &{
                let mut set = set;
                backend.apply(&mut set);
                set
            },
            RunFlags {
                format,
                quiet,
                preview,
                certify,
            },
        ),
        Command::Render(args) => render::run(args),
        Command::Export(args) => export::run(args),
        Command::Reproduce(args) => reproduce::run(args),
        Command::Ccd { files } => ccd::run(&files),
        Command::Check { paths } => check::run(&paths),
        Command::Scenes => {
            for name in builtin::names() {
                println!("{name:<20} {}", builtin::description(name));
            }
            Ok(())
        }
        Command::Show { scene, set } => scene::load(&scene, &set)
            .map(|s| print!("{}", s.resolved))
            .map_err(|e| e.to_string()),
        Command::Bench {
            vertices,
            threads,
            iterations,
            repeats,
            scene,
            quality,
            mut set,
            frames,
            json,
            backend,
        } => match scene {
            Some(scene) => {
                if let Some(q) = quality {
                    set.insert(0, format!("quality={q}"));
                }
                backend.apply(&mut set);
                bench::run_scene(&scene, &set, frames, threads.as_deref(), json)
            }
            None if quality.is_some() || !set.is_empty() || json => {
                Err("--quality, --set and --json need --scene".into())
            }
            None => bench::run(
                &vertices,
                threads.as_deref().unwrap_or(&[1, 2]),
                iterations,
                repeats,
            ),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}

/// The output options of `run`.
struct RunFlags {
    format: Option<MeshFormat>,
    quiet: bool,
    preview: Option<usize>,
    certify: bool,
}

#[allow(clippy::too_many_arguments)]
fn run(
    scene_name: Option<&str>,
    resume: Option<PathBuf>,
    out: Option<PathBuf>,
    frames: Option<usize>,
    threads: Option<usize>,
    set: &[String],
    flags: RunFlags,
) -> Result<(), String> {
    let RunFlags {
        format,
        quiet,
        preview,
        certify,
    } = flags;
    let pool = pool(threads)?;
    let (loaded, checkpoint) = match (&resume, scene_name) {
        (Some(dir), _) => {
            let (loaded, ck) = run_module::load_resume(dir).map_err(|e| e.to_string())?;
            (loaded, Some(Arc::new(ck)))
        }
        (None, Some(name)) => (scene::load(name, set).map_err(|e| e.to_string())?, None),
        (None, None) => return Err("give a scene, or --resume DIR".into()),
    };
    let out_dir = match &resume {
        Some(dir) => dir.clone(),
        None => out.unwrap_or_else(|| PathBuf::from("out").join(&loaded.scene.name)),
    };
    let stop = stop_on_ctrl_c();
    let total = frames.unwrap_or(
        checkpoint
            .as_ref()
            .map_or(loaded.scene.output.frames, |ck| ck.target_frames),
    );
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} frame {pos}/{len}  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut previewer = match preview {
        Some(every) => Some(render::previewer(&loaded, &out_dir, every)?),
        None => None,
    };
    let frame_ext = checkpoint
        .as_ref()
        .map_or(format.unwrap_or(loaded.scene.output.format), |ck| ck.format)
        .extension();
    if let Some(ck) = &checkpoint {
        bar.set_position(ck.frame as u64);
    }
    let started = std::time::Instant::now();
    let options = RunOptions {
        out_dir: out_dir.clone(),
        frames,
        format,
        certify,
        resume: checkpoint,
    };
    let warn_bar = bar.clone();
    let mut warn = move |w: String| warn_bar.suspend(|| eprintln!("warning: {w}"));
    let summary = pool
        .install(|| {
            run_scene_with_warnings(
                &loaded,
                &options,
                &stop,
                &mut |stats, _| {
                    let elapsed = started.elapsed().as_secs_f64().max(1e-9);
                    bar.set_position(stats.frame as u64);
                    bar.set_message(format!(
                        "t = {:.3} s  {:.2} frames/s  {} iterations  stretch {:.3}",
                        stats.time,
                        stats.frame as f64 / elapsed,
                        stats.iterations,
                        stats.max_stretch
                    ));
                    if let Some(p) = previewer.as_mut() {
                        let mesh = out_dir.join(format!("frame_{:05}.{frame_ext}", stats.frame));
                        if let Err(e) = p.frame(stats.frame, stats.time, &mesh) {
                            bar.println(format!("warning: preview stopped: {e}"));
                            previewer = None;
                        }
                    }
                },
                &mut warn,
            )
        })
        .map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    if let Some(p) = previewer {
        match p.finish() {
            Ok(Some(sheet)) => println!("preview: {}", sheet.display()),
            Ok(None) => {}
            Err(e) => eprintln!("warning: preview: {e}"),
        }
    }
    println!(
        "{}: {} vertices, {} frames{} in {:.1} s{} -> {}",
        loaded.scene.name,
        summary.vertices,
        summary.frames,
        summary
            .resumed_from
            .map(|k| format!(" (resumed after frame {k})"))
            .unwrap_or_default(),
        summary.wall_seconds,
        if summary.interrupted {
            " (interrupted)"
        } else {
            ""
        },
        summary.out_dir.display()
    );
    Ok(())
}

/// The worker threads of a simulation (`--threads`; default all cores). A simulation runs
/// inside it (`install`), so that its parallel loops start on a worker: from outside the pool
/// every loop would be handed over and waited for (the skirt's steps were 1.2× slower so).
pub fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool, String> {
    if threads == Some(0) {
        return Err("--threads must be ≥ 1".into());
    }
    pericloth::run::thread_pool(threads)
}

fn stop_on_ctrl_c() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    });
    stop
}
