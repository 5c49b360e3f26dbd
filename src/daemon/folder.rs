//! Watched recorder folders: which files are complete (unchanged for a settling time), which
//! were done before (from the ledger), and the processing of one file into its views.

use super::camera::{camera_job, camera_views, CameraRun, Naming, Shared};
use super::clock::Clock;
use crate::cluster::{Claim, Cluster, Delivery};
use crate::error::{Error, Result};
use crate::media::video;
use crate::pipeline::video::run;
use crate::provenance::body::{Duplicate, Failed, Input, Interrupted, Processed, Superseded, Watched};
use crate::provenance::FileName;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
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
    /// Not to be tried again before this (a file that could not be read).
    retry_at: Option<Instant>,
}

/// A file's version as the folder shows it: size and modification time.
type Version = (u64, Option<SystemTime>);

/// How often a watched folder is read whole besides its events (events can be lost: a full
/// queue, a network file system that sends none).
pub(super) const RESCAN: Duration = Duration::from_secs(60);

/// What a watched folder holds that is not yet taken, kept up to date by reading the whole
/// folder rarely and, in between, only the files that events named or that are still
/// settling: noticing a new file costs the same with ten files done or a hundred thousand.
pub(super) struct FolderScan {
    dir: PathBuf,
    pattern: Pattern,
    settle: Duration,
    /// Files not yet taken in their present version.
    pending: HashMap<PathBuf, Seen>,
    /// The version of each file taken (or set aside) in this run.
    taken: HashMap<PathBuf, Version>,
    /// Metadata reads so far: the cost of watching.
    pub(super) stats: u64,
}

impl FolderScan {
    pub(super) fn new(dir: &Path, pattern: Pattern, settle: Duration) -> FolderScan {
        FolderScan { dir: dir.to_path_buf(), pattern, settle, pending: HashMap::new(), taken: HashMap::new(), stats: 0 }
    }

    fn wanted(&self, name: &std::ffi::OsStr) -> bool {
        !name.as_encoded_bytes().starts_with(b".") && self.pattern.matches(name)
    }

    /// Reads the whole folder (linear in the files it holds).
    pub(super) fn full_scan(&mut self, now: Instant) {
        let Ok(rd) = std::fs::read_dir(&self.dir) else { return };
        let mut present = HashSet::new();
        for e in rd.flatten() {
            if !self.wanted(&e.file_name()) {
                continue;
            }
            let path = e.path();
            self.stats += 1;
            // A link to a recording is followed: the recorder's export may be made of them.
            let meta = match e.file_type() {
                Ok(t) if t.is_symlink() => std::fs::metadata(&path),
                _ => e.metadata(),
            };
            if let Ok(meta) = meta {
                self.observe(&path, &meta, now);
            }
            present.insert(path);
        }
        self.pending.retain(|p, _| present.contains(p));
    }

    /// Looks again at the files events named and at those still settling.
    pub(super) fn recheck(&mut self, events: impl IntoIterator<Item = PathBuf>, now: Instant) {
        let mut paths: HashSet<PathBuf> = events
            .into_iter()
            .filter(|p| p.parent() == Some(self.dir.as_path()) && p.file_name().is_some_and(|n| self.wanted(n)))
            .collect();
        paths.extend(self.pending.keys().cloned());
        for path in paths {
            self.stats += 1;
            match std::fs::metadata(&path) {
                Ok(meta) => self.observe(&path, &meta, now),
                Err(_) => {
                    self.pending.remove(&path);
                }
            }
        }
    }

