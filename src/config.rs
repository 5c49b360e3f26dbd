//! The configuration schema (SPEC §3) and its validation: cameras, their lenses and views, and
//! the daemon's paths. The command line's camera and view options fill the same structures,
//! so a parameter means the same thing wherever it is given and is checked in one place.
//!
//! Validation names the field and the value at fault; nothing here panics on user input.

use crate::error::{Error, Result};
use crate::geometry::{rad, Camera, DualLens, FisheyeLens, LensModel, Orientation, Projection};
use crate::remap::{Antialias, Interp, MAX_SOURCE_SIDE};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Largest output side a view may ask for.
pub const MAX_VIEW_SIDE: u32 = 16_384;
/// Largest output a view may ask for, in pixels.
pub const MAX_VIEW_PIXELS: u64 = 1 << 27;
/// Most worker threads that may be asked for.
pub const MAX_THREADS: usize = 1024;

/// A closed set of names, as the configuration and the command line spell them: a serde enum
/// (an unknown name is a parse error naming the line and the names expected), `FromStr` for
/// the command line, `Display` giving the name back.
macro_rules! names {
    ($(#[$m:meta])* $ty:ident { $($(#[$vm:meta])* $variant:ident = $text:literal $(| $alias:literal)*),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        pub enum $ty {
            $($(#[$vm])* #[serde(rename = $text $(, alias = $alias)*)] $variant),+
        }

        impl $ty {
            /// Every value, in the order of [`Self::NAMES`].
            pub const ALL: &'static [$ty] = &[$($ty::$variant),+];
            /// The names, for messages.
            pub const NAMES: &'static str = names!(@list $($text),+);

            /// The name as written in the configuration.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $text),+
                }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> std::result::Result<Self, String> {
                match s {
                    $($text $(| $alias)* => Ok($ty::$variant),)+
                    _ => Err(format!("expected {}", Self::NAMES)),
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
    (@list $first:literal $(, $rest:literal)*) => { concat!($first $(, ", ", $rest)*) };
}

names! {
    /// The projection of an input camera.
    ProjectionKind {
        /// Equirectangular panorama.
        Equirect = "equirect",
        /// One fisheye lens.
        Fisheye = "fisheye",
        /// Two fisheye lenses in one frame (Theta-style).
        DualFisheye = "dual-fisheye",
        /// Rectilinear (a flattened view used as an input).
        Flat = "flat",
        /// Cylindrical panorama.
        Cylindrical = "cylindrical",
    }
}

names! {
    /// A fisheye lens model r(θ) (SPEC §2).
    LensKind {
        /// r = f θ.
        Equidistant = "equidistant",
        /// r = 2 f sin(θ/2).
        Equisolid = "equisolid",
        /// r = 2 f tan(θ/2).
        Stereographic = "stereographic",
        /// r = f sin θ.
        Orthographic = "orthographic",
        /// OpenCV's fisheye model with k1..k4.
        KannalaBrandt = "kannala-brandt",
    }
}

names! {
    /// How a camera is installed: an orientation preset.
    Mount {
        /// Optical axis straight down.
        Ceiling = "ceiling",
        /// Optical axis straight up.
        Floor = "floor",
        /// Optical axis horizontal.
        Wall = "wall",
    }
}

names! {
    /// The kinds of output view.
    ViewKind {
        /// Rectilinear.
        Flat = "flat",
        /// Cylindrical panorama.
        Cylindrical = "cylindrical",
        /// The thesis's cylinder-to-flat view.
        CylinderFlat = "cylinder-flat",
        /// Equirectangular panorama (full or partial).
        Equirect = "equirect",
        /// Equidistant fisheye.
        Fisheye = "fisheye",
    }
}

names! {
    /// Still-image and video output formats of a view.
    OutputFormat {
        /// Lossless PNG.
        Png = "png",
        /// JPEG.
        Jpeg = "jpeg" | "jpg",
        /// TIFF.
        Tiff = "tiff" | "tif",
        /// H.264 in MP4.
        Mp4 = "mp4",
        /// FFV1 in Matroska.
        Mkv = "mkv",
    }
}

/// Serde for an optional value written by its name (`FromStr` and `Display`), for the
/// closed sets that the remapper defines (kernels, antialiasing).
mod by_name {
    use serde::{de::Error as _, Deserialize, Deserializer, Serializer};
    use std::fmt::Display;
    use std::str::FromStr;

    pub(super) fn serialize<S: Serializer, T: Display>(v: &Option<T>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(v) => s.serialize_str(&v.to_string()),
            None => s.serialize_none(),
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>, T: FromStr<Err = String>>(
        d: D,
    ) -> Result<Option<T>, D::Error> {
        let text: Option<String> = Option::deserialize(d)?;
        text.map(|t| t.parse().map_err(|e: String| D::Error::custom(format!("\"{t}\": {e}")))).transpose()
    }
}

/// A whole configuration file.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Paths and settings of the daemon.
    #[serde(default)]
    pub daemon: DaemonSpec,
    /// The cameras, each with its views.
    #[serde(default)]
    pub camera: Vec<CameraSpec>,
    /// Several instances sharing the work through NATS JetStream; one process when absent.
    #[serde(default)]
    pub cluster: Option<ClusterSpec>,
}

/// The `[cluster]` table: the NATS JetStream server(s) the instances share, and who this
/// instance is. Credentials are kept out of logs and the ledger.
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ClusterSpec {
    /// Server URL(s), e.g. "nats://10.0.0.5:4222" or a list of them.
    pub nats: Option<NatsUrls>,
    /// Prefix of the streams and buckets (default "flat360"): clusters that share a server
    /// keep apart by it.
    pub name: Option<String>,
    /// This instance's name (default: the host name); names its ledger `ledger_dir/<instance>.jsonl`.
    pub instance: Option<String>,
    /// The shared folder of the instances' ledgers.
    pub ledger_dir: Option<PathBuf>,
    /// NATS user name (kept out of logs and the ledger).
    pub username: Option<String>,
    /// NATS password (kept out of logs and the ledger).
    pub password: Option<String>,
    /// NATS token (kept out of logs and the ledger).
    pub token: Option<String>,
    /// A NATS credentials file (JWT and NKey seed).
    pub credentials: Option<PathBuf>,
    /// A job not acknowledged (nor its progress) for this long goes to another instance (s, default 30).
    pub ack_wait_seconds: Option<f64>,
    /// Attempts at a recording before it is recorded as failed (default 3).
    pub max_deliver: Option<u32>,
    /// A stream camera's lease lasts this long unless renewed (s, default 6).
    pub lease_seconds: Option<f64>,
}

/// One server URL or several.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(untagged)]
pub enum NatsUrls {
    /// One URL.
    One(String),
    /// Several (a NATS cluster).
    Many(Vec<String>),
}

impl NatsUrls {
    /// The URLs as a list.
    pub fn list(&self) -> Vec<String> {
        match self {
            NatsUrls::One(u) => vec![u.clone()],
            NatsUrls::Many(v) => v.clone(),
        }
    }
}

impl ClusterSpec {
    fn check(&self) -> Result<()> {
        let urls = self.nats.as_ref().map(NatsUrls::list).unwrap_or_default();
        if urls.is_empty() {
            return Err(Error::param(
                "cluster.nats",
                "missing",
                "name the NATS server, e.g. \"nats://127.0.0.1:4222\"",
            ));
        }
        for u in &urls {
            let scheme = u.split_once("://").map(|(s, _)| s.to_ascii_lowercase());
            if !matches!(scheme.as_deref(), Some("nats") | Some("tls")) {
                return Err(Error::param(
                    "cluster.nats",
                    format!("\"{}\"", redact_userinfo(u)),
                    "expected nats://HOST:PORT or tls://HOST:PORT",
                ));
            }
        }
        for (field, v) in [("cluster.name", &self.name), ("cluster.instance", &self.instance)] {
            if let Some(n) = v {
                if n.is_empty()
                    || n.len() > 64
                    || !n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
                {
                    return Err(Error::param(field, format!("\"{n}\""), "1 to 64 letters, digits, '-' or '_'"));
                }
            }
        }
        if self.ledger_dir.is_none() {
            return Err(Error::param("cluster.ledger_dir", "missing", "the instances' ledgers go to a shared folder"));
        }
        for (field, v) in
            [("cluster.ack_wait_seconds", self.ack_wait_seconds), ("cluster.lease_seconds", self.lease_seconds)]
        {
            if let Some(x) = v {
                if !(x.is_finite() && (0.5..=3600.0).contains(&x)) {
                    return Err(Error::param(field, x, "must be 0.5 to 3600 seconds"));
                }
            }
        }
        if self.max_deliver == Some(0) {
            return Err(Error::param("cluster.max_deliver", 0, "must be at least 1 attempt"));
        }
        Ok(())
    }
}

/// A URL with its user name and password replaced by `***` (for logs and errors).
pub fn redact_userinfo(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else { return url.to_string() };
    let authority = &rest[..rest.find('/').unwrap_or(rest.len())];
    match authority.rfind('@') {
        Some(at) => format!("{scheme}://***@{}", &rest[at + 1..]),
        None => url.to_string(),
    }
}

/// The `[daemon]` table.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonSpec {
    /// The provenance ledger (JSON Lines).
    pub ledger: Option<PathBuf>,
    /// Views land in `output_dir/<camera>/<view>/`.
    pub output_dir: Option<PathBuf>,
    /// Where remap tables are cached.
    pub cache_dir: Option<PathBuf>,
    /// Optional Ed25519 signing key for the ledger.
    pub signing_key: Option<PathBuf>,
    /// Worker threads; 0 = all cores.
    pub threads: Option<usize>,
    /// A watched file is taken once its size and time have not changed for this long (s).
    pub settle_seconds: Option<f64>,
    /// How often watched folders are scanned besides file-system events (s).
    pub poll_seconds: Option<f64>,
    /// Prometheus metrics on this loopback address (for example "127.0.0.1:9360"); off when absent.
    pub metrics: Option<String>,
    /// First and longest wait before reconnecting a dropped stream (s).
    pub reconnect_min_seconds: Option<f64>,
    /// Longest wait before reconnecting a dropped stream (s).
    pub reconnect_max_seconds: Option<f64>,
    /// Length of each video segment written from a live stream (s).
    pub segment_seconds: Option<f64>,
    /// Records between signed checkpoints.
    pub checkpoint_every: Option<u64>,
    /// Outputs older than this many days are deleted (and the deletion recorded); kept forever
    /// when absent.
    pub retention_days: Option<f64>,
}

/// Where a camera's footage comes from.
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SourceSpec {
    /// A recorder's export folder to watch.
    pub watch: Option<PathBuf>,
    /// File-name pattern within the watched folder (default `*`).
    pub pattern: Option<String>,
    /// A stream URL (rtsp://, http://, https://).
    pub url: Option<String>,
    /// Stream user name (kept out of logs and the ledger).
    pub username: Option<String>,
    /// Stream password (kept out of logs and the ledger).
    pub password: Option<String>,
    /// No data for this long ends a connection (s, default 10).
    pub timeout_seconds: Option<u32>,
}

impl SourceSpec {
    fn check(&self, ctx: &str) -> Result<()> {
        if self.watch.is_some() == self.url.is_some() {
            return Err(Error::param(
                format!("{ctx}source"),
                "{ … }",
                "give exactly one of watch = \"DIR\" or url = \"…\"",
            ));
        }
        if let Some(url) = &self.url {
            let scheme = url.split_once("://").map(|(s, _)| s.to_ascii_lowercase()).unwrap_or_default();
            if !["rtsp", "rtsps", "http", "https"].contains(&scheme.as_str()) {
                return Err(Error::param(
                    format!("{ctx}source.url"),
                    format!("\"{}\"", redacted_url(url)),
                    "expected an rtsp://, rtsps://, http:// or https:// stream (a recorded file goes in a watch folder)",
                ));
            }
        }
        if let Some(p) = &self.pattern {
            globset::Glob::new(p)
                .map_err(|e| Error::param(format!("{ctx}source.pattern"), format!("\"{p}\""), e.kind().to_string()))?;
        }
        Ok(())
    }
}

/// A source as it may be shown (logs, errors, the ledger): the ledger's own redaction.
pub use crate::provenance::paths::redacted_url;

#[cfg(test)]
mod redaction_tests {
    use super::redacted_url as redacted;

    #[test]
    fn passwords_in_urls_are_redacted() {
        assert_eq!(redacted("rtsp://admin:s3cr%40t@10.0.0.5:554/live?x=1"), "rtsp://admin:***@10.0.0.5:554/live?x=1");
        assert_eq!(redacted("http://user@cam/x.ts"), "http://user:***@cam/x.ts");
        assert_eq!(redacted("rtsp://cam/a@b"), "rtsp://cam/a@b");
        assert_eq!(redacted("/srv/rec/cam 50%.mp4"), "/srv/rec/cam 50%.mp4");
    }
}

/// `path` made absolute and, as far as it exists, with symbolic links resolved: two names of
/// one folder compare equal.
pub fn resolved(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_path_buf())
    };
    let mut existing = abs.as_path();
    let mut tail = Vec::new();
    loop {
        if let Ok(c) = existing.canonicalize() {
            return tail.iter().rev().fold(c, |acc: PathBuf, t| acc.join(t));
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_os_string());
                existing = parent;
            }
            _ => return abs,
        }
    }
}

