//! `verify`: checks every line, the hash chain, each record's hash, checkpoints (Merkle tree
//! heads recomputed from the records), signatures, and the files that records name; names
//! the first problem. Optionally re-creates every output from its recorded recipe.

use super::keys;
use super::merkle::{leaf_hash, Frontier};
use super::record::{self, sha256_hex, Record, GENESIS};
use crate::error::{Error, Result};
use ed25519_dalek::VerifyingKey;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// What to check besides the ledger itself.
#[derive(Debug, Default, Clone)]
pub struct Options {
    /// The trusted public key; without it signatures are checked against the key the ledger's
    /// start record announces.
    pub public_key: Option<PathBuf>,
    /// A checkpoint line kept elsewhere: the ledger must still contain it (catches truncation).
    pub retained_checkpoint: Option<PathBuf>,
    /// Skip re-hashing the files the records name.
    pub skip_files: bool,
}

/// Re-creates an output's bytes from the recipe its record holds (the pipeline's
/// `reproduce::output_bytes`, handed in by the command: provenance depends on nothing above it).
pub trait Reproducer {
    /// The bytes `recipe` produces.
    fn reproduce(&self, recipe: &serde_json::Value) -> Result<Vec<u8>>;
}

impl<F: Fn(&serde_json::Value) -> Result<Vec<u8>>> Reproducer for F {
    fn reproduce(&self, recipe: &serde_json::Value) -> Result<Vec<u8>> {
        self(recipe)
    }
}

/// What a successful verification covered.
#[derive(Debug, Default, Clone)]
pub struct Report {
    /// Records read.
    pub records: u64,
    /// Checkpoints whose tree head matched.
    pub checkpoints: u64,
    /// Signatures that verified.
    pub signatures: u64,
    /// Files re-hashed.
    pub files: u64,
    /// Outputs re-created bit for bit.
    pub reproduced: u64,
    /// The key fingerprint signatures were checked against.
    pub key_fingerprint: Option<String>,
    /// True when the key came from the ledger itself rather than `--public-key`.
    pub key_from_ledger: bool,
    /// True when the ledger ends with a clean stop.
    pub clean_end: bool,
}

fn bad(path: &Path, seq: u64, why: impl std::fmt::Display) -> Error {
    Error::Decode { path: path.to_path_buf(), reason: format!("record {seq}: {why}") }
}

