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
use super::paths::{self, absolute, Base};
use super::record::{self, encode, sha256_hex, Kind, GENESIS};
use super::time;
use crate::error::{Error, Result};
use ed25519_dalek::SigningKey;
use serde_json::{json, Value};
use std::collections::HashMap;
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
    /// The ledger's folder: paths inside it are recorded relative to it.
    base: Base,
    /// Every output path the ledger records (in recorded form), with the record that first
    /// holds it and the file's SHA-256: a recorded output is never overwritten.
    outputs: HashMap<PathBuf, (u64, String)>,
    file: File,
    seq: u64,
    prev: String,
    frontier: Frontier,
    key: Option<SigningKey>,
    pending: Vec<u8>,
    since_checkpoint: u64,
    checkpoint_every: u64,
    /// The ledger as the last successful commit left it on disk: what a failed write (a full
    /// disk, an I/O error) is cut back to before anything else is written.
    durable: Durable,
    /// Changes to `outputs` since that commit, oldest first, with the value each replaced.
    undo: Vec<(PathBuf, Option<(u64, String)>)>,
    /// True when a write failed and the file may hold bytes past `durable.len`.
    torn: bool,
}

/// The state of the ledger after its last successful commit.
#[derive(Debug, Clone)]
struct Durable {
    len: u64,
    seq: u64,
    prev: String,
    frontier: Frontier,
    since_checkpoint: u64,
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
        let base = Base::of_ledger(path);
        let mut outputs = HashMap::new();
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
            index_outputs(&mut outputs, &base, r.seq, r.kind(), &r.body, |_, _| {});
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
                let (Some(p), Some(tmp), Some(sum)) =
                    (paths::get(o, "path"), paths::get(o, "tmp"), o.get("sha256").and_then(Value::as_str))
                else {
                    continue;
                };
                let (at, tmp_at) = (base.resolve(&p), base.resolve(&tmp));
                if at.exists() {
                    continue;
                }
                // The record's own text for the path, so that verify matches the claim to it.
                let named = o.get("path").and_then(Value::as_str).unwrap_or_default().to_string();
                match std::fs::read(&tmp_at) {
                    Ok(bytes) if sha256_hex(&bytes) == sum => {
                        std::fs::rename(&tmp_at, &at).map_err(|e| Error::io(&at, e))?;
                        rec.completed.push(named);
                    }
                    _ => rec.lost.push(named),
                }
            }
        }
        let durable =
            Durable { len: good_end as u64, seq, prev: prev.clone(), frontier: frontier.clone(), since_checkpoint };
        let mut ledger = Ledger {
            path: path.to_path_buf(),
            base,
            outputs,
            file,
            seq,
            prev,
            frontier,
            key,
            pending: Vec::new(),
            since_checkpoint,
            checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
            durable,
            undo: Vec::new(),
            torn: false,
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
    ///
    /// Paths the caller wrote as text (an input's or output's `path`, an output's `tmp`, its
    /// recipe's input and the recording of a frames record, a retired record's `paths`;
    /// relative ones to the current folder) are recorded in the ledger's form: relative to
    /// the ledger's folder inside it, absolute elsewhere, with `abs_path` keeping the absolute
    /// name (docs/ledger.md "Paths"). An output record naming a path the ledger already
    /// records with other content is refused (see [`Ledger::publish`]).
    pub fn append<K>(&mut self, kind: K, mut body: Value) -> Result<u64>
    where
        K: TryInto<Kind>,
        K::Error: std::fmt::Display,
    {
        let kind = kind.try_into().map_err(|e| Error::param("record kind", "?", e.to_string()))?;
        if kind.is_writer_managed() {
            return Err(Error::param("record kind", kind, "written by the ledger itself"));
        }
        self.localise(kind, &mut body, true);
        if kind == Kind::Output {
            return Ok(self.append_output(body)?.0);
        }
        self.append_localised(kind, body)
    }

    /// [`Ledger::append`] of a body whose paths are already in recorded form.
    fn append_localised(&mut self, kind: Kind, body: Value) -> Result<u64> {
        let seq = self.push(kind, body)?;
        if kind == Kind::Retired && self.key.is_some() {
            self.checkpoint()?;
        }
        Ok(seq)
    }

    /// Rewrites the paths a caller wrote as text into the recorded form; `own` includes the
    /// record's own `path` (and an output's `tmp`), which publishing writes itself.
    fn localise(&self, kind: Kind, body: &mut Value, own: bool) {
        let base = &self.base;
        let text = |v: Option<&mut Value>| {
            if let Some(v) = v {
                if let Some(s) = v.as_str() {
                    *v = Value::String(base.recorded_str(s));
                }
            }
        };
        let own_path = |body: &mut Value| {
            let Some(o) = body.as_object_mut() else { return };
            if o.contains_key("path_bytes") {
                return;
            }
            let Some(p) = o.get("path").and_then(Value::as_str).map(String::from) else { return };
            if p.contains("://") {
                return;
            }
            let rec = base.recorded_str(&p);
            if Path::new(&rec).is_relative() {
                let abs = clean_abs(Path::new(&p));
                o.entry("abs_path").or_insert_with(|| Value::String(abs.to_string_lossy().into_owned()));
            }
            o.insert("path".into(), Value::String(rec));
        };
        let url = |v: Option<&mut Value>| {
            if let Some(v) = v {
                if let Some(s) = v.as_str() {
                    *v = Value::String(paths::redacted_url(s));
                }
            }
        };
        match kind {
            Kind::Input | Kind::Superseded => {
                if own {
                    own_path(body);
                }
                url(body.get_mut("url"));
            }
            Kind::Output => {
                if own {
                    own_path(body);
                    text(body.get_mut("tmp"));
                }
                let recipe_input = body.get_mut("recipe").and_then(|r| r.get_mut("input"));
                if let Some(i) = recipe_input {
                    text(i.get_mut("path"));
                    url(i.get_mut("url"));
                }
                text(body.get_mut("frames").and_then(|f| f.get_mut("input")));
            }
            Kind::Retired => {
                if let Some(list) = body.get_mut("paths").and_then(Value::as_array_mut) {
                    for p in list {
                        text(Some(p));
                    }
                }
            }
            _ => {}
        }
    }

    /// True when the ledger records an output at `path` that no later record retired or
    /// declared lost: a file flat360 wrote, as opposed to anything else found beside it.
    pub fn records_output(&self, path: &Path) -> bool {
        self.outputs.contains_key(&self.key_of(&self.base.recorded(&absolute(path))))
    }

    /// The record that holds the output path `key` (recorded form), with the file's SHA-256.
    fn recorded_output(&self, key: &Path) -> Option<&(u64, String)> {
        self.outputs.get(key)
    }

    /// Checks that an output may be recorded at `key` with content `sum`: refused when the
    /// ledger records other content there; Some(record) when it records the same content.
    fn claim(&self, key: &Path, shown: &Path, sum: &str) -> Result<Option<u64>> {
        match self.recorded_output(key) {
            None => Ok(None),
            Some((seq, old)) if old == sum => Ok(Some(*seq)),
            Some((seq, old)) => Err(Error::encode(
                shown.to_path_buf(),
                format!(
                    "refused: already recorded by record {seq} of {} with other content (SHA-256 {}…, this one {}…); \
                     a recorded output is never overwritten: write it under another name",
                    self.path.display(),
                    old.get(..12).unwrap_or(old),
                    sum.get(..12).unwrap_or(sum),
                ),
            )),
        }
    }

    /// Appends an output record whose `path` is in recorded form: refused when the path is
    /// recorded with other content; when it is recorded with the same content the record
    /// names the earlier one in `same_as` (and the file is not written again).
    fn append_output(&mut self, mut body: Value) -> Result<(u64, Option<u64>)> {
        let key = paths::get(&body, "path").map(|p| self.key_of(&p));
        let sum = body.get("sha256").and_then(Value::as_str).unwrap_or_default().to_string();
        let same_as = match &key {
            Some(k) => self.claim(k, &self.base.resolve(k), &sum)?,
            None => None,
        };
        if let (Some(seq), Some(o)) = (same_as, body.as_object_mut()) {
            o.insert("same_as".into(), json!(seq));
            o.remove("tmp");
            o.remove("tmp_bytes");
        }
        let seq = self.push(Kind::Output, body)?;
        if let Some(k) = key {
            if let std::collections::hash_map::Entry::Vacant(e) = self.outputs.entry(k) {
                self.undo.push((e.key().clone(), None));
                e.insert((seq, sum));
            }
        }
        Ok((seq, same_as))
    }

    /// The index key of a recorded path: its recorded form as this ledger's folder sees it
    /// (an absolute path inside the folder, as older ledgers wrote them, becomes relative).
    fn key_of(&self, recorded: &Path) -> PathBuf {
        key_of(&self.base, recorded)
    }

    /// Appends any record; a checkpoint follows when `checkpoint_every` records have passed
    /// since the last one.
    fn push(&mut self, kind: Kind, body: Value) -> Result<u64> {
        if matches!(kind, Kind::Retired | Kind::Recovery) {
            let undo = &mut self.undo;
            index_outputs(&mut self.outputs, &self.base, self.seq, kind, &body, |k, old| undo.push((k, old)));
        }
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
    ///
    /// When the write or the `fsync` fails (a full disk, an I/O error) none of the group
    /// counts: the file is cut back to the end of the last committed record and the ledger
    /// forgets the group, so that the next commit continues the chain from there and no
    /// broken record is ever left between good ones.
    pub fn commit(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let path = self.path.clone();
        let written = self.cut_back().and_then(|_| {
            self.file.write_all(&self.pending).and_then(|_| self.file.sync_data()).map_err(|e| Error::io(&path, e))
        });
        match written {
            Ok(()) => {
                self.durable = Durable {
                    len: self.durable.len + self.pending.len() as u64,
                    seq: self.seq,
                    prev: self.prev.clone(),
                    frontier: self.frontier.clone(),
                    since_checkpoint: self.since_checkpoint,
                };
                self.pending.clear();
                self.undo.clear();
                Ok(())
            }
            Err(e) => {
                self.torn = true;
                self.roll_back();
                if let Err(cut) = self.cut_back() {
                    tracing::error!(ledger = %path.display(), error = %cut, "cannot cut the ledger back to its last good record; will try again before the next write");
                }
                Err(e)
            }
        }
    }

    /// Cuts the file back to the end of the last committed record after a failed write.
    fn cut_back(&mut self) -> Result<()> {
        if self.torn {
            let len = self.durable.len;
            self.file.set_len(len).and_then(|_| self.file.sync_all()).map_err(|e| Error::io(&self.path, e))?;
            self.torn = false;
        }
        Ok(())
    }

    /// Forgets every record since the last commit.
    fn roll_back(&mut self) {
        let d = self.durable.clone();
        (self.seq, self.prev, self.frontier, self.since_checkpoint) = (d.seq, d.prev, d.frontier, d.since_checkpoint);
        self.pending.clear();
        for (k, old) in self.undo.drain(..).rev() {
            match old {
                Some(v) => self.outputs.insert(k, v),
                None => self.outputs.remove(&k),
            };
        }
    }

    /// Records `bytes` as an output at `path` and makes both visible together: the file is
    /// written under a temporary name and flushed, its record committed, then it is renamed
    /// into place. After a crash the next writer finishes or records any rename left undone.
    ///
    /// A recorded output is never overwritten: when the ledger already records `path` (in
    /// this session or an earlier one) with other content, nothing is written and the error
    /// names the path and the record that holds it. With the same content the file is left
    /// as it is and the new record names the earlier one in `same_as`.
    pub fn publish(&mut self, path: &Path, bytes: &[u8], body: Value) -> Result<u64> {
        let abs = absolute(path);
        let sum = sha256_hex(bytes);
        let same = self.claim(&self.key_of(&self.base.recorded(&abs)), &abs, &sum)?;
        let tmp = match same {
            Some(_) => None,
            None => Some(write_temp(&abs, bytes)?),
        };
        let recorded = self.record_output(&abs, tmp.as_deref(), &sum, bytes.len() as u64, body);
        let (seq, same_as) = match recorded.and_then(|r| self.commit().map(|_| r)) {
            Ok(r) => r,
            Err(e) => {
                if let Some(tmp) = &tmp {
                    let _ = std::fs::remove_file(tmp);
                }
                return Err(e);
            }
        };
        match (tmp, same_as) {
            (Some(tmp), None) => rename_into_place(&tmp, &abs)?,
            (Some(tmp), Some(_)) => {
                let _ = std::fs::remove_file(tmp);
            }
            (None, _) => {}
        }
        Ok(seq)
    }

    /// Appends the record of an output file at `abs` (written under `tmp` until it is renamed;
    /// None when nothing is to be written) with its SHA-256 and size. Returns the record's
    /// number, and the earlier record of the same path and content if there is one (then the
    /// caller must not rename `tmp` over the file). Refused as [`Ledger::publish`] says.
    pub(crate) fn record_output(
        &mut self,
        abs: &Path,
        tmp: Option<&Path>,
        sum: &str,
        size: u64,
        mut body: Value,
    ) -> Result<(u64, Option<u64>)> {
        self.localise(Kind::Output, &mut body, false);
        if let Some(o) = body.as_object_mut() {
            self.put_path(o, abs);
            if let Some(tmp) = tmp {
                paths::put(o, "tmp", &self.base.recorded(tmp));
            }
            o.insert("size".into(), json!(size));
            o.insert("sha256".into(), json!(sum));
        }
        self.append_output(body)
    }

    /// Writes `path` (recorded form, lossless) and, when that is relative, `abs_path`.
    fn put_path(&self, o: &mut serde_json::Map<String, Value>, p: &Path) {
        let rec = self.base.recorded(p);
        if rec.is_relative() {
            paths::put(o, "abs_path", &clean_abs(p));
        }
        paths::put(o, "path", &rec);
    }

    /// Records an input file: its path (relative to the ledger's folder when inside it, with
    /// `abs_path`; absolute otherwise), size and SHA-256 (read without modifying it).
    pub fn record_input(&mut self, path: &Path, extra: Value) -> Result<(u64, String)> {
        let (sum, size) = record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        let mut body = json!({ "size": size, "sha256": sum });
        if let Some(o) = body.as_object_mut() {
            self.put_path(o, path);
        }
        merge(&mut body, extra);
        Ok((self.append_localised(Kind::Input, body)?, sum))
    }

    /// The ledger's folder, against which its relative paths are recorded.
    pub fn base(&self) -> &Base {
        &self.base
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
    if let Err(e) = f.write_all(bytes).and_then(|_| f.sync_all()) {
        // A partial file (a full disk) would only keep the disk full.
        drop(f);
        let _ = std::fs::remove_file(&tmp);
        return Err(werr(e));
    }
    Ok(tmp)
}

/// The temporary name an output is written under before its record is durable.
pub fn temp_name(abs: &Path) -> PathBuf {
    let dir = abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    let mut name = std::ffi::OsString::from(".");
    name.push(abs.file_name().unwrap_or_else(|| std::ffi::OsStr::new("out")));
    name.push(format!(".tmp.{}", std::process::id()));
    dir.join(name)
}

/// `p` absolute, without `.` components.
fn clean_abs(p: &Path) -> PathBuf {
    absolute(p).components().filter(|c| !matches!(c, std::path::Component::CurDir)).collect()
}

/// The index key of a recorded path (see [`Ledger::key_of`]).
fn key_of(base: &Base, recorded: &Path) -> PathBuf {
    if recorded.is_relative() {
        recorded.to_path_buf()
    } else {
        base.recorded(recorded)
    }
}

/// Keeps the index of recorded outputs up to date with record `seq`: an output adds its path
/// (the first record of a path holds it); a `retired` or `recovery` record frees the paths it
/// says are deleted or lost, which may then be written again.
/// `changed` hears of each path whose entry changes, with the entry it had.
fn index_outputs(
    index: &mut HashMap<PathBuf, (u64, String)>,
    base: &Base,
    seq: u64,
    kind: Kind,
    body: &Value,
    mut changed: impl FnMut(PathBuf, Option<(u64, String)>),
) {
    let freed = match kind {
        Kind::Output => {
            if let (Some(p), Some(sum)) = (paths::get(body, "path"), body.get("sha256").and_then(Value::as_str)) {
                if let std::collections::hash_map::Entry::Vacant(e) = index.entry(key_of(base, &p)) {
                    changed(e.key().clone(), None);
                    e.insert((seq, sum.to_string()));
                }
            }
            return;
        }
        Kind::Retired => body.get("paths"),
        Kind::Recovery => body.get("lost_outputs"),
        _ => return,
    };
    for p in freed.and_then(Value::as_array).into_iter().flatten().filter_map(Value::as_str) {
        let k = key_of(base, Path::new(p));
        if let Some(old) = index.remove(&k) {
            changed(k, Some(old));
        }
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

/// A clean end, given the last two kinds: a stop record, possibly followed by its checkpoint.
pub(crate) fn ends_cleanly(last_two: (Option<Kind>, Option<Kind>)) -> bool {
    matches!(last_two, (_, Some(Kind::Stop)) | (Some(Kind::Stop), Some(Kind::Checkpoint)))
}

fn damaged(path: &Path, seq: u64, why: &str) -> Error {
    Error::decode(path.to_path_buf(), format!("record {seq}: {why}; the ledger is left untouched"))
}
