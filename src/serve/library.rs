//! What the examiner may reach: the configured cameras, the recordings in their watch folders
//! and in the case folder's `recordings/`. A recording is named by an opaque id (a digest of
//! its camera and file name); a request's id is looked up among the files a listing found, so
//! no path is ever made from request text: `..`, absolute paths, encoded tricks and NUL bytes
//! are simply ids that match nothing (404), and nothing is opened for them. A listed file must
//! be a regular file whose real path (links resolved) lies inside its folder's real path.

use crate::config::{CameraSpec, Config};
use crate::error::{Error, Result};
use crate::media::video::{is_video_path, Recording};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

/// One recording the examiner may open.
#[derive(Debug, Clone)]
pub(super) struct Listed {
    /// Stable id: the camera and the file name, hashed.
    pub(super) id: String,
    /// The file name in its folder.
    pub(super) name: String,
    /// `watch` (the camera's watch folder) or `case` (the case folder's `recordings/`).
    pub(super) origin: &'static str,
    /// The real path, inside its folder.
    pub(super) path: PathBuf,
}

/// A recording's scan with the size and time of the file it was made from.
type Scanned = (u64, Option<SystemTime>, Arc<Recording>);

/// The cameras and their recordings.
pub(super) struct Library {
    /// The configuration.
    pub(super) config: Config,
    /// The case folder.
    pub(super) case: PathBuf,
    /// Scans of recordings, by path, kept while size and time are unchanged.
    scans: Mutex<HashMap<PathBuf, Scanned>>,
}

fn id_of(camera: &str, origin: &str, name: &[u8]) -> String {
    let mut h = Sha256::new();
    h.update(camera.as_bytes());
    h.update([0]);
    h.update(origin.as_bytes());
    h.update([0]);
    h.update(name);
    hex::encode(&h.finalize()[..12])
}

/// The regular files of `dir` matching `pattern` whose real path is inside `dir`'s.
fn files_in(dir: &Path, pattern: Option<&str>) -> Vec<(String, PathBuf)> {
    let Ok(root) = std::fs::canonicalize(dir) else { return Vec::new() };
    let matcher =
        pattern.and_then(|p| globset::GlobBuilder::new(p).case_insensitive(true).literal_separator(true).build().ok());
    let matcher = matcher.map(|g| g.compile_matcher());
    let Ok(rd) = std::fs::read_dir(&root) else { return Vec::new() };
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name();
        if name.as_encoded_bytes().starts_with(b".") {
            continue;
        }
        let wanted = match &matcher {
            Some(m) => m.is_match(&name),
            None => is_video_path(Path::new(&name)),
        };
        if !wanted {
            continue;
        }
        // Links are resolved; one that leads out of the folder is not listed.
        let Ok(real) = std::fs::canonicalize(e.path()) else { continue };
        if !real.starts_with(&root) || !real.is_file() {
            continue;
        }
        out.push((name.to_string_lossy().into_owned(), real));
    }
    out.sort();
    out
}

impl Library {
    /// The library of `config`, with `case` as the case folder.
    pub(super) fn new(config: Config, case: PathBuf) -> Library {
        Library { config, case, scans: Mutex::new(HashMap::new()) }
    }

    /// The camera named `name`, or a 404-worthy error naming it.
    pub(super) fn camera(&self, name: &str) -> Result<&CameraSpec> {
        self.config.camera(name).ok_or_else(|| {
            let known: Vec<_> = self.config.camera.iter().filter_map(|c| c.name.clone()).collect();
            Error::param("camera", name, format!("no such camera (cameras: {})", known.join(", ")))
        })
    }

    /// The recordings of a camera: its watch folder's, then the case folder's `recordings/`.
    pub(super) fn recordings(&self, camera: &str) -> Result<Vec<Listed>> {
        let cam = self.camera(camera)?;
        let mut out = Vec::new();
        if let Some(src) = cam.source.as_ref() {
            if let Some(w) = &src.watch {
                for (name, path) in files_in(w, src.pattern.as_deref()) {
                    out.push(Listed { id: id_of(camera, "watch", name.as_bytes()), name, origin: "watch", path });
                }
            }
        }
        for (name, path) in files_in(&self.case.join("recordings"), None) {
            out.push(Listed { id: id_of(camera, "case", name.as_bytes()), name, origin: "case", path });
        }
        Ok(out)
    }

