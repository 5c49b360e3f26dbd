//! The ledger writer: one per ledger file (an exclusive lock enforces it), append-only,
//! hash-chained, with periodic Merkle checkpoints signed when a key is configured, and group
//! commit — records are buffered and made durable together by one `fsync`.
//!
//! Opening recovers from a crash: a torn last line is cut off and the cut recorded; outputs
//! whose record was committed but whose rename did not happen are completed (or recorded as
//! lost). A damaged line anywhere else refuses the open: evidence is never rewritten.

use super::keys;
use super::merkle::{leaf_hash, Frontier};
use super::record::{self, encode, sha256_hex, GENESIS};
use super::time;
use crate::error::{Error, Result};
use ed25519_dalek::SigningKey;
use serde_json::{json, Value};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Records between automatic checkpoints.
pub const DEFAULT_CHECKPOINT_EVERY: u64 = 1000;

/// The program's identity, written in every start record.
pub fn program() -> Value {
    json!({
        "name": env!("CARGO_PKG_NAME"),
        "version": env!("CARGO_PKG_VERSION"),
        "build": env!("FLAT360_BUILD"),
        "target": std::env::consts::ARCH,
        "os": std::env::consts::OS,
    })
}

/// An open ledger with its single writer.
pub struct Ledger {
    path: PathBuf,
    file: File,
    seq: u64,
    prev: String,
    frontier: Frontier,
    key: Option<SigningKey>,
    pending: Vec<u8>,
    since_checkpoint: u64,
    checkpoint_every: u64,
}

/// What opening found and did.
#[derive(Debug, Clone, Default)]
pub struct Recovery {
    /// Bytes of a torn last line that were cut off.
    pub truncated_bytes: u64,
    /// Outputs whose pending rename was completed.
    pub completed: Vec<String>,
    /// Outputs recorded but found neither under their name nor their temporary name.
    pub lost: Vec<String>,
    /// True when the previous writer did not end with a stop record.
    pub unclean: bool,
}

