//! `flat360 measure`: the height of a person or object from clicks on one image, with its
//! one-sigma uncertainty (SPEC §3, §4).

use super::args::{parse_array, parse_pair, CameraArgs, ViewArgs};
use crate::config::{CameraSpec, Config, LensField};
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::measure::{annotate, measure, measure_with_model, Click, Measurement, Reference, Request, Source};
use crate::media::still;
use crate::provenance::body::Output;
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
    /// One-sigma uncertainty of --camera-height (the same as --reference-sigma for that
    /// reference).
    #[arg(
        long,
        value_name = "CM",
        allow_negative_numbers = true,
        requires = "camera_height",
        conflicts_with = "reference_sigma"
    )]
    pub camera_height_sigma: Option<f64>,
    /// Standard deviation of each click, pixels.
    #[arg(long, value_name = "PX", default_value_t = 1.0, allow_negative_numbers = true)]
    pub click_sigma: f64,
    /// The image's camera from this configuration (its `*_sigma` values included), instead
    /// of camera options.
    #[arg(long, value_name = "FILE", requires = "camera")]
    pub config: Option<PathBuf>,
    /// The camera's name in --config.
    #[arg(long, value_name = "NAME", requires = "config")]
    pub camera: Option<String>,
    /// One-sigma uncertainty of the image circle's centre, pixels (one value for both
    /// coordinates, or X,Y).
    #[arg(long, value_name = "PX|X,Y", value_parser = parse_sigma_pair, allow_negative_numbers = true)]
    pub center_sigma: Option<[f64; 2]>,
    /// One-sigma uncertainty of the image circle's radius, pixels.
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    pub radius_sigma: Option<f64>,
    /// One-sigma uncertainty of the field of view, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub fov_sigma: Option<f64>,
    /// One-sigma uncertainties of the Kannala–Brandt coefficients.
    #[arg(long, value_name = "S1,S2,S3,S4", value_parser = parse_array::<4>, allow_negative_numbers = true)]
    pub kb_sigma: Option<[f64; 4]>,
    /// One-sigma uncertainty of the camera's pitch, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub camera_pitch_sigma: Option<f64>,
    /// One-sigma uncertainty of the camera's roll, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub camera_roll_sigma: Option<f64>,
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

fn parse_sigma_pair(s: &str) -> std::result::Result<[f64; 2], String> {
    match s.trim().parse::<f64>() {
        Ok(v) => Ok([v, v]),
        Err(_) => parse_pair(s),
    }
}

impl MeasureArgs {
    /// True when any camera-model uncertainty was given on the command line.
    fn any_model_sigma(&self) -> bool {
        self.center_sigma.is_some()
            || self.radius_sigma.is_some()
            || self.fov_sigma.is_some()
            || self.kb_sigma.is_some()
            || self.camera_pitch_sigma.is_some()
            || self.camera_roll_sigma.is_some()
    }
}