    fn observe(&mut self, path: &Path, meta: &std::fs::Metadata, now: Instant) {
        if !meta.is_file() {
            self.pending.remove(path);
            return;
        }
        let (size, modified) = (meta.len(), meta.modified().ok());
        if self.taken.get(path) == Some(&(size, modified)) {
            self.pending.remove(path);
            return;
        }
        // A file last changed longer than the settling time ago (an archive, a restart) is
        // complete when first seen; otherwise its size and time must hold for `settle`.
        let age = modified.and_then(|m| SystemTime::now().duration_since(m).ok()).unwrap_or_default();
        let first_seen = if age >= self.settle { now.checked_sub(self.settle).unwrap_or(now) } else { now };
        let fresh = Seen { size, modified, stable_since: first_seen, retry_at: None };
        let entry = self.pending.entry(path.to_path_buf()).or_insert(fresh);
        if entry.size != size || entry.modified != modified {
            *entry = Seen { stable_since: now, ..fresh };
        }
    }

    /// Files that have settled as of `now`, in name order.
    pub(super) fn ready(&self, now: Instant) -> Vec<PathBuf> {
        let mut ready: Vec<PathBuf> = self
            .pending
            .iter()
            .filter(|(_, s)| {
                s.size > 0
                    && now.saturating_duration_since(s.stable_since) >= self.settle
                    && s.retry_at.is_none_or(|t| now >= t)
            })
            .map(|(p, _)| p.clone())
            .collect();
        ready.sort();
        ready
    }

    /// The size and modification time a file not yet taken was last seen with.
    pub(super) fn version(&self, path: &Path) -> Option<(u64, Option<SystemTime>)> {
        self.pending.get(path).map(|s| (s.size, s.modified))
    }

    /// Marks a settled file as taken in the version last seen.
    pub(super) fn take(&mut self, path: &Path) {
        if let Some(s) = self.pending.remove(path) {
            self.taken.insert(path.to_path_buf(), (s.size, s.modified));
        }
    }

    /// A taken file that could not be read is tried again, not before `at`.
    pub(super) fn retry(&mut self, path: &Path, at: Instant) {
        if let Some((size, modified)) = self.taken.remove(path) {
            self.pending.insert(
                path.to_path_buf(),
                Seen { size, modified, stable_since: at.checked_sub(self.settle).unwrap_or(at), retry_at: Some(at) },
            );
        }
    }

    /// Whether every file present was taken in its present version.
    pub(super) fn all_taken(&self) -> bool {
        self.pending.values().all(|s| s.size == 0)
    }
}

/// A watched folder's loop: events and a rare full read find files, each complete file is
/// processed once; with `once`, return when every file present was taken.
pub(super) struct Watch {
    pub(super) dir: PathBuf,
    pub(super) pattern: Pattern,
    pub(super) settle: Duration,
    pub(super) poll: Duration,
    pub(super) once: bool,
}

/// The first wait before trying an unreadable file again; it doubles up to [`RESCAN`] × 10.
const RETRY: Duration = Duration::from_secs(15);

/// The first wait before trying again a file that met a full disk; it doubles up to [`RESCAN`].
const SPACE_RETRY: Duration = Duration::from_secs(5);

