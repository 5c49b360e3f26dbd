//! `verify`: checks every line (canonical form), the hash chain, each record's hash,
//! checkpoints (Merkle tree heads recomputed from the records), signatures, key rotations,
//! and the files that records name; names the first problem. Optionally re-creates every
//! output from its recorded recipe through a [`Reproducer`] the caller supplies (the
//! re-rendering lives in the pipeline, above this module).
//!
//! The trust model (SPEC §5, docs/ledger.md "Trust"): without trusted keys the result is
//! integrity only — the chain and tree heads agree and every signature present verifies with
//! the key the ledger itself announces, which anyone who can write the file could also have
//! done. With trusted keys every checkpoint must be signed by one of them or by a key that a
//! rotation record endorsed by an already accepted key introduced, and every record must be
//! covered by such a checkpoint; records after the last one are an open tail, an error unless
//! allowed. Claims that excuse a missing output (`recovery`, `retired`) count only when such a
//! checkpoint covers them.

use super::body::Recipe;
use super::frames;
use super::keys::{self, Rotation};
use super::ledger::ends_cleanly;
use super::merkle::{leaf_hash, Frontier};
use super::paths::{self, Resolver};
use super::record::{self, is_hex, sha256_hex, Kind, Record, GENESIS};
use crate::error::{Error, Result};
use ed25519_dalek::VerifyingKey;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What to check besides the ledger itself.
#[derive(Debug, Default, Clone)]
pub struct Options {
    /// Trusted public keys (`--public-key`, trust files). None: integrity only.
    pub trusted: Vec<VerifyingKey>,
    /// A checkpoint line kept elsewhere: the ledger must still contain it (catches truncation).
    pub retained_checkpoint: Option<PathBuf>,
    /// Accept records after the last checkpoint signed by a trusted key (a ledger still being
    /// written), counting them in the report.
    pub allow_open_tail: bool,
    /// Skip re-hashing the files the records name (and checking frames sidecars).
    pub skip_files: bool,
    /// Where to look for files recorded by an absolute path outside the ledger's folder
    /// (`--root`; docs/ledger.md "Paths").
    pub root: Option<PathBuf>,
}

/// Re-creates an output's bytes from the recipe its record holds.
pub trait Reproducer {
    /// The bytes `recipe` produces from its input, which is at `input` now (the recipe's
    /// recorded input resolved as the ledger's paths are: see docs/ledger.md "Paths").
    fn reproduce(&self, recipe: &Recipe, input: &Path) -> Result<Vec<u8>>;
}

impl<F: Fn(&Recipe, &Path) -> Result<Vec<u8>>> Reproducer for F {
    fn reproduce(&self, recipe: &Recipe, input: &Path) -> Result<Vec<u8>> {
        self(recipe, input)
    }
}

/// What the signatures show.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Trust {
    /// No trusted key was given: integrity only.
    #[default]
    IntegrityOnly,
    /// Every record is covered by a checkpoint signed by a trusted key.
    Authentic,
    /// Records `covered..records` follow the last checkpoint signed by a trusted key
    /// (accepted with `allow_open_tail`).
    OpenTail {
        /// Records covered (0 … covered − 1).
        covered: u64,
        /// Records after them.
        uncovered: u64,
    },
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
    /// Key rotations whose certificate verified.
    pub rotations: u64,
    /// Files re-hashed.
    pub files: u64,
    /// Frames records checked against their sidecars, and the frames they commit.
    pub frames_records: u64,
    /// Frames committed by those records.
    pub frames: u64,
    /// Outputs re-created bit for bit.
    pub reproduced: u64,
    /// Outputs whose recipe says they cannot be re-created (`"reproducible": false`: a live
    /// stream's, whose source was not kept).
    pub not_reproducible: u64,
    /// Inputs not re-hashed because a later `superseded` record says their file was replaced
    /// by another version (the new version has its own input record).
    pub superseded: u64,
    /// Outputs not re-created because their input was superseded.
    pub input_superseded: u64,
    /// Fingerprints of the keys whose signatures verified, in order of first use.
    pub signing_keys: Vec<String>,
    /// What the signatures show.
    pub trust: Trust,
    /// The kept checkpoint's record number, when one was given and found.
    pub kept_checkpoint: Option<u64>,
    /// True when the ledger ends with a clean stop.
    pub clean_end: bool,
}

