//! `flat360 flatten`: one input image to one view (options on the command line), or to every
//! view of a configured camera (`--config FILE --camera NAME --out DIR`).

use super::args::{CameraArgs, ViewArgs};
use crate::config::{CameraSpec, Config, OutputFormat, ViewPlan, ViewSpec};
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::media::still;
use crate::media::video::{self, VideoCodec};
use crate::pipeline::frames::DEFAULT_SEGMENT_FRAMES;
use crate::pipeline::render_views;
use crate::pipeline::reproduce::still_recipe;
use crate::pipeline::{
    self,
    video::{FrameNames, Sink, VideoJob, VideoSummary, VideoView},
};
use crate::provenance::body::{Damage, ErrorRecord, Frame, Input, Output, Summary};
use crate::provenance::LedgerWriter;
use crate::provenance::Sha256;
use crate::provenance::{absolute, keys, Ledger};
use crate::remap::LutCache;
use crate::remap::Plane;
use clap::Args;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Arguments of `flatten`.
#[derive(Debug, Args)]
pub struct FlattenArgs {
    /// The 360° image (JPEG, PNG or TIFF).
    pub input: PathBuf,
    /// Output image; the format follows the extension (.png, .jpg, .tif).
    #[arg(short, long, value_name = "OUTPUT")]
    pub output: Option<PathBuf>,
    /// Take the camera and its views from this configuration file.
    #[arg(long, value_name = "FILE", requires = "camera")]
    pub config: Option<PathBuf>,
    /// The camera of the configuration file.
    #[arg(long, value_name = "NAME", requires = "config")]
    pub camera: Option<String>,
    /// With --config: write each view to DIR/<view>.<ext>.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Flatten but write nothing (a benchmark aid).
    #[arg(long)]
    pub discard: bool,
    /// JPEG quality, 1–100.
    #[arg(long, value_name = "Q")]
    pub quality: Option<u8>,
    /// Remap-table cache folder [default: $XDG_CACHE_HOME/flat360 or ~/.cache/flat360].
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Keep remap tables in memory only.
    #[arg(long)]
    pub no_cache: bool,
    /// Append provenance records (input, frame, outputs with their recipes) to this ledger.
    #[arg(long, value_name = "FILE")]
    pub ledger: Option<PathBuf>,
    /// Sign the ledger's checkpoints with this Ed25519 key (from `flat360 keygen`).
    #[arg(long, value_name = "FILE", requires = "ledger")]
    pub signing_key: Option<PathBuf>,
    /// Video: flatten every Nth frame only.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub every: u64,
    /// Video: stop after this many frames (for live streams).
    #[arg(long, value_name = "N")]
    pub max_frames: Option<u64>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Network sources: give up when no data arrives for this many seconds.
    #[arg(long, value_name = "SECS", default_value_t = 10)]
    pub timeout: u32,
    /// Camera options.
    #[command(flatten)]
    pub cam: CameraArgs,
    /// View options.
    #[command(flatten)]
    pub view: ViewArgs,
}

/// The default remap-table cache folder.
pub fn default_cache_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("FLAT360_CACHE_DIR") {
        return Some(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(d).join("flat360"));
    }
    std::env::var_os("HOME").filter(|d| !d.is_empty()).map(|h| PathBuf::from(h).join(".cache").join("flat360"))
}

fn check_output_dir(path: &Path, field: &str) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(Error::param(field, path.display(), format!("folder {} does not exist", dir.display())));
    }
    Ok(())
}

