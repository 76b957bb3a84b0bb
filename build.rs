//! Records the git commit the program is built from (`PERICLOTH_GIT_COMMIT`, read by
//! `pericloth::run::Provenance`): `git rev-parse HEAD` when git and a repository are there,
//! `unknown` otherwise (never fails the build). Uncommitted changes are not flagged.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!text.is_empty()).then_some(text)
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=PERICLOTH_GIT_COMMIT={commit}");
    // rebuild when HEAD moves (a worktree's HEAD and refs live in its git directory)
    if let Some(p) = git(&["rev-parse", "--git-path", "HEAD"]) {
        if std::path::Path::new(&p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    if let Some(reference) = git(&["symbolic-ref", "-q", "HEAD"]) {
        // (a packed ref has no file of its own; HEAD and packed-refs then cover it)
        for path in [reference.as_str(), "packed-refs"] {
            if let Some(p) = git(&["rev-parse", "--git-path", path]) {
                if std::path::Path::new(&p).exists() {
                    println!("cargo:rerun-if-changed={p}");
                }
            }
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