fn bad(path: &Path, seq: u64, why: impl std::fmt::Display) -> Error {
    Error::decode(path.to_path_buf(), format!("record {seq}: {why}"))
}

/// The keys signatures are checked against: in trusted mode the trusted keys and those that
/// rotations from them introduced; without trusted keys those the ledger announces (start
/// and rotation records).
struct KeyRing {
    trusted_mode: bool,
    known: BTreeMap<String, VerifyingKey>,
}

impl KeyRing {
    fn new(trusted: &[VerifyingKey]) -> KeyRing {
        KeyRing {
            trusted_mode: !trusted.is_empty(),
            known: trusted.iter().map(|k| (keys::fingerprint(k), *k)).collect(),
        }
    }

    fn add(&mut self, k: VerifyingKey) {
        self.known.insert(keys::fingerprint(&k), k);
    }

    /// Checks a rotation record's certificate and, when its old key is accepted (or in
    /// integrity mode), accepts the new key.
    fn rotate(&mut self, body: &Value) -> std::result::Result<(), String> {
        let r = Rotation::from_body(body).map_err(|e| format!("key rotation: {e}"))?;
        if !r.is_valid() {
            return Err("the key rotation's signature does not verify with the old key".into());
        }
        let old_fp = keys::fingerprint(&r.old);
        if self.trusted_mode && !self.known.contains_key(&old_fp) {
            return Err(format!("key rotation endorsed by key {old_fp}, which is not trusted"));
        }
        if !self.trusted_mode {
            self.add(r.old);
        }
        self.add(r.new);
        Ok(())
    }

    /// The key to check a signature by the key with fingerprint `fp` against.
    fn key(&self, fp: &str) -> std::result::Result<&VerifyingKey, String> {
        self.known.get(fp).ok_or_else(|| {
            if self.trusted_mode {
                format!(
                    "checkpoint signed by key {fp}, which is not trusted (not given, and not introduced by a key \
                     rotation from a trusted key)"
                )
            } else {
                format!(
                    "checkpoint signed by key {fp}, which the ledger does not announce (no start or rotation record \
                     names it); give --public-key"
                )
            }
        })
    }
}

/// A checkpoint's body: exactly `key_fingerprint` (64 hex digits or null), `root` (64 hex
/// digits) and `tree_size`.
fn checkpoint_body(body: &Value) -> std::result::Result<(u64, &str, Option<&str>), String> {
    let Some(obj) = body.as_object() else { return Err("checkpoint body is not an object".into()) };
    let names: Vec<&str> = obj.keys().map(String::as_str).collect();
    if names != ["key_fingerprint", "root", "tree_size"] {
        return Err(format!(
            "checkpoint body must hold key_fingerprint, root and tree_size; found {}",
            names.join(", ")
        ));
    }
    let size = body.get("tree_size").and_then(Value::as_u64).ok_or("checkpoint tree_size is not a whole number")?;
    let root = body
        .get("root")
        .and_then(Value::as_str)
        .filter(|r| is_hex(r, 64))
        .ok_or("checkpoint root is not 64 hex digits")?;
    let fp = match body.get("key_fingerprint") {
        Some(Value::Null) => None,
        Some(Value::String(s)) if is_hex(s, 64) => Some(s.as_str()),
        _ => return Err("checkpoint key_fingerprint is neither 64 hex digits nor null".into()),
    };
    Ok((size, root, fp))
}

