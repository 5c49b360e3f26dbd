//! The daemon's bodies: watched files (duplicate, processed, failed, interrupted, superseded),
//! stream sessions, reloads, its configuration and a video run's totals.

use super::names::{FileName, Sha256};
use super::Body;
use crate::provenance::paths::{redacted_url, Base};
use crate::provenance::record::Kind;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What the daemon's bookkeeping records (`duplicate`, `processed`, `failed`, `interrupted`,
/// `superseded`) say of a watched file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Watched {
    /// The camera.
    pub camera: String,
    /// The file (as the daemon saw it; a `superseded` one in recorded form).
    #[serde(flatten)]
    pub file: FileName,
    /// Its content's SHA-256.
    pub sha256: Sha256,
}

impl Watched {
    /// `camera`'s file `path` with content `sha256`.
    pub fn new(camera: &str, path: &Path, sha256: &str) -> Watched {
        Watched { camera: camera.into(), file: FileName::given(path), sha256: sha256.into() }
    }
}

/// `duplicate`: a watched file whose content was processed before under another name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Duplicate {
    /// The file.
    #[serde(flatten)]
    pub of: Watched,
    /// The name it was processed under.
    pub same_as: String,
}

impl Body for Duplicate {
    const KIND: Kind = Kind::Duplicate;
}

/// `processed`: a watched file processed completely.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Processed {
    /// The file.
    #[serde(flatten)]
    pub of: Watched,
    /// Frames decoded.
    pub frames: u64,
    /// Outputs written.
    pub outputs: u64,
}

impl Body for Processed {
    const KIND: Kind = Kind::Processed;
}

/// `failed`: a watched file that could not be processed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Failed {
    /// The file.
    #[serde(flatten)]
    pub of: Watched,
    /// Why.
    pub reason: String,
}

impl Body for Failed {
    const KIND: Kind = Kind::Failed;
}

/// `interrupted`: a watched file cut short (shutdown, reload, a full disk, a lost claim).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Interrupted {
    /// The file.
    #[serde(flatten)]
    pub of: Watched,
    /// Frames decoded before.
    pub frames: u64,
    /// Why, when it is not a shutdown or reload.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl Body for Interrupted {
    const KIND: Kind = Kind::Interrupted;
}

/// `superseded`: a watched file found with other content than it was last recorded with.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Superseded {
    /// The file, with its new content.
    #[serde(flatten)]
    pub of: Watched,
    /// The version the earlier records name.
    pub previous_sha256: Sha256,
}

impl Body for Superseded {
    const KIND: Kind = Kind::Superseded;
    fn localise(&mut self, base: &Base) {
        self.of.file.localise(base);
    }
}

/// `connect`, `gap`, `disconnect`: a stream session's events.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Session {
    /// The camera.
    pub camera: String,
    /// The URL without its password (not in `disconnect` records).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// The session's number.
    pub session: u64,
    /// Frames of the session (gap, disconnect).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames: Option<u64>,
    /// Frames dropped (gap, disconnect).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dropped: Option<u64>,
    /// Why it ended (gap, disconnect).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Seconds until the next attempt (gap).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retry_in_s: Option<f64>,
}

/// `connect`: a stream session began.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Connect(pub Session);

/// `gap`: a stream dropped; reconnecting.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Gap(pub Session);

/// `disconnect`: a stream session ended.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Disconnect(pub Session);

impl Body for Connect {
    const KIND: Kind = Kind::Connect;
    fn localise(&mut self, _base: &Base) {
        self.0.url = self.0.url.as_deref().map(redacted_url);
    }
}

impl Body for Gap {
    const KIND: Kind = Kind::Gap;
    fn localise(&mut self, _base: &Base) {
        self.0.url = self.0.url.as_deref().map(redacted_url);
    }
}

impl Body for Disconnect {
    const KIND: Kind = Kind::Disconnect;
}

/// `reload`: the daemon reloaded its configuration, or refused to.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Reload {
    /// The cameras running after it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cameras: Option<Vec<String>>,
    /// The fields that changed but take effect only on a restart.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refused: Option<Vec<String>>,
    /// Why it was refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl Body for Reload {
    const KIND: Kind = Kind::Reload;
}

/// Who a ledger's writer is in a cluster (`config.cluster`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClusterIdentity {
    /// The cluster's name.
    pub name: String,
    /// This instance's name.
    pub instance: String,
    /// The NATS servers, without credentials, separated by commas.
    pub nats: String,
}

/// `config`: the daemon's configuration file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Config {
    /// The file.
    pub path: String,
    /// Its SHA-256.
    pub sha256: String,
    /// With `[cluster]`: who this writer is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cluster: Option<ClusterIdentity>,
}

impl Body for Config {
    const KIND: Kind = Kind::Config;
}

/// A frame a video run could not decode cleanly.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Damage {
    /// The frame's index.
    pub frame: u64,
    /// What the decoder said.
    pub reason: String,
}

/// `summary`: a video run's totals.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Summary {
    /// The recording or stream.
    pub input: String,
    /// Frames decoded.
    pub frames: u64,
    /// Frames flattened.
    pub processed: u64,
    /// Outputs written.
    pub outputs: u64,
    /// Damage found.
    pub damage: Vec<Damage>,
}

impl Body for Summary {
    const KIND: Kind = Kind::Summary;
}
