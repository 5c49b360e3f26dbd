//! The ledger writer: one per ledger file (an exclusive lock enforces it), append-only,
//! hash-chained, with periodic Merkle checkpoints signed when a key is configured, and group
//! commit — records are buffered and made durable together by one `fsync`.
//!
//! Opening recovers from a crash: a torn last line is cut off and the cut recorded; outputs
//! whose record was committed but whose rename did not happen are completed (or recorded as
//! lost). A damaged line anywhere else refuses the open: evidence is never rewritten.
//!
//! Opening with a key other than the one that signed the ledger's last checkpoint records the
//! change in `rotation` records when the key came with certificates from that older key
//! ([`keys::rotation_chain`]); records that excuse a missing file (`recovery`, `retired`) are
//! followed at once by a signed checkpoint, so their claim is covered before anyone relies on
//! it.

use super::keys;
use super::merkle::{leaf_hash, Frontier};
use super::record::{self, encode, sha256_hex, Kind, GENESIS};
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
            let busy =
                std::io::Error::new(std::io::ErrorKind::WouldBlock, "another flat360 process is writing this ledger");
            Error::io(path, busy)
        })?;
        let mut text = Vec::new();
        file.read_to_end(&mut text).map_err(|e| Error::io(path, e))?;
        let mut rec = Recovery::default();
        let mut good_end = 0usize;
        let mut seq = 0u64;
        let mut prev = GENESIS.to_string();
        let mut frontier = Frontier::default();
        let mut last_kinds: (Option<Kind>, Option<Kind>) = (None, None);
        let mut outputs_since_start: Vec<Value> = Vec::new();
        let mut since_checkpoint = 0;
        // The fingerprint of the key the ledger is signed with now: the last signed checkpoint's,
        // or the new key of a rotation recorded after it.
        let mut signed_by: Option<String> = None;
        let mut at = 0usize;
        while let Some(nl) = text.get(at..).and_then(|rest| rest.iter().position(|b| *b == b'\n')) {
            let line = text.get(at..at + nl).unwrap_or_default();
            let r = record::parse_bytes(line).map_err(|e| damaged(path, seq, &e))?;
            if r.seq != seq || r.prev != prev || sha256_hex(&r.canonical) != r.hash {
                return Err(damaged(path, seq, "broken chain; run `flat360 verify`"));
            }
            frontier.push(leaf_hash(&r.canonical));
            prev = r.hash.clone();
            seq += 1;
            since_checkpoint = if r.kind() == Kind::Checkpoint { 0 } else { since_checkpoint + 1 };
            match r.kind() {
                Kind::Start => outputs_since_start.clear(),
                Kind::Output => outputs_since_start.push(r.body.clone()),
                Kind::Checkpoint if r.sig.is_some() => {
                    signed_by = r.body.get("key_fingerprint").and_then(Value::as_str).map(String::from);
                }
                Kind::Rotation => {
                    signed_by = r.body.get("new_key_fingerprint").and_then(Value::as_str).map(String::from);
                }
                _ => {}
            }
            last_kinds = (last_kinds.1, Some(r.kind()));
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
        let clean = ends_cleanly(last_kinds);
        rec.unclean = seq > 0 && !clean;
        if rec.unclean || rec.truncated_bytes > 0 {
            for o in &outputs_since_start {
                let field = |k: &str| o.get(k).and_then(Value::as_str);
                let (Some(p), Some(tmp), Some(sum)) = (field("path"), field("tmp"), field("sha256")) else {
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
        let mut seal = false;
        if rec.unclean || rec.truncated_bytes > 0 {
            ledger.push(
                Kind::Recovery,
                json!({
                    "truncated_bytes": rec.truncated_bytes,
                    "unclean_shutdown": rec.unclean,
                    "completed_outputs": rec.completed,
                    "lost_outputs": rec.lost,
                }),
            )?;
            seal = true;
        }
        if let (Some(key), Some(from)) = (ledger.key.as_ref().map(|k| k.verifying_key()), signed_by) {
            if from != keys::fingerprint(&key) {
                match keys::rotation_chain(&from, &key) {
                    Some(chain) => {
                        for cert in chain {
                            ledger.push(Kind::Rotation, cert.body())?;
                            seal = true;
                        }
                    }
                    None => tracing::warn!(
                        ledger = %path.display(),
                        last_key = %from,
                        key = %keys::fingerprint(&key),
                        "the ledger was signed with another key and this key carries no rotation from it \
                         (flat360 keygen --rotate); verifying it will need both keys trusted"
                    ),
                }
            }
        }
        if seal && ledger.key.is_some() {
            ledger.checkpoint()?;
        }
        let key_fp = ledger.key.as_ref().map(|k| keys::fingerprint(&k.verifying_key()));
        let public_key = ledger.key.as_ref().map(|k| hex::encode(k.verifying_key().to_bytes()));
        ledger.push(
            Kind::Start,
            json!({ "program": program(), "key_fingerprint": key_fp, "public_key": public_key, "pid": std::process::id() }),
        )?;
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
    /// `kind` is a [`Kind`] or its name; the kinds the ledger writes itself (start, stop,
    /// checkpoint, rotation, recovery) are refused. A `retired` record is followed at once by
    /// a checkpoint (signed when a key is configured): the files it names are deleted after it.
    pub fn append<K>(&mut self, kind: K, body: Value) -> Result<u64>
    where
        K: TryInto<Kind>,
        K::Error: std::fmt::Display,
    {
        let kind = kind.try_into().map_err(|e| Error::param("record kind", "?", e.to_string()))?;
        if kind.is_writer_managed() {
            return Err(Error::param("record kind", kind, "written by the ledger itself"));
        }
        let seq = self.push(kind, body)?;
        if kind == Kind::Retired && self.key.is_some() {
            self.checkpoint()?;
        }
        Ok(seq)
    }

    /// Appends any record; a checkpoint follows when `checkpoint_every` records have passed
    /// since the last one.
    fn push(&mut self, kind: Kind, body: Value) -> Result<u64> {
        let seq = self.write(kind, body, false);
        self.since_checkpoint += 1;
        if self.since_checkpoint >= self.checkpoint_every {
            self.checkpoint()?;
        }
        Ok(seq)
    }

    fn write(&mut self, kind: Kind, body: Value, signed: bool) -> u64 {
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
        self.seq - 1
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
        Ok(self.write(Kind::Checkpoint, body, true))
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
        let seq = self.append(Kind::Output, body)?;
        self.commit()?;
        rename_into_place(&tmp, &abs)?;
        Ok(seq)
    }

    /// Records an input file: its absolute path, size and SHA-256 (read without modifying it).
    pub fn record_input(&mut self, path: &Path, extra: Value) -> Result<(u64, String)> {
        let (sum, size) = record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        let mut body = json!({ "path": absolute(path).to_string_lossy(), "size": size, "sha256": sum });
        merge(&mut body, extra);
        Ok((self.append(Kind::Input, body)?, sum))
    }

    /// Ends the session: a stop record and a final checkpoint, committed.
    pub fn close(mut self) -> Result<()> {
        self.push(Kind::Stop, json!({}))?;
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

/// A clean end, given the last two kinds: a stop record, possibly followed by its checkpoint.
pub(crate) fn ends_cleanly(last_two: (Option<Kind>, Option<Kind>)) -> bool {
    matches!(last_two, (_, Some(Kind::Stop)) | (Some(Kind::Stop), Some(Kind::Checkpoint)))
}

fn damaged(path: &Path, seq: u64, why: &str) -> Error {
    Error::decode(path.to_path_buf(), format!("record {seq}: {why}; the ledger is left untouched"))
}
