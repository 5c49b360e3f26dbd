//! The bodies the commands and the ledger itself write: sessions, inputs, frames, extractions,
//! measurements, errors, recoveries, retirements, rotations, checkpoints.

use super::names::{FileName, RecordedPath, Sha256};
use super::Body;
use crate::provenance::paths::{redacted_url, Base};
use crate::provenance::record::Kind;
use serde::{Deserialize, Serialize};
use serde_json::Value;

// The kinds

/// The program's identity, in every `start` record.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Program {
    /// The crate's name.
    pub name: String,
    /// Its version.
    pub version: String,
    /// The git commit (`-modified` if the tree was) and profile it was built from.
    pub build: String,
    /// The CPU architecture.
    pub target: String,
    /// The operating system.
    pub os: String,
}

impl Program {
    /// This program.
    pub fn this() -> Program {
        Program {
            name: env!("CARGO_PKG_NAME").into(),
            version: env!("CARGO_PKG_VERSION").into(),
            build: env!("FLAT360_BUILD").into(),
            target: std::env::consts::ARCH.into(),
            os: std::env::consts::OS.into(),
        }
    }
}

/// `start`: a writer opened the ledger.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Start {
    /// The program.
    pub program: Program,
    /// The signing key's fingerprint (null when not signing).
    pub key_fingerprint: Option<String>,
    /// The signing key's public half, hex (null when not signing).
    pub public_key: Option<String>,
    /// The writer's process id.
    pub pid: u32,
}

impl Body for Start {
    const KIND: Kind = Kind::Start;
}

/// `input`: a file's path, size and SHA-256 (or a stream's URL), and the command that read it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Input {
    /// The file (empty for a stream).
    #[serde(flatten, skip_serializing_if = "FileName::is_empty")]
    pub file: FileName,
    /// Its size in bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub size: Option<u64>,
    /// The SHA-256 of its bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sha256: Option<Sha256>,
    /// A stream's URL, without its password.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// `flatten`, `extract`, `measure`, `run`, `serve export`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// The daemon's camera.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<String>,
}

impl Body for Input {
    const KIND: Kind = Kind::Input;
    fn localise(&mut self, base: &Base) {
        self.file.localise(base);
        if let Some(u) = &mut self.url {
            *u = redacted_url(u);
        }
    }
}

/// `frame`: a decoded still's (or an extracted video frame's) pixels' SHA-256.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Frame {
    /// The frame's index, from 0.
    pub index: u64,
    /// Its width in pixels.
    pub width: u64,
    /// Its height in pixels.
    pub height: u64,
    /// `rgb24`, `yuv420p`, `yuvj420p`.
    pub pixel_format: String,
    /// The SHA-256 of its packed pixels.
    pub sha256: Sha256,
    /// A video frame's timestamp in `time_base` units (null when the stream gives none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pts: Option<Option<i64>>,
    /// A video frame's time base, "num/den" seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_base: Option<String>,
    /// A video frame's time in seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<f64>,
}

impl Body for Frame {
    const KIND: Kind = Kind::Frame;
}

/// `extract`: which frame of which recording was asked for.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Extract {
    /// The request as given (`{"Index":13}`, `{"Time":0.45}`, …).
    pub at: Value,
    /// The index it resolved to.
    pub frame: u64,
    /// The camera's name.
    pub camera: Option<String>,
    /// The configuration's path.
    pub config: String,
    /// `serve` for the workstation's exports.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// The examiner's note of a workstation export (null when none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<Option<String>>,
}

impl Body for Extract {
    const KIND: Kind = Kind::Extract;
}

/// `measure`: a height measurement with its clicks, reference and result.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Measure {
    /// The clicked image.
    pub image: String,
    /// The camera resolved (radians).
    pub camera: Value,
    /// The feet click.
    pub feet: Value,
    /// The head click.
    pub head: Value,
    /// Vertical segments for levelling.
    pub verticals: Value,
    /// The reference.
    pub reference: Value,
    /// The clicks' sigma, pixels.
    pub click_sigma: f64,
    /// The camera as given with its sigmas (null on a flattened view).
    pub camera_model: Option<Value>,
    /// `--config`'s path.
    pub config: Option<String>,
    /// `--camera`.
    pub config_camera: Option<String>,
    /// The workstation's view, when the clicks were on one (null otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub view: Option<Value>,
    /// The result.
    pub result: Value,
}

impl Body for Measure {
    const KIND: Kind = Kind::Measure;
}

/// `error`: a command that failed on an input.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ErrorRecord {
    /// The command.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// The input it failed on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    /// The error, one line.
    pub error: String,
}

impl Body for ErrorRecord {
    const KIND: Kind = Kind::Error;
}

/// `recovery`: what a writer found and did after an unclean end.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Recovery {
    /// The torn last line's bytes cut off.
    pub truncated_bytes: u64,
    /// True when the previous writer did not stop cleanly.
    pub unclean_shutdown: bool,
    /// Renames it finished.
    pub completed_outputs: Vec<String>,
    /// Recorded outputs found nowhere.
    pub lost_outputs: Vec<String>,
}

impl Body for Recovery {
    const KIND: Kind = Kind::Recovery;
}

/// `retired`: outputs deleted past their retention.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Retired {
    /// The outputs.
    pub paths: Vec<RecordedPath>,
    /// Why.
    pub reason: String,
}

impl Body for Retired {
    const KIND: Kind = Kind::Retired;
    fn localise(&mut self, base: &Base) {
        for p in &mut self.paths {
            p.localise(base);
        }
    }
}

/// `rotation`: a new signing key endorsed by the previous one (exactly these five members).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Rotation {
    /// The new key's fingerprint.
    pub new_key_fingerprint: String,
    /// The new key, hex.
    pub new_public_key: String,
    /// The old key's fingerprint.
    pub old_key_fingerprint: String,
    /// The old key, hex.
    pub old_public_key: String,
    /// The old key's signature of the rotation statement.
    pub signature: String,
}

impl Body for Rotation {
    const KIND: Kind = Kind::Rotation;
}

/// `checkpoint`: a Merkle tree head over every record before it (exactly these three members).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Records before it (= its `seq`).
    pub tree_size: u64,
    /// The tree head, hex.
    pub root: String,
    /// The signing key's fingerprint (null when unsigned).
    pub key_fingerprint: Option<String>,
}

impl Body for Checkpoint {
    const KIND: Kind = Kind::Checkpoint;
}

/// `stop`: the writer closed cleanly.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Stop {}

impl Body for Stop {
    const KIND: Kind = Kind::Stop;
}