impl Ledger {
    /// Opens (creating if needed) the ledger at `path`, recovers it, and writes a start record.
    pub fn open(path: &Path, key: Option<SigningKey>) -> Result<(Ledger, Recovery)> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut file =
            OpenOptions::new().read(true).append(true).create(true).open(path).map_err(|e| Error::io(path, e))?;
        file.try_lock().map_err(|_| {
            Error::Unsupported(format!("{}: another flat360 process is writing this ledger", path.display()))
        })?;
        let mut text = Vec::new();
        file.read_to_end(&mut text).map_err(|e| Error::io(path, e))?;
        let mut rec = Recovery::default();
        let mut good_end = 0usize;
        let mut seq = 0u64;
        let mut prev = GENESIS.to_string();
        let mut frontier = Frontier::default();
        let mut last_kinds = (String::new(), String::new());
        let mut outputs_since_start: Vec<Value> = Vec::new();
        let mut since_checkpoint = 0;
        let mut at = 0usize;
        while at < text.len() {
            let Some(nl) = text[at..].iter().position(|b| *b == b'\n') else { break };
            let line = std::str::from_utf8(&text[at..at + nl]).map_err(|_| damaged(path, seq, "not UTF-8"))?;
            let r = record::parse(line).map_err(|e| damaged(path, seq, &e))?;
            if r.seq != seq || r.prev != prev || sha256_hex(&r.canonical) != r.hash {
                return Err(damaged(path, seq, "broken chain; run `flat360 verify`"));
            }
            frontier.push(leaf_hash(&r.canonical));
            prev = r.hash.clone();
            seq += 1;
            since_checkpoint = if r.kind == "checkpoint" { 0 } else { since_checkpoint + 1 };
            match r.kind.as_str() {
                "start" => outputs_since_start.clear(),
                "output" => outputs_since_start.push(r.body.clone()),
                _ => {}
            }
            last_kinds = (std::mem::take(&mut last_kinds.1), r.kind);
            at += nl + 1;
            good_end = at;
        }
        if good_end < text.len() {
            // A torn last line (a crash mid-write): cut it off; the cut is recorded below.
            rec.truncated_bytes = (text.len() - good_end) as u64;
            file.set_len(good_end as u64).map_err(|e| Error::io(path, e))?;
            file.sync_all().map_err(|e| Error::io(path, e))?;
        }
        file.seek(SeekFrom::End(0)).map_err(|e| Error::io(path, e))?;
        // A clean end is a stop record, possibly followed by its final checkpoint.
        let clean = last_kinds.1 == "stop" || (last_kinds.0 == "stop" && last_kinds.1 == "checkpoint");
        rec.unclean = seq > 0 && !clean;
        if rec.unclean || rec.truncated_bytes > 0 {
            for o in &outputs_since_start {
                let (Some(p), Some(tmp), Some(sum)) = (o["path"].as_str(), o["tmp"].as_str(), o["sha256"].as_str())
                else {
                    continue;
                };
                if Path::new(p).exists() {
                    continue;
                }
                match std::fs::read(tmp) {
                    Ok(bytes) if sha256_hex(&bytes) == sum => {
                        std::fs::rename(tmp, p).map_err(|e| Error::io(Path::new(p), e))?;
                        rec.completed.push(p.to_string());
                    }
                    _ => rec.lost.push(p.to_string()),
                }
            }
        }
        let mut ledger = Ledger {
            path: path.to_path_buf(),
            file,
            seq,
            prev,
            frontier,
            key,
            pending: Vec::new(),
            since_checkpoint,
            checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
        };
        if rec.unclean || rec.truncated_bytes > 0 {
            ledger.append(
                "recovery",
                json!({
                    "truncated_bytes": rec.truncated_bytes,
                    "unclean_shutdown": rec.unclean,
                    "completed_outputs": rec.completed,
                    "lost_outputs": rec.lost,
                }),
            )?;
        }
        let key_fp = ledger.key.as_ref().map(|k| keys::fingerprint(&k.verifying_key()));
        let public_key = ledger.key.as_ref().map(|k| hex::encode(k.verifying_key().to_bytes()));
        ledger.append("start", json!({ "program": program(), "key_fingerprint": key_fp, "public_key": public_key, "pid": std::process::id() }))?;
        ledger.commit()?;
        Ok((ledger, rec))
    }

    /// Sets how many records pass between automatic checkpoints.
    pub fn set_checkpoint_every(&mut self, n: u64) {
        self.checkpoint_every = n.max(1);
    }

    /// The ledger file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of records so far (the next record's sequence number).
    pub fn len(&self) -> u64 {
        self.seq
    }

    /// True when the ledger holds no record.
    pub fn is_empty(&self) -> bool {
        self.seq == 0
    }

    /// Appends a record to the pending group; it is durable after the next [`Ledger::commit`].
    pub fn append(&mut self, kind: &str, body: Value) -> Result<u64> {
        let seq = self.push(kind, body, false)?;
        self.since_checkpoint += 1;
        if self.since_checkpoint >= self.checkpoint_every {
            self.checkpoint()?;
        }
        Ok(seq)
    }

    fn push(&mut self, kind: &str, body: Value, signed: bool) -> Result<u64> {
        let key = self.key.as_ref();
        let (line, canonical, hash) = encode(self.seq, &time::now(), kind, &self.prev, &body, |h| {
            if signed {
                key.map(|k| keys::sign(k, h))
            } else {
                None
            }
        });
        self.pending.extend_from_slice(line.as_bytes());
        self.pending.push(b'\n');
        self.frontier.push(leaf_hash(&canonical));
        self.prev = hex::encode(hash);
        self.seq += 1;
        Ok(self.seq - 1)
    }

    /// Appends a checkpoint: the Merkle tree head over every record before it, signed when a
    /// key is configured.
    pub fn checkpoint(&mut self) -> Result<u64> {
        let key_fp = self.key.as_ref().map(|k| keys::fingerprint(&k.verifying_key()));
        let body = json!({
            "tree_size": self.frontier.size(),
            "root": hex::encode(self.frontier.root()),
            "key_fingerprint": key_fp,
        });
        self.since_checkpoint = 0;
        self.push("checkpoint", body, true)
    }

    /// Writes the pending group and makes it durable (one `fsync`).
    pub fn commit(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        self.file.write_all(&self.pending).map_err(|e| Error::io(&self.path, e))?;
        self.file.sync_data().map_err(|e| Error::io(&self.path, e))?;
        self.pending.clear();
        Ok(())
    }

    /// Records `bytes` as an output at `path` and makes both visible together: the file is
    /// written under a temporary name and flushed, its record committed, then it is renamed
    /// into place. After a crash the next writer finishes or records any rename left undone.
    pub fn publish(&mut self, path: &Path, bytes: &[u8], mut body: Value) -> Result<u64> {
        let abs = absolute(path);
        let tmp = write_temp(&abs, bytes)?;
        describe_output(&mut body, &abs, &tmp, bytes);
        let seq = self.append("output", body)?;
        self.commit()?;
        rename_into_place(&tmp, &abs)?;
        Ok(seq)
    }

    /// Records an input file: its absolute path, size and SHA-256 (read without modifying it).
    pub fn record_input(&mut self, path: &Path, extra: Value) -> Result<(u64, String)> {
        let (sum, size) = record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        let mut body = json!({ "path": absolute(path).to_string_lossy(), "size": size, "sha256": sum });
        merge(&mut body, extra);
        Ok((self.append("input", body)?, sum))
    }

    /// Ends the session: a stop record and a final checkpoint, committed.
    pub fn close(mut self) -> Result<()> {
        self.append("stop", json!({}))?;
        self.checkpoint()?;
        self.commit()
    }
}

