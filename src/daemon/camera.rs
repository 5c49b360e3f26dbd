//! What every camera loop shares and how a camera's job is made: the shared ledger, table
//! cache and output folder, a running camera's stop and counters, and where its views go.

use crate::config::{CameraSpec, OutputFormat};
use crate::error::{Error, Result};
use crate::media::video::{self, VideoCodec};
use crate::pipeline::frames::DEFAULT_SEGMENT_FRAMES;
use crate::pipeline::video::{FrameNames, Sink, Stats, VideoJob, VideoView};
use crate::pipeline::Stop;
use crate::provenance::LedgerClient;
use crate::remap::LutCache;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What every camera loop shares.
pub(super) struct Shared {
    pub(super) ledger: LedgerClient,
    pub(super) cache: LutCache,
    pub(super) output_dir: PathBuf,
    /// Content hash → (path, "processed" | "failed"); "path\0sha" keys for recorded duplicates.
    pub(super) done: Mutex<HashMap<String, (String, String)>>,
    /// Watched path → the SHA-256 it was last recorded with: a different one is a new version
    /// of the file (a recorder that overwrites), recorded as superseding the old.
    pub(super) versions: Mutex<HashMap<String, String>>,
    /// The cluster this instance shares its work with (`[cluster]`); none on its own.
    pub(super) cluster: Option<Arc<crate::cluster::Cluster>>,
    /// Stream views are flattened and not written (`run --discard`).
    pub(super) discard: bool,
}

/// What the ledger says the daemon did before (see [`Shared`]).
#[derive(Debug, Default)]
pub(super) struct Memory {
    pub(super) done: HashMap<String, (String, String)>,
    pub(super) versions: HashMap<String, String>,
}

impl Shared {
    pub(super) fn remember(&self, path: &str, sha: &str, status: &str) {
        if let Ok(mut d) = self.done.lock() {
            if status == "duplicate" {
                d.insert(format!("{path}\0{sha}"), (path.to_string(), status.to_string()));
            } else {
                d.insert(sha.to_string(), (path.to_string(), status.to_string()));
            }
        }
    }
}

/// One running camera.
pub(super) struct CameraRun {
    pub(super) name: String,
    pub(super) spec: CameraSpec,
    pub(super) stop: Stop,
    pub(super) stats: Arc<Stats>,
}

/// How a camera's outputs are named under `output_dir/<camera>/<view>/`.
pub(super) enum Naming<'a> {
    /// A recording: `<stem>_<view digest>_<frame>.<ext>` stills, `<stem>.<ext>` video (never
    /// replacing one).
    File { stem: &'a str },
    /// A live session: `<stamp>_<frame>.<ext>` stills, `<stamp>_<segment>.<ext>` video segments.
    Live { stamp: &'a str, segment_frames: u64 },
}

/// Resolves a camera's views against its camera and chooses where each goes.
pub(super) fn camera_views(
    cam: &CameraRun,
    out_root: &Path,
    camera: &crate::geometry::Camera,
    naming: &Naming<'_>,
) -> Result<Vec<VideoView>> {
    let mut views = Vec::new();
    for vs in &cam.spec.view {
        let plan = vs.build(camera, vs.name.as_deref().unwrap_or_default())?;
        let dir = out_root.join(&plan.name);
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let video = |ext: &str, codec: VideoCodec| match naming {
            Naming::File { stem } => Sink::Video { path: fresh(&dir, stem, ext), codec, segment_frames: None },
            Naming::Live { stamp, segment_frames } => Sink::Video {
                path: dir.join(format!("{stamp}_{{segment}}.{ext}")),
                codec,
                segment_frames: Some(*segment_frames),
            },
        };
        let prefix = match naming {
            Naming::File { stem } => format!("{stem}_{}", view_digest(&cam.spec, vs)),
            Naming::Live { stamp, .. } => stamp.to_string(),
        };
        let sink = match plan.output {
            OutputFormat::Mp4 => video("mp4", VideoCodec::H264),
            OutputFormat::Mkv => video("mkv", VideoCodec::Ffv1),
            f => Sink::Images {
                names: FrameNames::Numbered { dir: dir.clone(), stem: prefix, ext: f.extension() },
                format: f,
                quality: plan.quality,
            },
        };
        views.push(VideoView { sink, spec: serde_json::to_value(vs).unwrap_or_default(), plan });
    }
    Ok(views)
}

/// Six hex digits of the SHA-256 of what a view's pictures depend on (the camera model and
/// the view): a recording's stills are named with it, so that a view or camera changed after
/// an interrupted run writes new names instead of meeting the stills of the old one, and the
/// same view run again finds its own stills under the names it would write.
pub(super) fn view_digest(camera: &CameraSpec, view: &crate::config::ViewSpec) -> String {
    let text = serde_json::to_string(&(bare(camera), view)).unwrap_or_default();
    crate::provenance::record::sha256_hex(text.as_bytes())[..6].to_string()
}

/// The video job of one recording or one live session of a camera.
pub(super) fn camera_job<'a>(
    shared: &'a Shared,
    cam: &CameraRun,
    source: String,
    camera: &'a (dyn Fn(u32, u32) -> Result<crate::geometry::Camera> + Sync),
    views: &'a (dyn Fn(&crate::geometry::Camera) -> Result<Vec<VideoView>> + Sync),
    open: video::OpenOptions,
    naming: &Naming<'_>,
) -> VideoJob<'a> {
    let frames_dir = shared.output_dir.join(&cam.name).join(crate::config::RESERVED_VIEW_NAME);
    let (live, frames) = match naming {
        Naming::File { stem } => (false, (frames_dir.join(stem), DEFAULT_SEGMENT_FRAMES)),
        Naming::Live { stamp, segment_frames } => (true, (frames_dir.join(stamp), *segment_frames)),
    };
    VideoJob {
        source,
        camera,
        camera_spec: serde_json::to_value(bare(&cam.spec)).unwrap_or_default(),
        views,
        every: 1,
        cache: &shared.cache,
        ledger: Some(shared.ledger.clone()),
        progress: false,
        max_frames: None,
        open,
        stop: Some(cam.stop.clone()),
        live,
        stats: Some(cam.stats.clone()),
        frames: Some(frames),
        source_sha256: None,
    }
}

/// The camera without its name, source and views: what a recipe needs.
pub(super) fn bare(c: &CameraSpec) -> CameraSpec {
    CameraSpec { name: None, source: None, view: Vec::new(), ..c.clone() }
}

pub(super) fn secs(v: Option<f64>, default: f64) -> Duration {
    Duration::from_secs_f64(v.unwrap_or(default))
}

/// `dir/stem.ext`, or `stem_2.ext`, `stem_3.ext`… when an earlier, interrupted run of the
/// same file already recorded an output under that name: recorded outputs are never replaced.
pub(super) fn fresh(dir: &Path, stem: &str, ext: &str) -> PathBuf {
    let first = dir.join(format!("{stem}.{ext}"));
    if !first.exists() {
        return first;
    }
    (2..).map(|k| dir.join(format!("{stem}_{k}.{ext}"))).find(|p| !p.exists()).unwrap_or(first)
}
