//! Inclusion proofs of single records (docs/ledger.md "Inclusion proofs"): the record's stored
//! line, the audit path of RFC 9162 §2.1.3.1 to the tree head of a later checkpoint, that
//! checkpoint's stored line, and the key rotation lines that connect a trusted key to the
//! checkpoint's key. Everything is carried as the exact bytes of the ledger, never re-encoded.
//!
//! Frame proofs (docs/ledger.md "Frame proofs") prove one decoded frame's hash in two levels:
//! its RFC 6962 audit path to the Merkle root of the frames record that commits its recording,
//! and that record's inclusion proof in a checkpoint; the input record of the recording is
//! proven alongside, so the proof names the file (by its SHA-256) the frame was decoded from.

use super::frames;
use super::keys;
use super::merkle::{inclusion_path, leaf_hash, verify_inclusion, Hash};
use super::paths::{self, Resolver};
use super::read_records;
use super::record::{self, is_hex, sha256_hex, Kind, Record};
use crate::error::{Error, Result};
use ed25519_dalek::VerifyingKey;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// The proof format's name.
pub const FORMAT: &str = "flat360-inclusion-proof-v1";

/// The frame proof format's name.
pub const FRAME_FORMAT: &str = "flat360-frame-proof-v1";

/// The proof of record `n` against the latest checkpoint that covers it (preferring a signed
/// one), as a JSON document.
pub fn prove(ledger: &Path, n: u64) -> Result<Value> {
    let recs = read_records(ledger)?;
    prove_in(&recs, n)
}

/// [`prove`] over records already read.
fn prove_in(recs: &[Record], n: u64) -> Result<Value> {
    let cp = covering_checkpoint(recs, n).ok_or_else(|| Error::param("--record", n, "no checkpoint covers it yet"))?;
    prove_at(recs, n, cp)
}

/// The latest signed checkpoint that covers record `n`, else the latest unsigned one.
fn covering_checkpoint(recs: &[Record], n: u64) -> Option<&Record> {
    let covering = |r: &&Record| r.kind() == Kind::Checkpoint && tree_size(r).is_some_and(|s| s > n);
    recs.iter().rev().filter(covering).find(|r| r.sig.is_some()).or_else(|| recs.iter().rev().find(covering))
}

fn tree_size(cp: &Record) -> Option<u64> {
    super::body::read::<super::body::Checkpoint>(&cp.body).map(|c| c.tree_size)
}

/// The proof of record `n` against the checkpoint `cp` (which must cover it).
fn prove_at(recs: &[Record], n: u64, cp: &Record) -> Result<Value> {
    let target = recs
        .get(n as usize)
        .ok_or_else(|| Error::param("--record", n, format!("the ledger has {} records", recs.len())))?;
    let size = tree_size(cp).unwrap_or(0) as usize;
    if size as u64 <= n {
        return Err(Error::param("--record", n, format!("record {} does not cover it", cp.seq)));
    }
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

/// The input records `input` names: a SHA-256 (64 hex digits) names those with that content;
/// otherwise a path names those whose recorded path, `abs_path` or URL is it, whose file is
/// it (resolved against the current folder), or that end with it by whole components
/// (`clip.mp4` names `/cctv/cam1/clip.mp4`).
fn named_inputs<'a>(recs: &'a [Record], input: &str, resolver: &Resolver) -> Vec<&'a Record> {
    let wanted = Path::new(input);
    let here = super::absolute(wanted);
    recs.iter()
        .filter(|r| r.kind() == Kind::Input)
        .filter(|r| {
            let s = |k: &str| r.body.get(k).and_then(Value::as_str);
            if is_hex(input, 64) {
                return s("sha256") == Some(input);
            }
            if s("url") == Some(input) || s("path") == Some(input) || s("abs_path") == Some(input) {
                return true;
            }
            let Some(p) = paths::get(&r.body, "path") else { return false };
            resolver.resolve(&p) == here
                || paths::get(&r.body, "abs_path").is_some_and(|a| a == here)
                || paths::same_tail(&p, wanted)
        })
        .collect()
}