impl Watch {
    pub(super) fn run(&self, shared: &Shared, cam: &CameraRun, clock: &dyn Clock) {
        use notify::Watcher;
        let (tx, events) = crossbeam_channel::bounded::<PathBuf>(4096);
        let overflow = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (flag, relaxed) = (overflow.clone(), std::sync::atomic::Ordering::Relaxed);
        let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(1);
        cam.stop.wake_on_stop(stop_tx);
        let mut watcher = notify::recommended_watcher(move |res: notify::Result<notify::Event>| match res {
            Ok(ev) => {
                for p in ev.paths {
                    if tx.try_send(p).is_err() {
                        flag.store(true, relaxed);
                    }
                }
            }
            Err(_) => flag.store(true, relaxed),
        })
        .ok();
        let watching = match watcher.as_mut().map(|w| w.watch(&self.dir, notify::RecursiveMode::NonRecursive)) {
            Some(Ok(())) => true,
            Some(Err(e)) => {
                tracing::warn!(camera = %cam.name, dir = %self.dir.display(), error = %e, "cannot watch the folder; scanning it whole every poll");
                false
            }
            None => false,
        };
        let mut scan = FolderScan::new(&self.dir, self.pattern.clone(), self.settle);
        let mut last_full: Option<Instant> = None;
        let mut backoff: HashMap<PathBuf, Duration> = HashMap::new();
        let mut named: Vec<PathBuf> = Vec::new();
        while !cam.stop.is_stopped() {
            let now = clock.now();
            named.extend(events.try_iter());
            let full = !watching
                || self.once
                || overflow.swap(false, relaxed)
                || last_full.is_none_or(|t| now.saturating_duration_since(t) >= RESCAN);
            if full {
                scan.full_scan(now);
                last_full = Some(now);
                named.clear();
            } else {
                scan.recheck(named.drain(..), now);
            }
            for path in scan.ready(now) {
                if cam.stop.is_stopped() {
                    return;
                }
                if let Some(cl) = &shared.cluster {
                    // In a cluster a settled file is a job for whichever instance takes it.
                    let (size, modified) = scan.version(&path).unwrap_or_default();
                    scan.take(&path);
                    let abs = crate::provenance::absolute(&path);
                    if let Err(e) = cl.publish_job(&cam.name, &abs, size, modified) {
                        tracing::warn!(camera = %cam.name, file = %path.display(), error = %e, "job not published; will try again");
                        scan.retry(&path, clock.now() + JOB_RETRY);
                    }
                    continue;
                }
                scan.take(&path);
                match process_file(shared, cam, &path) {
                    Ok(_) => {
                        backoff.remove(&path);
                    }
                    Err(e) if e.out_of_space() => {
                        // A pause, not a fault of the recording: tried again until space returns.
                        cam.stats.out_of_space.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let wait = backoff.get(&path).map_or(SPACE_RETRY, |w| (*w * 2).min(RESCAN));
                        backoff.insert(path.clone(), wait);
                        scan.retry(&path, clock.now() + wait);
                        tracing::warn!(camera = %cam.name, file = %path.display(), error = %e, retry_in_s = wait.as_secs(), "no space left; paused, will try again");
                    }
                    Err(e) => {
                        cam.stats.errors.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let unreadable = matches!(e, Error::Io { .. });
                        if unreadable {
                            // Not recorded as failed: it may become readable (permissions, a mount).
                            let wait = backoff.get(&path).map_or(RETRY, |w| (*w * 2).min(RESCAN * 10));
                            backoff.insert(path.clone(), wait);
                            scan.retry(&path, clock.now() + wait);
                            tracing::warn!(camera = %cam.name, file = %path.display(), error = %e, retry_in_s = wait.as_secs(), "cannot read; will try again");
                        } else {
                            tracing::error!(camera = %cam.name, file = %path.display(), error = %e, "cannot process");
                        }
                    }
                }
            }
            let mut worked = false;
            if let Some(cl) = &shared.cluster {
                worked = take_job(shared, cam, cl, self.poll);
                if self.once && scan.all_taken() && !worked && cl.pending(&cam.name).is_ok_and(|n| n == 0) {
                    return;
                }
            } else if self.once && scan.all_taken() {
                return;
            }
            if worked {
                continue;
            }
            crossbeam_channel::select! {
                recv(events) -> p => named.extend(p.ok()),
                recv(stop_rx) -> _ => {}
                default(self.poll) => {}
            }
        }
    }
}

/// A settled file whose job could not be published (NATS unreachable) is published again,
/// not before this.
const JOB_RETRY: Duration = Duration::from_secs(2);

