//! `flat360 verify --cluster DIR` and `flat360 status --cluster`: a cluster's ledgers verified
//! and cross-checked, and what its instances, leases and queue look like now.

use crate::cluster::check::{cross_check, InstanceLedger, Scope};
use crate::cluster::{witness, Cluster, Settings};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::provenance::{verify, Options};
use std::path::{Path, PathBuf};

/// The files `verify --cluster` may be given besides the ledger folder.
pub struct ClusterFiles<'a> {
    /// The cluster's configuration.
    pub config: Option<&'a Path>,
    /// Witnessed checkpoints exported before.
    pub witness: Option<&'a Path>,
    /// Where to export the witnessed checkpoints.
    pub export: Option<&'a Path>,
}

/// The instance ledgers of a shared ledger folder, by name.
fn ledgers_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out: Vec<PathBuf> =
        rd.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "jsonl") && p.is_file()).collect();
    out.sort();
    if out.is_empty() {
        return Err(Error::param("--cluster", dir.display(), "holds no instance ledger (*.jsonl)"));
    }
    Ok(out)
}

/// The files of every watched folder that the cluster must account for.
fn watched_files(cfg: &Config) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for c in &cfg.camera {
        let Some(src) = &c.source else { continue };
        let Some(dir) = &src.watch else { continue };
        let pattern = crate::daemon::Pattern::new(src.pattern.as_deref().unwrap_or("*"))?;
        let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        for e in rd.flatten() {
            let name = e.file_name();
            let path = e.path();
            let size = std::fs::metadata(&path).map(|m| if m.is_file() { m.len() } else { 0 }).unwrap_or(0);
            if !name.as_encoded_bytes().starts_with(b".") && pattern.matches(&name) && size > 0 {
                out.push((c.name.clone().unwrap_or_default(), crate::provenance::absolute(&path)));
            }
        }
    }
    out.sort();
    Ok(out)
}

fn connect(cfg: &Config) -> Result<Option<Cluster>> {
    let Some(spec) = &cfg.cluster else { return Ok(None) };
    Cluster::connect(Settings::new(spec, None)?).map(Some)
}

/// Runs `verify --cluster DIR`.
pub fn verify_cluster(dir: &Path, files: &ClusterFiles<'_>, opts: &Options) -> Result<()> {
    let mut ledgers = Vec::new();
    for path in ledgers_in(dir)? {
        let r = verify(&path, opts, None)?;
        println!(
            "ok: {} — {} records, {} checkpoints, {} signatures",
            path.display(),
            r.records,
            r.checkpoints,
            r.signatures
        );
        ledgers.push(InstanceLedger::read(&path)?);
    }
    let cfg = files.config.map(Config::load).transpose()?;
    let cluster = match &cfg {
        Some(c) => connect(c)?,
        None => None,
    };
    let witnessed = match (files.witness, &cluster) {
        (Some(f), _) => Some(witness::import(f)?),
        (None, Some(cl)) => match cl.witnessed() {
            Ok(w) => Some(w),
            Err(e) => {
                println!("note: checkpoints not compared with the witness stream: {e}");
                None
            }
        },
        (None, None) => None,
    };
    if let (Some(out), Some(w)) = (files.export, &witnessed) {
        witness::export(out, w)?;
        println!("witnessed checkpoints written to {}", out.display());
    }
    let watched = match &cfg {
        Some(c) => watched_files(c)?,
        None => Vec::new(),
    };
    let output_dir = cfg.as_ref().and_then(|c| c.daemon.output_dir.clone());
    let scope = Scope { watched, output_dir: output_dir.as_deref(), witnessed: witnessed.as_deref() };
    let s = cross_check(&ledgers, &scope)?;
    if let Some(cl) = &cluster {
        match cl.jobs_left() {
            Ok(0) => println!("job queue: empty"),
            Ok(n) => {
                return Err(Error::param(
                    "cluster",
                    format!("{n} jobs"),
                    "still queued: the cluster has not finished (run verify again when it has)",
                ))
            }
            Err(e) => println!("note: job queue not read: {e}"),
        }
    }
    println!(
        "cluster ok: {} instance ledgers; {} recordings taken up: {} processed exactly once, {} failed; {} duplicates; {} attempts interrupted and taken up again; {} watched files accounted for; {} outputs match their records; {} checkpoints match the witness stream",
        ledgers.len(),
        s.contents,
        s.processed,
        s.failed,
        s.duplicates,
        s.interrupted,
        s.watched,
        s.outputs,
        s.witnessed
    );
    Ok(())
}

/// Prints `status --cluster`: instances, leases, queue depth and lag.
pub fn status_cluster(cfg: &Config) -> Result<()> {
    let Some(cl) = connect(cfg)? else {
        return Err(Error::param("cluster", "missing", "the configuration has no [cluster] table"));
    };
    println!("cluster {} at {}", cl.settings.name, cl.settings.shown_urls());
    let now = crate::cluster::unix_ms_now();
    println!("{:<20} {:>8} {:>12}  ledger", "instance", "pid", "seen s ago");
    for (name, doc) in cl.instances()? {
        let seen =
            doc["time"].as_str().and_then(crate::cluster::parse_time_ms).map(|t| now.saturating_sub(t) as f64 / 1000.0);
        println!(
            "{name:<20} {:>8} {:>12}  {}",
            doc["pid"].as_u64().unwrap_or(0),
            seen.map_or("?".into(), |s| format!("{s:.1}")),
            doc["ledger"].as_str().unwrap_or("")
        );
    }
    let leases = cl.leases()?;
    println!("leases: {}", if leases.is_empty() { "none".into() } else { String::new() });
    for (camera, owner) in leases {
        println!("  {camera:<20} owned by {owner}");
    }
    println!("{:<24} {:>8} {:>12}", "job consumer", "waiting", "in progress");
    for (name, waiting, working) in cl.job_consumers()? {
        println!("{name:<24} {waiting:>8} {working:>12}");
    }
    let claims = cl.claims()?;
    let count = |s: &str| claims.iter().filter(|(_, c)| c.state == s).count();
    println!(
        "claims: {} processed, {} failed, {} working, {} released",
        count("processed"),
        count("failed"),
        count("working"),
        count("released")
    );
    let oldest = claims.iter().filter(|(_, c)| c.state == "working").map(|(_, c)| now.saturating_sub(c.beat_ms)).max();
    if let Some(lag) = oldest {
        println!("lag: the stalest claim being worked on was renewed {:.1} s ago", lag as f64 / 1000.0);
    }
    Ok(())
}
