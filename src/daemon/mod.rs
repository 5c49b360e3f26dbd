//! The daemon (`flat360 run`): watched recorder folders and live streams, one supervised loop
//! per camera, a single ledger writer, signals (SIGTERM/SIGINT stop, SIGHUP reloads), systemd
//! notifications, a loopback metrics endpoint and a status file.
//!
//! Orchestration runs on `tokio`; the frame work runs on blocking threads (the video
//! pipeline). Originals are opened read-only and never moved or changed; a file that cannot be
//! decoded is recorded as failed with its reason and set aside, and the daemon carries on.

pub mod clock;
mod folder;
pub mod metrics;
mod retention;
pub mod stream;
mod supervise;
mod systemd;

pub use folder::Pattern;

use crate::config::{CameraSpec, Config, OutputFormat};
use crate::error::{Error, Result};
use crate::media::video::{self, VideoCodec};
use crate::pipeline::frames::DEFAULT_SEGMENT_FRAMES;
use crate::pipeline::video::{FrameNames, Sink, Stats, VideoJob, VideoView};
use crate::pipeline::Stop;
use crate::provenance::{keys, read_records, Ledger, LedgerClient, LedgerWriter};
use crate::remap::LutCache;
use serde_json::json;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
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
    stop: Stop,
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
                names: FrameNames::Numbered { dir: dir.clone(), stem: prefix.to_string(), ext: f.extension() },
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
    naming: &Naming<'_>,
) -> VideoJob<'a> {
    let frames_dir = shared.output_dir.join(&cam.name).join("frames");
    let (live, frames) = match naming {
        Naming::File { stem } => (false, (frames_dir.join(stem), DEFAULT_SEGMENT_FRAMES)),
        Naming::Live { stamp, segment_frames } => (true, (frames_dir.join(stamp), *segment_frames)),
    };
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
        frames: Some(frames),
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

/// A camera's stream URL with its credentials (for FFmpeg only), and the same redacted for
/// logs, the ledger and errors — whether the credentials were given as `username` and
/// `password` or written inside the URL.
fn stream_url(spec: &CameraSpec) -> Option<(String, String)> {
    let src = spec.source.as_ref()?;
    let url = src.url.clone()?;
    let full = match (&src.username, &src.password) {
        (Some(u), p) => {
            let (scheme, rest) = url.split_once("://")?;
            let cred = match p {
                Some(p) => format!("{}:{}@", userinfo(u), userinfo(p)),
                None => format!("{}@", userinfo(u)),
            };
            format!("{scheme}://{cred}{rest}")
        }
        _ => url,
    };
    let shown = video::redacted(&full);
    Some((full, shown))
}

/// Percent-encodes a user name or password for the userinfo part of a URL.
fn userinfo(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => (b as char).to_string(),
            _ => format!("%{b:02X}"),
        })
        .collect()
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
        stop: Stop::new(),
        stats: Arc::new(Stats::default()),
    });
    let src = spec.source.clone().unwrap_or_default();
    let (sh, c) = (shared.clone(), cam.clone());
    let thread = if let Some(dir) = src.watch.clone() {
        let pattern = match folder::Pattern::new(src.pattern.as_deref().unwrap_or("*")) {
            Ok(p) => p,
            Err(e) => {
                tracing::error!(camera = %name, error = %e, "not started");
                return None;
            }
        };
        let watch = folder::Watch {
            dir,
            pattern,
            settle: secs(cfg.daemon.settle_seconds, 5.0),
            poll: secs(cfg.daemon.poll_seconds, 1.0),
            once,
        };
        std::thread::Builder::new()
            .name(format!("watch-{name}"))
            .spawn(move || watch.run(&sh, &c, &clock::RealClock))
            .ok()?
    } else if src.url.is_some() && !once {
        let daemon = cfg.daemon.clone();
        std::thread::Builder::new().name(format!("stream-{name}")).spawn(move || run_stream(&sh, &c, &daemon)).ok()?
    } else {
        return None;
    };
    tracing::info!(camera = %name, "started");
    Some(Running { fingerprint: fingerprint(spec), cam, thread })
}

/// A stream camera's reconnect loop on the real clock and the real pipeline.
fn run_stream(shared: &Shared, cam: &CameraRun, daemon: &crate::config::DaemonSpec) {
    let Some((url, shown)) = stream_url(&cam.spec) else { return };
    let opener = stream::PipelineOpener {
        shared,
        cam,
        url,
        timeout_s: cam.spec.source.as_ref().and_then(|s| s.timeout_seconds).unwrap_or(10),
        segment_seconds: daemon.segment_seconds.unwrap_or(60.0),
    };
    let mut backoff = stream::Backoff::new(
        secs(daemon.reconnect_min_seconds, 1.0),
        secs(daemon.reconnect_max_seconds, 30.0),
        std::process::id() as u64 ^ 0x9E37_79B9_7F4A_7C15,
    );
    let lp = stream::StreamLoop {
        ledger: &shared.ledger,
        camera: &cam.name,
        shown_url: &shown,
        stop: &cam.stop,
        errors: &cam.stats.errors,
    };
    lp.run(&opener, &clock::RealClock, &mut backoff);
}

/// The status file beside the outputs, read by `flat360 status`.
pub fn status_path(cfg: &Config) -> PathBuf {
    cfg.daemon.output_dir.clone().unwrap_or_else(|| PathBuf::from("flat360-out")).join(".flat360-status.json")
}

/// What `run` would refuse about a valid configuration, found without changing anything:
/// the ledger, output and cache folders, the signing key. `check-config` reports all of
/// them; `run` stops at the first.
pub fn preflight(cfg: &Config) -> Vec<Error> {
    let d = &cfg.daemon;
    let mut problems = Vec::new();
    match &d.ledger {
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
    if let Some(k) = &d.signing_key {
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
fn remove_stray_temporaries(root: &Path) {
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
            if let Some(pid) = pid {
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
    let (Some(ledger_path), Some(output_dir)) = (cfg.daemon.ledger.clone(), cfg.daemon.output_dir.clone()) else {
        return Err(Error::param("daemon.ledger", "missing", "the daemon needs a ledger and an output folder"));
    };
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
    // The ledger's recovery has completed or recorded its unfinished renames: what is left of
    // writes cut short by a kill is debris.
    remove_stray_temporaries(&output_dir);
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
        .map_err(|e| Error::system("the async runtime", e))?;
    let result = rt.block_on(supervise::supervise(opts, cfg, shared.clone()));
    drop(shared);
    writer.close()?;
    result
}