/// Verifies the ledger at `path`; re-creates every output with `reproducer` when given.
pub fn verify(path: &Path, opts: &Options, reproducer: Option<&dyn Reproducer>) -> Result<Report> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut trusted: Option<VerifyingKey> = match &opts.public_key {
        Some(p) => Some(keys::read_verifying(p)?),
        None => None,
    };
    let mut rep = Report { key_from_ledger: opts.public_key.is_none(), ..Report::default() };
    let mut frontier = Frontier::default();
    let mut prev = GENESIS.to_string();
    let mut seq = 0u64;
    let mut at = 0usize;
    let mut kinds = (String::new(), String::new());
    let mut lost: BTreeSet<String> = BTreeSet::new();
    let mut records: Vec<Record> = Vec::new();
    while at < bytes.len() {
        let Some(nl) = bytes[at..].iter().position(|b| *b == b'\n') else {
            return Err(bad(path, seq, format!("torn last line ({} bytes without a newline)", bytes.len() - at)));
        };
        let line = std::str::from_utf8(&bytes[at..at + nl]).map_err(|_| bad(path, seq, "not UTF-8"))?;
        let r = record::parse(line).map_err(|e| bad(path, seq, e))?;
        if r.seq != seq {
            return Err(bad(
                path,
                seq,
                format!("sequence number {} where {seq} was expected (deleted, inserted or reordered records)", r.seq),
            ));
        }
        if r.prev != prev {
            return Err(bad(path, seq, "prev does not match the previous record's hash (the chain is broken)"));
        }
        if sha256_hex(&r.canonical) != r.hash {
            return Err(bad(path, seq, "hash does not match the record's content (edited)"));
        }
        if r.kind == "start" && trusted.is_none() {
            if let Some(k) = r.body["public_key"].as_str() {
                let b = hex::decode(k).ok().and_then(|b| <[u8; 32]>::try_from(b).ok());
                trusted = b.and_then(|b| VerifyingKey::from_bytes(&b).ok());
            }
        }
        if r.kind == "checkpoint" {
            let size = r.body["tree_size"].as_u64().ok_or_else(|| bad(path, seq, "checkpoint without tree_size"))?;
            if size != frontier.size() {
                return Err(bad(
                    path,
                    seq,
                    format!("checkpoint covers {size} records, {} precede it", frontier.size()),
                ));
            }
            if r.body["root"].as_str() != Some(&hex::encode(frontier.root())) {
                return Err(bad(path, seq, "checkpoint tree head does not match the records before it"));
            }
            let fp = r.body["key_fingerprint"].as_str();
            match (fp, &r.sig) {
                (Some(_), None) => return Err(bad(path, seq, "checkpoint names a key but carries no signature")),
                (None, Some(_)) => return Err(bad(path, seq, "signature without a key fingerprint")),
                _ => {}
            }
            rep.checkpoints += 1;
        }
        if let Some(sig) = &r.sig {
            let key = trusted
                .as_ref()
                .ok_or_else(|| bad(path, seq, "signed, but no public key is known (give --public-key)"))?;
            let fp = keys::fingerprint(key);
            if r.body["key_fingerprint"].as_str().is_some_and(|f| f != fp) {
                return Err(bad(path, seq, "signed by another key than the one given"));
            }
            let hash = hex::decode(&r.hash).unwrap_or_default();
            if !keys::verify(key, &hash, sig) {
                return Err(bad(path, seq, "wrong signature"));
            }
            rep.signatures += 1;
            rep.key_fingerprint = Some(fp);
        }
        if r.kind == "recovery" || r.kind == "retired" {
            let list = if r.kind == "recovery" { &r.body["lost_outputs"] } else { &r.body["paths"] };
            for p in list.as_array().into_iter().flatten().filter_map(|v| v.as_str()) {
                lost.insert(p.to_string());
            }
        }
        frontier.push(leaf_hash(&r.canonical));
        prev = r.hash.clone();
        kinds = (std::mem::take(&mut kinds.1), r.kind.clone());
        records.push(r);
        seq += 1;
        at += nl + 1;
    }
    rep.records = seq;
    rep.clean_end = kinds.1 == "stop" || (kinds.0 == "stop" && kinds.1 == "checkpoint");

    if let Some(cp) = &opts.retained_checkpoint {
        let text = std::fs::read_to_string(cp).map_err(|e| Error::io(cp, e))?;
        let kept = record::parse(text.trim_end()).map_err(|e| Error::Decode { path: cp.clone(), reason: e })?;
        match records.get(kept.seq as usize) {
            None => {
                return Err(Error::Decode {
                    path: path.to_path_buf(),
                    reason: format!(
                        "truncated: the retained checkpoint is record {} but the ledger ends after {} records",
                        kept.seq, seq
                    ),
                })
            }
            Some(r) if r.hash != kept.hash => return Err(bad(path, kept.seq, "differs from the retained checkpoint")),
            Some(_) => {}
        }
    }

    if !opts.skip_files {
        for r in &records {
            if r.kind != "input" && r.kind != "output" {
                continue;
            }
            let (Some(p), Some(sum)) = (r.body["path"].as_str(), r.body["sha256"].as_str()) else { continue };
            if r.kind == "output" && lost.contains(p) {
                continue;
            }
            let (got, size) =
                record::sha256_file(Path::new(p)).map_err(|e| bad(path, r.seq, format!("{} {p}: {e}", r.kind)))?;
            if got != sum || r.body["size"].as_u64() != Some(size) {
                let what = if r.kind == "input" { "replaced or altered" } else { "altered" };
                return Err(bad(path, r.seq, format!("{} {p}: SHA-256 does not match ({what})", r.kind)));
            }
            rep.files += 1;
        }
    }
    if let Some(repro) = reproducer {
        for r in records.iter().filter(|r| r.kind == "output" && r.body.get("recipe").is_some()) {
            let p = r.body["path"].as_str().unwrap_or("");
            if lost.contains(p) {
                continue;
            }
            let got = repro
                .reproduce(&r.body["recipe"])
                .map_err(|e| bad(path, r.seq, format!("cannot reproduce {p}: {e}")))?;
            if Some(sha256_hex(&got).as_str()) != r.body["sha256"].as_str() {
                return Err(bad(path, r.seq, format!("re-created {p} differs from the recorded output")));
            }
            rep.reproduced += 1;
        }
    }
    Ok(rep)
}

/// Every record's leaf hash and the parsed records, for proofs.
pub fn read_records(path: &Path) -> Result<Vec<Record>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    text.lines().enumerate().map(|(i, l)| record::parse(l).map_err(|e| bad(path, i as u64, e))).collect()
}
