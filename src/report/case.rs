//! What a ledger says, gathered for a reader: the writers (program, build, key), every input
//! with its frames, every output with the frame and input it came from and the parameters it
//! was made with, every measurement and extraction, and the records that tell of trouble
//! (errors, recoveries, gaps). Read leniently — a report must describe even a ledger that
//! failed verification, so reading stops at the first line that cannot be read and says so —
//! and never trusting a member's type: a hostile ledger's text is data, never a panic.
//!
//! Files the records name (frames sidecars, thumbnails' sources) are read only through
//! [`Evidence::read_recorded`], which returns their bytes only when they still have the
//! recorded size and SHA-256.

use crate::provenance::frames;
use crate::provenance::paths::{self, Resolver};
use crate::provenance::record::{self, sha256_hex, Kind, Record};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Files larger than this are not read for a picture or a frame list (they are still listed
/// with their hashes, which `verify` checked).
const MAX_READ: u64 = 512 << 20;

/// The case's own fields, given on the command line.
#[derive(Debug, Clone, Default)]
pub struct CaseFields {
    /// The report's title.
    pub title: Option<String>,
    /// The examiner's name.
    pub examiner: Option<String>,
    /// The case number.
    pub case_number: Option<String>,
}

/// One writer session: a start record and what follows up to the next start.
#[derive(Debug, Clone)]
pub(super) struct Session {
    /// The start record's number.
    pub(super) seq: u64,
    /// Its time.
    pub(super) time: String,
    /// The program: name, version, build, target, os.
    pub(super) program: Program,
    /// The announced key's fingerprint, when the session signed.
    pub(super) key_fingerprint: Option<String>,
    /// True when the session ended with a stop record.
    pub(super) clean: bool,
}

/// The program that wrote records.
#[derive(Debug, Clone, Default, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct Program {
    /// Its name.
    pub(super) name: String,
    /// Its version.
    pub(super) version: String,
    /// Its build: git commit, `-modified`, profile.
    pub(super) build: String,
    /// CPU architecture.
    pub(super) target: String,
    /// Operating system.
    pub(super) os: String,
}

impl Program {
    fn from_body(v: Option<&Value>) -> Program {
        let s = |k: &str| text(v.and_then(|v| v.get(k)));
        Program { name: s("name"), version: s("version"), build: s("build"), target: s("target"), os: s("os") }
    }

    /// `name version (build …, target-os)`.
    pub(super) fn words(&self) -> String {
        format!("{} {} (build {}, {}-{})", self.name, self.version, self.build, self.target, self.os)
    }
}

/// The frames of a recording committed by one frames record.
#[derive(Debug, Clone)]
pub(super) struct FrameSpan {
    /// The frames record's number.
    pub(super) seq: u64,
    /// First and last frame index, and how many frames.
    pub(super) first: u64,
    /// Last frame index.
    pub(super) last: u64,
    /// Frames committed.
    pub(super) count: u64,
    /// The Merkle root over their hashes.
    pub(super) merkle_root: String,
    /// Frame size in pixels and pixel format.
    pub(super) width: Option<u64>,
    /// Frame height.
    pub(super) height: Option<u64>,
    /// Pixel format.
    pub(super) pixel_format: String,
    /// "num/den" seconds.
    pub(super) time_base: String,
    /// Times of the first and last frame, seconds (from the sidecar, when it could be read).
    pub(super) first_time: Option<f64>,
    /// Time of the last frame.
    pub(super) last_time: Option<f64>,
    /// The sidecar as recorded.
    pub(super) sidecar: String,
    /// The sidecar's SHA-256.
    pub(super) sidecar_sha256: String,
}

/// A decoded frame recorded by a `frame` record (a still, or the frame `extract` took).
#[derive(Debug, Clone)]
pub(super) struct Frame {
    /// The record's number.
    pub(super) seq: u64,
    /// 0-based index.
    pub(super) index: u64,
    /// Size in pixels.
    pub(super) width: Option<u64>,
    /// Height.
    pub(super) height: Option<u64>,
    /// Pixel format.
    pub(super) pixel_format: String,
    /// SHA-256 of the decoded pixels.
    pub(super) sha256: String,
    /// Presentation time, seconds (video).
    pub(super) time: Option<f64>,
    /// Presentation timestamp and time base (video).
    pub(super) pts: Option<i64>,
    /// "num/den".
    pub(super) time_base: Option<String>,
}