/// Runs `flatten`.
pub fn run(a: FlattenArgs) -> Result<()> {
    let input_str = a.input.to_string_lossy().to_string();
    if video::is_url(&input_str) || video::is_video_path(&a.input) {
        return run_video(a);
    }
    // Decide what to write before doing any work, so a bad output fails fast.
    let target = match (&a.config, &a.output, &a.out, a.discard) {
        (_, _, _, true) => Target::Nothing,
        (None, Some(o), None, false) => {
            if still::format_of(o).is_none() {
                return Err(Error::param(
                    "--output",
                    o.display(),
                    "unknown output extension: use .png, .jpg, .jpeg, .tif or .tiff",
                ));
            }
            check_output_dir(o, "--output")?;
            Target::One(o.clone())
        }
        (None, None, _, false) => return Err(Error::param("--output", "missing", "give -o OUTPUT (or --discard)")),
        (None, Some(_), Some(_), _) => {
            return Err(Error::param("--out", "given", "--out DIR goes with --config; use -o OUTPUT"))
        }
        (Some(_), _, Some(d), false) => {
            std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
            Target::Dir(d.clone())
        }
        (Some(_), _, None, false) => {
            return Err(Error::param("--out", "missing", "with --config give --out DIR (or --discard)"))
        }
    };
    if let Some(q) = a.quality {
        if !(1..=100).contains(&q) {
            return Err(Error::param("--quality", q, "must be 1..=100"));
        }
    }

    let src = still::read(&a.input)?;
    let (camera_spec, view_specs, config_cache_dir) = resolve_specs(&a)?;
    let camera = camera_spec.build(src.width, src.height)?;
    let plans = build_plans(&camera, &view_specs)?;
    let cache = open_cache(&a, config_cache_dir);
    let mut ledger = match &a.ledger {
        Some(path) => {
            let key = a.signing_key.as_deref().map(keys::read_signing).transpose()?;
            Some(Ledger::open(path, key)?.0)
        }
        None => None,
    };
    let result =
        render_and_write(&a, &cache, &camera_spec, &camera, &view_specs, &plans, &src, &target, ledger.as_mut());
    if let Some(mut l) = ledger {
        if let Err(e) = &result {
            l.append(ErrorRecord {
                command: Some("flatten".into()),
                input: Some(absolute(&a.input).to_string_lossy().into_owned()),
                error: e.to_string(),
            })?;
        }
        l.close()?;
    }
    result
}

/// The camera and view specifications from the configuration file or the command line, and
/// the configuration's cache folder.
fn resolve_specs(a: &FlattenArgs) -> Result<(CameraSpec, Vec<ViewSpec>, Option<PathBuf>)> {
    let mut config_cache_dir = None;
    let (camera_spec, view_specs) = match (&a.config, &a.camera) {
        (Some(path), Some(name)) => {
            if a.cam.any() || a.view.any() {
                return Err(Error::param(
                    "--config",
                    path.display(),
                    "camera and view options come from the file; drop them from the command line",
                ));
            }
            let cfg = Config::load(path)?;
            let cam = cfg.camera(name).cloned().ok_or_else(|| {
                let known: Vec<_> = cfg.camera.iter().filter_map(|c| c.name.clone()).collect();
                Error::param("--camera", name, format!("not in {} (cameras: {})", path.display(), known.join(", ")))
            })?;
            if cam.view.is_empty() {
                return Err(Error::param("--camera", name, "has no [[camera.view]] in the configuration"));
            }
            let views = cam.view.clone();
            config_cache_dir = cfg.daemon.cache_dir.clone();
            (cam, views)
        }
        _ => (a.cam.spec(), vec![a.view.spec()]),
    };
    Ok((camera_spec, view_specs, config_cache_dir))
}

fn build_plans(camera: &Camera, view_specs: &[ViewSpec]) -> Result<Vec<ViewPlan>> {
    let mut plans: Vec<ViewPlan> = Vec::new();
    for (i, v) in view_specs.iter().enumerate() {
        let default = if view_specs.len() == 1 { "view".to_string() } else { format!("view{i}") };
        let ctx = v.name.as_ref().map(|n| format!("view '{n}': ")).unwrap_or_default();
        plans.push(v.build(camera, &default).map_err(|e| e.in_context(&ctx))?);
    }
    Ok(plans)
}

fn open_cache(a: &FlattenArgs, config_cache_dir: Option<PathBuf>) -> LutCache {
    match (a.cache_dir.clone().or(config_cache_dir), a.no_cache) {
        (_, true) => LutCache::in_memory(),
        (Some(d), false) => LutCache::on_disk(d),
        (None, false) => default_cache_dir().map(LutCache::on_disk).unwrap_or_else(LutCache::in_memory),
    }
}

/// Where `flatten` writes.
enum Target {
    One(PathBuf),
    Dir(PathBuf),
    Nothing,
}

