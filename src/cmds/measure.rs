//! `flat360 measure`: the height of a person or object from clicks on one image, with its
//! one-sigma uncertainty (SPEC §3, §4).

use super::args::{parse_array, parse_pair, CameraArgs, ViewArgs};
use crate::config::CameraSpec;
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::measure::{annotate, measure, Click, Measurement, Reference, Request};
use crate::media::still;
use crate::provenance::{absolute, keys, Ledger};
use crate::remap::Plane;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `measure`.
#[derive(Debug, Args)]
pub struct MeasureArgs {
    /// The image the clicks were made on (its own pixel coordinates).
    pub image: PathBuf,
    /// Where the person touches the floor.
    #[arg(long, value_name = "U,V", value_parser = parse_pair)]
    pub feet: [f64; 2],
    /// The top of the head.
    #[arg(long, value_name = "U,V", value_parser = parse_pair)]
    pub head: [f64; 2],
    /// Reference: the lens centre's height above the floor.
    #[arg(long, value_name = "CM", allow_negative_numbers = true)]
    pub camera_height: Option<f64>,
    /// Reference: leg spacing of an equilateral tripod centred under the camera.
    #[arg(long, value_name = "CM", allow_negative_numbers = true, requires = "tripod_foot")]
    pub tripod_spacing: Option<f64>,
    /// Reference: one tripod leg tip's pixel.
    #[arg(long, value_name = "U,V", value_parser = parse_pair, requires = "tripod_spacing")]
    pub tripod_foot: Option<[f64; 2]>,
    /// Reference: where a vertical object of known height meets the floor.
    #[arg(long, value_name = "U,V", value_parser = parse_pair, requires_all = ["reference_top", "reference_height"])]
    pub reference_base: Option<[f64; 2]>,
    /// Reference: that object's top.
    #[arg(long, value_name = "U,V", value_parser = parse_pair, requires_all = ["reference_base", "reference_height"])]
    pub reference_top: Option<[f64; 2]>,
    /// Reference: that object's height.
    #[arg(long, value_name = "CM", allow_negative_numbers = true, requires_all = ["reference_base", "reference_top"])]
    pub reference_height: Option<f64>,
    /// One-sigma uncertainty of the reference length, in its unit.
    #[arg(long, value_name = "CM", default_value_t = 0.0, allow_negative_numbers = true)]
    pub reference_sigma: f64,
    /// A segment that is vertical in the world (door frame, stud), to level a tilted camera;
    /// repeatable.
    #[arg(long = "vertical", value_name = "U1,V1,U2,V2", value_parser = parse_array::<4>)]
    pub verticals: Vec<[f64; 4]>,
    /// Standard deviation of each click, pixels.
    #[arg(long, value_name = "PX", default_value_t = 1.0, allow_negative_numbers = true)]
    pub click_sigma: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write a picture of the measurement here (.png, .jpg).
    #[arg(long, value_name = "OUT")]
    pub annotate: Option<PathBuf>,
    /// Record the image, the clicks, the reference and the result in this ledger.
    #[arg(long, value_name = "FILE")]
    pub ledger: Option<PathBuf>,
    /// Sign the ledger's checkpoints with this Ed25519 key.
    #[arg(long, value_name = "FILE", requires = "ledger")]
    pub signing_key: Option<PathBuf>,
    /// Camera options (the image's projection).
    #[command(flatten)]
    pub cam: CameraArgs,
    /// For a flattened image: the view options it was made with (`--view flat --azimuth …`).
    #[command(flatten)]
    pub view: ViewArgs,
}

fn click(p: [f64; 2]) -> Click {
    Click { u: p[0], v: p[1] }
}

/// The camera of the clicked image: its camera options, or the view it was flattened as.
fn image_camera(a: &MeasureArgs, w: u32, h: u32) -> Result<Camera> {
    if a.view.kind.is_none() {
        if a.view.any() {
            return Err(Error::param("--view", "missing", "view options describe a flattened image: give --view too"));
        }
        return a.cam.spec().build(w, h);
    }
    if a.cam.any() {
        return Err(Error::param(
            "--view",
            a.view.kind.map(|k| k.name()).unwrap_or_default(),
            "give either camera options or view options, not both",
        ));
    }
    let mut spec = a.view.spec();
    match spec.size {
        Some([sw, sh]) if [sw, sh] != [w, h] => {
            return Err(Error::param("--size", format!("{sw}x{sh}"), format!("the image is {w}x{h}")));
        }
        _ => spec.size = Some([w, h]),
    }
    let dummy = CameraSpec::default().build(w.max(2), h.max(1))?;
    Ok(spec.build(&dummy, "image")?.camera)
}