/// An input record.
#[derive(Debug, Clone)]
pub(super) struct Input {
    /// The record's number.
    pub(super) seq: u64,
    /// Its time.
    pub(super) time: String,
    /// The path as recorded (or a stream's URL).
    pub(super) path: String,
    /// The recorded path as a path (from `path_bytes` when not UTF-8); None for a stream.
    pub(super) recorded: Option<PathBuf>,
    /// True for a stream (a URL).
    pub(super) stream: bool,
    /// Size in bytes.
    pub(super) size: Option<u64>,
    /// SHA-256 of the file's bytes.
    pub(super) sha256: Option<String>,
    /// The command that read it.
    pub(super) command: String,
    /// The daemon's camera name.
    pub(super) camera: Option<String>,
    /// Frames records of this input.
    pub(super) spans: Vec<FrameSpan>,
    /// Frame records of this input.
    pub(super) frames: Vec<Frame>,
}

/// What an output is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum OutputKind {
    /// A flattened view.
    View,
    /// `extract`'s untouched frame.
    Original,
    /// A measurement's annotated picture.
    Annotation,
    /// A frames sidecar.
    FrameHashes,
}

/// An output record.
#[derive(Debug, Clone)]
pub(super) struct Output {
    /// The record's number.
    pub(super) seq: u64,
    /// Its time.
    pub(super) time: String,
    /// The path as recorded.
    pub(super) path: String,
    /// As a path (from `path_bytes` when not UTF-8).
    pub(super) recorded: Option<PathBuf>,
    /// Size in bytes.
    pub(super) size: Option<u64>,
    /// SHA-256 of the file.
    pub(super) sha256: String,
    /// The view's name.
    pub(super) view: String,
    /// What it is.
    pub(super) kind: OutputKind,
    /// Index of the frame it shows.
    pub(super) frame: Option<u64>,
    /// The SHA-256 of that frame's decoded pixels, when the ledger gives it.
    pub(super) frame_sha256: Option<String>,
    /// That frame's time, seconds, when known.
    pub(super) frame_time: Option<f64>,
    /// The input it came from (index into [`Case::inputs`]).
    pub(super) input: Option<usize>,
    /// The remap table's SHA-256 (luma, and chroma for video).
    pub(super) lut_sha256: Option<String>,
    /// The chroma table's SHA-256.
    pub(super) chroma_lut_sha256: Option<String>,
    /// The resolved input camera (radians).
    pub(super) camera: Option<Value>,
    /// The resolved view (radians).
    pub(super) plan: Option<Value>,
    /// The recipe (degrees, as given).
    pub(super) recipe: Option<Value>,
    /// The record this one repeats (`same_as`).
    pub(super) same_as: Option<u64>,
}

impl Output {
    /// True for a still picture a thumbnail can be made of.
    pub(super) fn is_still(&self) -> bool {
        let p = self.path.to_ascii_lowercase();
        [".png", ".jpg", ".jpeg", ".tif", ".tiff"].iter().any(|e| p.ends_with(e))
    }

    /// True for a video file.
    pub(super) fn is_video(&self) -> bool {
        let p = self.path.to_ascii_lowercase();
        [".mp4", ".mkv", ".avi", ".mov"].iter().any(|e| p.ends_with(e))
    }
}

/// A measure record.
#[derive(Debug, Clone)]
pub(super) struct Measurement {
    /// The record's number.
    pub(super) seq: u64,
    /// The image measured on.
    pub(super) image: String,
    /// The body as recorded (clicks, reference, result).
    pub(super) body: Value,
    /// Its annotated picture (index into [`Case::outputs`]).
    pub(super) annotation: Option<usize>,
    /// The image's input record (index into [`Case::inputs`]).
    pub(super) input: Option<usize>,
}

/// An extract record with the files it wrote.
#[derive(Debug, Clone)]
pub(super) struct Extraction {
    /// The record's number.
    pub(super) seq: u64,
    /// The request as given (`Index(13)`, `Time(0.45)`).
    pub(super) at: String,
    /// The frame index it resolved to.
    pub(super) frame: Option<u64>,
    /// The configured camera's name.
    pub(super) camera: String,
    /// The recording (index into [`Case::inputs`]).
    pub(super) input: Option<usize>,
    /// The untouched frame (index into [`Case::outputs`]).
    pub(super) original: Option<usize>,
    /// The views (indices into [`Case::outputs`]).
    pub(super) views: Vec<usize>,
}

