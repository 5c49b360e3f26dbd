//! The `output` body: what a written file is, how to make it again (`Recipe`), and the frames a
//! frames record commits.

use super::names::{lossless, RecordedPath, Sha256};
use super::Body;
use crate::provenance::paths::{redacted_url, Base};
use crate::provenance::record::Kind;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A recipe's input: a recording's or image's path (with its SHA-256 where recorded), or a
/// stream's URL that cannot be re-read.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RecipeInput {
    /// The file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<RecordedPath>,
    /// Its SHA-256.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sha256: Option<Sha256>,
    /// A stream's URL, without its password.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// False for a live stream: nothing but the outputs was kept.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reproducible: Option<bool>,
    /// Why it cannot be re-read.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl RecipeInput {
    /// A file, by the path the caller gave, with its SHA-256 when known.
    pub fn file(p: &Path, sha256: Option<Sha256>) -> RecipeInput {
        RecipeInput { path: Some(RecordedPath::given(p)), sha256, ..RecipeInput::default() }
    }

    /// A live stream: not reproducible.
    pub fn stream(url: &str) -> RecipeInput {
        RecipeInput {
            url: Some(redacted_url(url)),
            reproducible: Some(false),
            reason: Some("a live stream: nothing but the outputs was kept".into()),
            ..RecipeInput::default()
        }
    }

    fn localise(&mut self, base: &Base) {
        if let Some(p) = &mut self.path {
            p.localise(base);
        }
        if let Some(u) = &mut self.url {
            *u = redacted_url(u);
        }
    }
}

/// How to re-create a still `flatten` output.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StillRecipe {
    /// The image.
    pub input: RecipeInput,
    /// The camera as given (the configuration's schema, degrees).
    pub camera: Value,
    /// The view as given.
    pub view: Value,
    /// The output format's name.
    pub format: Value,
    /// The JPEG quality.
    pub quality: Value,
}

/// How to re-create an output of one video frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FrameRecipe {
    /// The recording.
    pub input: RecipeInput,
    /// The frame's index (absent from the shared part of a video view's records).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// The camera as given (the configuration's schema, degrees).
    pub camera: Value,
    /// The view as given; null for the untouched frame.
    pub view: Value,
    /// The output format's name (null for a video view).
    pub format: Value,
    /// The JPEG quality (null for a video view).
    pub quality: Value,
}

/// An output's `recipe`, dispatched on its `op`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op")]
pub enum Recipe {
    /// `flatten` of a still image.
    #[serde(rename = "flatten-still")]
    FlattenStill(StillRecipe),
    /// `extract`'s frame (untouched or flattened), and the workstation's exports.
    #[serde(rename = "extract-frame")]
    ExtractFrame(FrameRecipe),
    /// A still of a video view written by the daemon or `flatten VIDEO`.
    #[serde(rename = "flatten-video-frame")]
    FlattenVideoFrame(FrameRecipe),
}

impl Recipe {
    /// The recipe's `op`.
    pub fn op(&self) -> &'static str {
        match self {
            Recipe::FlattenStill(_) => "flatten-still",
            Recipe::ExtractFrame(_) => "extract-frame",
            Recipe::FlattenVideoFrame(_) => "flatten-video-frame",
        }
    }

    /// The input it re-reads.
    pub fn input(&self) -> &RecipeInput {
        match self {
            Recipe::FlattenStill(r) => &r.input,
            Recipe::ExtractFrame(r) | Recipe::FlattenVideoFrame(r) => &r.input,
        }
    }

    /// The camera as given.
    pub fn camera(&self) -> &Value {
        match self {
            Recipe::FlattenStill(r) => &r.camera,
            Recipe::ExtractFrame(r) | Recipe::FlattenVideoFrame(r) => &r.camera,
        }
    }

    /// The view as given (null for an untouched frame).
    pub fn view(&self) -> &Value {
        match self {
            Recipe::FlattenStill(r) => &r.view,
            Recipe::ExtractFrame(r) | Recipe::FlattenVideoFrame(r) => &r.view,
        }
    }

    /// False when the input cannot be re-read (a live stream's).
    pub fn is_reproducible(&self) -> bool {
        self.input().reproducible != Some(false)
    }

    fn localise(&mut self, base: &Base) {
        match self {
            Recipe::FlattenStill(r) => r.input.localise(base),
            Recipe::ExtractFrame(r) | Recipe::FlattenVideoFrame(r) => r.input.localise(base),
        }
    }
}