/// A start record's announced key, checked against its fingerprint.
fn start_key(body: &Value) -> std::result::Result<Option<VerifyingKey>, String> {
    match body.get("public_key") {
        None | Some(Value::Null) => Ok(None),
        Some(v) => {
            let k = v.as_str().and_then(keys::verifying_from_hex).ok_or("start public_key is not an Ed25519 key")?;
            if body.get("key_fingerprint").and_then(Value::as_str) != Some(keys::fingerprint(&k).as_str()) {
                return Err("start key_fingerprint does not match its public_key".into());
            }
            Ok(Some(k))
        }
    }
}

fn strings(v: Option<&Value>) -> impl Iterator<Item = &str> {
    v.and_then(Value::as_array).into_iter().flatten().filter_map(Value::as_str)
}

/// Verifies the ledger at `path`; re-creates every output with `reproducer` when given.
pub fn verify(path: &Path, opts: &Options, reproducer: Option<&dyn Reproducer>) -> Result<Report> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut chain = Chain::new(path, KeyRing::new(&opts.trusted));
    let mut at = 0usize;
    while at < bytes.len() {
        let rest = bytes.get(at..).unwrap_or_default();
        let Some(nl) = rest.iter().position(|b| *b == b'\n') else {
            return Err(bad(path, chain.seq, format!("torn last line ({} bytes without a newline)", rest.len())));
        };
        let r = record::parse_bytes(rest.get(..nl).unwrap_or_default()).map_err(|e| bad(path, chain.seq, e))?;
        chain.push(r)?;
        at += nl + 1;
    }
    if chain.seq == 0 {
        return Err(bad(path, 0, "the ledger holds no record (every ledger begins with a start record)"));
    }
    chain.rep.records = chain.seq;
    chain.rep.clean_end = ends_cleanly(chain.kinds);
    if let Some(cp) = &opts.retained_checkpoint {
        chain.rep.kept_checkpoint = Some(kept_checkpoint(path, cp, &chain.records, &chain.ring)?);
    }
    chain.check_tail(opts.allow_open_tail)?;
    let checks = Checks { chain: &chain, resolver: Resolver::new(path, opts.root.as_deref()) };
    let mut rep = chain.rep.clone();
    if !opts.skip_files {
        checks.files(&mut rep)?;
    }
    if let Some(repro) = reproducer {
        checks.reproduce(repro, &mut rep)?;
    }
    Ok(rep)
}

/// The walk along the chain: each record checked against the one before it, checkpoints
/// against the tree of the records before them, signatures against the keys accepted so far.
struct Chain<'a> {
    path: &'a Path,
    ring: KeyRing,
    rep: Report,
    frontier: Frontier,
    prev: String,
    seq: u64,
    kinds: (Option<Kind>, Option<Kind>),
    /// (record that makes the claim, path): outputs said to be lost or deleted.
    claims: Vec<(u64, String)>,
    /// (record, path, absolute path, SHA-256 before): watched files recorded as replaced.
    superseded: Vec<(u64, Option<PathBuf>, Option<PathBuf>, String)>,
    /// One past the last record covered by a checkpoint signed by an accepted key.
    covered: u64,
    records: Vec<Record>,
}