/// The reference given on the command line (exactly one).
fn reference(a: &MeasureArgs) -> Result<Reference> {
    if !(a.reference_sigma.is_finite() && a.reference_sigma >= 0.0) {
        return Err(Error::param("--reference-sigma", a.reference_sigma, "must be zero or positive"));
    }
    match (a.camera_height, a.tripod_spacing, a.reference_height) {
        (Some(h), None, None) => Ok(Reference::CameraHeight { height: h, sigma: a.reference_sigma }),
        (None, Some(s), None) => Ok(Reference::Tripod {
            spacing: s,
            sigma: a.reference_sigma,
            foot: click(a.tripod_foot.unwrap_or([f64::NAN; 2])),
        }),
        (None, None, Some(h)) => Ok(Reference::Object {
            base: click(a.reference_base.unwrap_or([f64::NAN; 2])),
            top: click(a.reference_top.unwrap_or([f64::NAN; 2])),
            height: h,
            sigma: a.reference_sigma,
        }),
        (None, None, None) => Err(Error::param(
            "reference",
            "missing",
            "give --camera-height, --tripod-spacing with --tripod-foot, or --reference-base/--reference-top/--reference-height",
        )),
        _ => Err(Error::param("reference", "several", "give exactly one reference")),
    }
}

/// Runs `measure`.
pub fn run(a: MeasureArgs) -> Result<()> {
    let reference = reference(&a)?;
    if let Some(out) = &a.annotate {
        if still::format_of(out).is_none() {
            return Err(Error::param("--annotate", out.display(), "unknown image extension: use .png, .jpg or .tif"));
        }
    }
    let img = still::read(&a.image)?;
    let camera = image_camera(&a, img.width, img.height)?;
    let req = Request {
        feet: click(a.feet),
        head: click(a.head),
        reference,
        verticals: a.verticals.iter().map(|v| (Click { u: v[0], v: v[1] }, Click { u: v[2], v: v[3] })).collect(),
        click_sigma: a.click_sigma,
    };
    let m = measure(&camera, &req)?;
    record(&a, &img, &camera, &req, &m)?;
    if a.json {
        println!("{}", json_report(&a, &req, &m));
    } else {
        print_report(&req, &m);
    }
    Ok(())
}

/// Writes the annotated picture, and with `--ledger` records the input, the picture and the
/// measurement.
fn record(a: &MeasureArgs, img: &Plane, camera: &Camera, req: &Request, m: &Measurement) -> Result<()> {
    let mut ledger = match &a.ledger {
        Some(p) => Some(Ledger::open(p, a.signing_key.as_deref().map(keys::read_signing).transpose()?)?.0),
        None => None,
    };
    if let Some(l) = ledger.as_mut() {
        l.record_input(&a.image, json!({ "command": "measure" }))?;
    }
    if let Some(out) = &a.annotate {
        let pic = annotate(img, camera, req, m)?;
        let bytes = still::encode(&pic, still::format_of(out).unwrap_or(crate::config::OutputFormat::Png), 92)?;
        match ledger.as_mut() {
            Some(l) => {
                l.publish(out, &bytes, json!({ "view": "measurement annotation" }))?;
            }
            None => still::write_atomic(out, &bytes)?,
        }
    }
    if let Some(mut l) = ledger {
        l.append(
            "measure",
            json!({
                "image": absolute(&a.image).to_string_lossy(),
                "camera": camera,
                "feet": req.feet,
                "head": req.head,
                "verticals": req.verticals,
                "reference": req.reference,
                "click_sigma": req.click_sigma,
                "result": m,
            }),
        )?;
        l.close()?;
    }
    Ok(())
}

/// The `--json` document.
fn json_report(a: &MeasureArgs, req: &Request, m: &Measurement) -> serde_json::Value {
    json!({
        "image": a.image,
        "height": m.height,
        "height_sigma": m.height_sigma,
        "camera_height": m.camera_height,
        "camera_height_sigma": m.camera_height_sigma,
        "ground_distance": m.ground_distance,
        "ground_distance_sigma": m.ground_distance_sigma,
        "feet_depression_deg": m.feet_depression,
        "head_elevation_deg": m.head_elevation,
        "azimuth_deg": m.azimuth,
        "tilt_deg": m.tilt,
        "click_sigma_px": req.click_sigma,
        "reference": req.reference,
    })
}

fn print_report(req: &Request, m: &Measurement) {
    println!("height          {:.1} ± {:.1} (one sigma)", m.height, m.height_sigma);
    println!("camera height   {:.1} ± {:.1}", m.camera_height, m.camera_height_sigma);
    println!("ground distance {:.1} ± {:.1}", m.ground_distance, m.ground_distance_sigma);
    println!(
        "feet {:.2}° below the horizon, head {:.2}° {}, azimuth {:.2}°, camera tilt {:.2}°",
        m.feet_depression,
        m.head_elevation.abs(),
        if m.head_elevation >= 0.0 { "above" } else { "below" },
        m.azimuth,
        m.tilt
    );
    println!("(units are the reference's; clicks assumed ±{} px)", req.click_sigma);
}
