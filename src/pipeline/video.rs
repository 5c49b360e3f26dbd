//! The video pipeline: a decode thread, remapping on `rayon`, one encode thread per view, and
//! bounded `crossbeam-channel` queues between them so memory stays bounded when a stage is
//! slow. Frames are remapped in planar YUV 4:2:0 — luma at full and chroma at half
//! resolution, each plane with its own table — straight from the decoder's planes.

use super::frames::{FrameLog, Hashed};
use super::lag::StreamClock;
use crate::config::{OutputFormat, ViewPlan};
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::media::selection::Selection;
use crate::media::still;
use crate::media::video::{to_rgb, Decoder, Item, OpenOptions, VideoCodec, VideoFrame, VideoWriter};
use crate::provenance::{body, temp_name, LedgerClient};
use crate::remap::{remap_together, Lut, LutCache, Plane, Pyramid};
use crossbeam_channel::{bounded, Receiver, Sender};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Frames waiting between two stages.
const QUEUE: usize = 4;

/// Decoded frames of a live source waiting for the remap stage: about half a second of a
/// 15 fps camera, so a moment's stall of the machine (other cameras, other work) is taken up
/// as lag instead of being a dropped frame; a stage slower than the camera still drops.
const LIVE_QUEUE: usize = 8;

/// The luma and chroma tables of one view.
#[derive(Clone)]
pub struct YuvLuts {
    /// Table for the Y plane.
    pub luma: Arc<Lut>,
    /// Table for the U and V planes.
    pub chroma: Arc<Lut>,
}

/// The chroma-plane camera of a 4:2:0 frame seen by `camera`.
fn chroma_camera(camera: &Camera) -> Camera {
    camera.scaled(0.5, camera.width.div_ceil(2), camera.height.div_ceil(2))
}

/// The luma and chroma tables of a view, made side by side by `make(input, view)`; a video
/// view needs an even size (4:2:0 chroma).
fn both_tables(
    input: &Camera,
    plan: &ViewPlan,
    make: impl Fn(&Camera, &Camera) -> Result<Arc<Lut>> + Sync,
) -> Result<YuvLuts> {
    if !plan.camera.width.is_multiple_of(2) || !plan.camera.height.is_multiple_of(2) {
        return Err(Error::param(
            format!("view '{}': size", plan.name),
            format!("{}x{}", plan.camera.width, plan.camera.height),
            "video views need an even width and height (4:2:0 chroma)",
        ));
    }
    let (luma, chroma) =
        rayon::join(|| make(input, &plan.camera), || make(&chroma_camera(input), &chroma_camera(&plan.camera)));
    Ok(YuvLuts { luma: luma?, chroma: chroma? })
}

/// Fetches (or builds) both tables of a view for frames of `input`.
pub fn yuv_luts(cache: &LutCache, input: &Camera, plan: &ViewPlan) -> Result<YuvLuts> {
    both_tables(input, plan, |i, v| Ok(cache.get(i, v, plan.interp, plan.antialias)?.0))
}

/// Both tables of a preview of a view ([`Lut::build_preview`]): built every time, never cached.
pub fn preview_luts(input: &Camera, plan: &ViewPlan) -> Result<YuvLuts> {
    both_tables(input, plan, |i, v| Ok(Arc::new(Lut::build_preview(i, v, plan.interp, plan.antialias)?)))
}

