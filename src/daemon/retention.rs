//! Retention: outputs older than `retention_days` are deleted, and each deletion is recorded
//! (before it happens) so that `verify` knows the file was retired, not lost. Only files the
//! ledger records as outputs are ever deleted: a recording, a note or anything else an operator
//! put under `output_dir` stays.

use super::camera::Shared;
use crate::provenance::body::Retired;
use crate::provenance::RecordedPath;
use std::path::Path;
use std::time::Duration;

/// Deletes outputs older than `days` under `root` that the ledger records as outputs (never
/// the status file, temporary files of writes in progress, or a file flat360 did not write)
/// and records each deletion.
pub(super) fn apply(shared: &Shared, root: &Path, days: f64) {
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
            } else if !e.file_name().as_encoded_bytes().starts_with(b".") && m.modified().is_ok_and(|t| t < cutoff) {
                retired.push(p);
            }
        }
    }
    retired.sort();
    let recorded = match shared.ledger.recorded_outputs(retired.clone()) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(error = %e, "retention skipped: cannot ask the ledger which files are outputs");
            return;
        }
    };
    let kept = retired.len() - recorded.iter().filter(|r| **r).count();
    if kept > 0 {
        tracing::info!(files = kept, "old files under output_dir that the ledger does not record as outputs are kept");
    }
    let retired: Vec<_> = retired.into_iter().zip(recorded).filter_map(|(p, r)| r.then_some(p)).collect();
    for chunk in retired.chunks(500) {
        let paths: Vec<RecordedPath> = chunk.iter().map(|p| RecordedPath::given(p)).collect();
        // Recorded first: a crash between record and deletion leaves a file verify no longer needs.
        if shared.ledger.append(Retired { paths, reason: format!("retention of {days} days") }).is_ok() {
            for p in chunk {
                let _ = std::fs::remove_file(p);
            }
            tracing::info!(files = chunk.len(), "outputs past retention deleted");
        }
    }
}