#[allow(clippy::too_many_arguments)]
fn render_and_write(
    a: &FlattenArgs,
    cache: &LutCache,
    camera_spec: &CameraSpec,
    camera: &Camera,
    view_specs: &[ViewSpec],
    plans: &[ViewPlan],
    src: &Plane,
    target: &Target,
    mut ledger: Option<&mut Ledger>,
) -> Result<()> {
    let mut input_sha = String::new();
    if let Some(l) = ledger.as_deref_mut() {
        let (_, sum) = l.record_input(&a.input, "flatten")?;
        input_sha = sum;
        l.append(Frame {
            index: 0,
            width: src.width as u64,
            height: src.height as u64,
            pixel_format: "rgb24".into(),
            sha256: Sha256::of(&src.data),
            ..Frame::default()
        })?;
    }
    let rendered = render_views(cache, camera, plans, src)?;
    for ((plan, spec), r) in plans.iter().zip(view_specs).zip(&rendered) {
        tracing::debug!(view = %plan.name, lut = ?r.origin, bytes_per_pixel = r.lut.bytes_per_pixel(), "rendered");
        let quality = a.quality.unwrap_or(plan.quality);
        let path = match target {
            Target::Nothing => continue,
            Target::One(path) => path.clone(),
            Target::Dir(dir) => {
                if !plan.output.is_still() {
                    return Err(Error::param(
                        format!("view '{}': output", plan.name),
                        format!("\"{}\"", plan.output.extension()),
                        "a still input gives still outputs: use png, jpeg or tiff",
                    ));
                }
                dir.join(format!("{}.{}", plan.name, plan.output.extension()))
            }
        };
        let format = still::format_of(&path).unwrap_or(plan.output);
        let bytes = still::encode(&r.plane, format, quality)?;
        match ledger.as_deref_mut() {
            None => still::write_atomic(&path, &bytes)?,
            Some(l) => {
                let recipe = still_recipe(&a.input, &input_sha, camera_spec, spec, format, quality);
                let body = Output {
                    frame: Some(0),
                    input_sha256: Some(input_sha.as_str().into()),
                    lut_sha256: Some(Some(r.lut.sha256())),
                    lut_bytes_per_pixel: Some(r.lut.bytes_per_pixel()),
                    camera: Some(serde_json::to_value(camera).unwrap_or_default()),
                    plan: Some(serde_json::to_value(plan).unwrap_or_default()),
                    recipe: Some(recipe),
                    ..Output::of_view(plan.name.clone())
                };
                l.publish(&path, &bytes, body)?;
            }
        }
    }
    Ok(())
}

/// Where a video view goes, from `-o`, `--out DIR` or `--discard`.
fn video_sink(a: &FlattenArgs, plan: &ViewPlan, stem: &str) -> Result<Sink> {
    if a.discard {
        return Ok(Sink::Discard);
    }
    let quality = a.quality.unwrap_or(plan.quality);
    if a.config.is_some() {
        let dir = a
            .out
            .as_ref()
            .ok_or_else(|| Error::param("--out", "missing", "with --config give --out DIR (or --discard)"))?;
        let vdir = dir.join(&plan.name);
        std::fs::create_dir_all(&vdir).map_err(|e| Error::io(&vdir, e))?;
        return Ok(match plan.output {
            OutputFormat::Mp4 => {
                Sink::Video { path: vdir.join(format!("{stem}.mp4")), codec: VideoCodec::H264, segment_frames: None }
            }
            OutputFormat::Mkv => {
                Sink::Video { path: vdir.join(format!("{stem}.mkv")), codec: VideoCodec::Ffv1, segment_frames: None }
            }
            f => Sink::Images {
                names: FrameNames::Numbered { dir: vdir, stem: stem.to_string(), ext: f.extension() },
                format: f,
                quality,
            },
        });
    }
    let o = a.output.as_ref().ok_or_else(|| Error::param("--output", "missing", "give -o OUTPUT (or --discard)"))?;
    check_output_dir(o, "--output")?;
    let ext = o.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match OutputFormat::parse(&ext) {
        Some(OutputFormat::Mp4) => Ok(Sink::Video { path: o.clone(), codec: VideoCodec::H264, segment_frames: None }),
        Some(OutputFormat::Mkv) => Ok(Sink::Video { path: o.clone(), codec: VideoCodec::Ffv1, segment_frames: None }),
        Some(f) => Ok(Sink::Images { names: FrameNames::pattern(o)?, format: f, quality }),
        None => Err(Error::param(
            "--output",
            o.display(),
            "unknown output extension: use .mp4, .mkv or an image pattern such as out_%06d.png",
        )),
    }
}