impl<'a> Chain<'a> {
    fn new(path: &'a Path, ring: KeyRing) -> Chain<'a> {
        Chain {
            path,
            ring,
            rep: Report::default(),
            frontier: Frontier::default(),
            prev: GENESIS.to_string(),
            seq: 0,
            kinds: (None, None),
            claims: Vec::new(),
            superseded: Vec::new(),
            covered: 0,
            records: Vec::new(),
        }
    }

    fn bad(&self, why: impl std::fmt::Display) -> Error {
        bad(self.path, self.seq, why)
    }

    /// Checks the next record and adds it to the chain.
    fn push(&mut self, r: Record) -> Result<()> {
        let seq = self.seq;
        if r.seq != seq {
            return Err(self.bad(format!(
                "sequence number {} where {seq} was expected (deleted, inserted or reordered records)",
                r.seq
            )));
        }
        if r.prev != self.prev {
            return Err(self.bad("prev does not match the previous record's hash (the chain is broken)"));
        }
        if sha256_hex(&r.canonical) != r.hash {
            return Err(self.bad("hash does not match the record's content (edited)"));
        }
        if r.sig.is_some() && r.kind() != Kind::Checkpoint {
            return Err(self.bad(format!("a {} record carries a signature; only checkpoints are signed", r.kind())));
        }
        match r.kind() {
            Kind::Checkpoint => self.checkpoint(&r)?,
            Kind::Rotation => {
                self.ring.rotate(&r.body).map_err(|e| self.bad(e))?;
                self.rep.rotations += 1;
            }
            Kind::Start => {
                let k = start_key(&r.body).map_err(|e| self.bad(e))?;
                if let (Some(k), false) = (k, self.ring.trusted_mode) {
                    self.ring.add(k);
                }
            }
            Kind::Recovery => {
                let truncated = r.body.get("truncated_bytes").and_then(Value::as_u64).unwrap_or(0);
                if ends_cleanly(self.kinds) && truncated == 0 {
                    return Err(
                        self.bad("a recovery record after a clean stop (flat360 writes one only after an unclean end)")
                    );
                }
                self.claims.extend(strings(r.body.get("lost_outputs")).map(|p| (seq, p.to_string())));
            }
            Kind::Retired => self.claims.extend(strings(r.body.get("paths")).map(|p| (seq, p.to_string()))),
            Kind::Superseded => {
                let before = r.body.get("previous_sha256").and_then(Value::as_str).filter(|s| is_hex(s, 64));
                let Some(before) = before else {
                    return Err(self.bad("a superseded record without the previous_sha256 it replaces"));
                };
                let (p, abs) = (paths::get(&r.body, "path"), paths::get(&r.body, "abs_path"));
                self.superseded.push((seq, p, abs, before.to_string()));
            }
            Kind::Input
            | Kind::Frame
            | Kind::Output
            | Kind::Extract
            | Kind::Measure
            | Kind::Error
            | Kind::Duplicate
            | Kind::Processed
            | Kind::Failed
            | Kind::Interrupted
            | Kind::Connect
            | Kind::Gap
            | Kind::Disconnect
            | Kind::Reload
            | Kind::Config
            | Kind::Summary
            | Kind::Stop => {}
        }
        self.frontier.push(leaf_hash(&r.canonical));
        self.prev = r.hash.clone();
        self.kinds = (self.kinds.1, Some(r.kind()));
        self.records.push(r);
        self.seq += 1;
        Ok(())
    }

    /// A checkpoint: its tree head against the records before it, its signature against an
    /// accepted key (required with trusted keys).
    fn checkpoint(&mut self, r: &Record) -> Result<()> {
        let (size, root, fp) = checkpoint_body(&r.body).map_err(|e| self.bad(e))?;
        if size != self.frontier.size() {
            return Err(self.bad(format!("checkpoint covers {size} records, {} precede it", self.frontier.size())));
        }
        if root != hex::encode(self.frontier.root()) {
            return Err(self.bad("checkpoint tree head does not match the records before it"));
        }
        match (fp, &r.sig) {
            (Some(_), None) => return Err(self.bad("checkpoint names a key but carries no signature")),
            (None, Some(_)) => return Err(self.bad("signature without a key fingerprint")),
            (None, None) if self.ring.trusted_mode => {
                return Err(
                    self.bad("checkpoint is not signed; with a trusted key every checkpoint must be signed by one")
                )
            }
            (Some(fp), Some(sig)) => {
                let key = self.ring.key(fp).map_err(|e| self.bad(e))?;
                if !keys::verify(key, &r.hash_bytes(), sig) {
                    return Err(self.bad(format!("wrong signature (key {fp})")));
                }
                self.rep.signatures += 1;
                if !self.rep.signing_keys.iter().any(|k| k == fp) {
                    self.rep.signing_keys.push(fp.to_string());
                }
                self.covered = self.seq + 1;
            }
            (None, None) => {}
        }
        self.rep.checkpoints += 1;
        Ok(())
    }

    /// With trusted keys: every record covered by a signed checkpoint, or an open tail that
    /// was allowed.
    fn check_tail(&mut self, allow_open_tail: bool) -> Result<()> {
        if !self.ring.trusted_mode {
            return Ok(());
        }
        let (covered, uncovered) = (self.covered, self.seq - self.covered);
        self.rep.trust = if uncovered == 0 { Trust::Authentic } else { Trust::OpenTail { covered, uncovered } };
        if uncovered == 0 || allow_open_tail {
            return Ok(());
        }
        let after = match covered {
            0 => "no checkpoint is signed by a trusted key".to_string(),
            c => format!("the last one is record {}", c - 1),
        };
        Err(bad(
            self.path,
            covered,
            format!(
                "not covered by a checkpoint signed by a trusted key ({uncovered} record{} after the last signed \
                 checkpoint; {after}); --allow-open-tail accepts a ledger still being written",
                if uncovered == 1 { "" } else { "s" }
            ),
        ))
    }

    /// The later `superseded` record that says the file of input record `r` was replaced by
    /// another version (with trusted keys only a covered one).
    fn superseded_by(&self, r: &Record) -> Option<u64> {
        if r.kind() != Kind::Input {
            return None;
        }
        let sum = r.body.get("sha256").and_then(Value::as_str)?;
        let (p, abs) = (paths::get(&r.body, "path"), paths::get(&r.body, "abs_path"));
        let same = |a: &Option<PathBuf>, b: &Option<PathBuf>| a.is_some() && a == b;
        self.superseded
            .iter()
            .find(|(c, q, q_abs, before)| {
                *c > r.seq
                    && before == sum
                    && (same(&p, q) || same(&abs, q_abs) || same(&abs, q) || same(&p, q_abs))
                    && (!self.ring.trusted_mode || *c < self.covered)
            })
            .map(|(c, ..)| *c)
    }

    /// A claim excuses outputs recorded before it; with trusted keys only a covered claim. It
    /// names the output as its record does (`path`, or the absolute `abs_path`).
    fn excused(&self, r: &Record, p: &str) -> bool {
        let abs = r.body.get("abs_path").and_then(Value::as_str);
        r.kind() == Kind::Output
            && self.claims.iter().any(|(c, q)| {
                *c > r.seq && (q == p || Some(q.as_str()) == abs) && (!self.ring.trusted_mode || *c < self.covered)
            })
    }
}

/// The checks of the files a verified chain names: inputs and outputs against their hashes,
/// frames sidecars against their records, outputs re-created from their recipes.
struct Checks<'a> {
    chain: &'a Chain<'a>,
    resolver: Resolver,
}

