//! The daemon's side of `[cluster]`: connecting, recording on start the attempts a killed run
//! left open (so the cluster-wide cross-check stays honest: the outputs that attempt wrote
//! are recorded, and so is that it did not finish), and the housekeeping thread that
//! publishes this instance's checkpoints to the witness stream and announces the instance.
//! The queue itself is worked by the folder loops (`folder`).

use super::camera::Shared;
use crate::cluster::witness::Publisher;
use crate::cluster::{Cluster, Settings};
use crate::pipeline::Stop;
use crate::provenance::body::{self, Input, Interrupted, Watched};
use crate::provenance::record::Record;
use crate::provenance::FileName;
use serde_json::json;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Attempts this instance's ledger shows begun and not ended (a kill, a crash): each gets an
/// `interrupted` record; the job itself comes back through NATS (its acknowledgement never
/// came) to this instance or another.
pub(super) fn record_unfinished(shared: &Shared, records: &[Record]) {
    let mut open: HashMap<String, &Record> = HashMap::new();
    for r in records {
        let Some(sha) = r.body["sha256"].as_str() else { continue };
        match r.kind.as_str() {
            "input" if r.body.get("camera").is_some() => {
                open.insert(sha.to_string(), r);
            }
            "processed" | "failed" | "interrupted" => {
                open.remove(sha);
            }
            _ => {}
        }
    }
    let mut open: Vec<&Record> = open.into_values().collect();
    open.sort_by_key(|r| r.seq);
    for r in open {
        let began: Input = body::read(&r.body).unwrap_or_default();
        let path = began.file.abs_path.clone().unwrap_or(began.file.path);
        let body = Interrupted {
            of: Watched {
                camera: began.camera.unwrap_or_default(),
                file: FileName::given(&path),
                sha256: began.sha256.unwrap_or_default(),
            },
            frames: 0,
            reason: Some(format!("record {} began it and this instance stopped in the middle (killed or crashed); the job goes back to the cluster", r.seq)),
        };
        if let Err(e) = shared.ledger.append(body) {
            tracing::error!(error = %e, "cannot record an attempt left unfinished");
        }
    }
}

/// Connects to the cluster's NATS server.
pub(super) fn connect(settings: Settings) -> crate::error::Result<Arc<Cluster>> {
    let shown = settings.shown_urls();
    let cl = Cluster::connect(settings)?;
    tracing::info!(nats = %shown, instance = %cl.settings.instance, "cluster member");
    Ok(Arc::new(cl))
}

/// The housekeeping thread: checkpoints witnessed every second, the instance announced every
/// five.
pub(super) fn housekeeping(cl: Arc<Cluster>, ledger: PathBuf, stop: Stop) -> Option<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("cluster".into())
        .spawn(move || {
            let mut publisher: Option<Publisher> = None;
            let started = crate::provenance::time::now();
            let mut last_announce: Option<Instant> = None;
            let (tx, rx) = crossbeam_channel::bounded::<()>(1);
            stop.wake_on_stop(tx);
            while !stop.is_stopped() {
                let p = publisher.get_or_insert_with(|| Publisher::new(&cl, &ledger));
                if let Err(e) = p.publish_new(&cl) {
                    tracing::debug!(error = %e, "checkpoints not witnessed yet");
                }
                if last_announce.is_none_or(|t| t.elapsed() >= Duration::from_secs(5)) {
                    let doc = json!({
                        "pid": std::process::id(), "started": started, "time": crate::provenance::time::now(),
                        "ledger": ledger.to_string_lossy(),
                    });
                    if cl.announce(doc).is_ok() {
                        last_announce = Some(Instant::now());
                    }
                }
                let _ = rx.recv_timeout(Duration::from_secs(1));
            }
        })
        .ok()
}

/// The last checkpoints (the writer's final one) published after the ledger was closed.
pub(super) fn final_witness(cl: &Cluster, ledger: &Path) {
    let mut p = Publisher::new(cl, ledger);
    if let Err(e) = p.publish_new(cl) {
        tracing::warn!(error = %e, "the last checkpoints were not witnessed (NATS unreachable); the next start publishes them");
    }
}
