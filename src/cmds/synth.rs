//! `flat360 synth`: renders the synthetic test room into any camera model, with a JSON file
//! of its known points (pole feet and tops, tripod feet) and where they appear in the image.

use super::args::{parse_array, parse_list, parse_size, CameraArgs};
use crate::config::ProjectionKind;
use crate::error::{Error, Result};
use crate::geometry::Vec3;
use crate::media::still;
use crate::synth::{Pole, Scene};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `synth`.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Output image (.png, .jpg, .tif).
    #[arg(short, long, value_name = "OUTPUT")]
    pub output: PathBuf,
    /// Image size [default: by projection, e.g. 2048x1024 for equirect].
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// Height of the lens centre above the floor, cm.
    #[arg(long, value_name = "CM", default_value_t = 150.0, allow_negative_numbers = true)]
    pub camera_height: f64,
    /// Camera position on the floor plan, cm (x right, z forward).
    #[arg(long, value_name = "X,Z", value_parser = parse_array::<2>, allow_negative_numbers = true)]
    pub camera_pos: Option<[f64; 2]>,
    /// Room width, depth and height, cm.
    #[arg(long, value_name = "W,D,H", value_parser = parse_array::<3>)]
    pub room: Option<[f64; 3]>,
    /// A pole at X,Z of height H (cm), optionally radius R; repeatable [default: three poles].
    #[arg(long = "pole", value_name = "X,Z,H[,R]", value_parser = parse_pole, allow_negative_numbers = true)]
    pub poles: Vec<Pole>,
    /// No poles at all.
    #[arg(long)]
    pub no_poles: bool,
    /// Leg spacing of a tripod centred under the camera, cm.
    #[arg(long, value_name = "CM")]
    pub tripod_spacing: Option<f64>,
    /// Azimuth of the tripod's first leg, degrees.
    #[arg(long, value_name = "DEG", default_value_t = 0.0, allow_negative_numbers = true)]
    pub tripod_azimuth: f64,
    /// Rays per pixel along each axis.
    #[arg(long, value_name = "N", default_value_t = 2)]
    pub supersample: u32,
    /// Write the scene and its landmarks' pixel positions as JSON here.
    #[arg(long, value_name = "FILE")]
    pub scene_json: Option<PathBuf>,
    /// Camera options.
    #[command(flatten)]
    pub cam: CameraArgs,
}

fn parse_pole(s: &str) -> std::result::Result<Pole, String> {
    let n = s.split(',').count();
    let v = parse_list(s, if n == 4 { 4 } else { 3 })?;
    Ok(Pole { x: v[0], z: v[1], height: v[2], radius: v.get(3).copied().unwrap_or(4.0) })
}

/// Runs `synth`.
pub fn run(a: SynthArgs) -> Result<()> {
    if still::format_of(&a.output).is_none() {
        return Err(Error::param("--output", a.output.display(), "unknown image extension: use .png, .jpg or .tif"));
    }
    if !(1..=8).contains(&a.supersample) {
        return Err(Error::param("--supersample", a.supersample, "must be 1..=8"));
    }
    let spec = a.cam.spec();
    let [w, h] = a.size.unwrap_or(match spec.projection_kind() {
        ProjectionKind::Fisheye => [1024, 1024],
        ProjectionKind::DualFisheye => [1920, 960],
        ProjectionKind::Flat => [1280, 720],
        ProjectionKind::Cylindrical => [2048, 800],
        ProjectionKind::Equirect => [2048, 1024],
    });
    let camera = spec.build(w, h)?;
    let mut scene = Scene::default();
    if let Some(r) = &a.room {
        for (name, v) in ["width", "depth", "height"].iter().zip(r) {
            if !(v.is_finite() && *v > 0.0) {
                return Err(Error::param(format!("--room {name}"), v, "must be a positive number of cm"));
            }
        }
        scene.room_width = r[0];
        scene.room_depth = r[1];
        scene.room_height = r[2];
    }
    let [cx, cz] = a.camera_pos.unwrap_or([0.0, 0.0]);
    if !(a.camera_height.is_finite() && a.camera_height > 0.0 && a.camera_height < scene.room_height) {
        return Err(Error::param("--camera-height", a.camera_height, "must be above the floor and below the ceiling"));
    }
    if !(cx.abs() < scene.room_width / 2.0 && cz.abs() < scene.room_depth / 2.0) {
        return Err(Error::param("--camera-pos", format!("{cx},{cz}"), "must be inside the room"));
    }
    scene.camera = Vec3::new(cx, a.camera_height, cz);
    if a.no_poles {
        scene.poles.clear();
    } else if !a.poles.is_empty() {
        scene.poles = a.poles.clone();
    }
    for p in &scene.poles {
        if !(p.height > 0.0 && p.radius > 0.0 && p.x.is_finite() && p.z.is_finite()) {
            return Err(Error::param(
                "--pole",
                format!("{},{},{},{}", p.x, p.z, p.height, p.radius),
                "needs a position, and a positive height and radius",
            ));
        }
    }
    if let Some(s) = a.tripod_spacing {
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::param("--tripod-spacing", s, "must be a positive number of cm"));
        }
    }
    scene.tripod_spacing = a.tripod_spacing;
    scene.tripod_azimuth = a.tripod_azimuth;

    let img = scene.render(&camera, a.supersample);
    still::write(&a.output, &img, 95)?;
    if let Some(path) = &a.scene_json {
        let doc = serde_json::json!({
            "image": a.output,
            "width": w,
            "height": h,
            "camera": spec,
            "scene": scene,
            "tripod_foot_distance": scene.tripod_foot_distance(),
            "landmarks": scene.landmarks(&camera),
        });
        let text =
            serde_json::to_string_pretty(&doc).map_err(|e| Error::Internal(format!("landmarks as JSON: {e}")))?;
        still::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
