//! Watched recorder folders: which files are complete (unchanged for a settling time), which
//! were done before (from the ledger), and the processing of one file into its views.

use super::{CameraRun, Shared};
use crate::error::{Error, Result};
use crate::media::video;
use crate::pipeline::video::run;
use serde_json::json;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// `*` and `?` matching of a file name.
pub fn glob_match(pattern: &str, name: &str) -> bool {
    fn go(p: &[u8], n: &[u8]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some(b'*'), _) => go(&p[1..], n) || (!n.is_empty() && go(p, &n[1..])),
            (Some(b'?'), Some(_)) => go(&p[1..], &n[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &n[1..]),
            _ => false,
        }
    }
    go(pattern.as_bytes(), name.as_bytes())
}

/// What the folder scan knows of a file that is not yet taken.
#[derive(Debug, Clone, Copy)]
pub(super) struct Seen {
    size: u64,
    modified: Option<SystemTime>,
    stable_since: Instant,
}

/// Files of `dir` matching `pattern` that have not changed for `settle`.
pub(super) fn complete_files(
    dir: &Path,
    pattern: &str,
    seen: &mut HashMap<PathBuf, Seen>,
    settle: Duration,
) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else { return Vec::new() };
    let now = Instant::now();
    let mut ready = Vec::new();
    let mut present = Vec::new();
    for e in rd.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with('.') || !glob_match(pattern, &name) {
            continue;
        }
        let Ok(meta) = e.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        present.push(path.clone());
        let (size, modified) = (meta.len(), meta.modified().ok());
        let entry = seen.entry(path.clone()).or_insert(Seen { size, modified, stable_since: now });
        if entry.size != size || entry.modified != modified {
            *entry = Seen { size, modified, stable_since: now };
        } else if now.duration_since(entry.stable_since) >= settle && size > 0 {
            ready.push(path);
        }
    }
    seen.retain(|p, _| present.contains(p));
    ready.sort();
    ready
}

fn file_sha256(path: &Path) -> Result<(String, u64)> {
    crate::provenance::record::sha256_file(path).map_err(|e| Error::io(path, e))
}

/// Processes one complete file of a watched camera; records what happened. Returns whether
/// the file was processed now (false when it was done, a duplicate, or set aside before).
pub(super) fn process_file(shared: &Shared, cam: &CameraRun, path: &Path) -> Result<bool> {
    let (sha, size) = file_sha256(path)?;
    let abs = crate::provenance::absolute(path);
    let key = abs.to_string_lossy().to_string();
    let known = {
        let done = shared.done.lock().map_err(|_| Error::Unsupported("state lock".into()))?;
        done.get(&sha).cloned().map(|prev| (prev, done.contains_key(&format!("{key}\0{sha}"))))
    };
    if let Some(((prev_path, status), recorded_duplicate)) = known {
        if prev_path != key && status == "processed" && !recorded_duplicate {
            shared
                .ledger
                .append("duplicate", json!({ "camera": cam.name, "path": key, "sha256": sha, "same_as": prev_path }))?;
            shared.remember(&key, &sha, "duplicate");
            tracing::info!(camera = %cam.name, file = %key, same_as = %prev_path, "duplicate content; not processed again");
        }
        return Ok(false);
    }
    tracing::info!(camera = %cam.name, file = %key, "processing");
    shared
        .ledger
        .append("input", json!({ "camera": cam.name, "path": key, "size": size, "sha256": sha, "command": "run" }))?;
    // Outputs are named after the file and its content, so a file that grew and is processed
    // again never overwrites the outputs of its earlier version.
    let stem = format!("{}_{}", path.file_stem().and_then(|s| s.to_str()).unwrap_or("video"), &sha[..8]);
    let out_root = shared.output_dir.join(&cam.name);
    let spec = cam.spec.clone();
    let naming = super::Naming::File { stem: &stem };
    let make_views = |camera: &crate::geometry::Camera| super::camera_views(cam, &out_root, camera, &naming);
    let camera_fn = |w: u32, h: u32| spec.build(w, h);
    let job =
        super::camera_job(shared, cam, key.clone(), &camera_fn, &make_views, video::OpenOptions::default(), false);
    let result = run(job);
    let stopped = cam.stop.load(std::sync::atomic::Ordering::Relaxed);
    match result {
        Ok(s) if s.damage.is_empty() && !stopped => {
            shared.ledger.append(
                "processed",
                json!({ "camera": cam.name, "path": key, "sha256": sha, "frames": s.frames, "outputs": s.outputs }),
            )?;
            shared.remember(&key, &sha, "processed");
            tracing::info!(camera = %cam.name, file = %key, frames = s.frames, outputs = s.outputs, "processed");
            Ok(true)
        }
        Ok(s) if stopped => {
            // Cut short by shutdown or reload: recorded, and taken up again next time.
            shared
                .ledger
                .append("interrupted", json!({ "camera": cam.name, "path": key, "sha256": sha, "frames": s.frames }))?;
            Ok(false)
        }
        Ok(s) => {
            let reason = s.damage.iter().take(5).map(|(f, r)| format!("frame {f}: {r}")).collect::<Vec<_>>().join("; ");
            fail(shared, cam, &key, &sha, &format!("incomplete after {} frames: {reason}", s.frames))
        }
        Err(e) => fail(shared, cam, &key, &sha, &e.to_string()),
    }
}

/// `dir/stem.ext`, or `stem_2.ext`, `stem_3.ext`… when an earlier, interrupted run of the
/// same file already recorded an output under that name: recorded outputs are never replaced.
pub(super) fn fresh(dir: &Path, stem: &str, ext: &str) -> PathBuf {
    let first = dir.join(format!("{stem}.{ext}"));
    if !first.exists() {
        return first;
    }
    (2..).map(|k| dir.join(format!("{stem}_{k}.{ext}"))).find(|p| !p.exists()).unwrap_or(first)
}

fn fail(shared: &Shared, cam: &CameraRun, key: &str, sha: &str, reason: &str) -> Result<bool> {
    cam.stats.errors.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    tracing::warn!(camera = %cam.name, file = %key, %reason, "set aside");
    shared.ledger.append("failed", json!({ "camera": cam.name, "path": key, "sha256": sha, "reason": reason }))?;
    shared.remember(key, sha, "failed");
    Ok(false)
}
