//! Watched recorder folders: which files are complete (unchanged for a settling time), which
//! were done before (from the ledger), and the processing of one file into its views.

use super::clock::Clock;
use super::{CameraRun, Shared};
use crate::error::{Error, Result};
use crate::media::video;
use crate::pipeline::video::run;
use serde_json::json;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// A watch folder's file-name pattern (`*`, `?`, `[abc]`, `{mp4,mkv}` as in `globset`),
/// matched without regard to case: recorders export `.MP4` as often as `.mp4`.
#[derive(Debug, Clone)]
pub struct Pattern(globset::GlobMatcher);

impl Pattern {
    /// Compiles `pattern`; an invalid one is an error naming it.
    pub fn new(pattern: &str) -> Result<Pattern> {
        globset::GlobBuilder::new(pattern)
            .case_insensitive(true)
            .literal_separator(true)
            .backslash_escape(true)
            .build()
            .map(|g| Pattern(g.compile_matcher()))
            .map_err(|e| Error::param("source.pattern", format!("\"{pattern}\""), e.kind().to_string()))
    }

    /// Whether a file name matches.
    pub fn matches(&self, name: &std::ffi::OsStr) -> bool {
        self.0.is_match(name)
    }
}

/// What the folder scan knows of a file that is not yet taken.
#[derive(Debug, Clone, Copy)]
pub(super) struct Seen {
    size: u64,
    modified: Option<SystemTime>,
    stable_since: Instant,
}

/// Files of `dir` matching `pattern` that have not changed for `settle` as of `now`.
pub(super) fn complete_files(
    dir: &Path,
    pattern: &Pattern,
    seen: &mut HashMap<PathBuf, Seen>,
    settle: Duration,
    now: Instant,
) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut ready = Vec::new();
    let mut present = HashSet::new();
    for e in rd.flatten() {
        let name = e.file_name();
        if name.as_encoded_bytes().starts_with(b".") || !pattern.matches(&name) {
            continue;
        }
        let path = e.path();
        let Ok(meta) = e.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        let (size, modified) = (meta.len(), meta.modified().ok());
        // A file last changed longer than the settling time ago (an archive, a restart) is
        // complete when first seen; otherwise its size and time must hold for `settle`.
        let age = modified.and_then(|m| SystemTime::now().duration_since(m).ok()).unwrap_or_default();
        let first_seen = if age >= settle { now.checked_sub(settle).unwrap_or(now) } else { now };
        let entry = seen.entry(path.clone()).or_insert(Seen { size, modified, stable_since: first_seen });
        if entry.size != size || entry.modified != modified {
            *entry = Seen { size, modified, stable_since: now };
        } else if now.saturating_duration_since(entry.stable_since) >= settle && size > 0 {
            ready.push(path.clone());
        }
        present.insert(path);
    }
    seen.retain(|p, _| present.contains(p));
    ready.sort();
    ready
}

/// A watched folder's loop: scan on file-system events and every `poll`, process each
/// complete file once; with `once`, return when every file present was taken.
pub(super) struct Watch {
    pub(super) dir: PathBuf,
    pub(super) pattern: Pattern,
    pub(super) settle: Duration,
    pub(super) poll: Duration,
    pub(super) once: bool,
}