/// `flatten` of a video file or stream.
fn run_video(a: FlattenArgs) -> Result<()> {
    if let Some(q) = a.quality {
        if !(1..=100).contains(&q) {
            return Err(Error::param("--quality", q, "must be 1..=100"));
        }
    }
    if a.every == 0 {
        return Err(Error::param("--every", 0, "must be at least 1"));
    }
    let source = a.input.to_string_lossy().to_string();
    if !video::is_url(&source) {
        if let Err(e) = std::fs::metadata(&a.input) {
            return Err(Error::io(&a.input, e));
        }
    }
    let (camera_spec, view_specs, cache_dir) = resolve_specs(&a)?;
    let cache = open_cache(&a, cache_dir);
    let stem = a.input.file_stem().and_then(|s| s.to_str()).unwrap_or("video").to_string();
    // Bad options fail before any decoding: resolve the views against a probe-sized camera.
    if let Ok(probe) = camera_spec.build(3840, 1920) {
        for plan in build_plans(&probe, &view_specs)? {
            video_sink(&a, &plan, &stem)?;
        }
    }
    let first_frame_camera = |w: u32, h: u32| camera_spec.build(w, h);
    let make_views = |camera: &Camera| -> Result<Vec<VideoView>> {
        build_plans(camera, &view_specs)?
            .into_iter()
            .zip(&view_specs)
            .map(|(plan, spec)| {
                Ok(VideoView {
                    sink: video_sink(&a, &plan, &stem)?,
                    spec: serde_json::to_value(spec).unwrap_or_default(),
                    plan,
                })
            })
            .collect()
    };
    let (writer, source_sha256) = video_ledger(&a, &source)?.unzip();
    let job = VideoJob {
        source: source.clone(),
        camera: &first_frame_camera,
        camera_spec: serde_json::to_value(&camera_spec).unwrap_or_default(),
        views: &make_views,
        every: a.every,
        cache: &cache,
        ledger: writer.as_ref().map(|w| w.client()),
        progress: std::io::stderr().is_terminal() && !a.quiet,
        max_frames: a.max_frames,
        open: video::OpenOptions {
            timeout_s: Some(a.timeout),
            file: (!video::is_url(&source)).then(|| a.input.clone()),
        },
        stop: None,
        live: false,
        stats: None,
        frames: a.ledger.as_deref().map(|l| (frames_prefix(l, &a.input), DEFAULT_SEGMENT_FRAMES)),
        source_sha256: source_sha256.flatten(),
    };
    let result = pipeline::video::run(job);
    let damage = result.as_ref().ok().and_then(|s| judge(&a.input, s).err());
    if let Some(w) = writer {
        close_video_ledger(w, &source, result.as_ref().ok(), damage.as_ref().or(result.as_ref().err()))?;
    }
    match (result, damage) {
        (Err(e), _) | (Ok(_), Some(e)) => Err(e),
        (Ok(_), None) => Ok(()),
    }
}

/// Where the frame hashes of `input` go: beside the ledger, in `<ledger>.frames/`.
fn frames_prefix(ledger: &Path, input: &Path) -> PathBuf {
    let name = input.file_name().map(|n| n.to_os_string()).unwrap_or_else(|| "stream".into());
    let mut dir = ledger.as_os_str().to_os_string();
    dir.push(".frames");
    PathBuf::from(dir).join(name)
}

/// With `--ledger`, the ledger's writer, the input already recorded, and the recording's
/// SHA-256 (None for a stream).
fn video_ledger(a: &FlattenArgs, source: &str) -> Result<Option<(LedgerWriter, Option<String>)>> {
    let Some(path) = &a.ledger else { return Ok(None) };
    let key = a.signing_key.as_deref().map(keys::read_signing).transpose()?;
    let (mut l, _) = Ledger::open(path, key)?;
    let sha = if video::is_url(source) {
        l.append(Input { url: Some(video::redacted(source)), command: Some("flatten".into()), ..Input::default() })?;
        None
    } else {
        Some(l.record_input(&a.input, "flatten")?.1)
    };
    l.commit()?;
    Ok(Some((LedgerWriter::spawn(l), sha)))
}

/// A recording with damage is done only in part.
fn judge(input: &Path, summary: &VideoSummary) -> Result<()> {
    if summary.damage.is_empty() {
        tracing::info!(frames = summary.frames, outputs = summary.outputs, "flattened");
        return Ok(());
    }
    let list: Vec<String> = summary.damage.iter().take(10).map(|(f, r)| format!("frame {f}: {r}")).collect();
    Err(Error::Incomplete {
        path: input.to_path_buf(),
        reason: format!(
            "{} frames decoded, damage at {}{}",
            summary.frames,
            list.join("; "),
            if summary.damage.len() > 10 { "; …" } else { "" }
        ),
    })
}

/// Records what the job did and any error, then closes the ledger.
fn close_video_ledger(
    w: LedgerWriter,
    source: &str,
    summary: Option<&VideoSummary>,
    error: Option<&Error>,
) -> Result<()> {
    let client = w.client();
    if let Some(summary) = summary {
        client.append(Summary {
            input: source.to_string(),
            frames: summary.frames,
            processed: summary.processed,
            outputs: summary.outputs,
            damage: summary.damage.iter().map(|(f, r)| Damage { frame: *f, reason: r.clone() }).collect(),
        })?;
    }
    if let Some(e) = error {
        client.append(ErrorRecord {
            command: Some("flatten".into()),
            input: Some(source.to_string()),
            error: e.to_string(),
        })?;
    }
    w.close()
}