/// Renders views of one frame, sharing each plane's pyramid between them.
pub fn render_yuv(frame: &VideoFrame, views: &[(&YuvLuts, [u8; 3])]) -> Result<Vec<[Plane; 3]>> {
    let luma_levels = views.iter().map(|(l, _)| l.luma.levels).max().unwrap_or(0);
    let chroma_levels = views.iter().map(|(l, _)| l.chroma.levels).max().unwrap_or(0);
    let (py, (pu, pv)) = rayon::join(
        || Pyramid::new(&frame.planes[0], luma_levels),
        || {
            rayon::join(
                || Pyramid::new(&frame.planes[1], chroma_levels),
                || Pyramid::new(&frame.planes[2], chroma_levels),
            )
        },
    );
    // Views of one size and kernel render row by row together (their tables often share
    // window data, see `remap_together`); all planes of all views are one parallel job, so a
    // worker that finishes its rows goes on to others instead of waiting.
    use rayon::prelude::*;
    let shape = |l: &YuvLuts| (l.luma.width, l.luma.height, l.luma.interp);
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (k, (l, _)) in views.iter().enumerate() {
        match groups.iter_mut().find(|g| shape(views[g[0]].0) == shape(l)) {
            Some(g) => g.push(k),
            None => groups.push(vec![k]),
        }
    }
    let rendered: Vec<(usize, [Plane; 3])> = groups
        .par_iter()
        .map(|g| {
            let (luma, chroma): (Vec<&Lut>, Vec<&Lut>) =
                g.iter().map(|&k| (&*views[k].0.luma, &*views[k].0.chroma)).unzip();
            let bgs: Vec<[u8; 3]> = g.iter().map(|&k| views[k].1).collect();
            let y_bgs: Vec<&[u8]> = bgs.iter().map(|b| &b[..1]).collect();
            let uv_bgs: Vec<&[u8]> = bgs.iter().map(|b| &b[1..]).collect();
            let (ys, uvs) =
                rayon::join(|| remap_together(&luma, &[&py], &y_bgs), || remap_together(&chroma, &[&pu, &pv], &uv_bgs));
            g.iter()
                .zip(ys?.into_iter().zip(uvs?))
                .map(|(&k, (y, uv))| match (<[Plane; 1]>::try_from(y), <[Plane; 2]>::try_from(uv)) {
                    (Ok([y]), Ok([u, v])) => Ok((k, [y, u, v])),
                    _ => Err(Error::Internal("a view's planes are missing".into())),
                })
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    let mut out: Vec<Option<[Plane; 3]>> = views.iter().map(|_| None).collect();
    for (k, planes) in rendered {
        out[k] = Some(planes);
    }
    out.into_iter().map(|p| p.ok_or_else(|| Error::Internal("a view was not rendered".into()))).collect()
}

/// How the stills of one view are named, one file per frame. Names are text: a `%` in a
/// recording's or a folder's name is a `%`, never a placeholder.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameNames {
    /// `dir/<stem>_<index:06>.<ext>` (the daemon, `flatten --out DIR`).
    Numbered {
        /// The view's folder.
        dir: PathBuf,
        /// The name before the frame number, used as it is.
        stem: String,
        /// The extension.
        ext: &'static str,
    },
    /// A pattern the user gave for the file name (`-o out_%06d.png`): one `%0Nd`, `%d` or
    /// `{index}`, `%%` for a literal `%`; the folder is taken as it is.
    Pattern {
        /// The folder.
        dir: PathBuf,
        /// The file name before the number.
        before: String,
        /// Digits, zero-padded to this width (0 = as many as needed).
        width: usize,
        /// The file name after the number.
        after: String,
    },
}

impl FrameNames {
    /// Parses the file name of `path` as a pattern; an error names the path when it has no
    /// placeholder, more than one, or a `%` that is none.
    pub fn pattern(path: &Path) -> Result<FrameNames> {
        let bad = |why: &str| Error::param("--output", path.display(), why.to_string());
        let name = path.file_name().and_then(|n| n.to_str()).ok_or_else(|| bad("the file name must be text"))?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let (mut before, mut after, mut width) = (String::new(), String::new(), None);
        let mut rest = name;
        while let Some(c) = rest.chars().next() {
            let out = if width.is_some() { &mut after } else { &mut before };
            if let Some(r) = rest.strip_prefix("%%") {
                out.push('%');
                rest = r;
            } else if let Some(r) = rest.strip_prefix('%') {
                let digits = r.bytes().take_while(u8::is_ascii_digit).count();
                let (n, r) = r.split_at(digits);
                let Some(r) = r.strip_prefix('d').filter(|_| width.is_none()) else {
                    return Err(bad("one %0Nd (or {index}) numbers the frames; write %% for a literal %"));
                };
                width = Some(n.parse::<usize>().unwrap_or(0).min(20));
                rest = r;
            } else if let Some(r) = rest.strip_prefix("{index}").filter(|_| width.is_none()) {
                width = Some(6);
                rest = r;
            } else {
                out.push(c);
                rest = &rest[c.len_utf8()..];
            }
        }
        let width = width.ok_or_else(|| bad("a video gives many frames: use a pattern such as out_%06d.png"))?;
        Ok(FrameNames::Pattern { dir, before, width, after })
    }

    /// The file of frame `index`.
    pub fn path(&self, index: u64) -> PathBuf {
        match self {
            FrameNames::Numbered { dir, stem, ext } => dir.join(format!("{stem}_{index:06}.{ext}")),
            FrameNames::Pattern { dir, before, width, after } => dir.join(format!("{before}{index:0width$}{after}")),
        }
    }
}

/// Where one view's frames go.
#[derive(Debug, Clone)]
pub enum Sink {
    /// Numbered still images.
    Images {
        /// How each frame's file is named.
        names: FrameNames,
        /// Image format.
        format: OutputFormat,
        /// JPEG quality.
        quality: u8,
    },
    /// One video file, or with `segment_frames` a new file every that many frames
    /// (`{segment}` in the path is replaced by the segment's number).
    Video {
        /// The file (or pattern).
        path: PathBuf,
        /// Its codec.
        codec: VideoCodec,
        /// Frames per file for live streams.
        segment_frames: Option<u64>,
    },
    /// Nothing (benchmarking).
    Discard,
}

/// One view of a video job.
pub struct VideoView {
    /// The resolved view.
    pub plan: ViewPlan,
    /// Its spec as given (for recipes).
    pub spec: Value,
    /// Where it goes.
    pub sink: Sink,
}

/// A whole video job.
pub struct VideoJob<'a> {
    /// File path or URL.
    pub source: String,
    /// Builds the input camera once the frame size is known.
    pub camera: &'a (dyn Fn(u32, u32) -> Result<Camera> + Sync),
    /// The input camera's spec as given (for recipes).
    pub camera_spec: Value,
    /// Resolves the views against the input camera once the frame size is known.
    pub views: &'a (dyn Fn(&Camera) -> Result<Vec<VideoView>> + Sync),
    /// Process every Nth frame (1 = all).
    pub every: u64,
    /// Remap tables.
    pub cache: &'a LutCache,
    /// Provenance records go here when given.
    pub ledger: Option<LedgerClient>,
    /// Show a progress bar.
    pub progress: bool,
    /// Stop after this many frames (live streams).
    pub max_frames: Option<u64>,
    /// How the source is opened (network timeouts).
    pub open: OpenOptions,
    /// Set from outside to stop after the frame in flight (shutdown, reload).
    pub stop: Option<super::Stop>,
    /// A live source: when the remap or a writer falls behind, frames are dropped and
    /// counted (and recorded) rather than queued without bound or slowing the camera.
    pub live: bool,
    /// Counters for metrics and status.
    pub stats: Option<Arc<Stats>>,
    /// With a ledger: where the frames' hashes go (sidecar path prefix) and how many frames
    /// each sidecar holds (see [`super::frames`]).
    pub frames: Option<(PathBuf, u64)>,
    /// The recording's SHA-256 as its input record has it (None for a stream): each frames
    /// record names it, so a frame proof is bound to the file's content, not only its name.
    pub source_sha256: Option<String>,
}