impl DaemonSpec {
    /// A watch folder must not hold what the daemon writes (outputs, the ledger, the cache)
    /// nor lie inside the output folder: the daemon would ingest its own outputs, and
    /// retention would delete recordings.
    fn check_watch(&self, ctx: &str, watch: &Path) -> Result<()> {
        let w = resolved(watch);
        let field = format!("{ctx}source.watch");
        let value = format!("\"{}\"", watch.display());
        let inside = |p: &Path| resolved(p).starts_with(&w);
        if let Some(out) = &self.output_dir {
            let o = resolved(out);
            if w.starts_with(&o) {
                return Err(Error::param(field, value, format!("lies inside daemon.output_dir = \"{}\": retention would delete recordings and outputs would be taken for new recordings", out.display())));
            }
            if o.starts_with(&w) {
                return Err(Error::param(
                    field,
                    value,
                    format!("holds daemon.output_dir = \"{}\": the daemon would ingest its own outputs", out.display()),
                ));
            }
        }
        for (name, p) in [("daemon.ledger", &self.ledger), ("daemon.cache_dir", &self.cache_dir)] {
            if let Some(p) = p.as_deref().filter(|p| inside(p)) {
                return Err(Error::param(
                    field,
                    value,
                    format!("holds {name} = \"{}\": the daemon would ingest what it writes", p.display()),
                ));
            }
        }
        Ok(())
    }
}