/// The clicked image's camera model, unless the image is a flattened view: from --config or
/// the camera options, with the command line's uncertainties over the configuration's.
fn model_spec(a: &MeasureArgs) -> Result<Option<CameraSpec>> {
    if a.view.kind.is_some() || a.view.any() {
        if a.any_model_sigma() || a.config.is_some() {
            return Err(Error::param(
                "--view",
                a.view.kind.map(|k| k.name()).unwrap_or("options"),
                "camera-model uncertainties and --config describe the original image; measure on it, not on a flattened view",
            ));
        }
        return Ok(None);
    }
    let mut spec = match (&a.config, &a.camera) {
        (Some(path), Some(name)) => {
            if a.cam.any() {
                return Err(Error::param(
                    "--config",
                    path.display(),
                    "give either --config or camera options, not both",
                ));
            }
            let cfg = Config::load(path)?;
            let mut c = cfg.camera(name).cloned().ok_or_else(|| {
                let known: Vec<_> = cfg.camera.iter().filter_map(|c| c.name.clone()).collect();
                Error::param("--camera", name, format!("not in {} (cameras: {})", path.display(), known.join(", ")))
            })?;
            c.view.clear();
            c.source = None;
            c
        }
        _ => a.cam.spec(),
    };
    spec.center_sigma = a.center_sigma.or(spec.center_sigma);
    spec.radius_sigma = a.radius_sigma.or(spec.radius_sigma);
    spec.fov_sigma = a.fov_sigma.or(spec.fov_sigma);
    spec.k_sigma = a.kb_sigma.or(spec.k_sigma);
    spec.camera_pitch_sigma = a.camera_pitch_sigma.or(spec.camera_pitch_sigma);
    spec.camera_roll_sigma = a.camera_roll_sigma.or(spec.camera_roll_sigma);
    if let Some(LensField::Lenses(lenses)) = &mut spec.lens {
        // The command line's value is for every lens.
        for l in lenses.iter_mut() {
            l.center_sigma = a.center_sigma.or(l.center_sigma);
            l.radius_sigma = a.radius_sigma.or(l.radius_sigma);
            l.fov_sigma = a.fov_sigma.or(l.fov_sigma);
            l.k_sigma = a.kb_sigma.or(l.k_sigma);
        }
    }
    Ok(Some(spec))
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
    if let Some(s) = a.camera_height_sigma {
        if !(s.is_finite() && s >= 0.0) {
            return Err(Error::param("--camera-height-sigma", s, "must be zero or positive"));
        }
    }
    match (a.camera_height, a.tripod_spacing, a.reference_height) {
        (Some(h), None, None) => {
            Ok(Reference::CameraHeight { height: h, sigma: a.camera_height_sigma.unwrap_or(a.reference_sigma) })
        }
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
    let model = model_spec(&a)?;
    let img = still::read(&a.image)?;
    let camera = match &model {
        Some(spec) => spec.with_defaults(img.width, img.height).build(img.width, img.height)?,
        None => image_camera(&a, img.width, img.height)?,
    };
    let req = Request {
        feet: click(a.feet),
        head: click(a.head),
        reference,
        verticals: a.verticals.iter().map(|v| (Click { u: v[0], v: v[1] }, Click { u: v[2], v: v[3] })).collect(),
        click_sigma: a.click_sigma,
    };
    let m = match &model {
        Some(spec) => measure_with_model(spec, img.width, img.height, &req)?,
        None => measure(&camera, &req)?,
    };
    record(&a, &img, &camera, model.as_ref(), &req, &m)?;
    if a.json {
        println!("{}", json_report(&a, model.as_ref(), &req, &m));
    } else {
        print_report(&req, &m);
    }
    Ok(())
}

/// Writes the annotated picture, and with `--ledger` records the input, the picture and the
/// measurement.
fn record(
    a: &MeasureArgs,
    img: &Plane,
    camera: &Camera,
    model: Option<&CameraSpec>,
    req: &Request,
    m: &Measurement,
) -> Result<()> {
    let mut ledger = match &a.ledger {
        Some(p) => Some(Ledger::open(p, a.signing_key.as_deref().map(keys::read_signing).transpose()?)?.0),
        None => None,
    };
    if let Some(l) = ledger.as_mut() {
        l.record_input(&a.image, "measure")?;
    }
    if let Some(out) = &a.annotate {
        let pic = annotate(img, camera, req, m)?;
        let bytes = still::encode(&pic, still::format_of(out).unwrap_or(crate::config::OutputFormat::Png), 92)?;
        match ledger.as_mut() {
            Some(l) => {
                l.publish(out, &bytes, Output::of_view("measurement annotation"))?;
            }
            None => still::write_atomic(out, &bytes)?,
        }
    }
    if let Some(mut l) = ledger {
        let source = crate::measure::Clicked {
            image: absolute(&a.image).to_string_lossy().into_owned(),
            config: a.config.as_ref().map(|p| absolute(p).to_string_lossy().into_owned()),
            config_camera: a.camera.as_deref(),
        };
        l.append(crate::measure::record(source, camera, model, req, m))?;
        l.close()?;
    }
    Ok(())
}

/// The `--json` document.
fn json_report(a: &MeasureArgs, model: Option<&CameraSpec>, req: &Request, m: &Measurement) -> serde_json::Value {
    crate::measure::json_document(json!(a.image), model, req, m)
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
    let c = &m.contributions;
    let shares: Vec<String> =
        Source::ALL.into_iter().filter(|&s| c.of(s) > 0.0).map(|s| format!("{} ±{:.1}", s.words(), c.of(s))).collect();
    if !shares.is_empty() {
        println!("height sigma from {}", shares.join(", "));
    }
    match m.dominant {
        Some(d) if m.height_sigma > 0.0 => {
            let part = (c.of(d) / m.height_sigma).powi(2) * 100.0;
            println!("dominated by {} ({part:.0} % of the variance)", d.words());
        }
        _ => println!("every input was taken as exact: the sigma is zero"),
    }
    let missing: Vec<&str> = [
        (c.circle == 0.0, "image circle"),
        (c.lens == 0.0, "field of view or lens"),
        (c.tilt == 0.0, "tilt"),
        (c.reference == 0.0, "reference"),
    ]
    .into_iter()
    .filter_map(|(zero, name)| zero.then_some(name))
    .collect();
    if !missing.is_empty() {
        println!("no uncertainty given (or none that moves the height) for: {}", missing.join(", "));
    }
}