/// Live counters of a camera's pipeline, for metrics and `flat360 status`.
#[derive(Debug, Default)]
pub struct Stats {
    /// Frames decoded.
    pub frames_in: AtomicU64,
    /// Frames remapped into their views.
    pub frames_out: AtomicU64,
    /// Frames dropped because a stage was slower than a live source.
    pub dropped: AtomicU64,
    /// Outputs written.
    pub outputs: AtomicU64,
    /// Errors (failed files, stream drops).
    pub errors: AtomicU64,
    /// Times work paused because the disk (or quota) was full; it is tried again later.
    pub out_of_space: AtomicU64,
    /// How far the views are behind the source (see [`super::lag`]): the last frame's lag,
    /// a histogram and the p99 over the last minute.
    pub lag: super::lag::Lag,
}

/// What a video job did.
#[derive(Debug, Clone, Default)]
pub struct VideoSummary {
    /// Frames decoded.
    pub frames: u64,
    /// Frames remapped (after `every`).
    pub processed: u64,
    /// Outputs written.
    pub outputs: u64,
    /// Damaged places, as (frame index, reason).
    pub damage: Vec<(u64, String)>,
    /// Frames the container declared (0 = unknown).
    pub declared_frames: u64,
    /// Frames dropped because a stage fell behind a live source.
    pub dropped: u64,
    /// Frames left undecoded because no view wanted them (counted in `frames`).
    pub skipped: u64,
}

struct Rendered {
    index: u64,
    pts: i64,
    planes: [Plane; 3],
    full_range: bool,
}

