//! `pericloth live` and `pericloth run --replay`.

use super::{pool, stop_on_ctrl_c};
use pericloth::live::{self, LiveOptions};
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `pericloth live`.
#[derive(clap::Args)]
pub struct LiveArgs {
    /// A built-in scene name (see `pericloth scenes`) or the path of a scene TOML file.
    scene: String,
    /// The port to listen on (0: any free port; the address is printed).
    #[arg(long, default_value_t = 8000)]
    port: u16,
    /// The address to listen on. Anything but loopback lets other machines drive the
    /// simulation (they still need the printed token).
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Worker threads of the simulation (default: all cores).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Write the session into DIR (a run directory plus inputs.jsonl, which
    /// `pericloth run --replay DIR` runs again to the same frames).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Override a scene value, as for `run`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Stiffness of the spring that pulls a grabbed vertex [N/m] (default: the free
    /// vertices' weight over 1 % of the membranes' size).
    #[arg(long, value_name = "N_PER_M")]
    grab_stiffness: Option<f64>,
}

pub fn run(args: LiveArgs) -> Result<(), String> {
    if !args.bind.is_loopback() {
        eprintln!(
            "warning: listening on {} lets other machines reach the simulation (with the token)",
            args.bind
        );
    }
    let stop = stop_on_ctrl_c();
    let options = LiveOptions {
        bind: args.bind,
        port: args.port,
        out: args.out.clone(),
        grab_stiffness: args.grab_stiffness,
        pool: Arc::new(pool(args.threads)?),
        log: Arc::new(|line: &str| eprintln!("live: {line}")),
    };
    let summary = live::serve(
        &args.scene,
        &args.set,
        &options,
        stop,
        &mut |url| {
            println!("open {url}");
            println!("(Ctrl-C ends the session)");
        },
        &mut |w| eprintln!("warning: {w}"),
    )
    .map_err(|e| e.to_string())?;
    let mut delays = summary.input_delays_ms.clone();
    delays.sort_by(f64::total_cmp);
    println!(
        "{} steps; while playing {:.2} simulated 1/60 s frames per second ({:.1} ms per 1/60 s)",
        summary.steps,
        summary.frames_per_second(60.0),
        1e3 / summary.frames_per_second(60.0).max(1e-9)
    );
    if let (Some(first), Some(last)) = (delays.first(), delays.last()) {
        println!(
            "grab/drag message to the first frame sent with it: {} messages, median {:.1} ms, \
             min {first:.1} ms, max {last:.1} ms",
            delays.len(),
            delays[delays.len() / 2]
        );
    }
    if let Some(out) = &args.out {
        println!("{} frames -> {}", summary.frames, out.display());
    }
    Ok(())
}

/// `pericloth run --replay DIR [--out DIR2]`.
pub fn replay(dir: &Path, out: Option<PathBuf>, threads: Option<usize>) -> Result<(), String> {
    let pool = pool(threads)?;
    let out = out.unwrap_or_else(|| dir.join("replay"));
    let stop = stop_on_ctrl_c();
    let started = std::time::Instant::now();
    let s = pool
        .install(|| live::session::replay(dir, &out, &stop))
        .map_err(|e| e.to_string())?;
    println!(
        "replayed {} steps, {} inputs, {} frames in {:.1} s{} -> {}",
        s.steps,
        s.inputs,
        s.frames,
        started.elapsed().as_secs_f64(),
        if s.interrupted { " (interrupted)" } else { "" },
        out.display()
    );
    Ok(())
}