    /// The recording `id` of `camera`, found among the listed ones only.
    pub(super) fn find(&self, camera: &str, id: &str) -> Result<Listed> {
        let valid = id.len() == 24 && id.bytes().all(|b| b.is_ascii_hexdigit());
        let found = if valid { self.recordings(camera)?.into_iter().find(|r| r.id == id) } else { None };
        found.ok_or_else(|| Error::param("recording", id, format!("no such recording of camera '{camera}'")))
    }

    /// The recording's scan (timestamps, keyframes), made once per version of the file.
    pub(super) fn scan(&self, r: &Listed) -> Result<Arc<Recording>> {
        let meta = std::fs::metadata(&r.path).map_err(|e| Error::io(&r.path, e))?;
        let stamp = (meta.len(), meta.modified().ok());
        if let Ok(m) = self.scans.lock() {
            if let Some((len, t, rec)) = m.get(&r.path) {
                if (*len, *t) == stamp {
                    return Ok(rec.clone());
                }
            }
        }
        let rec = Arc::new(Recording::open(&r.path)?);
        if let Ok(mut m) = self.scans.lock() {
            m.insert(r.path.clone(), (stamp.0, stamp.1, rec.clone()));
        }
        Ok(rec)
    }
}

/// Days since 1970-01-01 of a civil date (Howard Hinnant's algorithm).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146097 + doe - 719468
}

fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// The recorder's wall clock `seconds` after a container's `creation_time`
/// (`YYYY-MM-DDTHH:MM:SS[.ffffff]Z`), to the millisecond, or None when it is not in that form.
pub(super) fn wall_clock(start: &str, seconds: f64) -> Option<String> {
    let s = start.trim().trim_end_matches('Z');
    let (date, time) = s.split_once(['T', ' '])?;
    let d: Vec<i64> = date.split('-').map(|p| p.parse().ok()).collect::<Option<_>>()?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let t: Vec<i64> = hms.split(':').map(|p| p.parse().ok()).collect::<Option<_>>()?;
    let ([y, mo, da], [h, mi, se]) = (<[i64; 3]>::try_from(d).ok()?, <[i64; 3]>::try_from(t).ok()?);
    let frac: f64 = format!("0.{}", frac.chars().take_while(char::is_ascii_digit).collect::<String>()).parse().ok()?;
    let ms0 = ((days_from_civil(y, mo, da) * 86400 + h * 3600 + mi * 60 + se) as f64 + frac) * 1000.0;
    let ms = (ms0 + seconds * 1000.0).round() as i64;
    let (days, rem) = (ms.div_euclid(86_400_000), ms.rem_euclid(86_400_000));
    let (y, mo, d) = civil_from_days(days);
    Some(format!(
        "{y:04}-{mo:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3_600_000,
        rem / 60_000 % 60,
        rem / 1000 % 60,
        rem % 1000
    ))
}

#[cfg(test)]
mod tests {
    use super::wall_clock;

    #[test]
    fn the_wall_clock_counts_across_midnight_and_leap_days() {
        assert_eq!(wall_clock("2024-02-28T23:59:59.500000Z", 1.0).as_deref(), Some("2024-02-29T00:00:00.500Z"));
        assert_eq!(wall_clock("2023-12-31 23:59:59Z", 0.25).as_deref(), Some("2023-12-31T23:59:59.250Z"));
        assert_eq!(wall_clock("1999-12-31T23:59:59.999Z", 0.002).as_deref(), Some("2000-01-01T00:00:00.001Z"));
        assert_eq!(wall_clock("yesterday", 1.0), None);
        assert_eq!(wall_clock("2024-02-28", 1.0), None);
    }
}
