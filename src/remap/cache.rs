//! The remap-table cache: tables in memory for the life of the process and on disk across
//! runs, content-addressed by a hash of every parameter that shapes them and of the table
//! format version. A cache file is trusted only after its own checksum and key match; a
//! damaged or stale file is rebuilt and replaced, never used.

use super::kernel::Interp;
use super::lut::{Antialias, Lut, FORMAT_VERSION};
use crate::error::{Error, Result};
use crate::geometry::Camera;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The file's first bytes; the last one counts the file's layouts (0 ended with a SHA-256,
/// 1 ends with a CRC-32: checking 80 MB of tables took a tenth of a second of CPU at startup).
const MAGIC: &[u8; 8] = b"F360LUT\x01";

/// Bytes of the checksum that ends a cache file.
const SUM: usize = 4;

fn checksum(body: &[u8]) -> [u8; SUM] {
    let mut h = crc32fast::Hasher::new();
    h.update(body);
    h.finalize().to_le_bytes()
}

/// The identity of a table: SHA-256 over the canonical JSON of everything it depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LutKey(pub [u8; 32]);

#[derive(Serialize)]
struct KeyParams<'a> {
    format_version: u32,
    input: &'a Camera,
    view: &'a Camera,
    interp: Interp,
    antialias: Antialias,
}

impl LutKey {
    /// The key of the table for these parameters.
    pub fn new(input: &Camera, view: &Camera, interp: Interp, antialias: Antialias) -> LutKey {
        let params = KeyParams { format_version: FORMAT_VERSION, input, view, interp, antialias };
        // Serialising plain numbers and enums cannot fail; fall back to Debug just in case.
        let json = serde_json::to_vec(&params).unwrap_or_else(|_| format!("{input:?}{view:?}").into_bytes());
        LutKey(Sha256::digest(&json).into())
    }

    /// Lower-case hex.
    pub fn hex(&self) -> String {
        hex::encode(self.0)
    }
}

/// Where a table came from, for logs, metrics and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// Already in memory.
    Memory,
    /// Read from a valid cache file.
    Disk,
    /// Built now (no cache file, or a damaged or stale one).
    Built,
}

/// Tables in memory, optionally backed by a directory.
#[derive(Debug, Default)]
pub struct LutCache {
    dir: Option<PathBuf>,
    memory: Mutex<HashMap<LutKey, Arc<Lut>>>,
    counts: [std::sync::atomic::AtomicU64; 3],
}

/// How often the cache answered from memory, from disk, or had to build.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheCounts {
    /// Answers from memory.
    pub memory: u64,
    /// Answers from a valid cache file.
    pub disk: u64,
    /// Tables built.
    pub built: u64,
}

impl LutCache {
    /// A cache kept in memory only.
    pub fn in_memory() -> Self {
        Self::default()
    }

    /// A cache that also keeps tables as files in `dir` (created when needed).
    pub fn on_disk(dir: impl Into<PathBuf>) -> Self {
        Self { dir: Some(dir.into()), ..Self::default() }
    }

    /// The counts so far.
    pub fn counts(&self) -> CacheCounts {
        let g = |i: usize| self.counts[i].load(std::sync::atomic::Ordering::Relaxed);
        CacheCounts { memory: g(0), disk: g(1), built: g(2) }
    }

    fn count(&self, o: Origin) {
        let i = match o {
            Origin::Memory => 0,
            Origin::Disk => 1,
            Origin::Built => 2,
        };
        self.counts[i].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }

    /// The cache file of `key`, when the cache has a directory.
    pub fn file_of(&self, key: &LutKey) -> Option<PathBuf> {
        self.dir.as_ref().map(|d| d.join(format!("{}.lut", key.hex())))
    }

    /// The table for these parameters: from memory, from a valid cache file, or built.
    pub fn get(
        &self,
        input: &Camera,
        view: &Camera,
        interp: Interp,
        antialias: Antialias,
    ) -> Result<(Arc<Lut>, Origin)> {
        let key = LutKey::new(input, view, interp, antialias);
        if let Some(l) = self.memory.lock().map_err(|_| poisoned())?.get(&key) {
            self.count(Origin::Memory);
            return Ok((l.clone(), Origin::Memory));
        }
        let mut origin = Origin::Built;
        let mut lut = None;
        if let Some(path) = self.file_of(&key) {
            match read_file(&path, &key, interp) {
                Ok(Some(l)) => {
                    origin = Origin::Disk;
                    lut = Some(l);
                }
                Ok(None) => {}
                Err(reason) => {
                    tracing::warn!(file = %path.display(), %reason, "remap table cache file rejected; rebuilding")
                }
            }
        }
        let mut lut = match lut {
            Some(l) => l,
            None => {
                let l = Lut::build(input, view, interp, antialias)?;
                if let Some(path) = self.file_of(&key) {
                    if let Err(e) = write_file(&path, &key, &l) {
                        tracing::warn!(file = %path.display(), error = %e, "cannot write remap table cache file");
                    }
                }
                l
            }
        };
        let mut memory = self.memory.lock().map_err(|_| poisoned())?;
        // Tables of the same size often have the same window data (views of one camera at
        // other azimuths): one copy serves them all. The comparison runs under the lock, so
        // tables made at the same time still find each other (it does not use rayon: a
        // worker waiting here must not pick up a task that takes the lock too).
        for other in memory.values() {
            if lut.share_lanes(other) {
                break;
            }
        }
        let lut = Arc::new(lut);
        memory.insert(key, lut.clone());
        drop(memory);
        self.count(origin);
        Ok((lut, origin))
    }
}

fn poisoned() -> Error {
    Error::Internal("remap table cache lock poisoned".into())
}

/// Reads a cache file: `Ok(None)` when there is none, `Err(reason)` when it is unusable.
fn read_file(path: &Path, key: &LutKey, interp: Interp) -> std::result::Result<Option<Lut>, String> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e.to_string()),
    };
    let head = 8 + 4 + 32;
    if bytes.len() < head + SUM {
        return Err("truncated".into());
    }
    if bytes[..7] == MAGIC[..7] && bytes[7] != MAGIC[7] {
        return Err(format!("cache file layout {}, expected {}", bytes[7], MAGIC[7]));
    }
    if &bytes[..8] != MAGIC {
        return Err("not a flat360 remap table".into());
    }
    let (body, sum) = bytes.split_at(bytes.len() - SUM);
    if checksum(body) != sum {
        return Err("checksum mismatch".into());
    }
    let version = u32::from_le_bytes([body[8], body[9], body[10], body[11]]);
    if version != FORMAT_VERSION {
        return Err(format!("format version {version}, expected {FORMAT_VERSION}"));
    }
    if body[12..44] != key.0 {
        return Err("key mismatch".into());
    }
    Lut::from_bytes(&body[head..], interp).map(Some).ok_or_else(|| "inconsistent table".into())
}

fn write_file(path: &Path, key: &LutKey, lut: &Lut) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut body = Vec::new();
    body.extend_from_slice(MAGIC);
    body.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    body.extend_from_slice(&key.0);
    body.extend_from_slice(&lut.to_bytes());
    let sum = checksum(&body);
    body.extend_from_slice(&sum);
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    let mut f = fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(&body).and_then(|_| f.sync_all()).map_err(|e| Error::io(&tmp, e))?;
    fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
    Ok(())
}