fn sink_thread(
    view: &VideoView,
    rx: Receiver<Rendered>,
    ledger: Option<LedgerClient>,
    info: (body::Output, (i32, i32), Option<(i32, i32)>),
    stats: Option<Arc<Stats>>,
) -> Result<u64> {
    let (base_body, time_base, rate) = info;
    let mut outputs = 0;
    let mut frames_in_segment = 0u64;
    let mut segment = 0u64;
    let mut counted = 0u64;
    let mut writer: Option<Unpublished> = None;
    let record_of = |index: u64| {
        let mut b = base_body.clone();
        b.frame = Some(index);
        if let Some(body::Recipe::FlattenVideoFrame(r)) = &mut b.recipe {
            r.frame = Some(index);
        }
        b
    };
    for r in rx {
        match &view.sink {
            Sink::Discard => {}
            Sink::Images { names, format, quality } => {
                let path = names.path(r.index);
                let rgb = to_rgb(&r.planes, r.full_range)?;
                let bytes = still::encode(&rgb, *format, *quality)?;
                match &ledger {
                    Some(l) => {
                        l.publish(&path, &bytes, record_of(r.index))?;
                    }
                    None => still::write_atomic(&path, &bytes)?,
                }
                outputs += 1;
            }
            Sink::Video { path, codec, segment_frames } => {
                if let Some(n) = segment_frames {
                    if frames_in_segment >= *n {
                        if let Some(v) = writer.take() {
                            v.publish(&ledger, &base_body)?;
                            outputs += 1;
                        }
                        frames_in_segment = 0;
                        segment += 1;
                    }
                }
                if writer.is_none() {
                    let named = path.to_string_lossy().replace("{segment}", &format!("{segment:06}"));
                    let abs = crate::provenance::absolute(Path::new(&named));
                    let tmp = temp_name(&abs).with_extension(abs.extension().unwrap_or_default());
                    let w = VideoWriter::create(
                        &tmp,
                        *codec,
                        r.planes[0].width,
                        r.planes[0].height,
                        time_base,
                        rate,
                        r.full_range,
                    )
                    .inspect_err(|_| {
                        let _ = std::fs::remove_file(&tmp);
                    })?;
                    writer = Some(Unpublished { writer: Some(w), abs, tmp });
                }
                if let Some(w) = writer.as_mut().and_then(|v| v.writer.as_mut()) {
                    w.write(&r.planes, r.pts)?;
                    frames_in_segment += 1;
                }
            }
        }
        if let Some(s) = &stats {
            s.outputs.fetch_add(outputs - counted, Ordering::Relaxed);
        }
        counted = outputs;
    }
    if let Some(v) = writer {
        v.publish(&ledger, &base_body)?;
        outputs += 1;
        if let Some(s) = &stats {
            s.outputs.fetch_add(outputs - counted, Ordering::Relaxed);
        }
    }
    Ok(outputs)
}

/// A video file being written under its temporary name. Dropped before it is published (a
/// write that failed, a full disk), the temporary file is removed: a running daemon leaves
/// no debris that would keep a full disk full.
struct Unpublished {
    writer: Option<VideoWriter>,
    abs: PathBuf,
    tmp: PathBuf,
}

impl Unpublished {
    /// Finishes the file and publishes it (the publishing takes care of the temporary file).
    fn publish(mut self, ledger: &Option<LedgerClient>, base_body: &body::Output) -> Result<()> {
        if let Some(w) = self.writer.take() {
            w.finish()?;
        }
        let tmp = std::mem::take(&mut self.tmp);
        publish_video(ledger, base_body, &self.abs, &tmp)
    }
}

