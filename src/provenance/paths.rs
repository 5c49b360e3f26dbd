//! How the ledger names files (docs/ledger.md "Paths"), so that a case folder can be handed
//! over: a file inside the ledger's folder is recorded relative to that folder, anything else
//! by its absolute path; `verify --root DIR` looks the absolute ones up under DIR.
//!
//! A path is written as a JSON string. A path that is not valid UTF-8 cannot be written as a
//! string without loss, so it also gets a `<member>_bytes` member holding its bytes in hex,
//! which readers prefer: a name is never recorded lossily.

use serde_json::{Map, Value};
use std::ffi::OsString;
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Component, Path, PathBuf};

/// `path` made absolute against the current directory (without resolving links).
pub fn absolute(path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_path_buf())
    }
}

/// The folder a ledger's relative paths are relative to: the ledger file's own folder.
#[derive(Debug, Clone)]
pub struct Base {
    dir: PathBuf,
    canonical: Option<PathBuf>,
}

/// `.` components removed (`..` kept: without resolving links it cannot be removed safely).
fn clean(p: &Path) -> PathBuf {
    p.components().filter(|c| !matches!(c, Component::CurDir)).collect()
}

/// `rest` when it is a non-empty path going down only.
fn downward(rest: &Path) -> Option<PathBuf> {
    let down = !rest.as_os_str().is_empty() && rest.components().all(|c| matches!(c, Component::Normal(_)));
    down.then(|| rest.to_path_buf())
}

impl Base {
    /// The folder of the ledger file `ledger`.
    pub fn of_ledger(ledger: &Path) -> Base {
        let abs = clean(&absolute(ledger));
        let dir = abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("/"));
        let canonical = std::fs::canonicalize(&dir).ok();
        Base { dir, canonical }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The recorded form of `p` (relative to the current folder when relative): relative to
    /// the ledger's folder when it lies inside it, else absolute.
    pub fn recorded(&self, p: &Path) -> PathBuf {
        let abs = clean(&absolute(p));
        if let Some(rel) = abs.strip_prefix(&self.dir).ok().and_then(downward) {
            return rel;
        }
        // The same folder reached through a link: compare the folders' real names.
        if let (Some(canon_dir), Some(parent), Some(name)) = (&self.canonical, abs.parent(), abs.file_name()) {
            if let Ok(real) = std::fs::canonicalize(parent) {
                if let Some(rel) = real.join(name).strip_prefix(canon_dir).ok().and_then(downward) {
                    return rel;
                }
            }
        }
        abs
    }

    /// The recorded form of a path written as text by a caller; a URL is kept without the
    /// password of its user information ([`redacted_url`]).
    pub fn recorded_str(&self, s: &str) -> String {
        if s.contains("://") {
            return redacted_url(s);
        }
        if s.is_empty() {
            return String::new();
        }
        self.recorded(Path::new(s)).to_string_lossy().into_owned()
    }

    /// Where a recorded path is now: a relative one inside the ledger's folder, an absolute
    /// one under `root` when given (see [`Resolver`]).
    pub fn resolve(&self, recorded: &Path) -> PathBuf {
        if recorded.is_absolute() {
            recorded.to_path_buf()
        } else {
            self.dir.join(recorded)
        }
    }
}

/// Finds recorded files where they are now (docs/ledger.md "Paths"): a relative path in the
/// ledger's folder; an absolute path, with `--root DIR`, at the longest tail of it that names
/// a file under DIR (`DIR/a/b/c`, then `DIR/b/c`, then `DIR/c` for `/a/b/c`), else where it
/// was recorded.
#[derive(Debug, Clone)]
pub struct Resolver {
    base: Base,
    root: Option<PathBuf>,
}

impl Resolver {
    /// For the ledger at `ledger`, with the `--root` folder if any.
    pub fn new(ledger: &Path, root: Option<&Path>) -> Resolver {
        Resolver { base: Base::of_ledger(ledger), root: root.map(Path::to_path_buf) }
    }

    /// The ledger's folder.
    pub fn base(&self) -> &Base {
        &self.base
    }

    /// The `--root` folder.
    pub fn root(&self) -> Option<&Path> {
        self.root.as_deref()
    }

    /// Where the file recorded as `recorded` is now.
    pub fn resolve(&self, recorded: &Path) -> PathBuf {
        if !recorded.is_absolute() {
            return self.base.dir.join(recorded);
        }
        if let Some(root) = &self.root {
            let parts: Vec<Component> = recorded.components().filter(|c| matches!(c, Component::Normal(_))).collect();
            for k in 0..parts.len() {
                let candidate = root.join(parts[k..].iter().collect::<PathBuf>());
                if candidate.is_file() {
                    return candidate;
                }
            }
        }
        recorded.to_path_buf()
    }

    /// Words for an error about a recorded file that cannot be read at `found`.
    pub fn hint(&self, recorded: &Path, found: &Path) -> String {
        let shown = if recorded == found { String::new() } else { format!(" (recorded as {})", recorded.display()) };
        let advice = match (recorded.is_absolute(), &self.root) {
            (true, None) => "; recorded outside the ledger's folder: if it was moved, give --root DIR".to_string(),
            (true, Some(r)) => format!("; not found under --root {} either", r.display()),
            (false, _) => String::new(),
        };
        format!("{shown}{advice}")
    }
}