/// Writes `bytes` to a temporary name beside `abs` and flushes it to disk.
pub(crate) fn write_temp(abs: &Path, bytes: &[u8]) -> Result<PathBuf> {
    let tmp = temp_name(abs);
    let werr = |e: std::io::Error| Error::encode(abs.to_path_buf(), e.to_string());
    let mut f = File::create(&tmp).map_err(werr)?;
    f.write_all(bytes).and_then(|_| f.sync_all()).map_err(werr)?;
    Ok(tmp)
}

/// The temporary name an output is written under before its record is durable.
pub fn temp_name(abs: &Path) -> PathBuf {
    let dir = abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    let name = abs.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    dir.join(format!(".{name}.tmp.{}", std::process::id()))
}

/// Adds the output's path, temporary name, size and SHA-256 to its record body.
pub(crate) fn describe_output(body: &mut Value, abs: &Path, tmp: &Path, bytes: &[u8]) {
    if let Some(o) = body.as_object_mut() {
        o.insert("path".into(), json!(abs.to_string_lossy()));
        o.insert("tmp".into(), json!(tmp.to_string_lossy()));
        o.insert("size".into(), json!(bytes.len()));
        o.insert("sha256".into(), json!(sha256_hex(bytes)));
    }
}

/// Renames a recorded output into place and flushes its folder.
pub(crate) fn rename_into_place(tmp: &Path, abs: &Path) -> Result<()> {
    std::fs::rename(tmp, abs).map_err(|e| Error::encode(abs.to_path_buf(), e.to_string()))?;
    if let Some(dir) = abs.parent() {
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Adds `extra`'s members to `body`.
pub fn merge(body: &mut Value, extra: Value) {
    if let (Some(b), Value::Object(e)) = (body.as_object_mut(), extra) {
        b.extend(e);
    }
}

/// `path` made absolute against the current directory (without resolving links).
pub fn absolute(path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_path_buf())
    }
}

fn damaged(path: &Path, seq: u64, why: &str) -> Error {
    Error::decode(path.to_path_buf(), format!("record {seq}: {why}; the ledger is left untouched"))
}
