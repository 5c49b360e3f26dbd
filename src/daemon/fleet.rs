//! The cameras that run: starting each camera's loop on its own thread (a watched folder or
//! a stream), and what identifies a camera's settings for a reload.

use super::camera::{secs, CameraRun, Shared};
use super::{clock, folder, stream};
use crate::config::{CameraSpec, Config};
use crate::media::video;
use crate::pipeline::video::Stats;
use crate::pipeline::Stop;
use std::sync::Arc;

/// A camera's stream URL with its credentials (for FFmpeg only), and the same redacted for
/// logs, the ledger and errors — whether the credentials were given as `username` and
/// `password` or written inside the URL.
pub(super) fn stream_url(spec: &CameraSpec) -> Option<(String, String)> {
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

pub(super) struct Running {
    pub(super) fingerprint: String,
    pub(super) cam: Arc<CameraRun>,
    pub(super) thread: std::thread::JoinHandle<()>,
}

pub(super) fn fingerprint(c: &CameraSpec) -> String {
    serde_json::to_string(c).unwrap_or_default()
}

pub(super) fn start_camera(shared: &Arc<Shared>, cfg: &Config, spec: &CameraSpec, once: bool) -> Option<Running> {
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

/// A stream camera's loop: on its own, or in a cluster while this instance holds its lease.
pub(super) fn run_stream(shared: &Shared, cam: &CameraRun, daemon: &crate::config::DaemonSpec) {
    match &shared.cluster {
        None => run_stream_owned(shared, cam, daemon),
        Some(cl) => run_leased(shared, cam, daemon, cl),
    }
}

/// In a cluster: waits for the camera's lease, runs the stream while renewing it, and gives
/// the camera up when the lease is lost. An instance that takes a camera over from another
/// (whose lease expired: it died) records the gap. When NATS is unreachable the owner keeps
/// the stream running (its renewals fail quietly until the server is back).
fn run_leased(shared: &Shared, cam: &CameraRun, daemon: &crate::config::DaemonSpec, cl: &crate::cluster::Cluster) {
    let every = cl.settings.lease / 3;
    let shown = stream_url(&cam.spec).map(|(_, s)| s).unwrap_or_default();
    let mut seen_elsewhere = false;
    // When this instance last found NATS unreachable, once it had been reachable.
    let (mut was_up, mut unreachable_at) = (false, None::<std::time::Instant>);
    while !cam.stop.is_stopped() {
        let up = cl.connected();
        if !up && was_up {
            unreachable_at = Some(std::time::Instant::now());
        }
        was_up |= up;
        // Back from an outage (a server restart, a partition): the owner streamed on and makes
        // its lease again once it has reconnected; it is given that time before others try.
        let waiting = !up || unreachable_at.is_some_and(|t| t.elapsed() < cl.settings.outage_grace());
        let lease = match if waiting { Ok(None) } else { cl.acquire_lease(&cam.name) } {
            Ok(Some(l)) => l,
            other => {
                seen_elsewhere |= matches!(other, Ok(None)) && !waiting;
                if other.is_err() {
                    unreachable_at = Some(std::time::Instant::now());
                }
                if clock::Clock::sleep(&clock::RealClock, every, &cam.stop) {
                    return;
                }
                continue;
            }
        };
        cl.counters.leases_owned.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if seen_elsewhere {
            let _ = shared.ledger.append(crate::provenance::body::Gap(crate::provenance::body::Session {
                camera: cam.name.clone(),
                url: Some(shown.clone()),
                session: 0,
                frames: Some(0),
                dropped: Some(0),
                reason: Some("taken over: the instance that owned the camera stopped renewing its lease".into()),
                retry_in_s: Some(0.0),
            }));
        }
        tracing::info!(camera = %cam.name, "this instance owns the stream camera");
        let run =
            CameraRun { name: cam.name.clone(), spec: cam.spec.clone(), stop: Stop::new(), stats: cam.stats.clone() };
        let done = Stop::new();
        let (tx, rx) = crossbeam_channel::bounded::<()>(1);
        cam.stop.wake_on_stop(tx.clone());
        done.wake_on_stop(tx);
        std::thread::scope(|s| {
            s.spawn(|| {
                let mut lease = lease;
                loop {
                    let _ = rx.recv_timeout(every);
                    if cam.stop.is_stopped() || done.is_stopped() {
                        if cam.stop.is_stopped() {
                            cl.release_lease(&cam.name, lease);
                        }
                        run.stop.stop();
                        return;
                    }
                    match cl.renew_lease(&cam.name, lease) {
                        Ok(Some(l)) => lease = l,
                        Ok(None) => {
                            tracing::warn!(camera = %cam.name, "lease lost to another instance; giving the camera up");
                            run.stop.stop();
                            return;
                        }
                        Err(e) => tracing::debug!(camera = %cam.name, error = %e, "lease not renewed (NATS unreachable); streaming on"),
                    }
                }
            });
            run_stream_owned(shared, &run, daemon);
            done.stop();
        });
        cl.counters.leases_owned.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
        seen_elsewhere = true;
    }
}

/// A stream camera's reconnect loop on the real clock and the real pipeline.
fn run_stream_owned(shared: &Shared, cam: &CameraRun, daemon: &crate::config::DaemonSpec) {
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
