//! The cluster-wide cross-check of `flat360 verify --cluster`, over the instances' ledgers
//! (each verified on its own first): every recording taken up was processed exactly once
//! across the cluster, or recorded as failed; every attempt an instance started ends in its
//! own ledger (processed, failed or interrupted — a killed instance records its interruption
//! when it starts again); every duplicate names content processed somewhere; every file in a
//! watched folder is accounted for; every file under the output folder is an output some
//! ledger records with its bytes; every witnessed checkpoint is, byte for byte, the record of
//! that number in its instance's ledger.

use super::witness::Witnessed;
use crate::error::{Error, Result};
use crate::provenance::record::Record;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

/// One instance's ledger as read.
pub struct InstanceLedger {
    /// The instance (the ledger's file stem).
    pub instance: String,
    /// The ledger file.
    pub path: PathBuf,
    /// Its records.
    pub records: Vec<Record>,
    /// Its lines, without newlines (line n is record n).
    pub lines: Vec<String>,
}

impl InstanceLedger {
    /// Reads `path` (already verified).
    pub fn read(path: &Path) -> Result<InstanceLedger> {
        let records = crate::provenance::read_records(path)?;
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let instance = path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
        Ok(InstanceLedger {
            instance,
            path: path.to_path_buf(),
            records,
            lines: text.lines().map(str::to_string).collect(),
        })
    }
}

/// What else the cross-check looks at.
#[derive(Default)]
pub struct Scope<'a> {
    /// Watched folders' files that must be accounted for: (camera, path).
    pub watched: Vec<(String, PathBuf)>,
    /// The output folder whose files must all be recorded outputs.
    pub output_dir: Option<&'a Path>,
    /// The checkpoints the stream witnessed.
    pub witnessed: Option<&'a [Witnessed]>,
}

/// What the cross-check counted.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Summary {
    /// Distinct contents taken up.
    pub contents: usize,
    /// Processed (each exactly once).
    pub processed: usize,
    /// Recorded as failed.
    pub failed: usize,
    /// Duplicate names recorded.
    pub duplicates: usize,
    /// Attempts recorded as interrupted (taken up again elsewhere or later).
    pub interrupted: usize,
    /// Output files checked against their records.
    pub outputs: usize,
    /// Witnessed checkpoints matched.
    pub witnessed: usize,
    /// Watched files accounted for.
    pub watched: usize,
}

fn named(r: &Record) -> Option<String> {
    crate::provenance::paths::get(&r.body, "abs_path")
        .or_else(|| crate::provenance::paths::get(&r.body, "path"))
        .map(|p| p.to_string_lossy().to_string())
}

fn fail(what: String) -> Error {
    Error::Decode { path: PathBuf::from("cluster"), reason: what, source: None }
}

