//! The daemon (`flat360 run`): watched recorder folders and live streams, one supervised loop
//! per camera, a single ledger writer, signals (SIGTERM/SIGINT stop, SIGHUP reloads), systemd
//! notifications, a loopback metrics endpoint and a status file.
//!
//! Orchestration runs on `tokio`; the frame work runs on blocking threads (the video
//! pipeline). Originals are opened read-only and never moved or changed; a file that cannot be
//! decoded is recorded as failed with its reason and set aside, and the daemon carries on.

mod camera;
pub mod clock;
mod cluster;
mod fleet;
mod folder;
pub mod metrics;
mod retention;
pub mod stream;
mod supervise;
mod systemd;

pub use folder::Pattern;
pub use metrics::status_path;

use camera::Shared;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::provenance::{keys, read_records, Ledger, LedgerWriter};
use crate::remap::LutCache;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Options of `flat360 run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The configuration file.
    pub config: PathBuf,
    /// Process what the watched folders hold, then exit.
    pub once: bool,
    /// Stream views are flattened and not written (`run --discard`, a benchmark aid).
    pub discard: bool,
}

/// The cluster settings of `[cluster]`, if any.
fn cluster_settings(cfg: &Config) -> Result<Option<crate::cluster::Settings>> {
    cfg.cluster.as_ref().map(|c| crate::cluster::Settings::new(c, None)).transpose()
}

/// The ledger this process writes: `daemon.ledger`, or in a cluster `ledger_dir/<instance>.jsonl`.
fn ledger_path(cfg: &Config) -> Result<Option<PathBuf>> {
    Ok(match cluster_settings(cfg)? {
        Some(s) => Some(s.ledger_path()),
        None => cfg.daemon.ledger.clone(),
    })
}

/// The signing key: `daemon.signing_key`, where `{instance}` is this instance's name (in a
/// cluster each instance signs with its own key).
fn signing_key_path(cfg: &Config) -> Option<PathBuf> {
    let k = cfg.daemon.signing_key.as_ref()?;
    let instance = cluster_settings(cfg).ok().flatten().map(|s| s.instance);
    match (k.to_str(), instance) {
        (Some(t), Some(i)) if t.contains("{instance}") => Some(PathBuf::from(t.replace("{instance}", &i))),
        _ => Some(k.clone()),
    }
}

/// What the ledger says was done before: processed, failed and duplicate files by content,
/// and the content each watched path was last recorded with.
fn done_from_ledger(path: &Path) -> Result<camera::Memory> {
    let mut mem = camera::Memory::default();
    if !path.exists() {
        return Ok(mem);
    }
    for r in read_records(path)? {
        // The daemon names a file by its absolute path (`abs_path` when the ledger records
        // it relative to its own folder).
        let named = crate::provenance::paths::get(&r.body, "abs_path")
            .or_else(|| crate::provenance::paths::get(&r.body, "path"));
        let (Some(p), Some(sha)) = (named, r.body["sha256"].as_str()) else { continue };
        let p = p.to_string_lossy().to_string();
        match r.kind.as_str() {
            "processed" | "failed" => {
                mem.done.insert(sha.to_string(), (p, r.kind.clone()));
            }
            "duplicate" => {
                mem.done.insert(format!("{p}\0{sha}"), (p, r.kind.clone()));
            }
            "input" | "superseded" if r.body.get("camera").is_some() => {
                mem.versions.insert(p, sha.to_string());
            }
            _ => {}
        }
    }
    Ok(mem)
}

/// What `run` would refuse about a valid configuration, found without changing anything:
/// the ledger, output and cache folders, the signing key. `check-config` reports all of
/// them; `run` stops at the first.
pub fn preflight(cfg: &Config) -> Vec<Error> {
    let d = &cfg.daemon;
    let mut problems = Vec::new();
    let ledger = match ledger_path(cfg) {
        Ok(l) => l,
        Err(e) => {
            problems.push(e);
            None
        }
    };
    match &ledger {
        None => problems.push(Error::param("daemon.ledger", "missing", "the daemon needs a ledger")),
        Some(l) if l.is_dir() => {
            problems.push(Error::param("daemon.ledger", l.display(), "is a folder; name the ledger file in it"))
        }
        Some(l) => {
            if let Some(e) = creatable("daemon.ledger", l.parent().unwrap_or(Path::new("."))) {
                problems.push(e);
            }
        }
    }
    match &d.output_dir {
        None => problems.push(Error::param("daemon.output_dir", "missing", "the daemon needs an output folder")),
        Some(o) => problems.extend(creatable("daemon.output_dir", o)),
    }
    if let Some(c) = &d.cache_dir {
        problems.extend(creatable("daemon.cache_dir", c));
    }
    if let Some(k) = &signing_key_path(cfg) {
        if let Err(e) = keys::read_signing(k) {
            problems.push(Error::param("daemon.signing_key", k.display(), e.to_string()));
        }
    }
    problems
}

/// Whether folder `dir` exists or could be made: its nearest existing ancestor is a folder.
fn creatable(field: &str, dir: &Path) -> Option<Error> {
    let mut p = Some(dir);
    while let Some(d) = p {
        if let Ok(m) = std::fs::metadata(d) {
            return (!m.is_dir())
                .then(|| Error::param(field, dir.display(), format!("{} is a file, not a folder", d.display())));
        }
        p = d.parent().filter(|q| !q.as_os_str().is_empty());
    }
    None
}

/// Deletes the temporary files (`.NAME.tmp.PID`) that writes left under `root` when their
/// process was killed; a file of a process still running is left alone.
fn remove_stray_temporaries(root: &Path, min_age: Option<std::time::Duration>) {
    let mut stack = vec![root.to_path_buf()];
    let mut removed = 0u64;
    while let Some(dir) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&dir) else { continue };
        for e in rd.flatten() {
            let Ok(t) = e.file_type() else { continue };
            if t.is_dir() {
                stack.push(e.path());
                continue;
            }
            let name = e.file_name();
            let Some(name) = name.to_str() else { continue };
            let pid = name.strip_prefix('.').and_then(|n| n.rsplit_once(".tmp.")).and_then(|(_, pid)| {
                let digits = pid.split('.').next().unwrap_or(pid);
                digits.parse::<u32>().ok()
            });
            // Another machine's process is not in /proc here: in a cluster a temporary file is
            // also left alone until it has not changed for `min_age`.
            let young = min_age.is_some_and(|age| {
                e.metadata().and_then(|m| m.modified()).ok().and_then(|m| m.elapsed().ok()).is_none_or(|t| t < age)
            });
            if let (Some(pid), false) = (pid, young) {
                if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                    removed += u64::from(std::fs::remove_file(e.path()).is_ok());
                }
            }
        }
    }
    if removed > 0 {
        tracing::info!(files = removed, "temporary files of writes cut short were removed");
    }
}

/// Runs the daemon until a signal (or, with `once`, until the watched folders are done).
pub fn run(opts: RunOptions) -> Result<()> {
    let cfg = Config::load(&opts.config)?;
    if let Some(e) = preflight(&cfg).into_iter().next() {
        return Err(e);
    }
    if opts.discard {
        // A watched file would be recorded as processed with no outputs, and never done again.
        let folder = cfg.camera.iter().find(|c| c.source.as_ref().is_some_and(|s| s.watch.is_some()));
        if opts.once || folder.is_some() {
            let name = folder.and_then(|c| c.name.clone()).unwrap_or_default();
            return Err(Error::param(
                "--discard",
                if opts.once { "--once".to_string() } else { format!("camera '{name}' (source.watch)") },
                "--discard is for stream cameras only: a watched file would be recorded as processed without its outputs",
            ));
        }
    }
    let settings = cluster_settings(&cfg)?;
    let (Some(ledger_path), Some(output_dir)) = (ledger_path(&cfg)?, cfg.daemon.output_dir.clone()) else {
        return Err(Error::param("daemon.ledger", "missing", "the daemon needs a ledger and an output folder"));
    };
    std::fs::create_dir_all(&output_dir).map_err(|e| Error::io(&output_dir, e))?;
    if let Some(dir) = ledger_path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let key = signing_key_path(&cfg).as_deref().map(keys::read_signing).transpose()?;
    let memory = done_from_ledger(&ledger_path)?;
    let before = if settings.is_some() && ledger_path.exists() { read_records(&ledger_path)? } else { Vec::new() };
    let (mut ledger, recovery) = Ledger::open(&ledger_path, key)?;
    if let Some(n) = cfg.daemon.checkpoint_every {
        ledger.set_checkpoint_every(n);
    }
    if recovery.unclean {
        tracing::warn!(ledger = %ledger_path.display(), truncated = recovery.truncated_bytes, "the previous run did not stop cleanly; recovered");
    }
    // The ledger's recovery has completed or recorded its unfinished renames: what is left of
    // writes cut short by a kill is debris.
    let min_age = settings.as_ref().map(|_| std::time::Duration::from_secs(600));
    remove_stray_temporaries(&output_dir, min_age);
    let config_sha = crate::provenance::record::sha256_file(&opts.config).map(|(s, _)| s).unwrap_or_default();
    ledger.append(crate::provenance::body::Config {
        path: crate::provenance::absolute(&opts.config).to_string_lossy().into_owned(),
        sha256: config_sha,
        // Who this ledger's writer is in the cluster (the server URLs without credentials).
        cluster: settings.as_ref().map(|s| crate::provenance::body::ClusterIdentity {
            name: s.name.clone(),
            instance: s.instance.clone(),
            nats: s.shown_urls(),
        }),
    })?;
    let cluster = settings.map(cluster::connect).transpose()?;
    let writer = LedgerWriter::spawn(ledger);
    let cache = match &cfg.daemon.cache_dir {
        Some(d) => LutCache::on_disk(d),
        None => LutCache::in_memory(),
    };
    let shared = Arc::new(Shared {
        ledger: writer.client(),
        cache,
        output_dir,
        done: Mutex::new(memory.done),
        versions: Mutex::new(memory.versions),
        cluster: cluster.clone(),
        discard: opts.discard,
    });
    let housekeeping_stop = crate::pipeline::Stop::new();
    let housekeeping = cluster.as_ref().and_then(|cl| {
        cluster::record_unfinished(&shared, &before);
        cluster::housekeeping(cl.clone(), ledger_path.clone(), housekeeping_stop.clone())
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Error::system("the async runtime", e))?;
    let result = rt.block_on(supervise::supervise(
        supervise::Options { config: opts.config.clone(), once: opts.once },
        cfg,
        shared.clone(),
    ));
    drop(shared);
    housekeeping_stop.stop();
    if let Some(h) = housekeeping {
        let _ = h.join();
    }
    writer.close()?;
    if let Some(cl) = &cluster {
        cluster::final_witness(cl, &ledger_path);
    }
    result
}