/// A record that tells of trouble or of the daemon's bookkeeping, in words.
#[derive(Debug, Clone)]
pub(super) struct Event {
    /// The record's number.
    pub(super) seq: u64,
    /// Its time.
    pub(super) time: String,
    /// Its kind.
    pub(super) kind: Kind,
    /// What it says.
    pub(super) words: String,
}

/// Everything the ledger says, in order.
#[derive(Debug, Clone, Default)]
pub(super) struct Case {
    /// Records read.
    pub(super) records: u64,
    /// Why reading stopped before the end, with the record's number.
    pub(super) unread: Option<String>,
    /// Time of the first and of the last record read.
    pub(super) first_time: Option<String>,
    /// Time of the last record.
    pub(super) last_time: Option<String>,
    /// Writer sessions.
    pub(super) sessions: Vec<Session>,
    /// Inputs in order.
    pub(super) inputs: Vec<Input>,
    /// Outputs in order.
    pub(super) outputs: Vec<Output>,
    /// Measurements in order.
    pub(super) measurements: Vec<Measurement>,
    /// Extractions in order.
    pub(super) extractions: Vec<Extraction>,
    /// Errors, recoveries, retirements, stream gaps, failed files.
    pub(super) events: Vec<Event>,
    /// Records per kind.
    pub(super) kinds: BTreeMap<String, u64>,
    /// Checkpoints read, and how many were signed.
    pub(super) checkpoints: u64,
    /// Signed checkpoints.
    pub(super) signed_checkpoints: u64,
    /// The last checkpoint's line as stored (what to keep elsewhere).
    pub(super) last_checkpoint: Option<(u64, String)>,
    /// The daemon's configuration files (path, SHA-256).
    pub(super) configs: Vec<(String, String)>,
}

fn text(v: Option<&Value>) -> String {
    match v {
        Some(Value::String(s)) => s.clone(),
        Some(Value::Null) | None => String::new(),
        Some(other) => other.to_string(),
    }
}

fn opt_text(v: Option<&Value>) -> Option<String> {
    v.and_then(Value::as_str).map(str::to_string)
}

fn hex64(v: Option<&Value>) -> Option<String> {
    v.and_then(Value::as_str).filter(|s| record::is_hex(s, 64)).map(str::to_string)
}

/// The ledger's records read one line at a time; stops at the first line that is not a
/// record (and says why), so that what precedes a damaged line can still be described.
pub(super) fn read_lenient(path: &Path) -> std::result::Result<(Vec<Record>, Option<String>), String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let rest = bytes.get(at..).unwrap_or_default();
        let Some(nl) = rest.iter().position(|b| *b == b'\n') else {
            let why = format!("record {} has no newline (a torn last line): not read", out.len());
            return Ok((out, Some(why)));
        };
        match record::parse_bytes(rest.get(..nl).unwrap_or_default()) {
            Ok(r) => out.push(r),
            Err(e) => {
                let why =
                    format!("record {} could not be read ({e}); it and any after it are not described", out.len());
                return Ok((out, Some(why)));
            }
        }
        at += nl + 1;
    }
    Ok((out, None))
}

/// Finds recorded files where they are now and reads them only when they still are what the
/// ledger recorded.
#[derive(Debug, Clone)]
pub(super) struct Evidence {
    resolver: Resolver,
}

impl Evidence {
    /// For the ledger at `ledger` with verify's `--root`.
    pub(super) fn new(ledger: &Path, root: Option<&Path>) -> Evidence {
        Evidence { resolver: Resolver::new(ledger, root) }
    }

    /// Where the file recorded as `recorded` is now.
    pub(super) fn locate(&self, recorded: &Path) -> PathBuf {
        self.resolver.resolve(recorded)
    }

    /// Where a recorded file is now, when it is a regular file of the recorded size and
    /// SHA-256 (hashed as it is read, in pieces: for recordings too large to hold).
    pub(super) fn check_recorded(
        &self,
        recorded: &Path,
        size: Option<u64>,
        sha256: &str,
    ) -> std::result::Result<PathBuf, String> {
        let found = self.locate(recorded);
        let meta = std::fs::metadata(&found).map_err(|e| e.to_string())?;
        if !meta.is_file() {
            return Err("not a regular file".into());
        }
        let (sum, n) = record::sha256_file(&found).map_err(|e| e.to_string())?;
        if sum != sha256 || size.is_some_and(|s| s != n) {
            return Err("it differs from the record".into());
        }
        Ok(found)
    }

