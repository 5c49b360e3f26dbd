//! `flat360 run` (the daemon), `flat360 check-config` and `flat360 status`.

use crate::config::Config;
use crate::daemon::{self, RunOptions};
use crate::error::{Error, Result};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The configuration file.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Process what the watched folders hold, then exit (streams are skipped).
    #[arg(long)]
    pub once: bool,
    /// Stream cameras only: decode and flatten every frame but write no view (the ledger
    /// still commits every frame) — a benchmark aid, the counterpart of ffmpeg's `-f null -`.
    #[arg(long)]
    pub discard: bool,
}

/// Runs the daemon. `daemon.threads` bounds its threads as `--threads` does, unless
/// `--threads` was given.
pub fn run(a: RunArgs) -> Result<()> {
    if crate::media::video::decoder_threads() == 0 {
        if let Some(n) = Config::load(&a.config).ok().and_then(|c| c.daemon.threads).filter(|n| *n > 0) {
            crate::pipeline::bound_threads(n);
        }
    }
    daemon::run(RunOptions { config: a.config, once: a.once, discard: a.discard })
}

/// Arguments of `check-config`.
#[derive(Debug, Args)]
pub struct CheckConfigArgs {
    /// The configuration file.
    pub file: PathBuf,
}

/// Reports every problem of a configuration file, one per line, with its line and field.
pub fn check_config(a: CheckConfigArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.file).map_err(|e| Error::io(&a.file, e))?;
    let mut problems = Config::problems(&text, &a.file);
    if problems.is_empty() {
        if let Ok(cfg) = Config::parse(&text, &a.file) {
            problems.extend(daemon::preflight(&cfg).into_iter().map(|e| format!("{}: {e}", a.file.display())));
        }
    }
    if problems.is_empty() {
        let cfg = Config::parse(&text, &a.file)?;
        println!(
            "ok: {} — {} cameras, {} views",
            a.file.display(),
            cfg.camera.len(),
            cfg.camera.iter().map(|c| c.view.len()).sum::<usize>()
        );
        return Ok(());
    }
    for p in &problems[..problems.len() - 1] {
        eprintln!("error: {p}");
    }
    Err(Error::Config {
        path: a.file.clone(),
        reason: problems
            .last()
            .cloned()
            .unwrap_or_default()
            .split_once(": ")
            .map(|(_, r)| r.to_string())
            .unwrap_or_default(),
    })
}

/// Arguments of `status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The daemon's configuration file.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// The cluster's instances, leases, job queue and lag (from NATS) instead.
    #[arg(long)]
    pub cluster: bool,
}

/// Prints the running daemon's per-camera counters.
pub fn status(a: StatusArgs) -> Result<()> {
    let cfg = Config::load(&a.config)?;
    if a.cluster {
        return super::cluster::status_cluster(&cfg);
    }
    let path = daemon::status_path(&cfg);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::decode(path.clone(), e.to_string()))?;
    let pid = doc["pid"].as_u64().unwrap_or(0);
    let alive = std::path::Path::new(&format!("/proc/{pid}")).exists();
    println!(
        "daemon pid {pid} ({}), as of {}",
        if alive { "running" } else { "not running" },
        doc["time"].as_str().unwrap_or("?")
    );
    println!(
        "{:<16} {:>10} {:>10} {:>8} {:>8} {:>7} {:>8} {:>8}",
        "camera", "frames in", "flattened", "outputs", "dropped", "errors", "lag ms", "p99 ms"
    );
    if let Some(cams) = doc["cameras"].as_object() {
        for (name, c) in cams {
            let g = |k: &str| c[k].as_u64().unwrap_or(0);
            println!(
                "{name:<16} {:>10} {:>10} {:>8} {:>8} {:>7} {:>8} {:>8}",
                g("frames_in"),
                g("frames_out"),
                g("outputs"),
                g("dropped"),
                g("errors"),
                g("lag_ms"),
                g("lag_p99_ms")
            );
        }
    }
    let c = &doc["lut_cache"];
    println!("remap tables: {} from memory, {} from disk, {} built", c["memory"], c["disk"], c["built"]);
    Ok(())
}