/// `lens` is a model name for a single fisheye and a list of lenses for a dual fisheye.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(untagged)]
pub enum LensField {
    /// `lens = "equidistant"`.
    Model(LensKind),
    /// `[[camera.lens]]` tables.
    Lenses(Vec<LensSpec>),
}

/// One lens of a dual-fisheye camera (`[[camera.lens]]`).
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LensSpec {
    /// Image-circle centre in pixels.
    pub center: Option<[f64; 2]>,
    /// Image-circle radius in pixels at θ = fov/2.
    pub radius: Option<f64>,
    /// Field of view in degrees (default 190).
    pub fov: Option<f64>,
    /// Lens model (default equidistant).
    pub lens: Option<LensKind>,
    /// Focal scale in pixels (instead of deriving it from radius and fov).
    pub focal: Option<f64>,
    /// Vertical focal scale for an anamorphic Kannala–Brandt calibration.
    pub focal_y: Option<f64>,
    /// Kannala–Brandt k1..k4.
    pub k: Option<[f64; 4]>,
    /// Direction the lens faces, degrees (the second lens of a Theta faces 180).
    pub yaw: Option<f64>,
    /// Lens pitch, degrees.
    pub pitch: Option<f64>,
    /// Rotation of the circle in the frame, degrees.
    pub roll: Option<f64>,
    /// One-sigma uncertainty of `center`, pixels (as `calibrate` writes it; `measure`
    /// propagates it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_sigma: Option<[f64; 2]>,
    /// One-sigma uncertainty of `radius`, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_sigma: Option<f64>,
    /// One-sigma uncertainty of `fov`, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_sigma: Option<f64>,
    /// One-sigma uncertainties of the Kannala–Brandt `k`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_sigma: Option<[f64; 4]>,
    /// Correlation matrix of `fov`, k1..kn (n = 1..4, as `calibrate` fits them): `measure`
    /// propagates the lens's share with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_correlation: Option<Vec<Vec<f64>>>,
}

/// A camera (input): projection, lens, mount and orientation; in a configuration also its
/// name, source and views.
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Name (configuration only).
    pub name: Option<String>,
    /// Where the footage comes from (configuration only).
    pub source: Option<SourceSpec>,
    /// equirect | fisheye | dual-fisheye | flat | cylindrical.
    pub projection: Option<ProjectionKind>,
    /// Lens model (single fisheye) or lens list (dual fisheye).
    pub lens: Option<LensField>,
    /// Field of view in degrees.
    pub fov: Option<f64>,
    /// Image-circle centre in pixels.
    pub center: Option<[f64; 2]>,
    /// Image-circle radius in pixels.
    pub radius: Option<f64>,
    /// Focal scale in pixels (instead of deriving it from radius and fov).
    pub focal: Option<f64>,
    /// Vertical focal scale for an anamorphic Kannala–Brandt calibration.
    pub focal_y: Option<f64>,
    /// Kannala–Brandt k1..k4.
    pub k: Option<[f64; 4]>,
    /// ceiling | floor | wall.
    pub mount: Option<Mount>,
    /// Extra yaw of the installation, degrees.
    #[serde(alias = "yaw")]
    pub camera_yaw: Option<f64>,
    /// Extra pitch of the installation, degrees.
    #[serde(alias = "pitch")]
    pub camera_pitch: Option<f64>,
    /// Extra roll of the installation, degrees.
    #[serde(alias = "roll")]
    pub camera_roll: Option<f64>,
    /// One-sigma uncertainty of `center`, pixels (as `calibrate` writes it; `measure`
    /// propagates it; for a dual-fisheye camera it applies to each lens without its own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_sigma: Option<[f64; 2]>,
    /// One-sigma uncertainty of `radius`, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_sigma: Option<f64>,
    /// One-sigma uncertainty of `fov`, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov_sigma: Option<f64>,
    /// One-sigma uncertainties of the Kannala–Brandt `k`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_sigma: Option<[f64; 4]>,
    /// Correlation matrix of `fov`, k1..kn (n = 1..4, as `calibrate` fits them; for a
    /// dual-fisheye camera it applies to each lens without its own): `measure` propagates the
    /// lens's share with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_correlation: Option<Vec<Vec<f64>>>,
    /// One-sigma uncertainty of `camera_yaw`, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_yaw_sigma: Option<f64>,
    /// One-sigma uncertainty of `camera_pitch`, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_pitch_sigma: Option<f64>,
    /// One-sigma uncertainty of `camera_roll`, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_roll_sigma: Option<f64>,
    /// The views to flatten (configuration only).
    #[serde(default)]
    pub view: Vec<ViewSpec>,
}

/// An output view.
#[derive(Debug, Clone, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    /// Name (configuration only; names the output folder).
    pub name: Option<String>,
    /// flat | cylindrical | cylinder-flat | equirect | fisheye.
    #[serde(rename = "type")]
    pub kind: Option<ViewKind>,
    /// Centre azimuth, degrees.
    pub azimuth: Option<f64>,
    /// Centre elevation, degrees.
    pub elevation: Option<f64>,
    /// Roll, degrees.
    pub roll: Option<f64>,
    /// Horizontal field of view, degrees.
    pub hfov: Option<f64>,
    /// Width and height in pixels.
    pub size: Option<[u32; 2]>,
    /// nearest | bilinear | bicubic | lanczos3.
    #[serde(default, with = "by_name")]
    pub interp: Option<Interp>,
    /// auto | off.
    #[serde(default, with = "by_name")]
    pub antialias: Option<Antialias>,
    /// png | jpeg | tiff (stills); mp4 | mkv (video).
    pub output: Option<OutputFormat>,
    /// JPEG quality 1–100.
    pub quality: Option<u8>,
    /// Every Nth frame, or `"keyframes"` (only the frames the container marks as keyframes:
    /// a storyboard, decoded without the frames between them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every: Option<EverySpec>,
    /// One frame every this many seconds of the recording's time (the first frame at or after
    /// each multiple); not with `every`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every_seconds: Option<f64>,
    /// Colour outside the lens, RGB.
    pub background: Option<[u8; 3]>,
}

