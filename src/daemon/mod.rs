//! The daemon (`flat360 run`): watched recorder folders and live streams, one supervised loop
//! per camera, a single ledger writer, signals (SIGTERM/SIGINT stop, SIGHUP reloads), systemd
//! notifications, a loopback metrics endpoint and a status file.
//!
//! Orchestration runs on `tokio`; the frame work runs on blocking threads (the video
//! pipeline). Originals are opened read-only and never moved or changed; a file that cannot be
//! decoded is recorded as failed with its reason and set aside, and the daemon carries on.

mod folder;
mod systemd;

pub use folder::glob_match;

use crate::config::{CameraSpec, Config, OutputFormat};
use crate::error::{Error, Result};
use crate::media::video::{self, VideoCodec};
use crate::pipeline::video::{run as run_video, Sink, Stats, VideoJob, VideoView};
use crate::provenance::{keys, read_records, Ledger, LedgerClient, LedgerWriter};
use crate::remap::LutCache;
use serde_json::json;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Options of `flat360 run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The configuration file.
    pub config: PathBuf,
    /// Process what the watched folders hold, then exit.
    pub once: bool,
}

/// What every camera loop shares.
pub struct Shared {
    ledger: LedgerClient,
    cache: LutCache,
    output_dir: PathBuf,
    /// Content hash → (path, "processed" | "failed"); "path\0sha" keys for recorded duplicates.
    done: Mutex<HashMap<String, (String, String)>>,
}

impl Shared {
    fn remember(&self, path: &str, sha: &str, status: &str) {
        if let Ok(mut d) = self.done.lock() {
            if status == "duplicate" {
                d.insert(format!("{path}\0{sha}"), (path.to_string(), status.to_string()));
            } else {
                d.insert(sha.to_string(), (path.to_string(), status.to_string()));
            }
        }
    }
}

/// One running camera.
pub struct CameraRun {
    name: String,
    spec: CameraSpec,
    stop: Arc<AtomicBool>,
    stats: Arc<Stats>,
}

/// How a camera's outputs are named under `output_dir/<camera>/<view>/`.
enum Naming<'a> {
    /// A recording: `<stem>_<frame>.<ext>` stills, `<stem>.<ext>` video (never replacing one).
    File { stem: &'a str },
    /// A live session: `<stamp>_<frame>.<ext>` stills, `<stamp>_<segment>.<ext>` video segments.
    Live { stamp: &'a str, segment_frames: u64 },
}

/// Resolves a camera's views against its camera and chooses where each goes.
fn camera_views(
    cam: &CameraRun,
    out_root: &Path,
    camera: &crate::geometry::Camera,
    naming: &Naming<'_>,
) -> Result<Vec<VideoView>> {
    let mut views = Vec::new();
    for vs in &cam.spec.view {
        let plan = vs.build(camera, vs.name.as_deref().unwrap_or_default())?;
        let dir = out_root.join(&plan.name);
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let video = |ext: &str, codec: VideoCodec| match naming {
            Naming::File { stem } => Sink::Video { path: folder::fresh(&dir, stem, ext), codec, segment_frames: None },
            Naming::Live { stamp, segment_frames } => Sink::Video {
                path: dir.join(format!("{stamp}_{{segment}}.{ext}")),
                codec,
                segment_frames: Some(*segment_frames),
            },
        };
        let prefix = match naming {
            Naming::File { stem } => stem,
            Naming::Live { stamp, .. } => stamp,
        };
        let sink = match plan.output {
            OutputFormat::Mp4 => video("mp4", VideoCodec::H264),
            OutputFormat::Mkv => video("mkv", VideoCodec::Ffv1),
            f => Sink::Images {
                pattern: dir.join(format!("{prefix}_%06d.{}", f.extension())),
                format: f,
                quality: plan.quality,
            },
        };
        views.push(VideoView { sink, spec: serde_json::to_value(vs).unwrap_or_default(), plan });
    }
    Ok(views)
}

/// The video job of one recording or one live session of a camera.
fn camera_job<'a>(
    shared: &'a Shared,
    cam: &CameraRun,
    source: String,
    camera: &'a (dyn Fn(u32, u32) -> Result<crate::geometry::Camera> + Sync),
    views: &'a (dyn Fn(&crate::geometry::Camera) -> Result<Vec<VideoView>> + Sync),
    open: video::OpenOptions,
    live: bool,
) -> VideoJob<'a> {
    VideoJob {
        source,
        camera,
        camera_spec: serde_json::to_value(bare(&cam.spec)).unwrap_or_default(),
        views,
        every: 1,
        cache: &shared.cache,
        ledger: Some(shared.ledger.clone()),
        progress: false,
        max_frames: None,
        open,
        stop: Some(cam.stop.clone()),
        live,
        stats: Some(cam.stats.clone()),
    }
}

/// The camera without its name, source and views: what a recipe needs.
fn bare(c: &CameraSpec) -> CameraSpec {
    CameraSpec { name: None, source: None, view: Vec::new(), ..c.clone() }
}

fn secs(v: Option<f64>, default: f64) -> Duration {
    Duration::from_secs_f64(v.unwrap_or(default))
}

/// What the ledger says was done before: processed, failed and duplicate files by content.
fn done_from_ledger(path: &Path) -> Result<HashMap<String, (String, String)>> {
    let mut done = HashMap::new();
    if !path.exists() {
        return Ok(done);
    }
    for r in read_records(path)? {
        let (Some(p), Some(sha)) = (r.body["path"].as_str(), r.body["sha256"].as_str()) else { continue };
        match r.kind.as_str() {
            "processed" | "failed" => {
                done.insert(sha.to_string(), (p.to_string(), r.kind.clone()));
            }
            "duplicate" => {
                done.insert(format!("{p}\0{sha}"), (p.to_string(), r.kind.clone()));
            }
            _ => {}
        }
    }
    Ok(done)
}

/// A camera's stream URL with its credentials, and the same with them redacted.
fn stream_url(spec: &CameraSpec) -> Option<(String, String)> {
    let src = spec.source.as_ref()?;
    let url = src.url.clone()?;
    match (&src.username, &src.password) {
        (Some(u), p) => {
            let (scheme, rest) = url.split_once("://")?;
            let cred = match p {
                Some(p) => format!("{u}:{p}@"),
                None => format!("{u}@"),
            };
            Some((format!("{scheme}://{cred}{rest}"), format!("{scheme}://{u}:***@{rest}")))
        }
        _ => Some((url.clone(), url)),
    }
}

fn watch_loop(
    shared: Arc<Shared>,
    cam: Arc<CameraRun>,
    dir: PathBuf,
    pattern: String,
    settle: Duration,
    poll: Duration,
    once: bool,
) {
    use notify::Watcher;
    // File-system events only wake the scan early; the scan itself decides what is complete.
    let (tx, rx) = crossbeam_channel::bounded::<()>(1);
    let mut watcher = notify::recommended_watcher(move |_res: notify::Result<notify::Event>| {
        let _ = tx.try_send(());
    })
    .ok();
    if let Some(w) = watcher.as_mut() {
        if let Err(e) = w.watch(&dir, notify::RecursiveMode::NonRecursive) {
            tracing::warn!(camera = %cam.name, dir = %dir.display(), error = %e, "cannot watch the folder; scanning only");
        }
    }
    let mut seen = HashMap::new();
    // Files looked at in this run, by (path, size, time): each complete version is taken once.
    let mut attempted: std::collections::HashSet<(PathBuf, u64, Option<std::time::SystemTime>)> = Default::default();
    let stamp = |p: &Path| std::fs::metadata(p).map(|m| (p.to_path_buf(), m.len(), m.modified().ok())).ok();
    while !cam.stop.load(Ordering::Relaxed) {
        let ready = folder::complete_files(&dir, &pattern, &mut seen, settle);
        for path in ready {
            if cam.stop.load(Ordering::Relaxed) {
                return;
            }
            let Some(id) = stamp(&path) else { continue };
            if !attempted.insert(id) {
                continue;
            }
            if let Err(e) = folder::process_file(&shared, &cam, &path) {
                cam.stats.errors.fetch_add(1, Ordering::Relaxed);
                tracing::error!(camera = %cam.name, file = %path.display(), error = %e, "cannot process");
            }
        }
        // With --once: done when every file present was taken in its present form.
        if once && seen.keys().all(|p| stamp(p).is_none_or(|id| attempted.contains(&id))) {
            return;
        }
        let _ = rx.recv_timeout(poll);
    }
}

fn stream_loop(shared: Arc<Shared>, cam: Arc<CameraRun>, daemon: crate::config::DaemonSpec) {
    let Some((url, shown)) = stream_url(&cam.spec) else { return };
    let min = secs(daemon.reconnect_min_seconds, 1.0);
    let max = secs(daemon.reconnect_max_seconds, 30.0);
    let segment_s = daemon.segment_seconds.unwrap_or(60.0);
    let timeout = cam.spec.source.as_ref().and_then(|s| s.timeout_seconds).unwrap_or(10);
    let mut backoff = min;
    let mut session = 0u64;
    let mut jitter_state = std::process::id() as u64 ^ 0x9E37_79B9_7F4A_7C15;
    while !cam.stop.load(Ordering::Relaxed) {
        session += 1;
        let started = std::time::Instant::now();
        let stamp = crate::provenance::time::now().replace([':', '-'], "").replace('.', "");
        let out_root = shared.output_dir.join(&cam.name);
        // Live video is written in segments; stills get the session's time stamp.
        let naming = Naming::Live { stamp: &stamp, segment_frames: (segment_s * 30.0).max(1.0) as u64 };
        let make_views = |camera: &crate::geometry::Camera| camera_views(&cam, &out_root, camera, &naming);
        let spec = cam.spec.clone();
        let camera_fn = |w: u32, h: u32| spec.build(w, h);
        let _ = shared.ledger.append("connect", json!({ "camera": cam.name, "url": shown, "session": session }));
        let job = camera_job(
            &shared,
            &cam,
            url.clone(),
            &camera_fn,
            &make_views,
            video::OpenOptions { timeout_s: Some(timeout) },
            true,
        );
        let result = run_video(job);
        let (frames, dropped, reason) = match &result {
            Ok(s) => {
                (s.frames, s.dropped, s.damage.first().map(|d| d.1.clone()).unwrap_or_else(|| "stream ended".into()))
            }
            Err(e) => (0, 0, e.to_string()),
        };
        if cam.stop.load(Ordering::Relaxed) {
            let _ = shared.ledger.append("disconnect", json!({ "camera": cam.name, "session": session, "frames": frames, "dropped": dropped, "reason": "stopped" }));
            break;
        }
        cam.stats.errors.fetch_add(1, Ordering::Relaxed);
        if started.elapsed() > Duration::from_secs(10) && frames > 0 {
            backoff = min;
        }
        // Jitter of ±20 % so that many cameras do not reconnect in step.
        jitter_state ^= jitter_state << 13;
        jitter_state ^= jitter_state >> 7;
        jitter_state ^= jitter_state << 17;
        let j = 0.8 + 0.4 * ((jitter_state % 1000) as f64 / 1000.0);
        let wait = backoff.mul_f64(j);
        tracing::warn!(camera = %cam.name, url = %shown, %reason, frames, dropped, wait_s = wait.as_secs_f64(), "stream gap; reconnecting");
        let _ = shared.ledger.append(
            "gap",
            json!({ "camera": cam.name, "url": shown, "session": session, "frames": frames, "dropped": dropped, "reason": reason, "retry_in_s": wait.as_secs_f64() }),
        );
        let deadline = std::time::Instant::now() + wait;
        while std::time::Instant::now() < deadline && !cam.stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(100));
        }
        backoff = (backoff * 2).min(max);
    }
}

struct Running {
    fingerprint: String,
    cam: Arc<CameraRun>,
    thread: std::thread::JoinHandle<()>,
}

fn fingerprint(c: &CameraSpec) -> String {
    serde_json::to_string(c).unwrap_or_default()
}

fn start_camera(shared: &Arc<Shared>, cfg: &Config, spec: &CameraSpec, once: bool) -> Option<Running> {
    let name = spec.name.clone()?;
    let cam = Arc::new(CameraRun {
        name: name.clone(),
        spec: spec.clone(),
        stop: Arc::new(AtomicBool::new(false)),
        stats: Arc::new(Stats::default()),
    });
    let src = spec.source.clone().unwrap_or_default();
    let (sh, c) = (shared.clone(), cam.clone());
    let settle = secs(cfg.daemon.settle_seconds, 5.0);
    let poll = secs(cfg.daemon.poll_seconds, 1.0);
    let daemon = cfg.daemon.clone();
    let thread = if let Some(dir) = src.watch.clone() {
        let pattern = src.pattern.clone().unwrap_or_else(|| "*".into());
        std::thread::Builder::new()
            .name(format!("watch-{name}"))
            .spawn(move || watch_loop(sh, c, dir, pattern, settle, poll, once))
            .ok()?
    } else if src.url.is_some() && !once {
        std::thread::Builder::new().name(format!("stream-{name}")).spawn(move || stream_loop(sh, c, daemon)).ok()?
    } else {
        return None;
    };
    tracing::info!(camera = %name, "started");
    Some(Running { fingerprint: fingerprint(spec), cam, thread })
}

/// Deletes outputs older than `days` under `root` (never the status file or temporary files of
/// writes in progress) and records each deletion, so `verify` knows the file was retired.
fn apply_retention(shared: &Shared, root: &Path, days: f64) {
    let cutoff = std::time::SystemTime::now() - Duration::from_secs_f64(days * 86_400.0);
    let mut stack = vec![root.to_path_buf()];
    let mut retired = Vec::new();
    while let Some(dir) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&dir) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                stack.push(p);
            } else if !e.file_name().to_string_lossy().starts_with('.') && m.modified().is_ok_and(|t| t < cutoff) {
                retired.push(p);
            }
        }
    }
    retired.sort();
    for chunk in retired.chunks(500) {
        let paths: Vec<String> =
            chunk.iter().map(|p| crate::provenance::absolute(p).to_string_lossy().to_string()).collect();
        // Recorded first: a crash between record and deletion leaves a file verify no longer needs.
        if shared
            .ledger
            .append("retired", json!({ "paths": paths, "reason": format!("retention of {days} days") }))
            .is_ok()
        {
            for p in chunk {
                let _ = std::fs::remove_file(p);
            }
            tracing::info!(files = chunk.len(), "outputs past retention deleted");
        }
    }
}

fn metrics_text(running: &HashMap<String, Running>, cache: crate::remap::CacheCounts) -> String {
    let mut out = String::new();
    out.push_str("# HELP flat360_lut_cache_total remap table requests by where the table came from\n# TYPE flat360_lut_cache_total counter\n");
    for (origin, v) in [("memory", cache.memory), ("disk", cache.disk), ("built", cache.built)] {
        out.push_str(&format!("flat360_lut_cache_total{{origin=\"{origin}\"}} {v}\n"));
    }
    for (metric, help) in [
        ("flat360_frames_in_total", "frames decoded"),
        ("flat360_frames_out_total", "frames flattened into their views"),
        ("flat360_dropped_total", "frames dropped behind a live source"),
        ("flat360_outputs_total", "outputs written"),
        ("flat360_errors_total", "failed files and stream gaps"),
        ("flat360_lag_ms", "time from decoding to remapping of the last frame"),
    ] {
        out.push_str(&format!(
            "# HELP {metric} {help}\n# TYPE {metric} {}\n",
            if metric.ends_with("_ms") { "gauge" } else { "counter" }
        ));
        let mut names: Vec<&String> = running.keys().collect();
        names.sort();
        for n in names {
            let s = &running[n].cam.stats;
            let v = match metric {
                "flat360_frames_in_total" => s.frames_in.load(Ordering::Relaxed),
                "flat360_frames_out_total" => s.frames_out.load(Ordering::Relaxed),
                "flat360_dropped_total" => s.dropped.load(Ordering::Relaxed),
                "flat360_outputs_total" => s.outputs.load(Ordering::Relaxed),
                "flat360_errors_total" => s.errors.load(Ordering::Relaxed),
                _ => s.lag_ms.load(Ordering::Relaxed),
            };
            out.push_str(&format!("{metric}{{camera=\"{n}\"}} {v}\n"));
        }
    }
    out
}

/// The status file beside the outputs, read by `flat360 status`.
pub fn status_path(cfg: &Config) -> PathBuf {
    cfg.daemon.output_dir.clone().unwrap_or_else(|| PathBuf::from("flat360-out")).join(".flat360-status.json")
}

fn write_status(path: &Path, running: &HashMap<String, Running>, cache: crate::remap::CacheCounts) {
    let cams: serde_json::Map<String, serde_json::Value> = running
        .iter()
        .map(|(n, r)| {
            let s = &r.cam.stats;
            (
                n.clone(),
                json!({
                    "frames_in": s.frames_in.load(Ordering::Relaxed), "frames_out": s.frames_out.load(Ordering::Relaxed),
                    "dropped": s.dropped.load(Ordering::Relaxed), "outputs": s.outputs.load(Ordering::Relaxed),
                    "errors": s.errors.load(Ordering::Relaxed), "lag_ms": s.lag_ms.load(Ordering::Relaxed),
                }),
            )
        })
        .collect();
    let doc = json!({ "pid": std::process::id(), "time": crate::provenance::time::now(), "cameras": cams,
                      "lut_cache": { "memory": cache.memory, "disk": cache.disk, "built": cache.built } });
    let _ = crate::media::still::write_atomic(path, doc.to_string().as_bytes());
}

/// Runs the daemon until a signal (or, with `once`, until the watched folders are done).
pub fn run(opts: RunOptions) -> Result<()> {
    let cfg = Config::load(&opts.config)?;
    let ledger_path = cfg
        .daemon
        .ledger
        .clone()
        .ok_or_else(|| Error::param("daemon.ledger", "missing", "the daemon needs a ledger"))?;
    let output_dir = cfg
        .daemon
        .output_dir
        .clone()
        .ok_or_else(|| Error::param("daemon.output_dir", "missing", "the daemon needs an output folder"))?;
    std::fs::create_dir_all(&output_dir).map_err(|e| Error::io(&output_dir, e))?;
    let key = cfg.daemon.signing_key.as_deref().map(keys::read_signing).transpose()?;
    let done = done_from_ledger(&ledger_path)?;
    let (mut ledger, recovery) = Ledger::open(&ledger_path, key)?;
    if let Some(n) = cfg.daemon.checkpoint_every {
        ledger.set_checkpoint_every(n);
    }
    if recovery.unclean {
        tracing::warn!(ledger = %ledger_path.display(), truncated = recovery.truncated_bytes, "the previous run did not stop cleanly; recovered");
    }
    let config_sha = crate::provenance::record::sha256_file(&opts.config).map(|(s, _)| s).unwrap_or_default();
    ledger.append(
        "config",
        json!({ "path": crate::provenance::absolute(&opts.config).to_string_lossy(), "sha256": config_sha }),
    )?;
    let writer = LedgerWriter::spawn(ledger);
    let cache = match &cfg.daemon.cache_dir {
        Some(d) => LutCache::on_disk(d),
        None => LutCache::in_memory(),
    };
    let shared = Arc::new(Shared { ledger: writer.client(), cache, output_dir, done: Mutex::new(done) });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Error::Unsupported(format!("runtime: {e}")))?;
    let result = rt.block_on(supervise(opts, cfg, shared.clone()));
    drop(shared);
    writer.close()?;
    result
}

async fn supervise(opts: RunOptions, mut cfg: Config, shared: Arc<Shared>) -> Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut running: HashMap<String, Running> = HashMap::new();
    for c in &cfg.camera {
        if let Some(r) = start_camera(&shared, &cfg, c, opts.once) {
            running.insert(r.cam.name.clone(), r);
        }
    }
    systemd::notify("READY=1\nSTATUS=flattening");
    let status_file = status_path(&cfg);
    if opts.once {
        for (_, r) in running.drain() {
            let _ = tokio::task::spawn_blocking(move || r.thread.join()).await;
        }
        if let Some(days) = cfg.daemon.retention_days {
            let (sh, root) = (shared.clone(), shared.output_dir.clone());
            let _ = tokio::task::spawn_blocking(move || apply_retention(&sh, &root, days)).await;
        }
        return Ok(());
    }
    let mut term = signal(SignalKind::terminate()).map_err(|e| Error::Unsupported(e.to_string()))?;
    let mut int = signal(SignalKind::interrupt()).map_err(|e| Error::Unsupported(e.to_string()))?;
    let mut hup = signal(SignalKind::hangup()).map_err(|e| Error::Unsupported(e.to_string()))?;
    let metrics_running = Arc::new(Mutex::new(String::new()));
    if let Some(addr) = cfg.daemon.metrics.clone() {
        let text = metrics_running.clone();
        let listener = tokio::net::TcpListener::bind(&addr)
            .await
            .map_err(|e| Error::param("daemon.metrics", &addr, e.to_string()))?;
        tokio::spawn(async move {
            use tokio::io::{AsyncReadExt, AsyncWriteExt};
            while let Ok((mut sock, _)) = listener.accept().await {
                let body = text.lock().map(|t| t.clone()).unwrap_or_default();
                tokio::spawn(async move {
                    let mut buf = [0u8; 1024];
                    let _ = sock.read(&mut buf).await;
                    let resp = format!("HTTP/1.1 200 OK\r\nContent-Type: text/plain; version=0.0.4\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
                    let _ = sock.write_all(resp.as_bytes()).await;
                });
            }
        });
    }
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let watchdog = systemd::watchdog_interval();
    let mut last_watchdog = std::time::Instant::now();
    let mut config_mtime = std::fs::metadata(&opts.config).and_then(|m| m.modified()).ok();
    let frames_total = AtomicU64::new(0);
    let mut last_retention: Option<std::time::Instant> = None;
    loop {
        let reload = tokio::select! {
            _ = term.recv() => break,
            _ = int.recv() => break,
            _ = hup.recv() => true,
            _ = tick.tick() => {
                let m = std::fs::metadata(&opts.config).and_then(|m| m.modified()).ok();
                let changed = m != config_mtime;
                config_mtime = m;
                changed
            }
        };
        if let Some(days) = cfg.daemon.retention_days {
            if last_retention.is_none_or(|t| t.elapsed() > Duration::from_secs(600)) {
                last_retention = Some(std::time::Instant::now());
                let (sh, root) = (shared.clone(), shared.output_dir.clone());
                let _ = tokio::task::spawn_blocking(move || apply_retention(&sh, &root, days)).await;
            }
        }
        if let Ok(mut t) = metrics_running.lock() {
            *t = metrics_text(&running, shared.cache.counts());
        }
        write_status(&status_file, &running, shared.cache.counts());
        let total: u64 = running.values().map(|r| r.cam.stats.frames_out.load(Ordering::Relaxed)).sum();
        frames_total.store(total, Ordering::Relaxed);
        if let Some(w) = watchdog {
            if last_watchdog.elapsed() >= w {
                systemd::notify(&format!("WATCHDOG=1\nSTATUS={} cameras, {total} frames flattened", running.len()));
                last_watchdog = std::time::Instant::now();
            }
        }
        // A camera loop that ended (a folder removed, say) is restarted on the next reload.
        if reload {
            match Config::load(&opts.config) {
                Ok(new) => {
                    systemd::notify("RELOADING=1");
                    let wanted: HashMap<String, &CameraSpec> =
                        new.camera.iter().filter_map(|c| c.name.clone().map(|n| (n, c))).collect();
                    let names: Vec<String> = running.keys().cloned().collect();
                    for n in names {
                        let keep = wanted.get(&n).is_some_and(|c| fingerprint(c) == running[&n].fingerprint);
                        if !keep {
                            if let Some(r) = running.remove(&n) {
                                r.cam.stop.store(true, Ordering::Relaxed);
                                let _ = tokio::task::spawn_blocking(move || r.thread.join()).await;
                                tracing::info!(camera = %n, "stopped for reload");
                            }
                        }
                    }
                    for c in &new.camera {
                        let Some(n) = &c.name else { continue };
                        if !running.contains_key(n) {
                            if let Some(r) = start_camera(&shared, &new, c, false) {
                                running.insert(n.clone(), r);
                            }
                        }
                    }
                    let _ = shared.ledger.append("reload", json!({ "cameras": running.keys().collect::<Vec<_>>() }));
                    cfg = new;
                    systemd::notify("READY=1");
                }
                Err(e) => tracing::error!(error = %e, "configuration not reloaded; keeping the running one"),
            }
        }
    }
    // Stop: every camera finishes or cuts its frame in flight; a second signal exits at once.
    systemd::notify("STOPPING=1");
    tracing::info!("stopping");
    for r in running.values() {
        r.cam.stop.store(true, Ordering::Relaxed);
    }
    std::thread::spawn(|| {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build();
        if let Ok(rt) = rt {
            rt.block_on(async {
                use tokio::signal::unix::{signal, SignalKind};
                if let (Ok(mut t), Ok(mut i)) = (signal(SignalKind::terminate()), signal(SignalKind::interrupt())) {
                    tokio::select! { _ = t.recv() => {}, _ = i.recv() => {} }
                    std::process::exit(130);
                }
            });
        }
    });
    for (_, r) in running.drain() {
        let _ = tokio::task::spawn_blocking(move || r.thread.join()).await;
    }
    write_status(&status_file, &HashMap::new(), shared.cache.counts());
    let _ = cfg;
    Ok(())
}