/// True when the frames record's `input` (the recording as recorded) names input record `r`:
/// the same text as its path, `abs_path` or URL, or the same tail by whole components.
fn frames_name(input: &Value, frames_input: &str) -> bool {
    let s = |k: &str| input.get(k).and_then(Value::as_str);
    if frames_input.is_empty() {
        return false;
    }
    if [s("path"), s("abs_path"), s("url")].contains(&Some(frames_input)) {
        return true;
    }
    paths::get(input, "path").is_some_and(|p| paths::same_tail(&p, Path::new(frames_input)))
}

/// The input record that frames record `f` commits frames of: the latest input record of the
/// same writer session (no `start` record between them) that the frames record names — by its
/// content (`frames.input_sha256`) when the record has it, else by its name.
fn input_of<'a>(recs: &'a [Record], f: &Record, s: &frames::Summary) -> Option<&'a Record> {
    recs.get(..f.seq as usize)?
        .iter()
        .rev()
        .take_while(|r| r.kind() != Kind::Start)
        .find(|r| r.kind() == Kind::Input && frames_name(&r.body, &s.input) && same_content(&r.body, s))
}

/// True when the input record's SHA-256 is the one the frames record names (or the frames
/// record names none: ledgers written before `frames.input_sha256`).
fn same_content(input: &Value, s: &frames::Summary) -> bool {
    match &s.input_sha256 {
        None => true,
        Some(sum) => input.get("sha256").and_then(Value::as_str) == Some(sum.as_str()),
    }
}

/// The proof of frame `frame` of the recording `input` names (a path or a SHA-256; see
/// [`named_inputs`]) in the ledger at `ledger`: the frame's index and hash from the sidecar of
/// the latest frames record covering it, the sidecar checked against that record (its SHA-256,
/// count, indices and Merkle root), the frame's audit path to the record's root, and the
/// inclusion proofs of the frames record and of its input record. `root` re-bases recorded
/// absolute paths as `verify --root` does.
pub fn prove_frame(ledger: &Path, input: &str, frame: u64, root: Option<&Path>) -> Result<Value> {
    let recs = read_records(ledger)?;
    let resolver = Resolver::new(ledger, root);
    let named = named_inputs(&recs, input, &resolver);
    if named.is_empty() {
        return Err(Error::param(
            "--input",
            input,
            format!("no input record of {} has that path or SHA-256", ledger.display()),
        ));
    }
    let mut covering = Vec::new();
    let mut seen = Vec::new();
    for f in recs.iter().filter(|r| r.kind() == Kind::Output && frames::is_frames_record(&r.body)) {
        let Ok(s) = frames::summary(&f.body) else { continue };
        let Some(i) = input_of(&recs, f, &s) else { continue };
        if !named.iter().any(|n| n.seq == i.seq) {
            continue;
        }
        seen.push(format!("{}..={} in record {}", s.first, s.last, f.seq));
        if (s.first..=s.last).contains(&frame) {
            covering.push((f, i, s));
        }
    }
    // The latest frames record covering the frame that a checkpoint covers too.
    let Some((f, i, s)) = covering
        .iter()
        .rev()
        .find(|(f, _, _)| recs.iter().any(|c| c.kind() == Kind::Checkpoint && c.seq > f.seq))
        .or(covering.last())
        .cloned()
    else {
        let recorded = if seen.is_empty() { "none".to_string() } else { seen.join(", ") };
        return Err(Error::param(
            "--frame",
            frame,
            format!("no frames record of {input} covers frame {frame} (frames recorded: {recorded})"),
        ));
    };
    let sidecar = paths::get(&f.body, "path").map(|p| resolver.resolve(&p)).ok_or_else(|| {
        Error::decode(ledger.to_path_buf(), format!("record {}: the frames record names no file", f.seq))
    })?;
    let bytes = std::fs::read(&sidecar).map_err(|e| Error::io(&sidecar, e))?;
    if f.body.get("sha256").and_then(Value::as_str) != Some(sha256_hex(&bytes).as_str()) {
        return Err(Error::decode(
            sidecar.clone(),
            format!("frames sidecar: SHA-256 does not match record {} of {}", f.seq, ledger.display()),
        ));
    }
    let text = std::str::from_utf8(&bytes).map_err(|_| Error::decode(sidecar.clone(), "frames sidecar: not UTF-8"))?;
    let (list, leaves) = frames::check_sidecar(&s, text)
        .map_err(|e| Error::decode(sidecar.clone(), format!("frames sidecar of record {}: {e}", f.seq)))?;
    let Some(k) = list.iter().position(|(i, _, _)| *i == frame) else {
        return Err(Error::param(
            "--frame",
            frame,
            format!(
                "frame {frame} is not in record {} ({} of frames {}..={} were committed: a live source's frames were \
                 dropped)",
                f.seq, s.count, s.first, s.last
            ),
        ));
    };
    let (index, sha, packet) =
        list.get(k).cloned().ok_or_else(|| Error::Internal("frame outside its sidecar".into()))?;
    let path = inclusion_path(k, &leaves);
    // A frame not decoded is proven by its packet's hash, and the proof says so.
    let frame = match packet {
        false => json!({ "index": index, "sha256": sha }),
        true => json!({ "index": index, "sha256": sha, "hashed": frames::PACKET }),
    };
    // Both records proven against the same tree head: a frame proof never joins records of
    // two ledgers, or of two states of one ledger.
    let cp = covering_checkpoint(&recs, f.seq).ok_or_else(|| {
        Error::param("--frame", frame["index"].clone(), format!("no checkpoint covers record {} yet", f.seq))
    })?;
    Ok(json!({
        "format": FRAME_FORMAT,
        "frame": frame,
        "leaf_index": k,
        "frame_count": s.count,
        "merkle_root": s.merkle_root,
        "audit_path": path.iter().map(hex::encode).collect::<Vec<_>>(),
        "frames_record": prove_at(&recs, f.seq, cp)?,
        "input_record": prove_at(&recs, i.seq, cp)?,
    }))
}