impl OutputFormat {
    /// Parses a format name or file extension, in any case.
    pub fn parse(s: &str) -> Option<OutputFormat> {
        s.to_ascii_lowercase().parse().ok()
    }

    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            OutputFormat::Png => "png",
            OutputFormat::Jpeg => "jpg",
            OutputFormat::Tiff => "tif",
            OutputFormat::Mp4 => "mp4",
            OutputFormat::Mkv => "mkv",
        }
    }

    /// True for still-image formats.
    pub fn is_still(self) -> bool {
        matches!(self, OutputFormat::Png | OutputFormat::Jpeg | OutputFormat::Tiff)
    }
}

/// A view resolved against its input: everything needed to build its table and write it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewPlan {
    /// The view's name.
    pub name: String,
    /// The view's kind.
    pub kind: ViewKind,
    /// The view as a camera (projection, orientation, size).
    pub camera: Camera,
    /// Sampling kernel.
    pub interp: Interp,
    /// Antialiasing.
    pub antialias: Antialias,
    /// Colour outside the lens.
    pub background: [u8; 3],
    /// Output format.
    pub output: OutputFormat,
    /// JPEG quality.
    pub quality: u8,
    /// Which frames of a video it is rendered for.
    pub every: Every,
}

/// `every` as the configuration writes it: a whole number of frames or `"keyframes"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EverySpec {
    /// Every Nth frame.
    Frames(u32),
    /// The keyframes.
    Keyframes,
}

impl Serialize for EverySpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            EverySpec::Frames(n) => s.serialize_u32(*n),
            EverySpec::Keyframes => s.serialize_str("keyframes"),
        }
    }
}

impl<'de> Deserialize<'de> for EverySpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<EverySpec, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = EverySpec;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a whole number of frames or \"keyframes\"")
            }
            fn visit_u64<E: serde::de::Error>(self, n: u64) -> std::result::Result<EverySpec, E> {
                u32::try_from(n).map(EverySpec::Frames).map_err(|_| E::custom(format!("every = {n}: too many frames")))
            }
            fn visit_i64<E: serde::de::Error>(self, n: i64) -> std::result::Result<EverySpec, E> {
                match u64::try_from(n) {
                    Ok(n) => self.visit_u64(n),
                    Err(_) => Err(E::custom(format!("every = {n}: must be at least 1"))),
                }
            }
            fn visit_str<E: serde::de::Error>(self, t: &str) -> std::result::Result<EverySpec, E> {
                match t {
                    "keyframes" => Ok(EverySpec::Keyframes),
                    _ => Err(E::custom(format!("every = \"{t}\": expected a whole number of frames or \"keyframes\""))),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// Which frames of a video a view is rendered for. Frame indices count every frame of the
/// recording in presentation order, decoded or not; times are seconds since the first
/// frame's presentation time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Every {
    /// Frames whose index is a multiple of N.
    Frames(u32),
    /// The first frame at or after each multiple of this many seconds.
    Seconds(f64),
    /// The frames the container marks as keyframes.
    Keyframes,
}

impl Every {
    /// Whether every frame is wanted.
    pub fn is_all(&self) -> bool {
        *self == Every::Frames(1)
    }
}

impl Serialize for Every {
    /// As recorded in a view's plan: a number, `"keyframes"` or `{"seconds": S}`.
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        match self {
            Every::Frames(n) => s.serialize_u32(*n),
            Every::Keyframes => s.serialize_str("keyframes"),
            Every::Seconds(t) => {
                let mut m = s.serialize_map(Some(1))?;
                m.serialize_entry("seconds", t)?;
                m.end()
            }
        }
    }
}

fn finite(field: &str, v: Option<f64>, default: f64) -> Result<f64> {
    match v {
        None => Ok(default),
        Some(x) if x.is_finite() => Ok(x),
        Some(x) => Err(Error::param(field, x, "must be a finite number")),
    }
}

fn positive(field: &str, v: Option<f64>, default: f64) -> Result<f64> {
    let x = finite(field, v, default)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(Error::param(field, x, "must be greater than 0"))
    }
}

fn lens_model(kind: Option<LensKind>, k: Option<[f64; 4]>) -> Result<LensModel> {
    let model = match kind.unwrap_or(LensKind::Equidistant) {
        LensKind::Equidistant => LensModel::Equidistant,
        LensKind::Equisolid => LensModel::Equisolid,
        LensKind::Stereographic => LensModel::Stereographic,
        LensKind::Orthographic => LensModel::Orthographic,
        LensKind::KannalaBrandt => LensModel::KannalaBrandt { k: k.unwrap_or([0.0; 4]) },
    };
    if let Some(k) = k {
        if !matches!(model, LensModel::KannalaBrandt { .. }) {
            return Err(Error::param("k", format!("{k:?}"), "distortion coefficients need lens = \"kannala-brandt\""));
        }
        if k.iter().any(|v| !v.is_finite()) {
            return Err(Error::param("k", format!("{k:?}"), "must be finite numbers"));
        }
    }
    Ok(model)
}

struct LensParams {
    lens: Option<LensKind>,
    k: Option<[f64; 4]>,
    fov: Option<f64>,
    center: Option<[f64; 2]>,
    radius: Option<f64>,
    focal: Option<f64>,
    focal_y: Option<f64>,
}

fn fisheye_lens(
    p: &LensParams,
    default_fov: f64,
    default_center: [f64; 2],
    default_radius: f64,
    w: u32,
    h: u32,
) -> Result<FisheyeLens> {
    let model = lens_model(p.lens, p.k)?;
    let fov = positive("fov", p.fov, default_fov)?;
    let max_fov = 2.0 * crate::geometry::deg(model.max_half_fov());
    if fov > max_fov + 1e-9 {
        return Err(Error::param("fov", fov, format!("this lens model covers at most {max_fov:.0} degrees")));
    }
    let [cx, cy] = p.center.unwrap_or(default_center);
    if !(cx.is_finite() && cy.is_finite()) || cx < 0.0 || cy < 0.0 || cx > w as f64 || cy > h as f64 {
        return Err(Error::param("center", format!("{cx},{cy}"), format!("must lie inside the {w}x{h} image")));
    }
    let mut lens = FisheyeLens::from_radius(model, cx, cy, positive("radius", p.radius, default_radius)?, rad(fov));
    if let Some(f) = p.focal {
        lens.fx = positive("focal", Some(f), 1.0)?;
        lens.fy = lens.fx;
    }
    if let Some(fy) = p.focal_y {
        lens.fy = positive("focal_y", Some(fy), 1.0)?;
    }
    Ok(lens)
}