/// Cross-checks the cluster; the first inconsistency is the error.
pub fn cross_check(ledgers: &[InstanceLedger], scope: &Scope<'_>) -> Result<Summary> {
    let mut s = Summary::default();
    // Content → where it was processed, failed; (path, content) of duplicates.
    let mut processed: HashMap<String, Vec<(String, u64, String)>> = HashMap::new();
    let mut failed: HashMap<String, Vec<String>> = HashMap::new();
    let mut taken: BTreeMap<String, (String, u64)> = BTreeMap::new();
    let mut accounted: HashSet<(String, String)> = HashSet::new();
    let mut duplicates: Vec<(String, u64, String, String)> = Vec::new();
    let mut outputs: HashMap<String, HashSet<String>> = HashMap::new();
    for l in ledgers {
        // Attempts open in this ledger: content → the input record's number.
        let mut open: HashMap<String, u64> = HashMap::new();
        for r in &l.records {
            let sha = r.body["sha256"].as_str().map(str::to_string);
            match (r.kind.as_str(), sha) {
                ("input", Some(sha)) if r.body.get("camera").is_some() => {
                    open.insert(sha.clone(), r.seq);
                    taken.entry(sha).or_insert((l.instance.clone(), r.seq));
                }
                ("processed", Some(sha)) => {
                    open.remove(&sha);
                    let p = named(r).unwrap_or_default();
                    accounted.insert((p.clone(), sha.clone()));
                    processed.entry(sha).or_default().push((l.instance.clone(), r.seq, p));
                }
                ("failed", Some(sha)) => {
                    open.remove(&sha);
                    let p = named(r).unwrap_or_default();
                    accounted.insert((p.clone(), sha.clone()));
                    failed.entry(sha).or_default().push(l.instance.clone());
                }
                ("interrupted", Some(sha)) => {
                    open.remove(&sha);
                    s.interrupted += 1;
                }
                ("duplicate", Some(sha)) => {
                    let p = named(r).unwrap_or_default();
                    accounted.insert((p.clone(), sha.clone()));
                    let same_as = r.body["same_as"].as_str().unwrap_or_default().to_string();
                    duplicates.push((l.instance.clone(), r.seq, sha, same_as));
                }
                ("output", Some(sha)) => {
                    if let Some(p) = named(r) {
                        outputs.entry(p).or_default().insert(sha);
                    }
                }
                _ => {}
            }
        }
        if let Some((sha, seq)) = open.into_iter().min_by_key(|(_, seq)| *seq) {
            return Err(fail(format!(
                "{} record {seq}: the recording {sha} was taken up and never finished, failed or recorded as interrupted",
                l.instance
            )));
        }
    }
    for (sha, (instance, seq)) in &taken {
        let done = processed.get(sha).map_or(0, Vec::len);
        if done > 1 {
            let by: Vec<String> = processed[sha].iter().map(|(i, n, _)| format!("{i} record {n}")).collect();
            return Err(fail(format!("the recording {sha} was processed {done} times: {}", by.join(", "))));
        }
        if done == 0 && !failed.contains_key(sha) {
            return Err(fail(format!(
                "the recording {sha} (taken up by {instance} record {seq}) was never processed nor recorded as failed"
            )));
        }
        s.contents += 1;
    }
    s.processed = processed.len();
    s.failed = failed.keys().filter(|k| !processed.contains_key(*k)).count();
    for (instance, seq, sha, same_as) in &duplicates {
        let ok = processed.get(sha).is_some_and(|v| v.iter().any(|(_, _, p)| p == same_as));
        if !ok {
            return Err(fail(format!(
                "{instance} record {seq}: a duplicate of {same_as}, which no ledger records as processed with that content"
            )));
        }
    }
    s.duplicates = duplicates.len();
    for (camera, path) in &scope.watched {
        let (sha, _) = crate::provenance::record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        let key = path.to_string_lossy().to_string();
        if !accounted.contains(&(key.clone(), sha.clone())) {
            return Err(fail(format!(
                "camera {camera}: {key} is in a watched folder and no ledger says it was processed, failed or a duplicate"
            )));
        }
        s.watched += 1;
    }
    if let Some(root) = scope.output_dir {
        let mut stack = vec![root.to_path_buf()];
        while let Some(dir) = stack.pop() {
            let Ok(rd) = std::fs::read_dir(&dir) else { continue };
            for e in rd.flatten() {
                let path = e.path();
                let hidden = e.file_name().to_string_lossy().starts_with('.');
                match e.file_type() {
                    Ok(t) if t.is_dir() => stack.push(path),
                    Ok(t) if t.is_file() && !hidden => {
                        let key = path.to_string_lossy().to_string();
                        let (sha, _) =
                            crate::provenance::record::sha256_file(&path).map_err(|e| Error::io(&path, e))?;
                        match outputs.get(&key) {
                            Some(shas) if shas.contains(&sha) => s.outputs += 1,
                            Some(_) => {
                                return Err(fail(format!(
                                    "{key}: its bytes are not the bytes any ledger records for it"
                                )))
                            }
                            None => return Err(fail(format!("{key}: an output no ledger records"))),
                        }
                    }
                    _ => {}
                }
            }
        }
    }
    if let Some(list) = scope.witnessed {
        let by_instance: HashMap<&str, &InstanceLedger> = ledgers.iter().map(|l| (l.instance.as_str(), l)).collect();
        for w in list {
            let Some(l) = by_instance.get(w.instance.as_str()) else {
                return Err(fail(format!(
                    "instance {}: checkpoints were witnessed and its ledger is missing",
                    w.instance
                )));
            };
            match l.lines.get(w.seq as usize) {
                Some(line) if *line == w.line => s.witnessed += 1,
                Some(_) => {
                    return Err(fail(format!(
                        "{} record {}: not the checkpoint the stream witnessed (the ledger was changed after it)",
                        l.path.display(),
                        w.seq
                    )))
                }
                None => {
                    return Err(fail(format!(
                        "{}: the stream witnessed checkpoint record {}, which the ledger no longer has (cut back)",
                        l.path.display(),
                        w.seq
                    )))
                }
            }
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::provenance::Ledger;
    use serde_json::json;

    /// A ledger of `instance` in `dir` with the given daemon records.
    fn ledger(dir: &Path, instance: &str, records: &[(&str, serde_json::Value)]) -> InstanceLedger {
        let path = dir.join(format!("{instance}.jsonl"));
        let (mut l, _) = Ledger::open(&path, None).unwrap();
        for (kind, body) in records {
            l.append_json(kind.parse().unwrap(), body.clone()).unwrap();
        }
        l.close().unwrap();
        InstanceLedger::read(&path).unwrap()
    }

    fn body(path: &str, sha: &str) -> serde_json::Value {
        json!({ "camera": "lobby", "path": path, "sha256": sha })
    }

    #[test]
    fn one_processed_per_content_across_the_cluster() {
        let dir = tempfile::tempdir().unwrap();
        let (p, sha) = ("/w/a.mp4", "aa".repeat(32));
        let a = ledger(dir.path(), "a", &[("input", body(p, &sha)), ("interrupted", body(p, &sha))]);
        let b = ledger(dir.path(), "b", &[("input", body(p, &sha)), ("processed", body(p, &sha))]);
        let s = cross_check(&[a, b], &Scope::default()).unwrap();
        assert_eq!((s.contents, s.processed, s.interrupted), (1, 1, 1));
        // Processed by both: the cross-check names both records.
        let dir = tempfile::tempdir().unwrap();
        let a = ledger(dir.path(), "a", &[("input", body(p, &sha)), ("processed", body(p, &sha))]);
        let b = ledger(dir.path(), "b", &[("input", body(p, &sha)), ("processed", body(p, &sha))]);
        let e = cross_check(&[a, b], &Scope::default()).unwrap_err().to_string();
        assert!(e.contains("processed 2 times") && e.contains("a record") && e.contains("b record"), "{e}");
    }

    #[test]
    fn an_attempt_that_never_ended_and_a_duplicate_of_nothing_fail() {
        let dir = tempfile::tempdir().unwrap();
        let (p, sha) = ("/w/a.mp4", "bb".repeat(32));
        let a = ledger(dir.path(), "a", &[("input", body(p, &sha))]);
        let e = cross_check(&[a], &Scope::default()).unwrap_err().to_string();
        assert!(e.contains("never finished"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let mut dup = body("/w/b.mp4", &sha);
        dup["same_as"] = json!(p);
        let a = ledger(dir.path(), "a", &[("duplicate", dup)]);
        let e = cross_check(&[a], &Scope::default()).unwrap_err().to_string();
        assert!(e.contains("a duplicate of /w/a.mp4"), "{e}");
    }

    #[test]
    fn a_witnessed_checkpoint_must_be_the_ledgers_record() {
        let dir = tempfile::tempdir().unwrap();
        let a = ledger(dir.path(), "a", &[("reload", json!({ "cameras": [] }))]);
        let (seq, line) = a
            .lines
            .iter()
            .enumerate()
            .find(|(_, l)| l.contains("\"kind\":\"checkpoint\""))
            .map(|(i, l)| (i as u64, l.clone()))
            .unwrap();
        let good = [Witnessed { instance: "a".into(), seq, line: line.clone() }];
        let s = cross_check(std::slice::from_ref(&a), &Scope { witnessed: Some(&good), ..Scope::default() }).unwrap();
        assert_eq!(s.witnessed, 1);
        let other = [Witnessed { instance: "a".into(), seq: 1, line: line.clone() }];
        let e = cross_check(std::slice::from_ref(&a), &Scope { witnessed: Some(&other), ..Scope::default() })
            .unwrap_err()
            .to_string();
        assert!(e.contains("not the checkpoint the stream witnessed"), "{e}");
        let gone = [Witnessed { instance: "a".into(), seq: 10_000, line }];
        let e = cross_check(&[a], &Scope { witnessed: Some(&gone), ..Scope::default() }).unwrap_err().to_string();
        assert!(e.contains("no longer has"), "{e}");
    }
}