    /// The bytes of a recorded file when it is a regular file of the recorded size (at most
    /// [`MAX_READ`]) whose SHA-256 is the recorded one; else why not, in words.
    pub(super) fn read_recorded(
        &self,
        recorded: &Path,
        size: Option<u64>,
        sha256: &str,
    ) -> std::result::Result<Vec<u8>, String> {
        use std::io::Read;
        let found = self.locate(recorded);
        let meta = std::fs::metadata(&found).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => "not found".to_string(),
            _ => e.to_string(),
        })?;
        if !meta.is_file() {
            return Err("not a regular file".into());
        }
        if size.is_some_and(|s| s != meta.len()) {
            return Err("its size differs from the record".into());
        }
        if meta.len() > MAX_READ {
            return Err(format!("larger than {} MiB: not read for the report", MAX_READ >> 20));
        }
        let mut bytes = Vec::new();
        std::fs::File::open(&found)
            .and_then(|f| f.take(MAX_READ + 1).read_to_end(&mut bytes))
            .map_err(|e| e.to_string())?;
        if sha256_hex(&bytes) != sha256 {
            return Err("its SHA-256 differs from the record".into());
        }
        Ok(bytes)
    }
}

/// Gathers what the records say. `evidence` reads the frames sidecars (for the times of the
/// first and last frame and the hashes of frames that outputs show).
pub(super) fn gather(records: &[Record], unread: Option<String>, evidence: &Evidence) -> Case {
    let mut c = Case { records: records.len() as u64, unread, ..Case::default() };
    c.first_time = records.first().map(|r| r.time.clone());
    c.last_time = records.last().map(|r| r.time.clone());
    // Outputs whose annotation/extract links are made when the owning record comes.
    let mut session_outputs: Vec<usize> = Vec::new();
    for r in records {
        *c.kinds.entry(r.kind.clone()).or_default() += 1;
        let b = &r.body;
        match r.kind() {
            Kind::Start => {
                c.sessions.push(Session {
                    seq: r.seq,
                    time: r.time.clone(),
                    program: Program::from_body(b.get("program")),
                    key_fingerprint: hex64(b.get("key_fingerprint")),
                    clean: false,
                });
                session_outputs.clear();
            }
            Kind::Stop => {
                if let Some(s) = c.sessions.last_mut() {
                    s.clean = true;
                }
            }
            Kind::Checkpoint => {
                c.checkpoints += 1;
                if r.sig.is_some() {
                    c.signed_checkpoints += 1;
                }
                c.last_checkpoint = Some((r.seq, r.line.clone()));
            }
            Kind::Input => c.inputs.push(input(r)),
            Kind::Frame => {
                let f = frame(r);
                if let Some(i) = c.inputs.last_mut() {
                    i.frames.push(f);
                }
            }
            Kind::Output => {
                let o = output(r, &c);
                if o.kind == OutputKind::FrameHashes {
                    if let (Some(i), Some(span)) = (o.input, span(r)) {
                        if let Some(inp) = c.inputs.get_mut(i) {
                            inp.spans.push(span);
                        }
                    }
                }
                c.outputs.push(o);
                session_outputs.push(c.outputs.len() - 1);
            }
            Kind::Measure => {
                let image = text(b.get("image"));
                let annotation = session_outputs.iter().rev().copied().find(|&k| {
                    c.outputs.get(k).is_some_and(|o| o.kind == OutputKind::Annotation)
                        && !c.measurements.iter().any(|m| m.annotation == Some(k))
                });
                let start = session_seq(&c);
                let input = c.inputs.iter().rposition(|i| i.seq >= start && i.command == "measure");
                c.measurements.push(Measurement { seq: r.seq, image, body: b.clone(), annotation, input });
            }
            Kind::Extract => c.extractions.push(Extraction {
                seq: r.seq,
                at: text(b.get("at")),
                frame: b.get("frame").and_then(Value::as_u64),
                camera: text(b.get("camera")),
                input: c.inputs.len().checked_sub(1),
                original: None,
                views: Vec::new(),
            }),
            Kind::Config => c.configs.push((text(b.get("path")), text(b.get("sha256")))),
            Kind::Error
            | Kind::Recovery
            | Kind::Retired
            | Kind::Failed
            | Kind::Interrupted
            | Kind::Gap
            | Kind::Disconnect
            | Kind::Connect
            | Kind::Duplicate
            | Kind::Superseded
            | Kind::Rotation
            | Kind::Reload
            | Kind::Summary => c.events.push(Event {
                seq: r.seq,
                time: r.time.clone(),
                kind: r.kind(),
                words: event_words(r.kind(), b),
            }),
            Kind::Processed => {}
        }
    }
    link_extractions(&mut c);
    frame_facts(&mut c, evidence);
    c
}