impl CameraSpec {
    /// The projection, defaulting to equirect.
    pub fn projection_kind(&self) -> ProjectionKind {
        self.projection.unwrap_or(ProjectionKind::Equirect)
    }

    /// Resolves the camera for an image of `w` × `h` pixels.
    pub fn build(&self, w: u32, h: u32) -> Result<Camera> {
        if w == 0 || h == 0 || w > MAX_SOURCE_SIDE || h > MAX_SOURCE_SIDE {
            return Err(Error::param(
                "image size",
                format!("{w}x{h}"),
                format!("each side must be 1..={MAX_SOURCE_SIDE} pixels"),
            ));
        }
        self.check_sigmas()?;
        let kind = self.projection_kind();
        let single_lens = match &self.lens {
            None => None,
            Some(LensField::Model(m)) => Some(*m),
            Some(LensField::Lenses(_)) if kind == ProjectionKind::DualFisheye => None,
            Some(LensField::Lenses(_)) => {
                return Err(Error::param(
                    "lens",
                    "[[lens]] tables",
                    "a list of lenses needs projection = \"dual-fisheye\"",
                ))
            }
        };
        let (wf, hf) = (w as f64, h as f64);
        let only_for = |field: &str, present: bool| -> Result<()> {
            if present {
                Err(Error::param(field, "given", format!("does not apply to projection = \"{kind}\"")))
            } else {
                Ok(())
            }
        };
        let projection = match kind {
            ProjectionKind::Equirect => {
                only_for("fov", self.fov.is_some())?;
                only_for("lens", self.lens.is_some())?;
                only_for("center", self.center.is_some())?;
                only_for("radius", self.radius.is_some())?;
                Projection::Equirect { hfov: 2.0 * PI, vfov: PI }
            }
            ProjectionKind::Fisheye => {
                let single = LensParams {
                    lens: single_lens,
                    k: self.k,
                    fov: self.fov,
                    center: self.center,
                    radius: self.radius,
                    focal: self.focal,
                    focal_y: self.focal_y,
                };
                Projection::Fisheye(fisheye_lens(&single, 180.0, [wf / 2.0, hf / 2.0], wf.min(hf) / 2.0, w, h)?)
            }
            ProjectionKind::DualFisheye => {
                only_for("center", self.center.is_some())?;
                only_for("radius", self.radius.is_some())?;
                self.dual_fisheye(single_lens, w, h)?
            }
            ProjectionKind::Flat => {
                only_for("lens", self.lens.is_some())?;
                let fov = positive("fov", self.fov, 90.0)?;
                if fov >= 180.0 {
                    return Err(Error::param(
                        "fov",
                        fov,
                        "a flat image's horizontal field of view must be < 180 degrees",
                    ));
                }
                Projection::Flat { hfov: rad(fov) }
            }
            ProjectionKind::Cylindrical => {
                only_for("lens", self.lens.is_some())?;
                let fov = positive("fov", self.fov, 360.0)?;
                if fov > 360.0 {
                    return Err(Error::param("fov", fov, "a cylinder covers at most 360 degrees"));
                }
                Projection::Cylindrical { hfov: rad(fov), elevation: 0.0 }
            }
        };
        Ok(Camera::new(projection, self.orientation()?, w, h))
    }

    /// The same camera with the fisheye defaults written out (centre, radius, fov, for a
    /// dual-fisheye camera each lens's, with its yaw), so that each value can be varied by its
    /// uncertainty. Other projections are returned unchanged.
    pub fn with_defaults(&self, w: u32, h: u32) -> CameraSpec {
        let (wf, hf) = (w as f64, h as f64);
        let mut s = self.clone();
        match self.projection_kind() {
            ProjectionKind::Fisheye => {
                s.center = Some(self.center.unwrap_or([wf / 2.0, hf / 2.0]));
                s.radius = Some(self.radius.unwrap_or(wf.min(hf) / 2.0));
                s.fov = Some(self.fov.unwrap_or(180.0));
            }
            ProjectionKind::DualFisheye => {
                let model = match &self.lens {
                    Some(LensField::Model(m)) => Some(*m),
                    _ => None,
                };
                let mut lenses = match &self.lens {
                    Some(LensField::Lenses(l)) => l.clone(),
                    _ => vec![
                        LensSpec { yaw: Some(0.0), ..LensSpec::default() },
                        LensSpec { yaw: Some(180.0), ..LensSpec::default() },
                    ],
                };
                for (i, l) in lenses.iter_mut().enumerate() {
                    l.lens = l.lens.or(model);
                    l.center = Some(l.center.unwrap_or([wf / 4.0 * (1 + 2 * i) as f64, hf / 2.0]));
                    l.radius = Some(l.radius.unwrap_or((wf / 4.0).min(hf / 2.0)));
                    l.fov = Some(l.fov.or(self.fov).unwrap_or(190.0));
                    l.yaw = Some(l.yaw.unwrap_or(if i == 0 { 0.0 } else { 180.0 }));
                    l.center_sigma = l.center_sigma.or(self.center_sigma);
                    l.radius_sigma = l.radius_sigma.or(self.radius_sigma);
                    l.fov_sigma = l.fov_sigma.or(self.fov_sigma);
                    l.k_sigma = l.k_sigma.or(self.k_sigma);
                    l.k_correlation = l.k_correlation.clone().or_else(|| self.k_correlation.clone());
                }
                s.lens = Some(LensField::Lenses(lenses));
                s.fov = None;
                s.center_sigma = None;
                s.radius_sigma = None;
                s.fov_sigma = None;
                s.k_sigma = None;
                s.k_correlation = None;
            }
            _ => {}
        }
        s
    }