/// Takes the camera's next job from the cluster, waiting up to `wait`, and works on it.
/// Returns whether a job was taken.
fn take_job(shared: &Shared, cam: &CameraRun, cl: &Cluster, wait: Duration) -> bool {
    if cam.stop.is_stopped() {
        return false;
    }
    match cl.next_job(&cam.name, wait) {
        Ok(Some(d)) => {
            if let Err(e) = work_on(shared, cam, cl, &d) {
                tracing::warn!(camera = %cam.name, file = %d.job.path.display(), error = %e, "job put back");
                let _ = cl.put_back(&d, Duration::from_secs(2));
            }
            true
        }
        Ok(None) => false,
        Err(e) => {
            tracing::debug!(camera = %cam.name, error = %e, "no job taken (NATS unreachable?)");
            false
        }
    }
}

/// What `instance`'s ledger (in the shared ledger folder; this instance's own memory of it
/// when it is this one) records content `sha` as: `processed` or `failed` when the holder
/// recorded the outcome and then could not say so to NATS (it died, or the server was down
/// and the job came back after a restart).
fn finished_by(shared: &Shared, cl: &Cluster, instance: &str, sha: &str) -> Option<&'static str> {
    let outcome = |kind: &str| match kind {
        "processed" => Some("processed"),
        "failed" => Some("failed"),
        _ => None,
    };
    if instance == cl.settings.instance {
        return shared.done.lock().ok().and_then(|d| d.get(sha).and_then(|(_, k)| outcome(k)));
    }
    let path = cl.settings.ledger_dir.join(format!("{instance}.jsonl"));
    let records = crate::provenance::read_records(&path).ok()?;
    records.iter().rev().filter(|r| r.body["sha256"].as_str() == Some(sha)).find_map(|r| outcome(&r.kind))
}

/// Tells NATS what the ledger already says (a claim settled, a job acknowledged), again every
/// second while the server does not answer (an outage, a restart), until it does or the
/// daemon stops. An answer refusing it, given ten times while connected, is returned. A job
/// left unacknowledged comes back later and its claim or the ledger says it was done.
fn until_answered<T>(cl: &Cluster, cam: &CameraRun, what: &str, mut op: impl FnMut() -> Result<T>) -> Result<T> {
    let (mut warned, mut refused) = (false, 0);
    loop {
        let e = match op() {
            Ok(v) => {
                if warned {
                    tracing::info!(camera = %cam.name, "NATS answers again: {what}");
                }
                return Ok(v);
            }
            Err(e) => e,
        };
        refused += u32::from(cl.connected() && !crate::cluster::unanswered(&e));
        if refused >= 10 {
            return Err(e);
        }
        if !warned {
            tracing::warn!(camera = %cam.name, error = %e, "cannot {what} (NATS unreachable); trying again every second");
            warned = true;
        }
        if Clock::sleep(&super::clock::RealClock, Duration::from_secs(1), &cam.stop) {
            return Err(e);
        }
    }
}

