//! `flat360 extract`: one frame of a recording — a suspect's frame — exactly as decoded and
//! flattened into the views the examiner asks for, with its provenance.

use crate::config::{CameraSpec, Config, ViewPlan, ViewSpec};
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::media::still;
use crate::media::video::VideoFrame;
use crate::media::video::{frame_at, to_rgb, FrameTarget};
use crate::pipeline::frames::frame_record;
use crate::pipeline::reproduce::frame_recipe;
use crate::pipeline::{flatten_video_frame, FlatView};
use crate::provenance::body::{Extract, Output};
use crate::provenance::{absolute, keys, Ledger};
use crate::remap::LutCache;
use crate::remap::Plane;
use clap::Args;
use std::path::Path;
use std::path::PathBuf;

/// Arguments of `extract`.
#[derive(Debug, Args)]
pub struct ExtractArgs {
    /// The recording.
    pub video: PathBuf,
    /// Which frame: HH:MM:SS.mmm or seconds after the first frame (the frame shown at that
    /// time), frame:N (0-based), or pts:N (the stream's own timestamp).
    #[arg(long, value_name = "TIME|frame:N|pts:N")]
    pub at: FrameTarget,
    /// The configuration file.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// The camera in it.
    #[arg(long, value_name = "NAME")]
    pub camera: String,
    /// Where the frame and its views go.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Only these views (repeatable; default: all of the camera's views).
    #[arg(long = "view", value_name = "NAME")]
    pub views: Vec<String>,
    /// The ledger (default: the configuration's).
    #[arg(long, value_name = "FILE")]
    pub ledger: Option<PathBuf>,
    /// Sign checkpoints with this key (default: the configuration's signing_key).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
}

/// Runs `extract`.
pub fn run(a: ExtractArgs) -> Result<()> {
    let cfg = Config::load(&a.config)?;
    let cam = cfg.camera(&a.camera).cloned().ok_or_else(|| {
        let known: Vec<_> = cfg.camera.iter().filter_map(|c| c.name.clone()).collect();
        Error::param("--camera", &a.camera, format!("not in {} (cameras: {})", a.config.display(), known.join(", ")))
    })?;
    let specs = chosen_views(&a, &cam)?;
    if let Err(e) = std::fs::metadata(&a.video) {
        return Err(Error::io(&a.video, e));
    }
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let source = a.video.to_string_lossy().to_string();
    let frame = frame_at(&source, a.at)?;
    let rgb = to_rgb(&frame.planes, frame.full_range)?;
    let camera = cam.build(frame.width(), frame.height())?;
    let plans: Vec<ViewPlan> = specs
        .iter()
        .map(|v| {
            let name = v.name.clone().unwrap_or_default();
            v.build(&camera, &name).map_err(|e| e.in_context(&format!("view '{name}': ")))
        })
        .collect::<Result<_>>()?;
    let cache =
        LutCache::on_disk(cfg.daemon.cache_dir.clone().unwrap_or_else(|| std::env::temp_dir().join("flat360-cache")));
    let rendered = flatten_video_frame(&cache, &camera, &plans, &frame)?;

    let ledger_path = a.ledger.clone().or(cfg.daemon.ledger.clone());
    let key_path = a.signing_key.clone().or(cfg.daemon.signing_key.clone());
    let ledger = match &ledger_path {
        Some(p) => Some(Ledger::open(p, key_path.as_deref().map(keys::read_signing).transpose()?)?.0),
        None => None,
    };
    let nnnnnn = format!("{:06}", frame.index);
    let original = a.out.join(format!("frame_{nnnnnn}_original.png"));
    let written =
        Extracted { frame: &frame, rgb: &rgb, camera: &camera, plans: &plans, specs: &specs, rendered: &rendered };
    written.write(&a, &cam, &original, ledger)?;
    let pts = frame.pts.map(|p| format!("pts {p}, ")).unwrap_or_default();
    println!("frame {} ({pts}{}): {}", frame.index, FrameTarget::Seconds(frame.time), original.display());
    for p in &plans {
        println!("view {}: {}", p.name, a.out.join(format!("frame_{nnnnnn}_{}.png", p.name)).display());
    }
    if let Some(p) = ledger_path {
        println!("ledger: {}", p.display());
    }
    Ok(())
}