    /// Every `*_sigma` value is zero or positive.
    fn check_sigmas(&self) -> Result<()> {
        let mut all: Vec<(String, f64)> = Vec::new();
        let mut add = |name: &str, v: &[f64]| all.extend(v.iter().map(|x| (name.to_string(), *x)));
        let lens_sigmas = |add: &mut dyn FnMut(&str, &[f64]),
                           prefix: &str,
                           c: Option<[f64; 2]>,
                           r: Option<f64>,
                           f: Option<f64>,
                           k: Option<[f64; 4]>| {
            add(&format!("{prefix}center_sigma"), c.as_ref().map(|c| c.as_slice()).unwrap_or(&[]));
            add(&format!("{prefix}radius_sigma"), r.as_slice());
            add(&format!("{prefix}fov_sigma"), f.as_slice());
            add(&format!("{prefix}k_sigma"), k.as_ref().map(|k| k.as_slice()).unwrap_or(&[]));
        };
        lens_sigmas(&mut add, "", self.center_sigma, self.radius_sigma, self.fov_sigma, self.k_sigma);
        add("camera_yaw_sigma", self.camera_yaw_sigma.as_slice());
        add("camera_pitch_sigma", self.camera_pitch_sigma.as_slice());
        add("camera_roll_sigma", self.camera_roll_sigma.as_slice());
        if let Some(LensField::Lenses(l)) = &self.lens {
            for (i, l) in l.iter().enumerate() {
                lens_sigmas(&mut add, &format!("lens[{i}]."), l.center_sigma, l.radius_sigma, l.fov_sigma, l.k_sigma);
            }
        }
        for (name, v) in all {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::param(name, v, "an uncertainty must be zero or positive"));
            }
        }
        check_correlation("k_correlation", self.k_correlation.as_deref())?;
        if let Some(LensField::Lenses(l)) = &self.lens {
            for (i, l) in l.iter().enumerate() {
                check_correlation(&format!("lens[{i}].k_correlation"), l.k_correlation.as_deref())?;
            }
        }
        Ok(())
    }

    /// The mount preset turned by the installation's yaw, pitch and roll.
    fn orientation(&self) -> Result<Orientation> {
        let default_mount =
            if self.projection_kind() == ProjectionKind::Fisheye { Mount::Ceiling } else { Mount::Wall };
        let mount_pitch = match self.mount.unwrap_or(default_mount) {
            Mount::Ceiling => -90.0,
            Mount::Floor => 90.0,
            Mount::Wall => 0.0,
        };
        Ok(Orientation {
            yaw: rad(finite("camera_yaw", self.camera_yaw, 0.0)?),
            pitch: rad(mount_pitch + finite("camera_pitch", self.camera_pitch, 0.0)?),
            roll: rad(finite("camera_roll", self.camera_roll, 0.0)?),
        })
    }

    /// The two lenses of a dual-fisheye camera (default: two circles side by side, the second
    /// facing backwards).
    fn dual_fisheye(&self, camera_lens: Option<LensKind>, w: u32, h: u32) -> Result<Projection> {
        let (wf, hf) = (w as f64, h as f64);
        let specs: Vec<LensSpec> = match &self.lens {
            Some(LensField::Lenses(l)) => l.clone(),
            _ => vec![
                LensSpec { yaw: Some(0.0), ..LensSpec::default() },
                LensSpec { yaw: Some(180.0), ..LensSpec::default() },
            ],
        };
        let [first, second] = specs.as_slice() else {
            return Err(Error::param(
                "lens",
                format!("{} lenses", specs.len()),
                "a dual-fisheye camera has exactly 2 lenses",
            ));
        };
        let lens = |i: usize, s: &LensSpec| -> Result<DualLens> {
            let params = LensParams {
                lens: s.lens.or(camera_lens),
                k: s.k,
                fov: s.fov.or(self.fov),
                center: s.center,
                radius: s.radius,
                focal: s.focal,
                focal_y: s.focal_y,
            };
            let default_center = [wf / 4.0 * (1 + 2 * i) as f64, hf / 2.0];
            let lens = fisheye_lens(&params, 190.0, default_center, (wf / 4.0).min(hf / 2.0), w, h)?;
            let o = Orientation {
                yaw: rad(finite("yaw", s.yaw, if i == 0 { 0.0 } else { 180.0 })?),
                pitch: rad(finite("pitch", s.pitch, 0.0)?),
                roll: rad(finite("roll", s.roll, 0.0)?),
            };
            Ok(DualLens { lens, rotation: o.matrix() })
        };
        let a = lens(0, first).map_err(|e| e.in_context("lens[0]."))?;
        let b = lens(1, second).map_err(|e| e.in_context("lens[1]."))?;
        Ok(Projection::DualFisheye([a, b]))
    }

    /// Checks everything that does not depend on the image size (for configuration files).
    pub fn check(&self) -> Result<()> {
        // A 4096×4096 probe exercises every field; a centre outside it is reported at build.
        match self.build(4096, 4096) {
            Err(Error::Parameter { field, .. }) if field.ends_with("center") => Ok(()),
            other => other.map(|_| ()),
        }
    }
}

/// Angular resolution of a camera near its centre, pixels per radian (for default sizes).
fn pixels_per_radian(c: &Camera) -> f64 {
    match c.projection {
        Projection::Equirect { hfov, .. } => c.width as f64 / hfov,
        Projection::Fisheye(l) => l.fx * l.model.dg(0.0),
        Projection::DualFisheye(l) => l[0].lens.fx * l[0].lens.model.dg(0.0),
        Projection::Flat { hfov } | Projection::CylinderFlat { hfov, .. } => {
            (c.width as f64 / 2.0) / (hfov / 2.0).tan()
        }
        Projection::Cylindrical { hfov, .. } => c.width as f64 / hfov,
    }
}

fn even(x: f64) -> u32 {
    ((x / 2.0).round() as u32 * 2).clamp(2, 8192)
}

impl ViewSpec {
    /// The view type, defaulting to flat.
    pub fn kind(&self) -> ViewKind {
        self.kind.unwrap_or(ViewKind::Flat)
    }

    /// Resolves the view against its input camera.
    pub fn build(&self, input: &Camera, default_name: &str) -> Result<ViewPlan> {
        let kind = self.kind();
        let hfov = self.hfov(kind)?;
        let azimuth = rad(finite("azimuth", self.azimuth, 0.0)?);
        let elevation = finite("elevation", self.elevation, 0.0)?;
        if elevation.abs() >= 90.0 && matches!(kind, ViewKind::Cylindrical | ViewKind::CylinderFlat) {
            return Err(Error::param("elevation", elevation, "a cylinder's centre elevation must be within (-90, 90)"));
        }
        let (elevation, roll) = (rad(elevation), rad(finite("roll", self.roll, 0.0)?));
        let [w, h] = self.size(kind, hfov, pixels_per_radian(input))?;
        let hf = rad(hfov);
        let look = Orientation { yaw: azimuth, pitch: elevation, roll };
        let level = Orientation { yaw: azimuth, pitch: 0.0, roll };
        let (projection, orientation) = match kind {
            ViewKind::Flat => (Projection::Flat { hfov: hf }, look),
            ViewKind::Cylindrical => (Projection::Cylindrical { hfov: hf, elevation }, level),
            ViewKind::CylinderFlat => (Projection::CylinderFlat { hfov: hf, elevation }, level),
            ViewKind::Equirect => {
                let vfov = hf * h as f64 / w as f64;
                if vfov > PI + 1e-9 {
                    return Err(Error::param(
                        "size",
                        format!("{w}x{h}"),
                        "an equirect view taller than 180 degrees; lower the height",
                    ));
                }
                (Projection::Equirect { hfov: hf, vfov }, look)
            }
            ViewKind::Fisheye => {
                let (cx, cy, r) = (w as f64 / 2.0, h as f64 / 2.0, w.min(h) as f64 / 2.0);
                (Projection::Fisheye(FisheyeLens::from_radius(LensModel::Equidistant, cx, cy, r, hf)), look)
            }
        };
        let quality = self.quality.unwrap_or(95);
        if !(1..=100).contains(&quality) {
            return Err(Error::param("quality", quality, "must be 1..=100"));
        }
        let every = match (self.every, self.every_seconds) {
            (Some(e), Some(t)) => {
                let e = match e {
                    EverySpec::Frames(n) => n.to_string(),
                    EverySpec::Keyframes => "\"keyframes\"".into(),
                };
                return Err(Error::param("every_seconds", t, format!("cannot be combined with every = {e}")));
            }
            (Some(EverySpec::Frames(0)), None) => return Err(Error::param("every", 0, "must be at least 1")),
            (Some(EverySpec::Frames(n)), None) => Every::Frames(n),
            (Some(EverySpec::Keyframes), None) => Every::Keyframes,
            (None, Some(t)) if t.is_finite() && t > 0.0 => Every::Seconds(t),
            (None, Some(t)) => return Err(Error::param("every_seconds", t, "must be a positive number of seconds")),
            (None, None) => Every::Frames(1),
        };
        let name = self.name.clone().unwrap_or_else(|| default_name.to_string());
        check_name("name", &name)?;
        Ok(ViewPlan {
            name,
            kind,
            camera: Camera::new(projection, orientation, w, h),
            interp: self.interp.unwrap_or(Interp::Bicubic),
            antialias: self.antialias.unwrap_or(Antialias::Auto),
            background: self.background.unwrap_or([0, 0, 0]),
            output: self.output.unwrap_or(OutputFormat::Png),
            quality,
            every,
        })
    }

