//! The supervisor: starts one loop per camera, then waits for signals and ticks — SIGTERM and
//! SIGINT stop (a second one exits at once), SIGHUP or a changed configuration file reloads,
//! each tick refreshes the status file, the systemd watchdog and retention. It runs on the
//! `tokio` runtime; anything that blocks (joining a camera thread, writing a file with fsync)
//! goes to a blocking thread.

use super::camera::Shared;
use super::fleet::{fingerprint, start_camera, Running};
use super::metrics::status_path;
use super::metrics::{self, Cameras};
use super::{retention, systemd};
use crate::config::{CameraSpec, Config};
use crate::error::{Error, Result};
use crate::provenance::body::Reload;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};
use tokio::signal::unix::{signal, Signal, SignalKind};

/// What the supervisor is asked to do.
pub(super) struct Options {
    /// The configuration file, read again on reload.
    pub(super) config: PathBuf,
    /// Process what the folders hold, then return.
    pub(super) once: bool,
}

/// The cameras that run, with their counters published for metrics and status.
struct Fleet {
    running: HashMap<String, Running>,
    cameras: Cameras,
}

impl Fleet {
    fn insert(&mut self, r: Running) {
        if let Ok(mut c) = self.cameras.lock() {
            c.insert(r.cam.name.clone(), r.cam.stats.clone());
        }
        self.running.insert(r.cam.name.clone(), r);
    }

    fn remove(&mut self, name: &str) -> Option<Running> {
        if let Ok(mut c) = self.cameras.lock() {
            c.remove(name);
        }
        self.running.remove(name)
    }

    fn frames_out(&self) -> u64 {
        self.running.values().map(|r| r.cam.stats.frames_out.load(Ordering::Relaxed)).sum()
    }

    /// Asks every camera to stop and waits for each on a blocking thread.
    async fn stop_all(&mut self) {
        for r in self.running.values() {
            r.cam.stop.stop();
        }
        let names: Vec<String> = self.running.keys().cloned().collect();
        for n in names {
            if let Some(r) = self.remove(&n) {
                join(r).await;
            }
        }
    }
}

async fn join(r: Running) {
    let _ = tokio::task::spawn_blocking(move || r.thread.join()).await;
}

fn signal_of(kind: SignalKind, name: &str) -> Result<Signal> {
    signal(kind).map_err(|e| Error::system(format!("a handler for {name}"), e))
}

/// Runs the cameras until a stop signal (or, with `--once`, until the folders are done).
pub(super) async fn supervise(opts: Options, cfg: Config, shared: Arc<Shared>) -> Result<()> {
    let mut fleet = Fleet { running: HashMap::new(), cameras: Cameras::default() };
    for c in &cfg.camera {
        if let Some(r) = start_camera(&shared, &cfg, c, opts.once) {
            fleet.insert(r);
        }
    }
    systemd::notify("READY=1\nSTATUS=flattening");
    if opts.once {
        let names: Vec<String> = fleet.running.keys().cloned().collect();
        for n in names {
            if let Some(r) = fleet.remove(&n) {
                join(r).await;
            }
        }
        retain(&shared, &cfg).await;
        return Ok(());
    }
    let mut term = signal_of(SignalKind::terminate(), "SIGTERM")?;
    let mut int = signal_of(SignalKind::interrupt(), "SIGINT")?;
    let mut hup = signal_of(SignalKind::hangup(), "SIGHUP")?;
    if let Some(addr) = cfg.daemon.metrics.clone() {
        start_metrics(&addr, fleet.cameras.clone(), shared.clone()).await?;
    }
    let mut ticks = Ticks::new(&opts.config);
    let mut cfg = cfg;
    loop {
        let reload = tokio::select! {
            _ = term.recv() => break,
            _ = int.recv() => break,
            _ = hup.recv() => true,
            _ = ticks.interval.tick() => ticks.config_changed(),
        };
        ticks.tick(&shared, &cfg, &fleet).await;
        if reload {
            reload_config(&opts, &mut cfg, &shared, &mut fleet).await;
        }
    }
    // Stop: every camera finishes or cuts its frame in flight; a second signal exits at once.
    systemd::notify("STOPPING=1");
    tracing::info!("stopping");
    tokio::select! {
        _ = fleet.stop_all() => {}
        _ = term.recv() => std::process::exit(130),
        _ = int.recv() => std::process::exit(130),
    }
    write_status(status_path(&cfg), Cameras::default(), shared.clone()).await;
    Ok(())
}

async fn start_metrics(addr: &str, cameras: Cameras, shared: Arc<Shared>) -> Result<()> {
    let listener =
        tokio::net::TcpListener::bind(addr).await.map_err(|e| Error::param("daemon.metrics", addr, e.to_string()))?;
    let body = Arc::new(move || {
        let cams = cameras.lock().map(|c| c.clone()).unwrap_or_default();
        let mut text = metrics::render(&cams, shared.cache.counts());
        if let Some(cl) = &shared.cluster {
            text.push_str(&metrics::render_cluster(cl));
        }
        text
    });
    tokio::spawn(metrics::serve(listener, body, metrics::Limits::default()));
    Ok(())
}