/// A frames record's `frames` object: the recording, the frames committed and their root.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Frames {
    /// The recording (its path, or a stream's URL).
    pub input: RecordedPath,
    /// The recording's SHA-256, as its input record has it (absent for a stream, and in
    /// ledgers written before format 1.1): what binds the frames to the file's content.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_sha256: Option<Sha256>,
    /// The first frame's index.
    pub first: u64,
    /// The last frame's index.
    pub last: u64,
    /// How many frames.
    pub count: u64,
    /// The RFC 9162 root over their leaves.
    pub merkle_root: String,
    /// `rfc6962-sha256`.
    pub tree: String,
    /// What a leaf is.
    pub leaf: String,
    /// Frames decoded and hashed by their pixels (when some were committed by their packet).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decoded: Option<u64>,
    /// Frames committed by their packet.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_decoded: Option<u64>,
    /// The decoded frames' width.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width: Option<u64>,
    /// Their height.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<u64>,
    /// Their pixel format.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixel_format: Option<String>,
    /// Their time base.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_base: Option<String>,
}

/// `output`: a file written. The caller gives what the file is; the ledger adds the file's own
/// members (`path`, `tmp`, `size`, `sha256`, `same_as`) when it publishes it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Output {
    /// The view's name (`original`, `frame hashes`, `measurement annotation`, …).
    pub view: String,
    /// The frame an image shows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// The untouched frame's pixels' SHA-256.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_sha256: Option<Sha256>,
    /// The input's SHA-256.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_sha256: Option<Sha256>,
    /// The remap table's SHA-256 (null when none was kept).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lut_sha256: Option<Option<String>>,
    /// A video view's chroma table's SHA-256.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chroma_lut_sha256: Option<Option<String>>,
    /// The table's size per output pixel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lut_bytes_per_pixel: Option<f64>,
    /// The input camera resolved (radians).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<Value>,
    /// The view resolved (radians).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan: Option<Value>,
    /// How to re-create it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recipe: Option<Recipe>,
    /// A frames record's frames.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames: Option<Frames>,
    /// The rotation the container asks players to show the picture with (degrees).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub display_rotation: Option<f64>,
    /// The file as recorded (written by the ledger; see [`Output::file_path`]).
    #[serde(skip_serializing)]
    pub path: Option<String>,
    /// `path`'s bytes, hex, when not UTF-8 (written by the ledger).
    #[serde(skip_serializing)]
    pub path_bytes: Option<String>,
    /// The absolute name for a relative `path` (written by the ledger).
    #[serde(skip_serializing)]
    pub abs_path: Option<String>,
    /// The temporary name it was written under (written by the ledger).
    #[serde(skip_serializing)]
    pub tmp: Option<String>,
    /// `tmp`'s bytes, hex, when it is not UTF-8 (written by the ledger).
    #[serde(skip_serializing)]
    pub tmp_bytes: Option<String>,
    /// Its size (written by the ledger).
    #[serde(skip_serializing)]
    pub size: Option<u64>,
    /// Its SHA-256 (written by the ledger).
    #[serde(skip_serializing)]
    pub sha256: Option<Sha256>,
    /// The earlier record of the same path and bytes (written by the ledger).
    #[serde(skip_serializing)]
    pub same_as: Option<u64>,
}

impl Output {
    /// An output of the view `view` with nothing else said yet.
    pub fn of_view(view: impl Into<String>) -> Output {
        Output { view: view.into(), ..Output::default() }
    }

    /// The file's path as recorded (its bytes when not UTF-8).
    pub fn file_path(&self) -> Option<PathBuf> {
        lossless(self.path.as_deref(), self.path_bytes.as_deref())
    }

    /// The temporary name, as recorded (its bytes when not UTF-8).
    pub fn tmp_path(&self) -> Option<PathBuf> {
        lossless(self.tmp.as_deref(), self.tmp_bytes.as_deref())
    }
}

impl Body for Output {
    const KIND: Kind = Kind::Output;
    fn localise(&mut self, base: &Base) {
        if let Some(r) = &mut self.recipe {
            r.localise(base);
        }
        if let Some(f) = &mut self.frames {
            f.input.localise(base);
        }
    }
}