    /// The horizontal field of view in degrees, checked against what the kind can show.
    fn hfov(&self, kind: ViewKind) -> Result<f64> {
        let default = match kind {
            ViewKind::Flat | ViewKind::CylinderFlat => 90.0,
            ViewKind::Cylindrical | ViewKind::Equirect => 360.0,
            ViewKind::Fisheye => 180.0,
        };
        let hfov = positive("hfov", self.hfov, default)?;
        match kind {
            ViewKind::Flat | ViewKind::CylinderFlat if hfov >= 180.0 => {
                Err(Error::param("hfov", hfov, "must be < 180 degrees for a flat or cylinder-flat view"))
            }
            _ if hfov > 360.0 => Err(Error::param("hfov", hfov, "must be at most 360 degrees")),
            _ => Ok(hfov),
        }
    }

    /// The output size: as given, or one that keeps the input's resolution for panoramas.
    fn size(&self, kind: ViewKind, hfov: f64, pixels_per_radian: f64) -> Result<[u32; 2]> {
        let ppr = pixels_per_radian;
        let [w, h] = match self.size {
            Some(s) => s,
            None => match kind {
                ViewKind::Flat | ViewKind::CylinderFlat => [1920, 1080],
                ViewKind::Cylindrical => [even(ppr * rad(hfov)), even(ppr * PI)],
                ViewKind::Equirect => {
                    let w = even(ppr * rad(hfov));
                    [w, even(w as f64 / 2.0)]
                }
                ViewKind::Fisheye => [1024, 1024],
            },
        };
        if w == 0 || h == 0 || w > MAX_VIEW_SIDE || h > MAX_VIEW_SIDE || (w as u64 * h as u64) > MAX_VIEW_PIXELS {
            return Err(Error::param(
                "size",
                format!("{w}x{h}"),
                format!("each side must be 1..={MAX_VIEW_SIDE} and the area at most {MAX_VIEW_PIXELS} pixels"),
            ));
        }
        Ok([w, h])
    }
}

/// The folder beside a daemon camera's view folders that holds its frames sidecars: no view
/// may be named so.
pub const RESERVED_VIEW_NAME: &str = "frames";

/// Names become folder and file names: keep them to a safe alphabet.
fn check_name(field: &str, name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        && !name.starts_with('-');
    if ok {
        Ok(())
    } else {
        Err(Error::param(field, format!("\"{name}\""), "use 1–64 letters, digits, '-' or '_'"))
    }
}

/// 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].bytes().filter(|b| *b == b'\n').count() + 1
}

impl Config {
    /// Reads and validates a configuration file.
    pub fn load(path: &Path) -> Result<Config> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses and validates configuration text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Config> {
        let cfg: Config = toml::from_str(text).map_err(|e| {
            let place = e.span().map(|s| format!("line {}: ", line_of(text, s.start))).unwrap_or_default();
            let msg = e.message().replace('\n', " ");
            Error::Config { path: path.to_path_buf(), reason: format!("{place}{}", msg.trim()) }
        })?;
        cfg.validate().map_err(|e| Error::Config { path: path.to_path_buf(), reason: e.to_string() })?;
        Ok(cfg)
    }

    /// Checks names, uniqueness and every camera and view field that can be checked without
    /// an image.
    pub fn validate(&self) -> Result<()> {
        let d = &self.daemon;
        for (field, v) in [
            ("daemon.settle_seconds", d.settle_seconds),
            ("daemon.poll_seconds", d.poll_seconds),
            ("daemon.reconnect_min_seconds", d.reconnect_min_seconds),
            ("daemon.reconnect_max_seconds", d.reconnect_max_seconds),
            ("daemon.segment_seconds", d.segment_seconds),
            ("daemon.retention_days", d.retention_days),
        ] {
            if let Some(x) = v {
                if !(x.is_finite() && x > 0.0 && x < 1e7) {
                    return Err(Error::param(field, x, "must be a positive number of seconds"));
                }
            }
        }
        if let Some(x) = d.poll_seconds.filter(|x| *x < 0.01) {
            return Err(Error::param("daemon.poll_seconds", x, "must be at least 0.01 s (a scan is not free)"));
        }
        if let (Some(lo), Some(hi)) = (d.reconnect_min_seconds, d.reconnect_max_seconds) {
            if lo > hi {
                return Err(Error::param(
                    "daemon.reconnect_min_seconds",
                    lo,
                    format!("must not exceed daemon.reconnect_max_seconds = {hi}"),
                ));
            }
        }
        if d.checkpoint_every == Some(0) {
            return Err(Error::param("daemon.checkpoint_every", 0, "must be at least 1 record"));
        }
        if let Some(c) = &self.cluster {
            c.check()?;
        }
        if let Some(t) = d.threads.filter(|t| *t > MAX_THREADS) {
            return Err(Error::param("daemon.threads", t, format!("at most {MAX_THREADS} (0 = all cores)")));
        }
        if let Some(m) = &d.metrics {
            let addr: std::net::SocketAddr = m.parse().map_err(|_| {
                Error::param("daemon.metrics", format!("\"{m}\""), "expected IP:PORT, e.g. \"127.0.0.1:9360\"")
            })?;
            if !addr.ip().is_loopback() {
                return Err(Error::param(
                    "daemon.metrics",
                    format!("\"{m}\""),
                    "metrics are served on a loopback address only",
                ));
            }
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, cam) in self.camera.iter().enumerate() {
            let name = cam
                .name
                .clone()
                .ok_or_else(|| Error::param(format!("camera[{i}].name"), "missing", "every camera needs a name"))?;
            check_name(&format!("camera[{i}].name"), &name)?;
            if !names.insert(name.clone()) {
                return Err(Error::param(format!("camera[{i}].name"), format!("\"{name}\""), "used by another camera"));
            }
            let ctx = format!("camera '{name}': ");
            cam.check().map_err(|e| e.in_context(&ctx))?;
            if let Some(src) = &cam.source {
                src.check(&ctx)?;
                if let Some(w) = &src.watch {
                    self.daemon.check_watch(&ctx, w)?;
                }
            }
            let probe =
                cam.build(4096, 4096).or_else(|_| CameraSpec { center: None, ..cam.clone() }.build(4096, 4096))?;
            let mut views = std::collections::BTreeSet::new();
            for (k, v) in cam.view.iter().enumerate() {
                let vname = v.name.clone().ok_or_else(|| {
                    Error::param(format!("{ctx}view[{k}].name"), "missing", "every view needs a name")
                })?;
                if !views.insert(vname.clone()) {
                    return Err(Error::param(
                        format!("{ctx}view[{k}].name"),
                        format!("\"{vname}\""),
                        "used by another view of this camera",
                    ));
                }
                if vname == RESERVED_VIEW_NAME {
                    return Err(Error::param(
                        format!("{ctx}view[{k}].name"),
                        format!("\"{vname}\""),
                        "reserved: the camera's frame hashes are kept in output_dir/<camera>/frames/",
                    ));
                }
                v.build(&probe, &vname).map_err(|e| e.in_context(&format!("{ctx}view '{vname}': ")))?;
            }
        }
        Ok(())
    }