/// One delivered job: claims its content across the cluster and flattens it, records it as
/// a duplicate or a failure, or puts it back; acknowledges it once the outcome is recorded.
fn work_on(shared: &Shared, cam: &CameraRun, cl: &Cluster, d: &Delivery) -> Result<()> {
    let path = d.job.path.clone();
    if !path.exists() {
        tracing::warn!(camera = %cam.name, file = %path.display(), "the job's file is gone; dropped");
        return cl.finished(d);
    }
    let _ = cl.progress(d);
    let (sha, size) = match file_sha256(&path) {
        Ok(v) => v,
        Err(e) => {
            // Not a fault of the recording (permissions, a mount): tried again later.
            tracing::warn!(camera = %cam.name, file = %path.display(), error = %e, "cannot read; will try again");
            return cl.put_back(d, RETRY);
        }
    };
    let abs = crate::provenance::absolute(&path);
    let key = abs.to_string_lossy().to_string();
    note_version(shared, cam, &abs, &key, &sha)?;
    let recorded = |k: &str| shared.done.lock().map(|d| d.contains_key(k)).unwrap_or(false);
    let held = match cl.claim(&sha, &key)? {
        Claim::Ours(held) => held,
        Claim::Done { path: first, state, .. } => {
            if first != key && !recorded(&format!("{key}\0{sha}")) {
                if state == "processed" {
                    record_duplicate(shared, cam, &abs, &sha, &first)?;
                    cl.counters.duplicates.fetch_add(1, Ordering::Relaxed);
                } else {
                    cl.counters.jobs_failed.fetch_add(1, Ordering::Relaxed);
                    let reason = format!("the same content as {first}, which failed");
                    shared.ledger.append(Failed { of: about(cam, &abs, &sha), reason })?;
                    shared.remember(&key, &sha, "duplicate");
                }
            }
            return cl.finished(d);
        }
        Claim::Busy { instance } => {
            tracing::debug!(camera = %cam.name, file = %key, holder = %instance, "content being worked on elsewhere");
            return cl.put_back(d, cl.settings.ack_wait);
        }
        Claim::Stale { left, revision } => {
            let Some(held) = cl.take_over(&sha, &key, &left, revision)? else {
                return cl.put_back(d, Duration::from_secs(1));
            };
            cl.counters.takeovers.fetch_add(1, Ordering::Relaxed);
            if let Some(state) = finished_by(shared, cl, &left.instance, &sha) {
                tracing::info!(camera = %cam.name, file = %key, from = %left.instance, state, "already recorded; the claim is settled");
                cl.settle_claim(&held, state)?;
                return cl.finished(d);
            }
            if left.attempts >= cl.settings.max_deliver {
                let reason = format!(
                    "{} attempts did not finish (the instances working on it stopped in the middle)",
                    left.attempts
                );
                fail(shared, cam, &abs, &sha, &reason)?;
                cl.counters.jobs_failed.fetch_add(1, Ordering::Relaxed);
                cl.settle_claim(&held, "failed")?;
                return cl.finished(d);
            }
            tracing::info!(camera = %cam.name, file = %key, from = %left.instance, attempt = held.attempts, "taking over an unfinished recording");
            held
        }
    };
    // Just before `processed` is recorded: the claim is still this instance's (renewed, so
    // nobody takes it over while the outcome is recorded). While NATS does not answer, asked
    // again until it does: the outputs are there, only the claim's answer is missing.
    let confirm = || until_answered(cl, cam, "confirm the claim", || cl.renew_claim(&held)).unwrap_or(false);
    let outcome = cl.while_working(d, &held, || flatten(shared, cam, &path, &sha, size, &confirm));
    match outcome {
        Ok(Outcome::Processed) => {
            cl.counters.jobs_finished.fetch_add(1, Ordering::Relaxed);
            until_answered(cl, cam, "settle the claim", || cl.settle_claim(&held, "processed"))?;
            until_answered(cl, cam, "acknowledge the job", || cl.finished(d))
        }
        Ok(Outcome::Failed) => {
            cl.counters.jobs_failed.fetch_add(1, Ordering::Relaxed);
            until_answered(cl, cam, "settle the claim", || cl.settle_claim(&held, "failed"))?;
            until_answered(cl, cam, "acknowledge the job", || cl.finished(d))
        }
        // Its delivery is the other instance's now: neither acknowledged nor put back here.
        Ok(Outcome::Lost) => Ok(()),
        Ok(Outcome::Interrupted) => {
            cl.settle_claim(&held, "released")?;
            cl.put_back(d, Duration::ZERO)
        }
        Err(e) => {
            let _ = cl.settle_claim(&held, "released");
            let wait = if e.out_of_space() { SPACE_RETRY } else { RETRY };
            tracing::warn!(camera = %cam.name, file = %key, error = %e, retry_in_s = wait.as_secs(), "not finished; put back");
            cl.put_back(d, wait)
        }
    }
}

pub(super) fn file_sha256(path: &Path) -> Result<(String, u64)> {
    crate::provenance::record::sha256_file(path).map_err(|e| Error::io(path, e))
}

