//! The typed values of record bodies: digests and the names of files.

use super::super::paths::{self, Base};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::ffi::OsString;
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};

// Values

/// A SHA-256 digest as 64 lower-case hex digits (as recorded; readers check it where it
/// matters with [`Sha256::is_valid`]).
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Sha256(pub String);

impl Sha256 {
    /// The digest of `bytes`.
    pub fn of(bytes: &[u8]) -> Sha256 {
        Sha256(crate::provenance::record::sha256_hex(bytes))
    }

    /// True for 64 lower-case hex digits.
    pub fn is_valid(&self) -> bool {
        crate::provenance::record::is_hex(&self.0, 64)
    }

    /// The hex digits.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl From<String> for Sha256 {
    fn from(s: String) -> Sha256 {
        Sha256(s)
    }
}

impl From<&str> for Sha256 {
    fn from(s: &str) -> Sha256 {
        Sha256(s.to_string())
    }
}

impl std::fmt::Display for Sha256 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl PartialEq<str> for Sha256 {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

/// A path written as text inside a body (a recipe's input, a frames record's recording, a
/// retired output): put into the recorded form by [`RecordedPath::localise`] (a URL loses the
/// password of its user information).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct RecordedPath(pub String);

impl RecordedPath {
    /// A path as the caller names it (absolute, or relative to the current folder).
    pub fn given(p: &Path) -> RecordedPath {
        RecordedPath(paths::absolute(p).to_string_lossy().into_owned())
    }

    /// The recorded form, against the ledger's folder.
    pub fn localise(&mut self, base: &Base) {
        self.0 = base.recorded_str(&self.0);
    }

    /// The path as recorded.
    pub fn as_path(&self) -> &Path {
        Path::new(&self.0)
    }

    /// The text as recorded.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A record's own file: `path` (lossy text), `path_bytes` (hex) when the name is not UTF-8,
/// and, when `path` is relative to the ledger's folder, `abs_path` (with `abs_path_bytes`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FileName {
    /// The name: as given, or in recorded form after [`FileName::localise`].
    pub path: PathBuf,
    /// The absolute name at the time, for a relative recorded `path`.
    pub abs_path: Option<PathBuf>,
}

impl FileName {
    /// The file as the caller names it; left as it is when written (the daemon's bookkeeping
    /// records) unless the body localises it.
    pub fn given(p: &Path) -> FileName {
        FileName { path: p.to_path_buf(), abs_path: None }
    }

    /// The recorded form of `p` (relative to the current folder when relative), lossless:
    /// relative to the ledger's folder inside it (with `abs_path`), else absolute.
    pub fn recorded(base: &Base, p: &Path) -> FileName {
        let rec = base.recorded(p);
        let abs_path = rec.is_relative().then(|| clean_abs(p));
        FileName { path: rec, abs_path }
    }

    /// The recorded form of a name given as text (an input's or a replaced file's `path`): a
    /// name that is not UTF-8, or is a URL, is kept as given; one in recorded form already
    /// (with its `abs_path`) too.
    pub fn localise(&mut self, base: &Base) {
        let Some(text) = self.path.to_str() else { return };
        if text.contains("://") || self.abs_path.is_some() {
            return;
        }
        let rec = base.recorded_str(text);
        if Path::new(&rec).is_relative() {
            self.abs_path = Some(PathBuf::from(clean_abs(Path::new(text)).to_string_lossy().into_owned()));
        }
        self.path = PathBuf::from(rec);
    }

    /// True when no name is held (a stream input has a URL instead).
    pub fn is_empty(&self) -> bool {
        self.path.as_os_str().is_empty()
    }
}

/// A recorded name: its bytes when given (hex), else its text.
pub fn lossless(text: Option<&str>, bytes_hex: Option<&str>) -> Option<PathBuf> {
    if let Some(b) = bytes_hex.and_then(|h| hex::decode(h).ok()) {
        return Some(PathBuf::from(OsString::from_vec(b)));
    }
    text.map(PathBuf::from)
}

/// `p` absolute, without `.` components.
fn clean_abs(p: &Path) -> PathBuf {
    paths::absolute(p).components().filter(|c| !matches!(c, std::path::Component::CurDir)).collect()
}

impl Serialize for FileName {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(None)?;
        let mut put = |key: &str, p: &Path| -> Result<(), S::Error> {
            m.serialize_entry(key, &p.to_string_lossy())?;
            if p.to_str().is_none() {
                m.serialize_entry(&format!("{key}_bytes"), &hex::encode(p.as_os_str().as_bytes()))?;
            }
            Ok(())
        };
        if let Some(a) = &self.abs_path {
            put("abs_path", a)?;
        }
        put("path", &self.path)?;
        m.end()
    }
}

impl<'de> Deserialize<'de> for FileName {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<FileName, D::Error> {
        #[derive(Deserialize)]
        struct Raw {
            #[serde(default)]
            path: Option<String>,
            #[serde(default)]
            path_bytes: Option<String>,
            #[serde(default)]
            abs_path: Option<String>,
            #[serde(default)]
            abs_path_bytes: Option<String>,
        }
        let r = Raw::deserialize(d)?;
        Ok(FileName {
            path: lossless(r.path.as_deref(), r.path_bytes.as_deref()).unwrap_or_default(),
            abs_path: lossless(r.abs_path.as_deref(), r.abs_path_bytes.as_deref()),
        })
    }
}