/// What the supervisor does every second besides waiting for signals.
struct Ticks {
    interval: tokio::time::Interval,
    config: PathBuf,
    config_mtime: Option<SystemTime>,
    watchdog: Option<Duration>,
    last_watchdog: Instant,
    last_retention: Option<Instant>,
}

impl Ticks {
    fn new(config: &std::path::Path) -> Ticks {
        Ticks {
            interval: tokio::time::interval(Duration::from_secs(1)),
            config: config.to_path_buf(),
            config_mtime: std::fs::metadata(config).and_then(|m| m.modified()).ok(),
            watchdog: systemd::watchdog_interval(),
            last_watchdog: Instant::now(),
            last_retention: None,
        }
    }

    fn config_changed(&mut self) -> bool {
        let m = std::fs::metadata(&self.config).and_then(|m| m.modified()).ok();
        let changed = m != self.config_mtime;
        self.config_mtime = m;
        changed
    }

    async fn tick(&mut self, shared: &Arc<Shared>, cfg: &Config, fleet: &Fleet) {
        if self.last_retention.is_none_or(|t| t.elapsed() > Duration::from_secs(600)) {
            self.last_retention = Some(Instant::now());
            retain(shared, cfg).await;
        }
        write_status(status_path(cfg), fleet.cameras.clone(), shared.clone()).await;
        if let Some(w) = self.watchdog {
            if self.last_watchdog.elapsed() >= w {
                let total = fleet.frames_out();
                systemd::notify(&format!(
                    "WATCHDOG=1\nSTATUS={} cameras, {total} frames flattened",
                    fleet.running.len()
                ));
                self.last_watchdog = Instant::now();
            }
        }
    }
}

async fn retain(shared: &Arc<Shared>, cfg: &Config) {
    if let Some(days) = cfg.daemon.retention_days {
        let (sh, root) = (shared.clone(), shared.output_dir.clone());
        let _ = tokio::task::spawn_blocking(move || retention::apply(&sh, &root, days)).await;
    }
}

/// Writes the status file (with fsync) on a blocking thread.
async fn write_status(path: PathBuf, cameras: Cameras, shared: Arc<Shared>) {
    let _ = tokio::task::spawn_blocking(move || {
        let cams = cameras.lock().map(|c| c.clone()).unwrap_or_default();
        let doc = metrics::status(&cams, shared.cache.counts());
        crate::media::still::write_atomic(&path, doc.to_string().as_bytes())
    })
    .await;
}

/// Applies a changed configuration: cameras whose settings changed restart, new ones start,
/// removed ones stop; a configuration that does not load leaves everything as it was.
async fn reload_config(opts: &Options, cfg: &mut Config, shared: &Arc<Shared>, fleet: &mut Fleet) {
    let new = match Config::load(&opts.config) {
        Ok(new) => new,
        Err(e) => {
            tracing::error!(error = %e, "configuration not reloaded; keeping the running one");
            return;
        }
    };
    // The ledger, the output and cache folders and the key are opened once: a reload cannot
    // move them under running cameras, and saying nothing would leave the operator believing
    // it had.
    let d = (&cfg.daemon, &new.daemon);
    let fixed = [
        ("daemon.ledger", d.0.ledger != d.1.ledger),
        ("daemon.output_dir", d.0.output_dir != d.1.output_dir),
        ("daemon.cache_dir", d.0.cache_dir != d.1.cache_dir),
        ("daemon.signing_key", d.0.signing_key != d.1.signing_key),
        ("daemon.metrics", d.0.metrics != d.1.metrics),
    ];
    let changed: Vec<&str> = fixed.iter().filter(|(_, c)| *c).map(|(n, _)| *n).collect();
    if !changed.is_empty() {
        tracing::error!(fields = %changed.join(", "), "configuration not reloaded: these take effect only on a restart; keeping the running configuration");
        let refused = Some(changed.iter().map(|c| c.to_string()).collect());
        let _ = shared.ledger.append(Reload { refused, reason: Some("needs a restart".into()), cameras: None });
        return;
    }
    systemd::notify("RELOADING=1");
    let wanted: HashMap<String, &CameraSpec> =
        new.camera.iter().filter_map(|c| c.name.clone().map(|n| (n, c))).collect();
    let names: Vec<String> = fleet.running.keys().cloned().collect();
    for n in names {
        let keep =
            wanted.get(&n).is_some_and(|c| fleet.running.get(&n).is_some_and(|r| fingerprint(c) == r.fingerprint));
        if !keep {
            if let Some(r) = fleet.remove(&n) {
                r.cam.stop.stop();
                join(r).await;
                tracing::info!(camera = %n, "stopped for reload");
            }
        }
    }
    // A camera loop that ended (a folder removed, say) is restarted here too.
    for c in &new.camera {
        let Some(n) = &c.name else { continue };
        if !fleet.running.contains_key(n) {
            if let Some(r) = start_camera(shared, &new, c, false) {
                fleet.insert(r);
            }
        }
    }
    let _ =
        shared.ledger.append(Reload { cameras: Some(fleet.running.keys().cloned().collect()), ..Reload::default() });
    *cfg = new;
    systemd::notify("READY=1");
}