fn path_text(r: &Record) -> String {
    r.body.get("path").and_then(Value::as_str).unwrap_or_default().to_string()
}

impl Checks<'_> {
    /// Every input and output not excused: present, the recorded size and SHA-256. Only a
    /// regular file is read, and never more than its recorded size.
    fn files(&self, rep: &mut Report) -> Result<()> {
        let path = self.chain.path;
        for r in self.chain.records.iter().filter(|r| matches!(r.kind(), Kind::Input | Kind::Output)) {
            let (Some(recorded), Some(sum)) =
                (paths::get(&r.body, "path"), r.body.get("sha256").and_then(Value::as_str))
            else {
                continue;
            };
            if self.chain.excused(r, &path_text(r)) {
                continue;
            }
            let found = self.resolver.resolve(&recorded);
            let size = r.body.get("size").and_then(Value::as_u64);
            let fail = |words: String| {
                bad(
                    path,
                    r.seq,
                    format!("{} {}{}: {words}", r.kind(), found.display(), self.resolver.hint(&recorded, &found)),
                )
            };
            let bytes = match (read_recorded(&found, size), self.chain.superseded_by(r)) {
                (Ok(b), Some(_)) if sha256_hex(&b) != sum => {
                    rep.superseded += 1;
                    continue;
                }
                (Err(_), Some(_)) => {
                    rep.superseded += 1;
                    continue;
                }
                (read, _) => read.map_err(fail)?,
            };
            if sha256_hex(&bytes) != sum || size != Some(bytes.len() as u64) {
                let what = if r.kind() == Kind::Input { "replaced or altered" } else { "altered" };
                return Err(bad(
                    path,
                    r.seq,
                    format!("{} {}: SHA-256 does not match ({what})", r.kind(), found.display()),
                ));
            }
            rep.files += 1;
            if r.kind() == Kind::Output && frames::is_frames_record(&r.body) {
                let fail = |why: String| bad(path, r.seq, format!("frames sidecar {}: {why}", found.display()));
                let s = frames::summary(&r.body).map_err(|e| bad(path, r.seq, e))?;
                let text = std::str::from_utf8(&bytes).map_err(|_| fail("not UTF-8".into()))?;
                frames::check_sidecar(&s, text).map_err(fail)?;
                rep.frames_records += 1;
                rep.frames += s.count;
            }
        }
        Ok(())
    }

    /// Every output with a recipe, re-created and compared byte for byte.
    fn reproduce(&self, repro: &dyn Reproducer, rep: &mut Report) -> Result<()> {
        let path = self.chain.path;
        for r in self.chain.records.iter().filter(|r| r.kind() == Kind::Output) {
            let Some(recipe) = r.body.get("recipe") else { continue };
            let p = path_text(r);
            if self.chain.excused(r, &p) {
                continue;
            }
            // A live stream's outputs: nothing but the outputs was kept.
            let marked = |v: &Value| v.get("reproducible") == Some(&Value::Bool(false));
            if marked(recipe) || recipe.get("input").is_some_and(marked) {
                rep.not_reproducible += 1;
                continue;
            }
            let sum = r.body.get("sha256").and_then(Value::as_str).unwrap_or_default();
            let (input, source) = recipe_input(&self.chain.records, r.seq, recipe, &self.resolver)
                .map_err(|e| bad(path, r.seq, format!("cannot reproduce {p}: {e}")))?;
            // Its input was replaced by a later version of the file, as the ledger records:
            // the version it was made from is no longer there to re-create it from.
            if source.is_some_and(|s| self.chain.superseded_by(s).is_some()) {
                rep.input_superseded += 1;
                continue;
            }
            let typed: Recipe = serde_json::from_value(recipe.clone())
                .map_err(|e| bad(path, r.seq, format!("cannot reproduce {p}: not a recipe flat360 knows ({e})")))?;
            let got =
                repro.reproduce(&typed, &input).map_err(|e| bad(path, r.seq, format!("cannot reproduce {p}: {e}")))?;
            if sha256_hex(&got) != sum {
                return Err(bad(path, r.seq, format!("re-created {p} differs from the recorded output")));
            }
            rep.reproduced += 1;
        }
        Ok(())
    }
}

