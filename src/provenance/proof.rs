//! Inclusion proofs of single records (docs/ledger.md "Inclusion proofs"): the record's stored
//! line, the audit path of RFC 9162 §2.1.3.1 to the tree head of a later checkpoint, that
//! checkpoint's stored line, and the key rotation lines that connect a trusted key to the
//! checkpoint's key. Everything is carried as the exact bytes of the ledger, never re-encoded.

use super::keys;
use super::merkle::{inclusion_path, leaf_hash, verify_inclusion, Hash};
use super::read_records;
use super::record::{self, is_hex, sha256_hex, Kind, Record};
use crate::error::{Error, Result};
use ed25519_dalek::VerifyingKey;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// The proof format's name.
pub const FORMAT: &str = "flat360-inclusion-proof-v1";

/// The proof of record `n` against the latest checkpoint that covers it (preferring a signed
/// one), as a JSON document.
pub fn prove(ledger: &Path, n: u64) -> Result<Value> {
    let recs = read_records(ledger)?;
    let target = recs
        .get(n as usize)
        .ok_or_else(|| Error::param("--record", n, format!("the ledger has {} records", recs.len())))?;
    let covering = |r: &&Record| {
        r.kind() == Kind::Checkpoint && r.body.get("tree_size").and_then(Value::as_u64).is_some_and(|s| s > n)
    };
    let cp = recs
        .iter()
        .rev()
        .filter(covering)
        .find(|r| r.sig.is_some())
        .or_else(|| recs.iter().rev().find(covering))
        .ok_or_else(|| Error::param("--record", n, "no checkpoint covers it yet"))?;
    let size = cp.body.get("tree_size").and_then(Value::as_u64).unwrap_or(0) as usize;
    let leaves: Vec<Hash> = recs.iter().take(size).map(|r| leaf_hash(&r.canonical)).collect();
    if leaves.len() != size {
        return Err(Error::param("--record", n, "the checkpoint covers more records than the ledger holds"));
    }
    let path = inclusion_path(n as usize, &leaves);
    let rotations: Vec<&str> = recs
        .iter()
        .take_while(|r| r.seq < cp.seq)
        .filter(|r| r.kind() == Kind::Rotation)
        .map(|r| r.line.as_str())
        .collect();
    Ok(json!({
        "format": FORMAT,
        "record": target.line,
        "leaf_index": n,
        "tree_size": size,
        "root": cp.body.get("root"),
        "audit_path": path.iter().map(hex::encode).collect::<Vec<_>>(),
        "checkpoint": cp.line,
        "rotations": rotations,
    }))
}

/// What a proof showed.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The record's sequence number.
    pub seq: u64,
    /// The tree's size.
    pub tree_size: u64,
    /// The tree head (hex).
    pub root: String,
    /// The fingerprint of the trusted (or rotated-to) key whose signature verified; None
    /// when no trusted key was given.
    pub signed_by: Option<String>,
}

fn hex32(s: &str) -> Option<Hash> {
    if !is_hex(s, 64) {
        return None;
    }
    hex::decode(s).ok().and_then(|b| b.try_into().ok())
}

fn member_line(proof: &Value, member: &str) -> std::result::Result<Record, String> {
    let line = proof.get(member).and_then(Value::as_str).ok_or_else(|| format!("{member} missing"))?;
    let r = record::parse(line).map_err(|e| format!("{member}: {e}"))?;
    if sha256_hex(&r.canonical) != r.hash {
        return Err(format!("{member}: its hash does not match its content"));
    }
    Ok(r)
}

/// Checks a proof (RFC 9162 §2.1.3.2) and, with trusted keys, the checkpoint's signature by
/// one of them or by a key the proof's rotation lines introduce from one of them.
pub fn check(proof: &Value, trusted: &[VerifyingKey]) -> std::result::Result<Checked, String> {
    if proof.get("format").and_then(Value::as_str) != Some(FORMAT) {
        return Err(format!("not a {FORMAT} document"));
    }
    let rec = member_line(proof, "record")?;
    let cp = member_line(proof, "checkpoint")?;
    if cp.kind() != Kind::Checkpoint {
        return Err("checkpoint: not a checkpoint record".into());
    }
    let size = cp.body.get("tree_size").and_then(Value::as_u64).ok_or("checkpoint without tree_size")?;
    let root_hex = cp.body.get("root").and_then(Value::as_str).ok_or("checkpoint without root")?;
    let root = hex32(root_hex).ok_or("checkpoint root is not 64 hex digits")?;
    if size != cp.seq {
        return Err("the checkpoint's tree_size is not its sequence number".into());
    }
    if proof.get("tree_size").and_then(Value::as_u64) != Some(size)
        || proof.get("root").and_then(Value::as_str) != Some(root_hex)
    {
        return Err("tree_size or root differ from the checkpoint's".into());
    }
    if proof.get("leaf_index").and_then(Value::as_u64) != Some(rec.seq) {
        return Err("leaf_index does not match the record's sequence number".into());
    }
    let mut path = Vec::new();
    for h in proof.get("audit_path").and_then(Value::as_array).ok_or("audit_path missing")? {
        path.push(h.as_str().and_then(hex32).ok_or("audit_path holds something other than 64 hex digits")?);
    }
    if !verify_inclusion(rec.seq, size, &leaf_hash(&rec.canonical), &path, &root) {
        return Err("the record is not included in the checkpoint's tree".into());
    }
    let mut checked = Checked { seq: rec.seq, tree_size: size, root: root_hex.to_string(), signed_by: None };
    if trusted.is_empty() {
        return Ok(checked);
    }
    let mut known: BTreeMap<String, VerifyingKey> = trusted.iter().map(|k| (keys::fingerprint(k), *k)).collect();
    let empty = Vec::new();
    let rotations = match proof.get("rotations") {
        None => &empty,
        Some(v) => v.as_array().ok_or("rotations is not a list")?,
    };
    for (i, line) in rotations.iter().enumerate() {
        let line = line.as_str().ok_or_else(|| format!("rotation {i} is not a line"))?;
        let r = record::parse(line).map_err(|e| format!("rotation {i}: {e}"))?;
        if sha256_hex(&r.canonical) != r.hash {
            return Err(format!("rotation {i}: its hash does not match its content"));
        }
        if r.kind() != Kind::Rotation || r.seq >= cp.seq {
            return Err(format!("rotation {i}: not a rotation record before the checkpoint"));
        }
        let cert = keys::Rotation::from_body(&r.body).map_err(|e| format!("rotation {i}: {e}"))?;
        if !cert.is_valid() {
            return Err(format!("rotation {i}: its signature does not verify with the old key"));
        }
        if known.contains_key(&keys::fingerprint(&cert.old)) {
            known.insert(keys::fingerprint(&cert.new), cert.new);
        }
    }
    let sig = cp.sig.as_deref().ok_or("the checkpoint is not signed")?;
    let fp = cp.body.get("key_fingerprint").and_then(Value::as_str).ok_or("the checkpoint names no key")?;
    let key = known.get(fp).ok_or_else(|| format!("the checkpoint is signed by key {fp}, which is not trusted"))?;
    if !keys::verify(key, &cp.hash_bytes(), sig) {
        return Err("the checkpoint's signature does not verify with that key".into());
    }
    checked.signed_by = Some(fp.to_string());
    Ok(checked)
}