    /// Every problem of a configuration text, each with its line where it can be found:
    /// for `flat360 check-config`.
    pub fn problems(text: &str, path: &Path) -> Vec<String> {
        let cfg: Config = match toml::from_str(text) {
            Ok(c) => c,
            Err(e) => {
                let place = e.span().map(|s| format!("line {}: ", line_of(text, s.start))).unwrap_or_default();
                return vec![format!("{}: {place}{}", path.display(), e.message().replace('\n', " ").trim())];
            }
        };
        let mut out = Vec::new();
        let line_for = |camera: usize, field: &str| -> Option<usize> {
            let starts: Vec<usize> = text.match_indices("[[camera]]").map(|(i, _)| i).collect();
            let from = *starts.get(camera)?;
            let to = starts.get(camera + 1).copied().unwrap_or(text.len());
            let key = field.rsplit(['.', ' ']).next().unwrap_or(field);
            text[from..to]
                .lines()
                .scan(from, |pos, l| {
                    let at = *pos;
                    *pos += l.len() + 1;
                    Some((at, l))
                })
                .find(|(_, l)| {
                    l.trim_start().starts_with(&format!("{key} ")) || l.trim_start().starts_with(&format!("{key}="))
                })
                .map(|(at, _)| line_of(text, at))
                .or_else(|| Some(line_of(text, from)))
        };
        let daemon_only = Config { camera: Vec::new(), ..cfg.clone() };
        if let Err(e) = daemon_only.validate() {
            out.push(format!("{}: {e}", path.display()));
        }
        for (i, cam) in cfg.camera.iter().enumerate() {
            let no_views = Config {
                daemon: DaemonSpec::default(),
                camera: vec![CameraSpec { view: Vec::new(), ..cam.clone() }],
                cluster: None,
            };
            let mut report = |e: Error| {
                let field = match &e {
                    Error::Parameter { field, .. } => field.clone(),
                    _ => String::new(),
                };
                let line = line_for(i, &field).map(|l| format!("line {l}: ")).unwrap_or_default();
                out.push(format!("{}: {line}{e}", path.display()));
            };
            if let Err(e) = no_views.validate() {
                report(e);
                continue;
            }
            let probe = cam.build(4096, 4096).or_else(|_| CameraSpec { center: None, ..cam.clone() }.build(4096, 4096));
            for (k, v) in cam.view.iter().enumerate() {
                let vname = v.name.clone().unwrap_or_else(|| format!("view[{k}]"));
                if let Ok(p) = &probe {
                    if let Err(e) = v.build(p, &vname) {
                        report(
                            e.in_context(&format!("camera '{}': view '{vname}': ", cam.name.as_deref().unwrap_or("?"))),
                        );
                    }
                }
            }
        }
        let mut names = std::collections::BTreeSet::new();
        for c in &cfg.camera {
            if let Some(n) = &c.name {
                if !names.insert(n) {
                    out.push(format!("{}: camera name \"{n}\" is used twice", path.display()));
                }
            }
        }
        out
    }

    /// The camera called `name`.
    pub fn camera(&self, name: &str) -> Option<&CameraSpec> {
        self.camera.iter().find(|c| c.name.as_deref() == Some(name))
    }
}

/// A correlation matrix of fov, k1..kn: 2×2 to 5×5, square, symmetric, ones on the diagonal,
/// every entry within [−1, 1], and positive semi-definite (a Cholesky factorisation exists).
fn check_correlation(name: &str, m: Option<&[Vec<f64>]>) -> Result<()> {
    let Some(m) = m else { return Ok(()) };
    let text = || format!("{m:?}");
    let n = m.len();
    if !(2..=5).contains(&n) || m.iter().any(|row| row.len() != n) {
        return Err(Error::param(
            name,
            text(),
            "must be a square matrix of 2 to 5 rows (fov, k1..kn), each row as long as there are rows",
        ));
    }
    for (i, row) in m.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if !(v.is_finite() && (-1.0..=1.0).contains(&v)) {
                return Err(Error::param(format!("{name}[{i}][{j}]"), v, "a correlation must be within −1 and 1"));
            }
            if i == j && (v - 1.0).abs() > 1e-6 {
                return Err(Error::param(format!("{name}[{i}][{i}]"), v, "the diagonal of a correlation matrix is 1"));
            }
            if (v - m[j][i]).abs() > 1e-6 {
                return Err(Error::param(
                    format!("{name}[{i}][{j}]"),
                    v,
                    format!("the matrix must be symmetric ([{j}][{i}] is {})", m[j][i]),
                ));
            }
        }
    }
    // Cholesky, allowing rounding (calibrate writes three decimals).
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                let d = m[i][i] - s;
                if d < -1e-3 {
                    return Err(Error::param(
                        name,
                        text(),
                        "not a correlation matrix: not positive semi-definite (no set of values could be so correlated)",
                    ));
                }
                l[i][i] = d.max(0.0).sqrt();
            } else {
                l[i][j] = if l[j][j] > 1e-9 { (m[i][j] - s) / l[j][j] } else { 0.0 };
            }
        }
    }
    Ok(())
}