/// What a record says of the watched file `abs` with content `sha`: its camera and its path,
/// written without loss (the bytes of a name that is not UTF-8 kept beside it).
pub(super) fn about(cam: &CameraRun, abs: &Path, sha: &str) -> Watched {
    Watched::new(&cam.name, abs, sha)
}

/// Records that the file at `key` now holds other content than it was last recorded with (a
/// recorder that overwrites, a file that grew): both versions' records then verify.
pub(super) fn note_version(shared: &Shared, cam: &CameraRun, abs: &Path, key: &str, sha: &str) -> Result<()> {
    let lock = || shared.versions.lock().map_err(|_| Error::Internal("the file versions lock was poisoned".into()));
    let before = lock()?.get(key).cloned();
    match before {
        Some(old) if old != sha => {
            shared.ledger.append(Superseded { of: about(cam, abs, sha), previous_sha256: old.as_str().into() })?;
            tracing::info!(camera = %cam.name, file = %key, previous = %old, "the file was replaced or grew; recorded as a new version");
        }
        Some(_) => return Ok(()),
        None => {}
    }
    lock()?.insert(key.to_string(), sha.to_string());
    Ok(())
}

/// Processes one complete file of a watched camera; records what happened. Returns whether
/// the file was processed now (false when it was done, a duplicate, or set aside before).
/// A full disk is returned as an error ([`Error::out_of_space`]), never recorded as the
/// file's failure: the caller tries again.
pub(super) fn process_file(shared: &Shared, cam: &CameraRun, path: &Path) -> Result<bool> {
    let (sha, size) = file_sha256(path)?;
    let abs = crate::provenance::absolute(path);
    let key = abs.to_string_lossy().to_string();
    note_version(shared, cam, &abs, &key, &sha)?;
    let known = {
        let done =
            shared.done.lock().map_err(|_| Error::Internal("the processed-files state lock was poisoned".into()))?;
        done.get(&sha).cloned().map(|prev| (prev, done.contains_key(&format!("{key}\0{sha}"))))
    };
    if let Some(((prev_path, status), recorded_duplicate)) = known {
        if prev_path != key && status == "processed" && !recorded_duplicate {
            record_duplicate(shared, cam, &abs, &sha, &prev_path)?;
        }
        return Ok(false);
    }
    Ok(flatten(shared, cam, path, &sha, size, &|| true)? == Outcome::Processed)
}

/// Records that the file at `abs` has the content already processed as `prev_path`.
pub(super) fn record_duplicate(shared: &Shared, cam: &CameraRun, abs: &Path, sha: &str, prev_path: &str) -> Result<()> {
    let key = abs.to_string_lossy();
    shared.ledger.append(Duplicate { of: about(cam, abs, sha), same_as: prev_path.to_string() })?;
    shared.remember(&key, sha, "duplicate");
    tracing::info!(camera = %cam.name, file = %key, same_as = %prev_path, "duplicate content; not processed again");
    Ok(())
}

/// How one attempt at a recording ended (as recorded).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Outcome {
    /// Flattened; `processed` recorded.
    Processed,
    /// Set aside; `failed` recorded.
    Failed,
    /// Cut short by a stop; `interrupted` recorded, to be taken up again.
    Interrupted,
    /// Finished here, but `confirm` said another instance had taken it over: `interrupted`
    /// recorded instead of `processed` (the outputs written are recorded either way).
    Lost,
}

