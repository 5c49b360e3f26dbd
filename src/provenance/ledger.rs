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
//! ([`keys::LedgerKey::rotation_chain`]); records that excuse a missing file (`recovery`, `retired`) are
//! followed at once by a signed checkpoint, so their claim is covered before anyone relies on
//! it.

use super::body::{self, Body, FileName};
use super::keys;
use super::merkle::{leaf_hash, Frontier};
use super::paths::{self, absolute, Base};
use super::record::{self, encode, sha256_hex, Kind, GENESIS};
use super::time;
use crate::error::{Error, Result};
use serde::Deserialize;
use serde_json::Value;
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Records between automatic checkpoints.
pub const DEFAULT_CHECKPOINT_EVERY: u64 = 1000;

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
    key: Option<keys::LedgerKey>,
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

/// What reading an existing ledger found: where its last whole line ends, the chain's state,
/// the outputs it records and what the last session left.
struct Scan {
    good_end: usize,
    seq: u64,
    prev: String,
    frontier: Frontier,
    since_checkpoint: u64,
    last_kinds: (Option<Kind>, Option<Kind>),
    /// The output records of the last session (to finish their renames after a crash).
    outputs_since_start: Vec<body::Output>,
    outputs: HashMap<PathBuf, (u64, String)>,
    /// The fingerprint of the key the ledger is signed with now: the last signed
    /// checkpoint's, or the new key of a rotation recorded after it.
    signed_by: Option<String>,
}

impl Scan {
    /// Reads every whole line of `text`; a damaged one refuses the ledger. A torn last line
    /// (no newline) is left past `good_end`.
    fn read(path: &Path, text: &[u8], base: &Base) -> Result<Scan> {
        let mut s = Scan {
            good_end: 0,
            seq: 0,
            prev: GENESIS.to_string(),
            frontier: Frontier::default(),
            since_checkpoint: 0,
            last_kinds: (None, None),
            outputs_since_start: Vec::new(),
            outputs: HashMap::new(),
            signed_by: None,
        };
        let mut at = 0usize;
        while let Some(nl) = text.get(at..).and_then(|rest| rest.iter().position(|b| *b == b'\n')) {
            let line = text.get(at..at + nl).unwrap_or_default();
            let r = record::parse_bytes(line).map_err(|e| damaged(path, s.seq, &e))?;
            if r.seq != s.seq || r.prev != s.prev || sha256_hex(&r.canonical) != r.hash {
                return Err(damaged(path, s.seq, "broken chain; run `flat360 verify`"));
            }
            s.frontier.push(leaf_hash(&r.canonical));
            s.prev = r.hash.clone();
            s.seq += 1;
            s.since_checkpoint = if r.kind() == Kind::Checkpoint { 0 } else { s.since_checkpoint + 1 };
            index_outputs(&mut s.outputs, base, r.seq, r.kind(), &r.body, |_, _| {});
            match r.kind() {
                Kind::Start => s.outputs_since_start.clear(),
                Kind::Output => s.outputs_since_start.extend(body::read::<body::Output>(&r.body)),
                Kind::Checkpoint if r.sig.is_some() => {
                    s.signed_by = body::read::<body::Checkpoint>(&r.body).and_then(|c| c.key_fingerprint);
                }
                Kind::Rotation => s.signed_by = body::read::<body::Rotation>(&r.body).map(|c| c.new_key_fingerprint),
                _ => {}
            }
            s.last_kinds = (s.last_kinds.1, Some(r.kind()));
            at += nl + 1;
            s.good_end = at;
        }
        Ok(s)
    }
}