/// The views asked for with `--view` (default: all of the camera's).
fn chosen_views(a: &ExtractArgs, cam: &CameraSpec) -> Result<Vec<ViewSpec>> {
    if a.views.is_empty() {
        return Ok(cam.view.clone());
    }
    a.views
        .iter()
        .map(|n| {
            cam.view.iter().find(|v| v.name.as_deref() == Some(n)).cloned().ok_or_else(|| {
                let known: Vec<_> = cam.view.iter().filter_map(|v| v.name.clone()).collect();
                Error::param("--view", n, format!("camera '{}' has views: {}", a.camera, known.join(", ")))
            })
        })
        .collect()
}

/// One extracted frame and its rendered views, to be written and recorded.
struct Extracted<'a> {
    frame: &'a VideoFrame,
    rgb: &'a Plane,
    camera: &'a Camera,
    plans: &'a [ViewPlan],
    specs: &'a [ViewSpec],
    rendered: &'a [FlatView],
}

impl Extracted<'_> {
    /// Writes the original and the views; with a ledger, records the input, the frame, the
    /// extraction and each file with its recipe.
    fn write(&self, a: &ExtractArgs, cam: &CameraSpec, original: &Path, mut ledger: Option<Ledger>) -> Result<()> {
        let (frame, rgb, camera, plans, specs, rendered) =
            (self.frame, self.rgb, self.camera, self.plans, self.specs, self.rendered);
        let nnnnnn = format!("{:06}", frame.index);
        let original_bytes = still::encode(rgb, crate::config::OutputFormat::Png, 95)?;
        match ledger.as_mut() {
            Some(l) => {
                let (_, input_sha) = l.record_input(&a.video, "extract")?;
                l.append(frame_record(frame))?;
                l.append(Extract {
                    at: serde_json::to_value(a.at).unwrap_or_default(),
                    frame: frame.index,
                    camera: Some(a.camera.clone()),
                    config: absolute(&a.config).to_string_lossy().into_owned(),
                    ..Extract::default()
                })?;
                let recipe = |view: Option<&ViewSpec>| frame_recipe(&a.video, &input_sha, frame.index, cam, view);
                let untouched = Output {
                    frame: Some(frame.index),
                    frame_sha256: Some(frame.sha256().into()),
                    recipe: Some(recipe(None)),
                    ..Output::of_view("original")
                };
                l.publish(original, &original_bytes, untouched)?;
                for ((plan, spec), r) in plans.iter().zip(specs).zip(rendered) {
                    let path = a.out.join(format!("frame_{nnnnnn}_{}.png", plan.name));
                    let bytes = still::encode(&r.rgb, crate::config::OutputFormat::Png, 95)?;
                    let body = Output {
                        frame: Some(frame.index),
                        lut_sha256: Some(Some(r.luts.luma.sha256())),
                        chroma_lut_sha256: Some(Some(r.luts.chroma.sha256())),
                        camera: Some(serde_json::to_value(camera).unwrap_or_default()),
                        plan: Some(serde_json::to_value(plan).unwrap_or_default()),
                        recipe: Some(recipe(Some(spec))),
                        ..Output::of_view(plan.name.clone())
                    };
                    l.publish(&path, &bytes, body)?;
                }
            }
            None => {
                still::write_atomic(original, &original_bytes)?;
                for (plan, r) in plans.iter().zip(rendered) {
                    still::write(&a.out.join(format!("frame_{nnnnnn}_{}.png", plan.name)), &r.rgb, 95)?;
                }
            }
        }
        if let Some(l) = ledger {
            l.close()?;
        }
        Ok(())
    }
}