/// Flattens one recording whose content is `sha` (this instance holds it): records its
/// input, outputs and outcome. `confirm` is asked just before `processed` is recorded whether
/// the recording is still this instance's to finish.
pub(super) fn flatten(
    shared: &Shared,
    cam: &CameraRun,
    path: &Path,
    sha: &str,
    size: u64,
    confirm: &dyn Fn() -> bool,
) -> Result<Outcome> {
    let abs = crate::provenance::absolute(path);
    let key = abs.to_string_lossy().to_string();
    let sha = sha.to_string();
    tracing::info!(camera = %cam.name, file = %key, "processing");
    shared.ledger.append(Input {
        file: FileName::given(&abs),
        size: Some(size),
        sha256: Some(sha.as_str().into()),
        command: Some("run".into()),
        camera: Some(cam.name.clone()),
        ..Input::default()
    })?;
    // Outputs are named after the file and its content, so a file that grew and is processed
    // again never overwrites the outputs of its earlier version.
    let stem = format!("{}_{}", path.file_stem().and_then(|s| s.to_str()).unwrap_or("video"), &sha[..8]);
    let out_root = shared.output_dir.join(&cam.name);
    let spec = cam.spec.clone();
    let naming = Naming::File { stem: &stem };
    let make_views = |camera: &crate::geometry::Camera| camera_views(cam, &out_root, camera, &naming);
    let camera_fn = |w: u32, h: u32| spec.build(w, h);
    let open = video::OpenOptions { file: Some(abs.clone()), ..video::OpenOptions::default() };
    let mut job = camera_job(shared, cam, key.clone(), &camera_fn, &make_views, open, &naming);
    job.source_sha256 = Some(sha.clone());
    let result = run(job);
    let stopped = cam.stop.is_stopped();
    let full = match &result {
        Err(e) if e.out_of_space() => Some(e.to_string()),
        Ok(s) => s.damage.iter().map(|(_, r)| r).find(|r| crate::error::out_of_space_words(r)).cloned(),
        Err(_) => None,
    };
    if let Some(reason) = full {
        // Cut short by a full disk: recorded if the ledger still can be written, and tried again.
        let frames = result.as_ref().map_or(0, |s| s.frames);
        let body = Interrupted { of: about(cam, &abs, &sha), frames, reason: Some(reason.to_string()) };
        let _ = shared.ledger.append(body);
        return Err(match result {
            Err(e) => e,
            Ok(_) => Error::io(&abs, std::io::Error::new(std::io::ErrorKind::StorageFull, reason)),
        });
    }
    match result {
        Ok(s) if s.damage.is_empty() && !stopped && !confirm() => {
            if cam.stop.is_stopped() {
                // Stopped while NATS did not answer: not known to be another's; the job comes back.
                let reason = "stopped before the cluster could confirm the claim";
                let body = Interrupted { of: about(cam, &abs, &sha), frames: s.frames, reason: Some(reason.into()) };
                shared.ledger.append(body)?;
                return Ok(Outcome::Interrupted);
            }
            shared.ledger.append(Interrupted {
                of: about(cam, &abs, &sha),
                frames: s.frames,
                reason: Some("another instance took the recording over".into()),
            })?;
            tracing::warn!(camera = %cam.name, file = %key, "finished, but another instance had taken it over; recorded as interrupted");
            Ok(Outcome::Lost)
        }
        Ok(s) if s.damage.is_empty() && !stopped => {
            shared.ledger.append(Processed { of: about(cam, &abs, &sha), frames: s.frames, outputs: s.outputs })?;
            shared.remember(&key, &sha, "processed");
            tracing::info!(camera = %cam.name, file = %key, frames = s.frames, outputs = s.outputs, "processed");
            Ok(Outcome::Processed)
        }
        Ok(s) if stopped => {
            // Cut short by shutdown or reload: recorded, and taken up again next time.
            shared.ledger.append(Interrupted { of: about(cam, &abs, &sha), frames: s.frames, reason: None })?;
            Ok(Outcome::Interrupted)
        }
        Ok(s) => {
            let reason = s.damage.iter().take(5).map(|(f, r)| format!("frame {f}: {r}")).collect::<Vec<_>>().join("; ");
            fail(shared, cam, &abs, &sha, &format!("incomplete after {} frames: {reason}", s.frames))
        }
        Err(e) => fail(shared, cam, &abs, &sha, &e.to_string()),
    }
}