/// After an unclean end: completes the renames of the last session's outputs whose record was
/// committed but whose file is still under its temporary name (when its SHA-256 matches), and
/// notes those found nowhere as lost.
fn finish_renames(base: &Base, outputs: &[body::Output], rec: &mut Recovery) -> Result<()> {
    for o in outputs {
        let (Some(p), Some(tmp), Some(sum)) = (o.file_path(), o.tmp_path(), o.sha256.as_ref()) else { continue };
        let (at, tmp_at) = (base.resolve(&p), base.resolve(&tmp));
        if at.exists() {
            continue;
        }
        // The record's own text for the path, so that verify matches the claim to it.
        let named = o.path.clone().unwrap_or_default();
        match std::fs::read(&tmp_at) {
            Ok(bytes) if sha256_hex(&bytes) == sum.as_str() => {
                std::fs::rename(&tmp_at, &at).map_err(|e| Error::io(&at, e))?;
                rec.completed.push(named);
            }
            _ => rec.lost.push(named),
        }
    }
    Ok(())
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
    pub fn open(path: &Path, key: Option<keys::LedgerKey>) -> Result<(Ledger, Recovery)> {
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
        let base = Base::of_ledger(path);
        let scan = Scan::read(path, &text, &base)?;
        let mut rec = Recovery::default();
        if scan.good_end < text.len() {
            // A torn last line (a crash mid-write): cut it off; the cut is recorded below.
            rec.truncated_bytes = (text.len() - scan.good_end) as u64;
            file.set_len(scan.good_end as u64).map_err(|e| Error::io(path, e))?;
            file.sync_all().map_err(|e| Error::io(path, e))?;
        }
        file.seek(SeekFrom::End(0)).map_err(|e| Error::io(path, e))?;
        // A clean end is a stop record, possibly followed by its final checkpoint.
        rec.unclean = scan.seq > 0 && !ends_cleanly(scan.last_kinds);
        if rec.unclean || rec.truncated_bytes > 0 {
            finish_renames(&base, &scan.outputs_since_start, &mut rec)?;
        }
        let durable = Durable {
            len: scan.good_end as u64,
            seq: scan.seq,
            prev: scan.prev.clone(),
            frontier: scan.frontier.clone(),
            since_checkpoint: scan.since_checkpoint,
        };
        let mut ledger = Ledger {
            path: path.to_path_buf(),
            base,
            outputs: scan.outputs,
            file,
            seq: scan.seq,
            prev: scan.prev,
            frontier: scan.frontier,
            key,
            pending: Vec::new(),
            since_checkpoint: scan.since_checkpoint,
            checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
            durable,
            undo: Vec::new(),
            torn: false,
        };
        ledger.begin(&rec, scan.signed_by)?;
        Ok((ledger, rec))
    }

    /// The records a session starts with: a `recovery` after an unclean end, `rotation`s to
    /// this key from the one the ledger was last signed with, a checkpoint sealing them, and
    /// `start`; committed.
    fn begin(&mut self, rec: &Recovery, signed_by: Option<String>) -> Result<()> {
        let mut seal = false;
        if rec.unclean || rec.truncated_bytes > 0 {
            self.push_body(body::Recovery {
                truncated_bytes: rec.truncated_bytes,
                unclean_shutdown: rec.unclean,
                completed_outputs: rec.completed.clone(),
                lost_outputs: rec.lost.clone(),
            })?;
            seal = true;
        }
        if let (Some(signer), Some(from)) = (self.key.as_ref(), signed_by) {
            let key = signer.verifying_key();
            if from != keys::fingerprint(&key) {
                match signer.rotation_chain(&from) {
                    Some(chain) => {
                        for cert in chain {
                            self.push_body(cert.body())?;
                            seal = true;
                        }
                    }
                    None => tracing::warn!(
                        ledger = %self.path.display(),
                        last_key = %from,
                        key = %keys::fingerprint(&key),
                        "the ledger was signed with another key and this key carries no rotation from it \
                         (flat360 keygen --rotate); verifying it will need both keys trusted"
                    ),
                }
            }
        }
        if seal && self.key.is_some() {
            self.checkpoint()?;
        }
        let verifying = self.key.as_ref().map(|k| k.verifying_key());
        self.push_body(body::Start {
            program: body::Program::this(),
            key_fingerprint: verifying.as_ref().map(keys::fingerprint),
            public_key: verifying.map(|k| hex::encode(k.to_bytes())),
            pid: std::process::id(),
        })?;
        self.commit()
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
    /// The kind is the body's; the kinds the ledger writes itself (start, stop, checkpoint,
    /// rotation, recovery) are refused. A `retired` record is followed at once by a checkpoint
    /// (signed when a key is configured): the files it names are deleted after it.
    ///
    /// The body's paths are put into the ledger's form by its type ([`Body::localise`]):
    /// relative to the ledger's folder inside it, absolute elsewhere, with `abs_path` keeping
    /// the absolute name (docs/ledger.md "Paths"). An output record naming a path the ledger
    /// already records with other content is refused (see [`Ledger::publish`]).
    pub fn append<B: Body>(&mut self, body: B) -> Result<u64> {
        let (kind, v) = body::encode(body, &self.base)?;
        self.append_encoded(kind, v)
    }

    /// Appends a body given as JSON, written exactly as given (no path is rewritten): for
    /// tools and tests that write records of their own making. Prefer [`Ledger::append`].
    pub fn append_json(&mut self, kind: Kind, body: Value) -> Result<u64> {
        self.append_encoded(kind, body)
    }

    /// Appends a body already in recorded form.
    pub(crate) fn append_encoded(&mut self, kind: Kind, body: Value) -> Result<u64> {
        if kind.is_writer_managed() {
            return Err(Error::param("record kind", kind, "written by the ledger itself"));
        }
        if kind == Kind::Output {
            return Ok(self.append_output(body)?.0);
        }
        let seq = self.push(kind, body)?;
        if kind == Kind::Retired && self.key.is_some() {
            self.checkpoint()?;
        }
        Ok(seq)
    }

    /// A body the ledger writes itself, in recorded form.
    fn push_body<B: Body>(&mut self, body: B) -> Result<u64> {
        let (kind, v) = body::encode(body, &self.base)?;
        self.push(kind, v)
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
        let file = OutputFile::of(&body);
        let key = file.path().map(|p| self.key_of(&p));
        let sum = file.sha256.unwrap_or_default();
        let same_as = match &key {
            Some(k) => self.claim(k, &self.base.resolve(k), &sum)?,
            None => None,
        };
        if let (Some(seq), Some(o)) = (same_as, body.as_object_mut()) {
            o.insert("same_as".into(), Value::from(seq));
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
        let key_fingerprint = self.key.as_ref().map(|k| keys::fingerprint(&k.verifying_key()));
        let body = body::Checkpoint {
            tree_size: self.frontier.size(),
            root: hex::encode(self.frontier.root()),
            key_fingerprint,
        };
        let (kind, v) = body::encode(body, &self.base)?;
        self.since_checkpoint = 0;
        Ok(self.write(kind, v, true))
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
    pub fn publish(&mut self, path: &Path, bytes: &[u8], body: body::Output) -> Result<u64> {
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
        body: body::Output,
    ) -> Result<(u64, Option<u64>)> {
        let (_, mut v) = body::encode(body, &self.base)?;
        if let Some(o) = v.as_object_mut() {
            let file = serde_json::to_value(FileName::recorded(&self.base, abs)).unwrap_or_default();
            if let Value::Object(members) = file {
                o.extend(members);
            }
            if let Some(tmp) = tmp {
                paths::put(o, "tmp", &self.base.recorded(tmp));
            }
            o.insert("size".into(), Value::from(size));
            o.insert("sha256".into(), Value::from(sum));
        }
        self.append_output(v)
    }

    /// Records an input file read by `command`: its path (relative to the ledger's folder
    /// when inside it, with `abs_path`; absolute otherwise), size and SHA-256 (read without
    /// modifying it).
    pub fn record_input(&mut self, path: &Path, command: &str) -> Result<(u64, String)> {
        let (sum, size) = record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        // The path lossless and in recorded form whatever its bytes.
        let input = body::Input {
            file: FileName::recorded(&self.base, path),
            size: Some(size),
            sha256: Some(sum.as_str().into()),
            command: Some(command.into()),
            ..body::Input::default()
        };
        let (kind, v) = body::encode(input, &self.base)?;
        Ok((self.append_encoded(kind, v)?, sum))
    }

    /// The ledger's folder, against which its relative paths are recorded.
    pub fn base(&self) -> &Base {
        &self.base
    }

    /// Ends the session: a stop record and a final checkpoint, committed.
    pub fn close(mut self) -> Result<()> {
        self.push_body(body::Stop {})?;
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

/// The members of an output record that name its file: what the index of recorded outputs
/// reads (without the rest of the body).
#[derive(Debug, Default, Deserialize)]
struct OutputFile {
    #[serde(default)]
    path: Option<String>,
    #[serde(default)]
    path_bytes: Option<String>,
    #[serde(default)]
    sha256: Option<String>,
}

impl OutputFile {
    fn of(body: &Value) -> OutputFile {
        body::read(body).unwrap_or_default()
    }

    fn path(&self) -> Option<PathBuf> {
        body::lossless(self.path.as_deref(), self.path_bytes.as_deref())
    }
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
    let freed: Vec<String> = match kind {
        Kind::Output => {
            let file = OutputFile::of(body);
            if let (Some(p), Some(sum)) = (file.path(), file.sha256) {
                if let std::collections::hash_map::Entry::Vacant(e) = index.entry(key_of(base, &p)) {
                    changed(e.key().clone(), None);
                    e.insert((seq, sum));
                }
            }
            return;
        }
        Kind::Retired => body::read::<body::Retired>(body).map(|r| r.paths.into_iter().map(|p| p.0).collect()),
        Kind::Recovery => body::read::<body::Recovery>(body).map(|r| r.lost_outputs),
        _ => return,
    }
    .unwrap_or_default();
    for p in freed {
        let k = key_of(base, Path::new(&p));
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