/// The first record of the current session.
fn session_seq(c: &Case) -> u64 {
    c.sessions.last().map(|s| s.seq).unwrap_or(0)
}

fn input(r: &Record) -> Input {
    let b = &r.body;
    let url = opt_text(b.get("url"));
    Input {
        seq: r.seq,
        time: r.time.clone(),
        path: url.clone().unwrap_or_else(|| text(b.get("path"))),
        recorded: if url.is_some() { None } else { paths::get(b, "path") },
        stream: url.is_some(),
        size: b.get("size").and_then(Value::as_u64),
        sha256: hex64(b.get("sha256")),
        command: text(b.get("command")),
        camera: opt_text(b.get("camera")),
        spans: Vec::new(),
        frames: Vec::new(),
    }
}

fn frame(r: &Record) -> Frame {
    let b = &r.body;
    Frame {
        seq: r.seq,
        index: b.get("index").and_then(Value::as_u64).unwrap_or(0),
        width: b.get("width").and_then(Value::as_u64),
        height: b.get("height").and_then(Value::as_u64),
        pixel_format: text(b.get("pixel_format")),
        sha256: text(b.get("sha256")),
        time: b.get("time").and_then(Value::as_f64),
        pts: b.get("pts").and_then(Value::as_i64),
        time_base: opt_text(b.get("time_base")),
    }
}

fn span(r: &Record) -> Option<FrameSpan> {
    let s = frames::summary(&r.body).ok()?;
    let f = r.body.get("frames");
    let g = |k: &str| f.and_then(|f| f.get(k));
    Some(FrameSpan {
        seq: r.seq,
        first: s.first,
        last: s.last,
        count: s.count,
        merkle_root: s.merkle_root,
        width: g("width").and_then(Value::as_u64),
        height: g("height").and_then(Value::as_u64),
        pixel_format: text(g("pixel_format")),
        time_base: text(g("time_base")),
        first_time: None,
        last_time: None,
        sidecar: text(r.body.get("path")),
        sidecar_sha256: text(r.body.get("sha256")),
    })
}

fn output(r: &Record, c: &Case) -> Output {
    let b = &r.body;
    let view = text(b.get("view"));
    let kind = if frames::is_frames_record(b) {
        OutputKind::FrameHashes
    } else if view == "original" {
        OutputKind::Original
    } else if view == "measurement annotation" {
        OutputKind::Annotation
    } else {
        OutputKind::View
    };
    let recipe = b.get("recipe").filter(|v| v.is_object()).cloned();
    let input = owning_input(r, c, recipe.as_ref());
    let frame = b.get("frame").and_then(Value::as_u64);
    let frame_sha256 = hex64(b.get("frame_sha256")).or_else(|| {
        let inp = c.inputs.get(input?)?;
        inp.frames.iter().rev().find(|f| Some(f.index) == frame).map(|f| f.sha256.clone())
    });
    let frame_time = input
        .and_then(|i| c.inputs.get(i))
        .and_then(|inp| inp.frames.iter().rev().find(|f| Some(f.index) == frame))
        .and_then(|f| f.time);
    Output {
        seq: r.seq,
        time: r.time.clone(),
        path: text(b.get("path")),
        recorded: paths::get(b, "path"),
        size: b.get("size").and_then(Value::as_u64),
        sha256: text(b.get("sha256")),
        view,
        kind,
        frame,
        frame_sha256,
        frame_time,
        input,
        lut_sha256: hex64(b.get("lut_sha256")),
        chroma_lut_sha256: hex64(b.get("chroma_lut_sha256")),
        camera: b.get("camera").filter(|v| v.is_object()).cloned(),
        plan: b.get("plan").filter(|v| v.is_object()).cloned(),
        recipe,
        same_as: b.get("same_as").and_then(Value::as_u64),
    }
}