/// A URL without the password of its user information (`rtsp://user:***@host/…`; a user
/// name alone gets `:***` too, as the configuration's redaction does): a ledger never records
/// a stream's credentials. Text that is not a URL is returned as it is.
pub fn redacted_url(src: &str) -> String {
    let Some((scheme, rest)) = src.split_once("://") else { return src.to_string() };
    let authority_end = rest.find(['/', '?', '#']).unwrap_or(rest.len());
    let (authority, tail) = rest.split_at(authority_end);
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => {
            let user = userinfo.split_once(':').map_or(userinfo, |(u, _)| u);
            format!("{scheme}://{user}:***@{host}{tail}")
        }
        None => src.to_string(),
    }
}

/// Writes `p` as `key` (text) and, when it is not UTF-8, as `key_bytes` (hex of its bytes).
pub fn put(obj: &mut Map<String, Value>, key: &str, p: &Path) {
    obj.insert(key.into(), Value::String(p.to_string_lossy().into_owned()));
    let bytes_key = format!("{key}_bytes");
    if p.to_str().is_none() {
        obj.insert(bytes_key, Value::String(hex::encode(p.as_os_str().as_bytes())));
    } else {
        obj.remove(&bytes_key);
    }
}

/// Reads the path `key` of a body: `key_bytes` when present (hex), else the text of `key`.
/// None when neither is there or `key_bytes` is not hex.
pub fn get(body: &Value, key: &str) -> Option<PathBuf> {
    if let Some(hex_text) = body.get(format!("{key}_bytes")).and_then(Value::as_str) {
        let bytes = hex::decode(hex_text).ok()?;
        return Some(PathBuf::from(OsString::from_vec(bytes)));
    }
    body.get(key).and_then(Value::as_str).map(PathBuf::from)
}

/// True when `a` and `b` name the same file as far as their text shows: equal, or one is the
/// other's tail by whole components (`clip.mp4`, `cam/clip.mp4`, `/cctv/cam/clip.mp4`).
pub fn same_tail(a: &Path, b: &Path) -> bool {
    let strip = |p: &Path| -> PathBuf { p.components().filter(|c| matches!(c, Component::Normal(_))).collect() };
    let (a, b) = (strip(a), strip(b));
    !a.as_os_str().is_empty() && !b.as_os_str().is_empty() && (a.ends_with(&b) || b.ends_with(&a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_is_relative_outside_is_absolute() {
        let dir = tempfile::tempdir().unwrap();
        let case = dir.path().join("case");
        std::fs::create_dir_all(case.join("out")).unwrap();
        let b = Base::of_ledger(&case.join("l.jsonl"));
        assert_eq!(b.recorded(&case.join("out/a.png")), PathBuf::from("out/a.png"));
        assert_eq!(b.recorded(&case.join("./out/./a.png")), PathBuf::from("out/a.png"));
        assert_eq!(b.recorded(&dir.path().join("x.png")), dir.path().join("x.png"));
        assert_eq!(b.recorded(&case), case);
        assert_eq!(b.recorded_str("rtsp://cam/1"), "rtsp://cam/1");
        assert_eq!(b.recorded_str("rtsp://admin:s3cr%40t@10.0.0.5:554/live"), "rtsp://admin:***@10.0.0.5:554/live");
        assert_eq!(redacted_url("rtsp://cam/a@b"), "rtsp://cam/a@b");
        // Through a link to the case folder.
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&case, &link).unwrap();
        assert_eq!(b.recorded(&link.join("out/a.png")), PathBuf::from("out/a.png"));
    }

    #[test]
    fn root_finds_the_longest_tail_that_exists() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("disk");
        std::fs::create_dir_all(root.join("cam")).unwrap();
        std::fs::write(root.join("cam/c.mp4"), b"x").unwrap();
        let r = Resolver::new(&dir.path().join("l.jsonl"), Some(&root));
        assert_eq!(r.resolve(Path::new("/mnt/cctv/cam/c.mp4")), root.join("cam/c.mp4"));
        assert_eq!(r.resolve(Path::new("/mnt/none.mp4")), PathBuf::from("/mnt/none.mp4"));
        assert_eq!(r.resolve(Path::new("rel/x")), dir.path().join("rel/x"));
    }

    #[test]
    fn names_that_are_not_utf8_round_trip() {
        use std::os::unix::ffi::OsStrExt;
        let p = PathBuf::from(std::ffi::OsStr::from_bytes(b"a/bad\xff.mp4"));
        let mut m = Map::new();
        put(&mut m, "path", &p);
        let v = Value::Object(m);
        assert_eq!(v["path_bytes"], hex::encode(b"a/bad\xff.mp4"));
        assert_eq!(get(&v, "path").unwrap(), p);
        let mut m = Map::new();
        put(&mut m, "path", Path::new("ok.mp4"));
        assert!(m.get("path_bytes").is_none());
        assert!(same_tail(Path::new("clip.mp4"), Path::new("/x/clip.mp4")));
        assert!(!same_tail(Path::new("lip.mp4"), Path::new("/x/clip.mp4")));
    }
}