impl Drop for Unpublished {
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            drop(self.writer.take());
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn publish_video(ledger: &Option<LedgerClient>, base_body: &body::Output, abs: &Path, tmp: &Path) -> Result<()> {
    let b = body::Output { recipe: None, ..base_body.clone() };
    match ledger {
        Some(l) => {
            l.publish_file(abs, tmp, b)?;
        }
        None => std::fs::rename(tmp, abs).map_err(|e| Error::encode(abs.to_path_buf(), e.to_string()))?,
    }
    Ok(())
}

struct StreamInfo {
    declared: u64,
    size: (u32, u32),
    time_base: (i32, i32),
    rate: Option<(i32, i32)>,
    /// The container's display rotation (degrees), when not 0: recorded, not applied.
    rotation: Option<f64>,
}

/// What the decode thread needs, moved into it.
struct DecodeStage {
    source: String,
    open: OpenOptions,
    max_frames: Option<u64>,
    stop: super::Stop,
    live: bool,
    dropped: Arc<AtomicU64>,
    /// Frames left undecoded.
    skipped: Arc<AtomicU64>,
    stats: Option<Arc<Stats>>,
    /// Where the commitments of frames that are not rendered go — dropped behind a live
    /// source (their pixels) or left undecoded (their packets) — when frames are committed.
    dropped_hashes: Option<Sender<Hashed>>,
}

/// A decoded frame on its way to the views: which views want it (`None`: the remap stage
/// asks its own selection) and when it was decoded.
type Decoded = (VideoFrame, Option<Vec<bool>>, Instant);

impl DecodeStage {
    /// Decodes frames into `frames` (dropping them when a live source runs ahead) after
    /// sending what the container declares to `info`; returns the damage seen.
    fn run(
        self,
        info: Sender<StreamInfo>,
        selection: Receiver<Option<Selection>>,
        frames: Sender<Decoded>,
    ) -> Result<Vec<(u64, String)>> {
        let mut decoder = Decoder::open(&self.source, &self.open)?;
        let _ = info.send(StreamInfo {
            declared: decoder.declared_frames,
            size: decoder.declared_size(),
            time_base: decoder.time_base(),
            rate: decoder.frame_rate,
            rotation: decoder.display_rotation,
        });
        if let Some(r) = decoder.display_rotation {
            tracing::warn!(source = %crate::media::video::redacted(&self.source), rotation_degrees = r, "the container asks players to show the picture rotated; flat360 flattens it as coded and records the rotation with each output");
        }
        // The views' choice of frames, once they are resolved (none when they could not be
        // before the first frame: then every frame is decoded and the remap stage chooses).
        if let Ok(Some(sel)) = selection.recv() {
            decoder.select(sel);
        }
        let mut size = None;
        while self.max_frames.is_none_or(|m| decoder.frames_decoded() < m) && !self.stop.is_stopped() {
            let (f, wanted) = match decoder.next_item()? {
                None => break,
                Some(Item::Decoded(f, wanted)) => (f, wanted),
                Some(Item::Skipped(k)) => {
                    self.skipped.fetch_add(1, Ordering::Relaxed);
                    if let Some(tx) = &self.dropped_hashes {
                        let _ = tx.send(Hashed::packet(&k));
                    }
                    continue;
                }
            };
            if let Some(s) = &self.stats {
                s.frames_in.fetch_add(1, Ordering::Relaxed);
            }
            let fs = (f.width(), f.height());
            if *size.get_or_insert(fs) != fs {
                decoder.damage.push(crate::media::video::Damage {
                    at_frame: f.index,
                    reason: format!("frame size changed to {}x{}; the rest is not processed", fs.0, fs.1),
                });
                break;
            }
            if self.live && f.index > 0 {
                match frames.try_send((f, wanted, Instant::now())) {
                    Ok(()) => {}
                    Err(crossbeam_channel::TrySendError::Full((f, _, _))) => {
                        if let Some(tx) = &self.dropped_hashes {
                            let _ = tx.send(Hashed::of(&f));
                        }
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                        if let Some(s) = &self.stats {
                            s.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Err(crossbeam_channel::TrySendError::Disconnected(_)) => break,
                }
            } else if frames.send((f, wanted, Instant::now())).is_err() {
                break;
            }
        }
        Ok(decoder.damage.iter().map(|d| (d.at_frame, d.reason.clone())).collect())
    }
}

/// The input camera and the views for frames of `w` × `h`.
fn resolve_views(job: &VideoJob<'_>, w: u32, h: u32) -> Result<(Camera, Vec<VideoView>)> {
    let camera = (job.camera)(w, h)?;
    let views = (job.views)(&camera)?;
    Ok((camera, views))
}

/// The tables of `views` for frames seen by `camera`.
fn resolve_luts(job: &VideoJob<'_>, camera: &Camera, views: &[VideoView]) -> Result<Vec<YuvLuts>> {
    use rayon::prelude::*;
    views.par_iter().map(|v| yuv_luts(job.cache, camera, &v.plan)).collect()
}

/// The input camera, the views and their tables for frames of `w` × `h`.
fn resolve(job: &VideoJob<'_>, w: u32, h: u32) -> Result<(Camera, Vec<VideoView>, Vec<YuvLuts>)> {
    let (camera, views) = resolve_views(job, w, h)?;
    let luts = resolve_luts(job, &camera, &views)?;
    Ok((camera, views, luts))
}

/// Which frames the views want, with the job's own `every`.
fn selection_of(job: &VideoJob<'_>, views: &[VideoView]) -> Selection {
    Selection::new(views.iter().map(|v| v.plan.every).collect(), job.every)
}

/// The body every output record of view `v` shares: the resolved camera and view, the
/// tables' digests and the recipe that reproduces a still.
fn record_base(job: &VideoJob<'_>, camera: &Camera, v: &VideoView, luts: &YuvLuts) -> body::Output {
    let (format, quality) = match &v.sink {
        Sink::Images { format, quality, .. } => (json_of(format), json_of(quality)),
        _ => (Value::Null, Value::Null),
    };
    body::Output {
        camera: Some(json_of(camera)),
        plan: Some(json_of(&v.plan)),
        // The tables' digests are for the records; without a ledger they are not needed.
        lut_sha256: Some(job.ledger.as_ref().map(|_| luts.luma.sha256())),
        chroma_lut_sha256: Some(job.ledger.as_ref().map(|_| luts.chroma.sha256())),
        recipe: Some(body::Recipe::FlattenVideoFrame(body::FrameRecipe {
            input: recipe_input(&job.source),
            frame: None,
            camera: job.camera_spec.clone(),
            view: v.spec.clone(),
            format,
            quality,
        })),
        ..body::Output::of_view(v.plan.name.clone())
    }
}

fn json_of<T: serde::Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap_or_default()
}

/// A recipe's input: a recording's path; a stream's URL without its password, marked as not
/// reproducible from a file (a live stream is not kept).
fn recipe_input(source: &str) -> body::RecipeInput {
    if crate::media::video::is_url(source) {
        body::RecipeInput::stream(source)
    } else {
        body::RecipeInput::file(Path::new(source), None)
    }
}

fn progress_bar(declared: u64) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(declared);
    b.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {pos}/{len} frames {per_sec} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b
}

fn joined<T>(h: std::thread::ScopedJoinHandle<'_, Result<T>>, stage: &str) -> Result<T> {
    h.join().unwrap_or_else(|_| Err(Error::Internal(format!("the {stage} thread failed"))))
}

/// Runs a video job to the end of the source.
pub fn run(job: VideoJob<'_>) -> Result<VideoSummary> {
    let dropped = Arc::new(AtomicU64::new(0));
    let skipped = Arc::new(AtomicU64::new(0));
    let stage = DecodeStage {
        source: job.source.clone(),
        open: job.open.clone(),
        max_frames: job.max_frames,
        stop: job.stop.clone().unwrap_or_default(),
        live: job.live,
        dropped: dropped.clone(),
        skipped: skipped.clone(),
        stats: job.stats.clone(),
        dropped_hashes: None,
    };
    // Drained by the remap stage at every frame, so it holds only the frames between two
    // decoded ones.
    let (drop_tx, drop_rx) = crossbeam_channel::unbounded::<Hashed>();
    let logged = job.frames.is_some() && job.ledger.is_some();
    let stage = DecodeStage { dropped_hashes: logged.then_some(drop_tx), ..stage };
    let mut summary = VideoSummary::default();
    // The views live outside the thread scope so the writer threads can borrow them.
    let views_cell: std::sync::OnceLock<Vec<VideoView>> = std::sync::OnceLock::new();
    std::thread::scope(|s| -> Result<()> {
        let (itx, irx) = bounded::<StreamInfo>(1);
        let (stx, srx) = bounded::<Option<Selection>>(1);
        let (ftx, frx) = bounded::<Decoded>(if job.live { LIVE_QUEUE } else { QUEUE });
        // Decode stage: the decoder lives on its own thread (FFmpeg's scaler is not Send).
        let decode = s.spawn(move || stage.run(itx, srx, ftx));
        // The views are resolved for the size the stream declares, and the decoder told which
        // frames they want; their tables are fetched while it works on its first frames. The
        // first frame confirms the size (or they are fetched again).
        let info = irx.recv().ok();
        let early_views = match info.as_ref().map(|i| i.size) {
            Some((w, h)) if w > 0 && h > 0 => resolve_views(&job, w, h).ok().map(|r| ((w, h), r)),
            _ => None,
        };
        let _ = stx.send(early_views.as_ref().map(|(_, (_, v))| selection_of(&job, v)));
        let early = early_views.and_then(|(size, (camera, views))| {
            let luts = resolve_luts(&job, &camera, &views).ok()?;
            Some((size, (camera, views, luts)))
        });
        let (Some(info), Ok((first, first_wanted, first_at))) = (info, frx.recv()) else {
            drop(frx);
            joined(decode, "decoder")?;
            return Err(Error::decode(PathBuf::from(&job.source), "no frame could be decoded"));
        };
        summary.declared_frames = info.declared;
        let (camera, resolved, luts) = match early {
            Some((size, r)) if size == (first.width(), first.height()) => r,
            _ => resolve(&job, first.width(), first.height())?,
        };
        let views: &Vec<VideoView> = views_cell.get_or_init(|| resolved);
        let bgs: Vec<[u8; 3]> = views.iter().map(|v| background_yuv(v.plan.background, first.full_range)).collect();
        let bar = job.progress.then(|| progress_bar(info.declared));

        // Encode stages, one per view.
        let mut senders = Vec::new();
        let mut sinks = Vec::new();
        for (v, l) in views.iter().zip(&luts) {
            let (tx, rx) = bounded::<Rendered>(QUEUE);
            senders.push(tx);
            let mut base = record_base(&job, &camera, v, l);
            base.display_rotation = info.rotation;
            let (ledger, stats) = (job.ledger.clone(), job.stats.clone());
            sinks.push(s.spawn(move || sink_thread(v, rx, ledger, (base, info.time_base, info.rate), stats)));
        }
        // Remap stage (this thread; each remap runs on rayon).
        let frames = std::iter::once((first, first_wanted, first_at)).chain(frx.iter());
        let remapped =
            remap_frames(&job, views, (&luts, &bgs), &senders, (frames, &drop_rx), bar.as_ref(), &mut summary);
        drop(frx);
        drop(senders);
        if let Some(b) = bar {
            b.finish_and_clear();
        }
        let mut sink_err = None;
        for h in sinks {
            match joined(h, "writer") {
                Ok(n) => summary.outputs += n,
                Err(e) => sink_err = sink_err.or(Some(e)),
            }
        }
        // A writer's own error explains a remap stage's "writer stopped".
        let mut first_err = sink_err.or(remapped.err());
        match joined(decode, "decoder") {
            Ok(damage) => summary.damage = damage,
            Err(e) => first_err = first_err.or(Some(e)),
        }
        first_err.map_or(Ok(()), Err)
    })?;
    summary.dropped = dropped.load(Ordering::Relaxed);
    summary.skipped = skipped.load(Ordering::Relaxed);
    summary.frames += summary.skipped;
    let declared = summary.declared_frames;
    if declared > 0 && summary.frames < declared && job.max_frames.is_none() {
        summary.damage.push((
            summary.frames,
            format!("the container declares {declared} frames, {} were decoded", summary.frames),
        ));
    }
    Ok(summary)
}

/// Remaps every frame into its views and hands them to the writers; stops at the first error.
fn remap_frames(
    job: &VideoJob<'_>,
    views: &[VideoView],
    (luts, bgs): (&[YuvLuts], &[[u8; 3]]),
    senders: &[Sender<Rendered>],
    (decoded, dropped): (impl Iterator<Item = Decoded>, &Receiver<Hashed>),
    bar: Option<&indicatif::ProgressBar>,
    summary: &mut VideoSummary,
) -> Result<()> {
    let mut frames = job
        .frames
        .as_ref()
        .map(|(prefix, n)| FrameLog::new(prefix.clone(), &job.source, job.source_sha256.as_deref(), *n));
    let mut pending: std::collections::VecDeque<Hashed> = std::collections::VecDeque::new();
    let mut own = selection_of(job, views);
    let mut clock = StreamClock::new(Instant::now());
    for (f, wanted, decoded_at) in decoded {
        summary.frames += 1;
        // A live frame was available when the stream's clock says; a recording's when decoded.
        let available = if job.live { clock.available(decoded_at, f.time) } else { decoded_at };
        if let Some(b) = bar {
            b.inc(1);
        }
        // Frames dropped before this one were decoded too: committed in their place (a frame
        // is dropped when the queue is full, so the queued ones before it come first).
        if let (Some(l), Some(log)) = (&job.ledger, frames.as_mut()) {
            pending.extend(dropped.try_iter());
            while pending.front().is_some_and(|h| h.index < f.index) {
                if let Some(h) = pending.pop_front() {
                    log.push_hash(&h, l)?;
                }
            }
        }
        let wanted = wanted.unwrap_or_else(|| own.choose(f.index, f.time, f.key));
        process_frame(job, views, (luts, bgs), senders, (&f, &wanted, available), frames.as_mut(), summary)?;
    }
    match (&job.ledger, frames.as_mut()) {
        (Some(l), Some(log)) => {
            pending.extend(dropped.try_iter());
            for h in pending {
                log.push_hash(&h, l)?;
            }
            log.commit(l)
        }
        _ => Ok(()),
    }
}

fn process_frame(
    job: &VideoJob<'_>,
    views: &[VideoView],
    (luts, bgs): (&[YuvLuts], &[[u8; 3]]),
    senders: &[Sender<Rendered>],
    (f, wanted, available): (&VideoFrame, &[bool], Instant),
    frames: Option<&mut FrameLog>,
    summary: &mut VideoSummary,
) -> Result<()> {
    // The frame's hash is computed beside its views, and committed (which may wait for a
    // segment's sidecar to be durable) only once they are on their way to the writers: the
    // ledger's work is never on the path between a decoded frame and its views.
    let log = job.ledger.as_ref().zip(frames);
    let wanted: Vec<usize> = (0..views.len()).filter(|&k| wanted.get(k).copied().unwrap_or(false)).collect();
    let args: Vec<(&YuvLuts, [u8; 3])> = wanted.iter().map(|&k| (&luts[k], bgs[k])).collect();
    let (hashed, planes) = rayon::join(
        || log.is_some().then(|| Hashed::of(f)),
        || if args.is_empty() { Ok(Vec::new()) } else { render_yuv(f, &args) },
    );
    let commit = |hashed: Option<Hashed>| match (log, hashed) {
        (Some((l, log)), Some(h)) => log.push_hash(&h, l),
        _ => Ok(()),
    };
    // The frame's lag ends when its views are on their way (or when it is known no view wants it).
    let lagged = || {
        if let Some(s) = &job.stats {
            let now = Instant::now();
            s.lag.record(now.saturating_duration_since(available), now);
        }
    };
    if wanted.is_empty() {
        lagged();
        return commit(hashed);
    }
    let planes = planes?;
    summary.processed += 1;
    if let Some(s) = &job.stats {
        s.frames_out.fetch_add(1, Ordering::Relaxed);
    }
    for (k, p) in wanted.into_iter().zip(planes) {
        let r = Rendered { index: f.index, pts: f.pts.unwrap_or(f.index as i64), planes: p, full_range: f.full_range };
        senders[k]
            .send(r)
            .map_err(|_| Error::Internal(format!("view '{}': its writer stopped", views[k].plan.name)))?;
    }
    lagged();
    commit(hashed)
}

/// The background colour in the frame's YUV levels (BT.601).
pub fn background_yuv(rgb: [u8; 3], full_range: bool) -> [u8; 3] {
    let [r, g, b] = rgb.map(|c| c as f64);
    let y = 0.299 * r + 0.587 * g + 0.114 * b;
    let u = 128.0 + (b - y) * 0.564;
    let v = 128.0 + (r - y) * 0.713;
    let (y, u, v) = if full_range {
        (y, u, v)
    } else {
        (16.0 + y * 219.0 / 255.0, 128.0 + (u - 128.0) * 224.0 / 255.0, 128.0 + (v - 128.0) * 224.0 / 255.0)
    };
    [y, u, v].map(|c| c.round().clamp(0.0, 255.0) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_names_are_text_and_patterns_are_parsed() {
        let p = |s: &str| FrameNames::pattern(Path::new(s));
        assert_eq!(p("out_%06d.png").unwrap().path(42), PathBuf::from("out_000042.png"));
        assert_eq!(p("d/f%d.jpg").unwrap().path(7), PathBuf::from("d/f7.jpg"));
        assert_eq!(p("v_{index}.png").unwrap().path(3), PathBuf::from("v_000003.png"));
        assert_eq!(p("o%ut/cam 50%%_%04d.png").unwrap().path(5), PathBuf::from("o%ut/cam 50%_0005.png"));
        for bad in ["out.png", "cam 50%.png", "a_%d_%d.png", "x%s.png"] {
            assert!(p(bad).is_err(), "{bad}");
        }
        let n = FrameNames::Numbered { dir: PathBuf::from("o%ut"), stem: "cam 50%_%06d".into(), ext: "png" };
        assert_eq!(n.path(1), PathBuf::from("o%ut/cam 50%_%06d_000001.png"));
        assert_ne!(n.path(1), n.path(2));
    }

    #[test]
    fn black_is_black_in_both_ranges() {
        assert_eq!(background_yuv([0, 0, 0], false), [16, 128, 128]);
        assert_eq!(background_yuv([0, 0, 0], true), [0, 128, 128]);
    }
}