pub(super) fn fail(shared: &Shared, cam: &CameraRun, abs: &Path, sha: &str, reason: &str) -> Result<Outcome> {
    cam.stats.errors.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let key = abs.to_string_lossy();
    tracing::warn!(camera = %cam.name, file = %key, %reason, "set aside");
    shared.ledger.append(Failed { of: about(cam, abs, sha), reason: reason.to_string() })?;
    shared.remember(&key, sha, "failed");
    Ok(Outcome::Failed)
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
        let mut scan = FolderScan::new(dir.path(), Pattern::new("*.mp4").unwrap(), Duration::from_secs(5));
        let file = dir.path().join("a.mp4");
        std::fs::write(&file, b"part").unwrap();
        std::fs::write(dir.path().join(".hidden.mp4"), b"x").unwrap();
        std::fs::write(dir.path().join("empty.mp4"), b"").unwrap();
        scan.full_scan(clock.now());
        assert!(scan.ready(clock.now()).is_empty());
        clock.advance(Duration::from_secs(4));
        scan.recheck([], clock.now());
        assert!(scan.ready(clock.now()).is_empty());
        // The recorder writes more: the settling time starts again.
        std::fs::write(&file, b"part and more").unwrap();
        clock.advance(Duration::from_secs(2));
        scan.recheck([file.clone()], clock.now());
        assert!(scan.ready(clock.now()).is_empty());
        clock.advance(Duration::from_secs(5));
        scan.recheck([], clock.now());
        assert_eq!(scan.ready(clock.now()), vec![file.clone()]);
        scan.take(&file);
        assert!(scan.ready(clock.now()).is_empty() && scan.all_taken());
        // A file that was last written long ago is complete when first seen.
        let old = dir.path().join("old.mp4");
        std::fs::write(&old, b"archive").unwrap();
        let f = std::fs::File::options().write(true).open(&old).unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(3600)).unwrap();
        drop(f);
        scan.recheck([old.clone()], clock.now());
        assert_eq!(scan.ready(clock.now()), vec![old.clone()]);
        // A file that could not be read is tried again later, not at once and not never.
        scan.take(&old);
        scan.retry(&old, clock.now() + Duration::from_secs(15));
        assert!(scan.ready(clock.now()).is_empty());
        clock.advance(Duration::from_secs(16));
        scan.recheck([], clock.now());
        assert_eq!(scan.ready(clock.now()), vec![old.clone()]);
        // A file that disappears is forgotten.
        std::fs::remove_file(&old).unwrap();
        scan.recheck([], clock.now());
        assert!(scan.ready(clock.now()).is_empty());
    }

    /// Issue 14, case 7: with many files already done, noticing a new one costs a few metadata
    /// reads, not one per file in the folder.
    #[test]
    fn noticing_a_new_file_does_not_grow_with_the_files_done() {
        use crate::daemon::clock::{Clock, SimClock};
        let dir = tempfile::tempdir().unwrap();
        let clock = SimClock::new();
        let mut scan = FolderScan::new(dir.path(), Pattern::new("*.mp4").unwrap(), Duration::from_secs(1));
        let n = 5_000;
        for k in 0..n {
            std::fs::write(dir.path().join(format!("old{k:05}.mp4")), b"done").unwrap();
        }
        scan.full_scan(clock.now());
        assert_eq!(scan.stats, n, "a full read is linear");
        clock.advance(Duration::from_secs(2));
        for p in scan.ready(clock.now()) {
            scan.take(&p);
        }
        assert!(scan.all_taken());
        let before = scan.stats;
        let new = dir.path().join("new.mp4");
        std::fs::write(&new, b"a new recording").unwrap();
        scan.recheck([new.clone()], clock.now());
        clock.advance(Duration::from_secs(2));
        scan.recheck([], clock.now());
        assert_eq!(scan.ready(clock.now()), vec![new]);
        assert!(scan.stats - before <= 2, "{} metadata reads to notice one new file", scan.stats - before);
    }
}