/// The proof's `frame`: its index, its hash (hex) and whether that is its packet's.
fn proven_frame(frame: &Value) -> std::result::Result<(u64, String, bool), String> {
    let index = frame.get("index").and_then(Value::as_u64).ok_or("frame.index is not a whole number")?;
    let sha = frame
        .get("sha256")
        .and_then(Value::as_str)
        .filter(|h| is_hex(h, 64))
        .ok_or("frame.sha256 is not 64 lower-case hex digits")?;
    let packet = match frame.get("hashed") {
        None => false,
        Some(Value::String(h)) if h == frames::PACKET => true,
        Some(h) => return Err(format!("frame.hashed = {h}: only \"{}\" is known", frames::PACKET)),
    };
    Ok((index, sha.to_string(), packet))
}

/// Checks that the frame `index` can be at `leaf_index` of the frames record `s`.
fn place_of(s: &frames::Summary, index: u64, leaf_index: u64) -> std::result::Result<(), String> {
    if !(s.first..=s.last).contains(&index) {
        return Err(format!("frame.index {index} is outside the record's frames {}..={}", s.first, s.last));
    }
    if s.contiguous() && leaf_index != index - s.first {
        return Err(format!("leaf_index {leaf_index} is not frame.index − first = {}", index - s.first));
    }
    // With dropped frames the indices increase but skip: the frame's place bounds its index.
    if leaf_index >= s.count || leaf_index > index - s.first || s.count - 1 - leaf_index > s.last - index {
        return Err(format!(
            "leaf_index {leaf_index} cannot hold frame {index} of the record's {} frames {}..={}",
            s.count, s.first, s.last
        ));
    }
    Ok(())
}

/// What a frame proof showed.
#[derive(Debug, Clone)]
pub struct CheckedFrame {
    /// The frame's index in its recording.
    pub index: u64,
    /// The SHA-256 of its decoded pixels (hex), or of its compressed packet when `packet`.
    pub sha256: String,
    /// The frame was not decoded: `sha256` is its packet's.
    pub packet: bool,
    /// The recording as its input record names it (path or URL).
    pub input: String,
    /// The recording's SHA-256 (hex), when its input record has one (a stream has not).
    pub input_sha256: Option<String>,
    /// True when the frames record names the recording's SHA-256 and the input record has it:
    /// the frame is bound to the file's content. False for ledgers written before
    /// `frames.input_sha256` (then the binding is by the recording's name and the records'
    /// places in one tree).
    pub bound_by_content: bool,
    /// True when the frames record has every index from first to last, so the frame's place
    /// in the tree fixes its index; false when a live source's frames were dropped (then the
    /// place only bounds the index, and the sidecar, whose SHA-256 the record holds, fixes it).
    pub index_proven: bool,
    /// The frames record's check.
    pub frames_record: Checked,
    /// The input record's check.
    pub input_record: Checked,
}