/// A recorded file's bytes: a regular file only (a device such as `/dev/zero` named by a
/// hostile ledger is never read), and at most one byte past its recorded size.
fn read_recorded(path: &Path, size: Option<u64>) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let words = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::NotFound => "not found".to_string(),
        _ => e.to_string(),
    };
    let meta = std::fs::metadata(path).map_err(words)?;
    if !meta.is_file() {
        return Err("not a regular file; only regular files are read".into());
    }
    let limit = size.unwrap_or(meta.len()).saturating_add(1);
    let mut bytes = Vec::new();
    std::fs::File::open(path).map_err(words)?.take(limit).read_to_end(&mut bytes).map_err(words)?;
    Ok(bytes)
}

/// Where the input of the recipe in record `seq` is now: the file of the latest input record
/// before it with the recipe's `sha256` (or, for recipes without one, with the recipe's path
/// as its `path` or `abs_path`), resolved as every recorded path is, with that record; else
/// the recipe's own path, resolved the same way.
fn recipe_input<'r>(
    records: &'r [Record],
    seq: u64,
    recipe: &Value,
    resolver: &Resolver,
) -> std::result::Result<(PathBuf, Option<&'r Record>), String> {
    let input = recipe.get("input").ok_or("the recipe names no input")?;
    let sum = input.get("sha256").and_then(Value::as_str);
    let text = input.get("path").and_then(Value::as_str);
    let matches = |r: &&Record| {
        let s = |k: &str| r.body.get(k).and_then(Value::as_str);
        r.kind() == Kind::Input
            && r.seq < seq
            && match sum {
                Some(sum) => s("sha256") == Some(sum),
                None => text.is_some() && (s("path") == text || s("abs_path") == text),
            }
    };
    if let Some((r, p)) = records.iter().rev().find(matches).and_then(|r| Some((r, paths::get(&r.body, "path")?))) {
        return Ok((resolver.resolve(&p), Some(r)));
    }
    let text = text.ok_or("the recipe's input has no path")?;
    Ok((resolver.resolve(Path::new(text)), None))
}