/// The input an output came from: the one with the output's `input_sha256` (or its recipe's
/// input SHA-256); else the one whose path the recipe or frames record names; else the latest
/// input of the same session.
fn owning_input(r: &Record, c: &Case, recipe: Option<&Value>) -> Option<usize> {
    let b = &r.body;
    let session_start = session_seq(c);
    let sum = hex64(b.get("input_sha256"))
        .or_else(|| recipe.and_then(|v| hex64(v.get("input").and_then(|i| i.get("sha256")))));
    if let Some(sum) = sum {
        if let Some(i) = c.inputs.iter().rposition(|i| i.sha256.as_deref() == Some(sum.as_str())) {
            return Some(i);
        }
    }
    let named = recipe
        .and_then(|v| v.get("input").and_then(|i| i.get("path").or_else(|| i.get("url"))))
        .or_else(|| b.get("frames").and_then(|f| f.get("input")))
        .and_then(Value::as_str);
    if let Some(name) = named {
        let hit = c.inputs.iter().rposition(|i| {
            i.seq >= session_start && (i.path == name || paths::same_tail(Path::new(&i.path), Path::new(name)))
        });
        if hit.is_some() {
            return hit;
        }
    }
    // A video view without a recipe: the input of an earlier output of this session made
    // from the same camera.
    if let Some(cam) = b.get("camera").filter(|v| v.is_object()) {
        let same =
            c.outputs.iter().rev().take_while(|o| o.seq >= session_start).find(|o| o.camera.as_ref() == Some(cam));
        if let Some(i) = same.and_then(|o| o.input) {
            return Some(i);
        }
    }
    c.inputs.iter().rposition(|i| i.seq >= session_start)
}

fn event_words(kind: Kind, b: &Value) -> String {
    let t = |k: &str| text(b.get(k));
    match kind {
        Kind::Error => format!("{} failed on {}: {}", t("command"), t("input"), t("error")),
        Kind::Recovery => format!(
            "the writer found an unclean end: {} bytes of a torn line cut, {} output(s) completed, {} output(s) lost{}",
            b.get("truncated_bytes").and_then(Value::as_u64).unwrap_or(0),
            b.get("completed_outputs").and_then(Value::as_array).map_or(0, Vec::len),
            b.get("lost_outputs").and_then(Value::as_array).map_or(0, Vec::len),
            list(b.get("lost_outputs"), ": lost "),
        ),
        Kind::Retired => format!(
            "{} output(s) deleted past retention ({}){}",
            b.get("paths").and_then(Value::as_array).map_or(0, Vec::len),
            t("reason"),
            list(b.get("paths"), ": "),
        ),
        Kind::Failed => format!("camera {}: {} could not be processed: {}", t("camera"), t("path"), t("reason")),
        Kind::Interrupted => match b.get("reason") {
            Some(_) => format!(
                "camera {}: {} was paused after {} frames: {}; it is tried again",
                t("camera"),
                t("path"),
                t("frames"),
                t("reason")
            ),
            None => format!("camera {}: {} was interrupted after {} frames", t("camera"), t("path"), t("frames")),
        },
        Kind::Duplicate => format!("camera {}: {} has the content of record {}", t("camera"), t("path"), t("same_as")),
        Kind::Superseded => format!(
            "camera {}: {} was replaced under its name (a recorder's overwrite or a file that grew): SHA-256 {} \
             before, {} now; the earlier version's records stand, its file is gone",
            t("camera"),
            t("path"),
            t("previous_sha256"),
            t("sha256")
        ),
        Kind::Connect => format!("camera {}: stream {} connected (session {})", t("camera"), t("url"), t("session")),
        Kind::Gap => format!(
            "camera {}: stream {} dropped after {} frames ({} dropped): {}; retry in {} s",
            t("camera"),
            t("url"),
            t("frames"),
            t("dropped"),
            t("reason"),
            t("retry_in_s")
        ),
        Kind::Disconnect => format!(
            "camera {}: stream {} ended after {} frames ({} dropped): {}",
            t("camera"),
            t("url"),
            t("frames"),
            t("dropped"),
            t("reason")
        ),
        Kind::Rotation => {
            format!("signing key changed from {} to {}", t("old_key_fingerprint"), t("new_key_fingerprint"))
        }
        Kind::Reload => format!("configuration reloaded: cameras {}", list(b.get("cameras"), "")),
        Kind::Summary => {
            let damage = b.get("damage").and_then(Value::as_array).map_or(0, Vec::len);
            format!(
                "{}: {} frames decoded, {} processed, {} outputs{}",
                t("input"),
                t("frames"),
                t("processed"),
                t("outputs"),
                if damage > 0 { format!("; damage reported at {damage} place(s)") } else { String::new() }
            )
        }
        _ => String::new(),
    }
}