/// Checks a frame proof: both record proofs as [`check`] does (with trusted keys, each
/// checkpoint signed by one), the frames record an `output` with a valid `frames` summary
/// whose `input` names the proof's input record (an earlier `input` record), the frame's
/// index within first..=last at `leaf_index` = index − first, `frame_count` and
/// `merkle_root` the record's, and the RFC 9162 audit path from the frame's leaf to that root.
pub fn check_frame(proof: &Value, trusted: &[VerifyingKey]) -> std::result::Result<CheckedFrame, String> {
    if proof.get("format").and_then(Value::as_str) != Some(FRAME_FORMAT) {
        return Err(format!("not a {FRAME_FORMAT} document"));
    }
    let sub = |k: &str| proof.get(k).ok_or_else(|| format!("{k} missing"));
    let frames_proof = sub("frames_record")?;
    let input_proof = sub("input_record")?;
    let frames_record = check(frames_proof, trusted).map_err(|e| format!("frames_record: {e}"))?;
    let input_record = check(input_proof, trusted).map_err(|e| format!("input_record: {e}"))?;
    let f = member_line(frames_proof, "record")?;
    let i = member_line(input_proof, "record")?;
    if frames_proof.get("checkpoint") != input_proof.get("checkpoint") {
        return Err("the frames record and the input record are proven against different checkpoints: both must \
                    be in one tree (a proof joining two ledgers, or two states of one, is refused)"
            .into());
    }
    if f.kind() != Kind::Output || !frames::is_frames_record(&f.body) {
        return Err(format!("frames_record: record {} is not a frames record", f.seq));
    }
    let s = frames::summary(&f.body).map_err(|e| format!("frames_record: {e}"))?;
    if i.kind() != Kind::Input || i.seq >= f.seq || !frames_name(&i.body, &s.input) {
        return Err(format!(
            "input_record: record {} is not an earlier input record of the recording {:?} that record {} commits",
            i.seq, s.input, f.seq
        ));
    }
    if !same_content(&i.body, &s) {
        return Err(format!(
            "input_record: record {} has SHA-256 {}, but record {} commits frames of the recording with SHA-256 {}",
            i.seq,
            i.body.get("sha256").and_then(Value::as_str).unwrap_or("(none)"),
            f.seq,
            s.input_sha256.as_deref().unwrap_or_default()
        ));
    }
    let (index, sha, packet) = proven_frame(sub("frame")?)?;
    let leaf_index = proof.get("leaf_index").and_then(Value::as_u64).ok_or("leaf_index is not a whole number")?;
    place_of(&s, index, leaf_index)?;
    if proof.get("frame_count").and_then(Value::as_u64) != Some(s.count)
        || proof.get("merkle_root").and_then(Value::as_str) != Some(s.merkle_root.as_str())
    {
        return Err("frame_count or merkle_root differ from the frames record's".into());
    }
    let root = hex32(&s.merkle_root).ok_or("merkle_root is not 64 hex digits")?;
    let mut path = Vec::new();
    for h in proof.get("audit_path").and_then(Value::as_array).ok_or("audit_path missing")? {
        path.push(h.as_str().and_then(hex32).ok_or("audit_path holds something other than 64 hex digits")?);
    }
    let leaf = frames::frame_leaf(&sha, packet).ok_or("frame.sha256 is not a SHA-256")?;
    if !verify_inclusion(leaf_index, s.count, &leaf, &path, &root) {
        return Err("the frame's hash is not included in the frames record's Merkle root".into());
    }
    let s_of = |k: &str| i.body.get(k).and_then(Value::as_str).map(String::from);
    Ok(CheckedFrame {
        index,
        sha256: sha,
        packet,
        input: s_of("path").or_else(|| s_of("url")).unwrap_or_default(),
        input_sha256: s_of("sha256"),
        bound_by_content: s.input_sha256.is_some(),
        index_proven: s.contiguous(),
        frames_record,
        input_record,
    })
}