impl Watch {
    pub(super) fn run(&self, shared: &Shared, cam: &CameraRun, clock: &dyn Clock) {
        use notify::Watcher;
        // File-system events only wake the scan early; the scan itself decides what is complete.
        let (tx, rx) = crossbeam_channel::bounded::<()>(1);
        cam.stop.wake_on_stop(tx.clone());
        let mut watcher = notify::recommended_watcher(move |_res: notify::Result<notify::Event>| {
            let _ = tx.try_send(());
        })
        .ok();
        if let Some(w) = watcher.as_mut() {
            if let Err(e) = w.watch(&self.dir, notify::RecursiveMode::NonRecursive) {
                tracing::warn!(camera = %cam.name, dir = %self.dir.display(), error = %e, "cannot watch the folder; scanning only");
            }
        }
        let mut seen = HashMap::new();
        // Files looked at in this run, by (path, size, time): each complete version is taken once.
        let mut attempted: HashSet<(PathBuf, u64, Option<SystemTime>)> = HashSet::new();
        let stamp = |p: &Path| std::fs::metadata(p).map(|m| (p.to_path_buf(), m.len(), m.modified().ok())).ok();
        while !cam.stop.is_stopped() {
            for path in complete_files(&self.dir, &self.pattern, &mut seen, self.settle, clock.now()) {
                if cam.stop.is_stopped() {
                    return;
                }
                let Some(id) = stamp(&path) else { continue };
                if !attempted.insert(id) {
                    continue;
                }
                if let Err(e) = process_file(shared, cam, &path) {
                    cam.stats.errors.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    tracing::error!(camera = %cam.name, file = %path.display(), error = %e, "cannot process");
                }
            }
            // With --once: done when every file present was taken in its present form.
            if self.once && seen.keys().all(|p| stamp(p).is_none_or(|id| attempted.contains(&id))) {
                return;
            }
            let _ = rx.recv_timeout(self.poll);
        }
    }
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
        let done =
            shared.done.lock().map_err(|_| Error::Internal("the processed-files state lock was poisoned".into()))?;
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
        super::camera_job(shared, cam, key.clone(), &camera_fn, &make_views, video::OpenOptions::default(), &naming);
    let result = run(job);
    let stopped = cam.stop.is_stopped();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_have_classes_alternatives_and_ignore_case() {
        let p = Pattern::new("*.[mM][pP]4").unwrap();
        assert!(p.matches("a.mp4".as_ref()) && p.matches("b.MP4".as_ref()));
        let p = Pattern::new("*.mp4").unwrap();
        assert!(p.matches("CAM 50%.MP4".as_ref()) && !p.matches("a.mkv".as_ref()) && !p.matches("a.mp4.part".as_ref()));
        let p = Pattern::new("cam?_*.{mp4,mkv}").unwrap();
        assert!(p.matches("cam1_x.mkv".as_ref()) && !p.matches("cam12_x.mkv".as_ref()));
        let err = Pattern::new("*.[mp4").unwrap_err().to_string();
        assert!(err.contains("source.pattern") && err.contains("[mp4"), "{err}");
    }

    #[test]
    fn a_long_pattern_does_not_backtrack_exponentially() {
        let p = Pattern::new(&"*a".repeat(30)).unwrap();
        let name = "a".repeat(29) + "b";
        let t = Instant::now();
        assert!(!p.matches(name.as_ref()));
        assert!(t.elapsed() < Duration::from_secs(1));
    }

    #[test]
    fn files_settle_on_simulated_time() {
        use crate::daemon::clock::{Clock, SimClock};
        let dir = tempfile::tempdir().unwrap();
        let clock = SimClock::new();
        let pattern = Pattern::new("*.mp4").unwrap();
        let settle = Duration::from_secs(5);
        let mut seen = HashMap::new();
        let file = dir.path().join("a.mp4");
        std::fs::write(&file, b"part").unwrap();
        std::fs::write(dir.path().join(".hidden.mp4"), b"x").unwrap();
        std::fs::write(dir.path().join("empty.mp4"), b"").unwrap();
        assert!(complete_files(dir.path(), &pattern, &mut seen, settle, clock.now()).is_empty());
        clock.advance(Duration::from_secs(4));
        assert!(complete_files(dir.path(), &pattern, &mut seen, settle, clock.now()).is_empty());
        // The recorder writes more: the settling time starts again.
        std::fs::write(&file, b"part and more").unwrap();
        clock.advance(Duration::from_secs(2));
        assert!(complete_files(dir.path(), &pattern, &mut seen, settle, clock.now()).is_empty());
        clock.advance(Duration::from_secs(5));
        assert_eq!(complete_files(dir.path(), &pattern, &mut seen, settle, clock.now()), vec![file.clone()]);
        // A file that was last written long ago is complete when first seen.
        let old = dir.path().join("old.mp4");
        std::fs::write(&old, b"archive").unwrap();
        let f = std::fs::File::options().write(true).open(&old).unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(3600)).unwrap();
        drop(f);
        assert_eq!(
            complete_files(dir.path(), &pattern, &mut seen, settle, clock.now()),
            vec![file.clone(), old.clone()]
        );
        // A file that disappears is forgotten.
        std::fs::remove_file(&file).unwrap();
        assert_eq!(complete_files(dir.path(), &pattern, &mut seen, settle, clock.now()), vec![old]);
        assert!(!seen.contains_key(&file));
    }
}