/// Checks a checkpoint line kept apart from the ledger: the ledger holds it (same record,
/// hence same size and root), and with trusted keys it is signed by an accepted key.
fn kept_checkpoint(path: &Path, cp: &Path, records: &[Record], ring: &KeyRing) -> Result<u64> {
    let bytes = std::fs::read(cp).map_err(|e| Error::io(cp, e))?;
    let fail = |why: String| Error::decode(cp.to_path_buf(), format!("kept checkpoint: {why}"));
    let line = bytes.strip_suffix(b"\n").unwrap_or(&bytes);
    let kept = record::parse_bytes(line).map_err(fail)?;
    if kept.kind() != Kind::Checkpoint {
        return Err(fail(format!("record {} is a {} record, not a checkpoint", kept.seq, kept.kind())));
    }
    if sha256_hex(&kept.canonical) != kept.hash {
        return Err(fail("its hash does not match its content".into()));
    }
    let Some(stored) = records.get(kept.seq as usize) else {
        return Err(Error::decode(
            path.to_path_buf(),
            format!(
                "truncated: the kept checkpoint is record {} but the ledger ends after {} records",
                kept.seq,
                records.len()
            ),
        ));
    };
    if stored.hash != kept.hash {
        return Err(bad(path, kept.seq, format!("differs from the kept checkpoint {}", cp.display())));
    }
    let (_, _, fp) = checkpoint_body(&kept.body).map_err(fail)?;
    match (fp, &kept.sig) {
        (Some(fp), Some(sig)) => {
            let key = ring.key(fp).map_err(fail)?;
            if !keys::verify(key, &kept.hash_bytes(), sig) {
                return Err(fail("its signature does not verify".into()));
            }
        }
        _ if ring.trusted_mode => return Err(fail("it is not signed, and a trusted key was given".into())),
        _ => {}
    }
    Ok(kept.seq)
}

/// Every record of the ledger at `path`, read strictly (canonical form; an error names the
/// line). A torn last line — a line without its newline, which the next writer cuts off — is
/// left out rather than refused, so a reader can start before the writer recovers the file.
pub fn read_records(path: &Path) -> Result<Vec<Record>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    let mut at = 0usize;
    while let Some(nl) = bytes.get(at..).and_then(|rest| rest.iter().position(|b| *b == b'\n')) {
        let line = bytes.get(at..at + nl).unwrap_or_default();
        out.push(record::parse_bytes(line).map_err(|e| bad(path, out.len() as u64, e))?);
        at += nl + 1;
    }
    Ok(out)
}