fn list(v: Option<&Value>, prefix: &str) -> String {
    let items: Vec<String> = v.and_then(Value::as_array).into_iter().flatten().map(|x| text(Some(x))).collect();
    if items.is_empty() {
        return String::new();
    }
    let shown: Vec<&str> = items.iter().take(10).map(String::as_str).collect();
    let more = if items.len() > 10 { format!(" and {} more", items.len() - 10) } else { String::new() };
    format!("{prefix}{}{more}", shown.join(", "))
}

/// Attaches to each extraction the original and the views written after it in its session.
fn link_extractions(c: &mut Case) {
    for k in 0..c.extractions.len() {
        let seq = c.extractions.get(k).map_or(0, |e| e.seq);
        let end = c
            .extractions
            .get(k + 1)
            .map(|e| e.seq)
            .into_iter()
            .chain(c.sessions.iter().map(|s| s.seq).filter(|&s| s > seq))
            .min()
            .unwrap_or(u64::MAX);
        let frame = c.extractions.get(k).and_then(|e| e.frame);
        let mine: Vec<usize> = c
            .outputs
            .iter()
            .enumerate()
            .filter(|(_, o)| o.seq > seq && o.seq < end && o.frame == frame)
            .filter(|(_, o)| {
                o.recipe.as_ref().and_then(|r| r.get("op")).and_then(Value::as_str) == Some("extract-frame")
            })
            .map(|(i, _)| i)
            .collect();
        if let Some(e) = c.extractions.get_mut(k) {
            for i in mine {
                match c.outputs.get(i).map(|o| o.kind) {
                    Some(OutputKind::Original) => e.original = Some(i),
                    Some(OutputKind::View) => e.views.push(i),
                    _ => {}
                }
            }
        }
    }
}

/// From each input's frames sidecars (read only when they are what was recorded): the times
/// of the first and last frame, and the pixel hash and time of each frame an output shows.
fn frame_facts(c: &mut Case, evidence: &Evidence) {
    let mut of_input: HashMap<usize, Vec<usize>> = HashMap::new();
    for (k, o) in c.outputs.iter().enumerate() {
        if let (Some(i), true) = (o.input, o.frame_sha256.is_none()) {
            of_input.entry(i).or_default().push(k);
        }
    }
    for i in 0..c.inputs.len() {
        let mine = of_input.remove(&i).unwrap_or_default();
        let wanted: HashSet<u64> = mine.iter().filter_map(|&k| c.outputs.get(k)).filter_map(|o| o.frame).collect();
        let mut found: HashMap<u64, (String, Option<f64>)> = HashMap::new();
        let Some(inp) = c.inputs.get_mut(i) else { continue };
        for s in &mut inp.spans {
            let Some(tb) = time_base(&s.time_base) else { continue };
            let Ok(bytes) = evidence.read_recorded(Path::new(&s.sidecar), None, &s.sidecar_sha256) else { continue };
            let Ok(text) = std::str::from_utf8(&bytes) else { continue };
            let Ok(lines) = frames::parse_sidecar(text) else { continue };
            let at = |p: Option<i64>| p.map(|p| p as f64 * tb);
            s.first_time = lines.first().and_then(|l| at(l.1));
            s.last_time = lines.last().and_then(|l| at(l.1));
            for (index, pts, sha) in lines {
                if wanted.contains(&index) {
                    found.insert(index, (sha, at(pts)));
                }
            }
        }
        for &k in &mine {
            let Some(o) = c.outputs.get_mut(k) else { continue };
            if let Some((sha, t)) = o.frame.and_then(|f| found.get(&f)) {
                o.frame_sha256 = Some(sha.clone());
                o.frame_time = o.frame_time.or(*t);
            }
        }
    }
}

/// "num/den" as seconds per unit.
fn time_base(s: &str) -> Option<f64> {
    let (n, d) = s.split_once('/')?;
    let (n, d) = (n.parse::<f64>().ok()?, d.parse::<f64>().ok()?);
    (d != 0.0 && n.is_finite()).then_some(n / d)
}
