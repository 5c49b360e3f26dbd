//! `flat360 calibrate`: the image circle(s), lens field of view and model, and tilt of a
//! fisheye or dual-fisheye camera, found from one frame or a video, with one-sigma
//! uncertainties (SPEC §10); prints them, writes a camera block and an annotated picture.

use super::args::{parse_array, parse_pair};
use crate::calibrate::{annotate, calibrate, Alignment, Brightness, Calibration, FovFit, Misalignment, Options};
use crate::config::{Config, LensKind, Mount, OutputFormat, ProjectionKind};
use crate::error::{Error, Result};
use crate::measure::Click;
use crate::media::{still, video};
use crate::remap::Plane;
use clap::Args;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// A still frame (.jpg, .png, .tif) or a recording (.mp4, .mkv, …).
    pub input: PathBuf,
    /// fisheye | dual-fisheye
    #[arg(long, value_name = "KIND", default_value = "fisheye", value_parser = str::parse::<ProjectionKind>)]
    pub projection: ProjectionKind,
    /// A segment vertical in the world (door frame, pole), bottom end first, to find the tilt;
    /// repeatable (two or more for a camera turned over 60°).
    #[arg(long = "vertical", value_name = "U1,V1,U2,V2", value_parser = parse_array::<4>, allow_negative_numbers = true)]
    pub verticals: Vec<[f64; 4]>,
    /// Points along one line straight in the world (U,V:U,V:…, at least 3), to find the lens's
    /// field of view and model; repeatable.
    #[arg(long = "line", value_name = "U,V:U,V:…", value_parser = parse_line, allow_negative_numbers = true)]
    pub lines: Vec<Vec<[f64; 2]>>,
    /// Without --line: do not look for straight lines in the frame (the fov and model are then
    /// the defaults, not measured).
    #[arg(long)]
    pub no_auto_lines: bool,
    /// The lens model when known (otherwise the lines choose it).
    #[arg(long, value_name = "MODEL", value_parser = str::parse::<LensKind>)]
    pub lens: Option<LensKind>,
    /// The field of view when known, degrees (instead of --line).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub fov: Option<f64>,
    /// ceiling | floor | wall [default: ceiling for fisheye, wall for dual-fisheye]
    #[arg(long, value_name = "MOUNT", value_parser = str::parse::<Mount>)]
    pub mount: Option<Mount>,
    /// Image-circle centre, instead of finding it (twice for a dual fisheye).
    #[arg(long, value_name = "X,Y", value_parser = parse_pair, allow_negative_numbers = true)]
    pub center: Vec<[f64; 2]>,
    /// Image-circle radius in pixels, with --center (twice for a dual fisheye).
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    pub radius: Vec<f64>,
    /// Rotation of each dual-fisheye circle in the frame, degrees (Theta S live frame: -90,90).
    #[arg(long, value_name = "R0,R1", value_parser = parse_pair, allow_negative_numbers = true)]
    pub lens_roll: Option<[f64; 2]>,
    /// Dual fisheye: keep the layout (fov, lens orientations) instead of aligning the lenses in
    /// their overlap.
    #[arg(long)]
    pub no_align: bool,
    /// Dual fisheye: fit each lens its own fov in the overlap (default: one for both).
    #[arg(long)]
    pub fov_per_lens: bool,
    /// Standard deviation of each click, pixels.
    #[arg(long, value_name = "PX", default_value_t = 1.0, allow_negative_numbers = true)]
    pub click_sigma: f64,
    /// A video: how many frames (spread over the recording) to take the brightest of.
    #[arg(long, value_name = "N", default_value_t = 60)]
    pub frames: u32,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write a `[[camera]]` block for the configuration here.
    #[arg(short, long, value_name = "camera.toml")]
    pub output: Option<PathBuf>,
    /// The camera's name in that block [default: from the input's file name].
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// Write a picture of what was found here (.png, .jpg).
    #[arg(long, value_name = "OUT")]
    pub annotate: Option<PathBuf>,
}

/// Parses `U,V:U,V:…`.
fn parse_line(s: &str) -> std::result::Result<Vec<[f64; 2]>, String> {
    s.split(':').map(|p| parse_pair(p).map_err(|e| format!("point \"{p}\": {e}"))).collect()
}

/// The frame to look at: a still as it is, or a video's per-pixel brightest over `frames`
/// frames spread over it (and the picture to draw on).
fn frame(a: &CalibrateArgs) -> Result<(Brightness, Plane, String)> {
    if !video::is_video_path(&a.input) {
        let img = still::read(&a.input)?;
        return Ok((Brightness::of_plane(&img), img, "still".into()));
    }
    if a.frames == 0 {
        return Err(Error::param("--frames", 0, "must be at least 1"));
    }
    let source = a.input.to_string_lossy().to_string();
    let opts = video::OpenOptions { file: Some(a.input.clone()), ..video::OpenOptions::default() };
    let mut dec = video::Decoder::open(&source, &opts)?;
    let stride = (dec.declared_frames / a.frames as u64).max(1);
    let (mut acc, mut used): (Option<Brightness>, u32) = (None, 0);
    while used < a.frames {
        let Some(f) = dec.next_frame()? else { break };
        if f.index % stride != 0 {
            continue;
        }
        let y = &f.planes[0];
        let b = Brightness::of_plane(&Plane {
            width: y.width,
            height: y.height,
            channels: 1,
            data: y.data.to_vec().into(),
        });
        match acc.as_mut() {
            Some(m) if m.width == b.width && m.height == b.height => m.keep_max(&b),
            Some(_) => return Err(Error::decode(&a.input, format!("frame {} changes the frame size", f.index))),
            None => acc = Some(b),
        }
        used += 1;
    }
    let b = acc.ok_or_else(|| Error::decode(&a.input, "no frame could be decoded"))?;
    let grey: Vec<u8> = b.data.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect();
    let pic = Plane { width: b.width as u32, height: b.height as u32, channels: 1, data: grey.into() };
    Ok((b, pic, format!("brightest of {used} frames")))
}

fn options(a: &CalibrateArgs) -> Result<Options> {
    if !matches!(a.projection, ProjectionKind::Fisheye | ProjectionKind::DualFisheye) {
        return Err(Error::param("--projection", a.projection, "calibrate knows fisheye and dual-fisheye frames"));
    }
    if a.center.len() != a.radius.len() {
        return Err(Error::param(
            "--center/--radius",
            format!("{} centres, {} radii", a.center.len(), a.radius.len()),
            "give one --radius with each --center",
        ));
    }
    for r in &a.radius {
        if !(r.is_finite() && *r > 0.0) {
            return Err(Error::param("--radius", r, "must be a positive number of pixels"));
        }
    }
    if a.lens_roll.is_some() && a.projection != ProjectionKind::DualFisheye {
        return Err(Error::param("--lens-roll", "given", "applies to --projection dual-fisheye only"));
    }
    if (a.no_align || a.fov_per_lens) && a.projection != ProjectionKind::DualFisheye {
        let flag = if a.no_align { "--no-align" } else { "--fov-per-lens" };
        return Err(Error::param(flag, "given", "applies to --projection dual-fisheye only"));
    }
    if a.no_align && a.fov_per_lens {
        return Err(Error::param("--fov-per-lens", "given", "fits the fovs in the overlap: not with --no-align"));
    }
    let click = |p: [f64; 2]| Click { u: p[0], v: p[1] };
    Ok(Options {
        projection: a.projection,
        lens: a.lens,
        fov: a.fov,
        mount: a.mount,
        circles: a.center.iter().copied().zip(a.radius.iter().copied()).collect(),
        lens_roll: a.lens_roll,
        align: !a.no_align,
        fov_per_lens: a.fov_per_lens,
        lines: a.lines.iter().map(|l| l.iter().map(|p| click(*p)).collect()).collect(),
        verticals: a.verticals.iter().map(|v| (click([v[0], v[1]]), click([v[2], v[3]]))).collect(),
        click_sigma: a.click_sigma,
        auto_lines: !a.no_auto_lines,
    })
}

/// Runs `calibrate`.
pub fn run(a: CalibrateArgs) -> Result<()> {
    if let Some(out) = &a.annotate {
        if still::format_of(out).is_none() {
            return Err(Error::param("--annotate", out.display(), "unknown image extension: use .png, .jpg or .tif"));
        }
    }
    let name = match &a.name {
        Some(n) => n.clone(),
        None => camera_name(&a.input),
    };
    let opts = options(&a)?;
    let (bright, pic, seen) = frame(&a)?;
    let cal = calibrate(&bright, &opts).map_err(|e| e.in_context(&format!("{}: ", a.input.display())))?;
    if let Some(out) = &a.output {
        let text = camera_toml(&cal, &name, &a.input);
        // What is written must be what the configuration accepts.
        Config::parse(&text, out)?;
        still::write_atomic(out, text.as_bytes())?;
    }
    if let Some(out) = &a.annotate {
        let img = annotate(&pic, &cal)?;
        let bytes = still::encode(&img, still::format_of(out).unwrap_or(OutputFormat::Png), 92)?;
        still::write_atomic(out, &bytes)?;
    }
    if a.json {
        println!("{}", json_report(&a, &cal, &seen));
    } else {
        print!("{}", text_report(&cal, &seen));
    }
    Ok(())
}

/// A configuration name from the input's file name.
fn camera_name(input: &Path) -> String {
    let stem = input.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let name: String = stem
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .take(64)
        .collect();
    match name.trim_start_matches('-') {
        "" => "camera".into(),
        n => n.to_string(),
    }
}

fn r2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

fn r3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Seven decimals: Kannala–Brandt coefficients (k4 of a real lens is some 1e-4).
fn r7(x: f64) -> f64 {
    (x * 1e7).round() / 1e7
}

/// `k = [..]` and `k_sigma = [..]` lines of a camera block, when the coefficients were fitted.
fn k_lines(s: &mut String, c: &Calibration) {
    if let (Some(k), Some(f)) = (c.k(), c.lens_fit.as_ref()) {
        let list = |v: [f64; 4]| v.map(|x| r7(x).to_string()).join(", ");
        let _ = writeln!(s, "k = [{}]   # k1..k{} fitted by the plumb lines, the rest held at 0", list(k), f.k_fitted);
        if let Some(ks) = f.k_sigma {
            let _ = writeln!(s, "k_sigma = [{}]", list(ks));
        }
        if let Some(m) = c.k_correlation() {
            let rows: Vec<String> = m
                .iter()
                .map(|r| format!("[{}]", r.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(", ")))
                .collect();
            let _ = writeln!(s, "k_correlation = [{}]   # of fov, k1..k{}", rows.join(", "), f.k_fitted);
        }
    }
}

/// The `--json` document (keys of SPEC §10, each value with its `_sigma`).
pub fn json_report(a: &CalibrateArgs, c: &Calibration, seen: &str) -> Value {
    let circle = |k: usize| {
        let ci = &c.circles[k];
        json!({
            "center": [r3(ci.center[0]), r3(ci.center[1])],
            "center_sigma": [r3(ci.center_sigma[0]), r3(ci.center_sigma[1])],
            "radius": r3(ci.radius),
            "radius_sigma": r3(ci.radius_sigma),
            "edge_points": ci.edge_points,
            "inliers": ci.inliers,
            "rms_px": r3(ci.rms),
            "coverage": r3(ci.coverage),
            "edge_width": r3(ci.edge_width),
        })
    };
    let single = c.projection == ProjectionKind::Fisheye;
    let t = c.tilt.as_ref();
    let mut doc = json!({
        "input": a.input,
        "frame": seen,
        "width": c.width,
        "height": c.height,
        "projection": c.projection.name(),
        "circles_found": c.circles_found,
        "center": if single { json!([r3(c.circles[0].center[0]), r3(c.circles[0].center[1])]) } else { Value::Null },
        "center_sigma": if single { json!([r3(c.circles[0].center_sigma[0]), r3(c.circles[0].center_sigma[1])]) } else { Value::Null },
        "radius": if single { json!(r3(c.circles[0].radius)) } else { Value::Null },
        "radius_sigma": if single { json!(r3(c.circles[0].radius_sigma)) } else { Value::Null },
        "fov": r3(c.fov),
        "fov_sigma": c.fov_sigma.map(r3),
        "fov_measured": c.fov_sigma.is_some(),
        "lens": c.lens.name(),
        // A model is a choice, not a number: its evidence is each candidate's misfit.
        "lens_sigma": Value::Null,
        "lens_measured": c.lens_fit.as_ref().is_some_and(|f| f.lens_distinguished),
        "lens_candidates": c.lens_fit.as_ref().map(|f| f.candidates.iter().map(|k| json!({
            "lens": k.lens.name(), "fov": r3(k.fov), "fov_sigma": r3(k.fov_sigma), "rms_deg": r3(k.rms_deg),
        })).collect::<Vec<_>>()),
        "k": c.k().map(|k| k.map(r7)),
        "k_sigma": c.lens_fit.as_ref().and_then(|f| f.k_sigma).map(|k| k.map(r7)),
        "k_fitted": c.lens_fit.as_ref().filter(|f| f.k.is_some()).map(|f| f.k_fitted),
        "k_correlation": c.lens_fit.as_ref().filter(|f| f.k.is_some()).map(|f| f.k_correlation.iter().map(|row| row.iter().map(|v| r3(*v)).collect::<Vec<_>>()).collect::<Vec<_>>()),
        "mount": c.mount.name(),
        "camera_pitch": t.map(|t| r3(t.camera_pitch)),
        "camera_pitch_sigma": t.map(|t| r3(t.camera_pitch_sigma)),
        "camera_roll": t.map(|t| r3(t.camera_roll)),
        "camera_roll_sigma": t.map(|t| r3(t.camera_roll_sigma)),
        "camera_yaw": t.map(|t| r3(t.camera_yaw)),
        "camera_yaw_sigma": t.map(|t| r3(t.camera_yaw_sigma)),
        "tilt": t.map(|t| r3(t.tilt)),
        "tilt_sigma": t.map(|t| r3(t.tilt_sigma)),
        "lines": c.lines.len(),
        "verticals": c.verticals.len(),
        "click_sigma_px": a.click_sigma,
    });
    if let Some(m) = doc.as_object_mut() {
        m.extend(lines_json(a, c));
    }
    if single {
        if let Some(m) = doc.as_object_mut() {
            for (k, v) in circle(0).as_object().into_iter().flatten() {
                if !m.contains_key(k) {
                    m.insert(k.clone(), v.clone());
                }
            }
        }
    } else if let Some(m) = doc.as_object_mut() {
        let lenses: Vec<Value> = (0..c.circles.len())
            .map(|k| {
                let mut l = circle(k);
                if let Some(o) = l.as_object_mut() {
                    o.insert("fov".into(), json!(r3(c.fov)));
                    o.insert("fov_sigma".into(), json!(c.fov_sigma.map(r3)));
                    o.insert("lens".into(), json!(c.lens.name()));
                    match &c.alignment {
                        Some(al) => {
                            let (p, ps) = (al.pose[k], al.pose_sigma[k]);
                            o.insert("fov".into(), json!(r3(al.fov[k])));
                            o.insert("fov_sigma".into(), json!(sigma3(al.fov_sigma[k])));
                            o.insert("yaw".into(), json!(r3(p.yaw)));
                            o.insert("yaw_sigma".into(), json!(sigma3(ps.yaw)));
                            o.insert("pitch".into(), json!(r3(p.pitch)));
                            o.insert("pitch_sigma".into(), json!(sigma3(ps.pitch)));
                            o.insert("roll".into(), json!(r3(p.roll)));
                            o.insert("roll_sigma".into(), json!(sigma3(ps.roll)));
                        }
                        None => {
                            o.insert("yaw".into(), json!(if k == 0 { 0.0 } else { 180.0 }));
                            o.insert("pitch".into(), json!(0.0));
                            o.insert("roll".into(), json!(c.lens_roll[k]));
                        }
                    }
                }
                l
            })
            .collect();
        m.insert("lenses".into(), Value::Array(lenses));
        m.insert("alignment".into(), c.alignment.as_ref().map(alignment_json).unwrap_or(Value::Null));
    }
    doc
}

/// Where the lines came from (`lines_source`: clicked, automatic or null), how many the
/// automatic search found (`lines_auto`) and used (`lines_used`), and what it saw.
fn lines_json(a: &CalibrateArgs, c: &Calibration) -> serde_json::Map<String, Value> {
    let auto = c.auto_lines.as_ref();
    let source = if !a.lines.is_empty() {
        json!("clicked")
    } else if auto.is_some_and(|l| l.used > 0) {
        json!("automatic")
    } else {
        Value::Null
    };
    let mut m = serde_json::Map::new();
    m.insert("lines_source".into(), source);
    m.insert("lines_auto".into(), json!(auto.map(|l| l.candidates)));
    m.insert("lines_used".into(), json!(c.lines.len()));
    m.insert(
        "auto_lines".into(),
        json!(auto.map(|l| json!({
            "chains": l.chains,
            "candidates": l.candidates,
            "used": l.used,
            "point_rms_px": l.point_rms_px.map(r3),
            "point_step_px": r2(l.point_step_px),
            "failure": l.failure,
        }))),
    );
    m
}

fn fit_name(f: FovFit) -> &'static str {
    match f {
        FovFit::Fixed => "kept",
        FovFit::Common => "one for both lenses",
        FovFit::PerLens => "each lens its own",
    }
}

/// A sigma rounded to 3 decimals; an undetermined one (infinite) as null.
fn sigma3(x: f64) -> Value {
    if x.is_finite() {
        json!(r3(x))
    } else {
        Value::Null
    }
}

fn misalignment_json(m: &Misalignment) -> Value {
    json!({
        "deg": r3(m.deg), "deg_sigma": r3(m.deg_sigma), "px": r3(m.px), "px_sigma": r3(m.px_sigma),
        "rms_deg": r3(m.rms_deg), "across_deg": r3(m.across_deg), "along_deg": r3(m.along_deg),
        "sectors": m.sectors, "sectors_tried": m.sectors_tried,
    })
}

/// The dual-fisheye alignment: how it was fitted, and the misalignment before and after.
fn alignment_json(a: &Alignment) -> Value {
    json!({
        "fov_fit": a.fov_fit,
        "roll_searched": a.roll_searched,
        "roll_start": a.roll_start,
        "band_deg": [r3(a.band_deg[0]), r3(a.band_deg[1])],
        "samples": a.samples,
        "correlation_before": r3(a.correlation_before),
        "correlation_after": r3(a.correlation_after),
        "misalignment_before": a.before.as_ref().map(misalignment_json),
        "misalignment_after": a.after.as_ref().map(misalignment_json),
    })
}

/// The summary for a person.
pub fn text_report(c: &Calibration, seen: &str) -> String {
    let mut s = String::new();
    let found = if c.circles_found { "found" } else { "given" };
    let _ = writeln!(s, "{} frame {}x{} ({seen}); values ± one sigma", c.projection, c.width, c.height);
    for (k, ci) in c.circles.iter().enumerate() {
        let which = if c.circles.len() > 1 { format!("lens {k} ") } else { String::new() };
        let _ = writeln!(
            s,
            "{which}image circle ({found}): centre {:.2} ± {:.2}, {:.2} ± {:.2} px; radius {:.2} ± {:.2} px \
             ({} of {} edge points, rms {:.2} px, edge seen on {:.0}% of the circle)",
            ci.center[0],
            ci.center_sigma[0],
            ci.center[1],
            ci.center_sigma[1],
            ci.radius,
            ci.radius_sigma,
            ci.inliers,
            ci.edge_points,
            ci.rms,
            ci.coverage * 100.0
        );
    }
    match (&c.lens_fit, c.fov_sigma) {
        (Some(f), Some(sig)) => {
            let _ = writeln!(
                s,
                "field of view {:.2} ± {:.2}°, lens {} ({} lines, {} points, rms {:.3}° off straight){}",
                c.fov,
                sig,
                c.lens.name(),
                f.lines,
                f.points,
                f.rms_deg,
                if f.lens_distinguished || f.candidates.len() == 1 {
                    ""
                } else {
                    "; the lines do not tell the models apart"
                }
            );
            if let Some(l) = c.auto_lines.as_ref().filter(|l| l.used > 0) {
                let _ = writeln!(
                    s,
                    "  lines found automatically: {} used of {} candidates ({} edge chains; points every {:.1} px, \
                     {:.2} px rms off straight)",
                    l.used,
                    l.candidates,
                    l.chains,
                    l.point_step_px,
                    l.point_rms_px.unwrap_or(f64::NAN)
                );
            }
            if let (Some(k), Some(ks)) = (f.k, f.k_sigma) {
                let _ = writeln!(
                    s,
                    "  Kannala–Brandt k1..k4 = {} (k1..k{} fitted, the rest held at 0)",
                    (0..4).map(|j| format!("{:.6} ± {:.6}", k[j], ks[j])).collect::<Vec<_>>().join(", "),
                    f.k_fitted
                );
            }
            for k in &f.candidates {
                let _ = writeln!(
                    s,
                    "  {:<14} fov {:.2} ± {:.2}°, rms {:.3}°",
                    k.lens.name(),
                    k.fov,
                    k.fov_sigma,
                    k.rms_deg
                );
            }
        }
        _ if c.alignment.as_ref().is_some_and(|a| a.fov_fit != FovFit::Fixed) => {
            let _ = writeln!(
                s,
                "field of view {:.2} ± {:.2}° (from the overlap), lens {}: not measured (give --line, or --lens)",
                c.fov,
                c.fov_sigma.unwrap_or(f64::NAN),
                c.lens.name()
            );
        }
        _ => match c.auto_lines.as_ref().and_then(|l| l.failure.as_ref()) {
            Some(why) => {
                let _ = writeln!(
                    s,
                    "field of view {:.1}°, lens {}: not measured — lines not found automatically: {why}",
                    c.fov,
                    c.lens.name()
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "field of view {:.1}°, lens {}: not measured (give --line U,V:U,V:… along lines straight in the world)",
                    c.fov,
                    c.lens.name()
                );
            }
        },
    }
    if let Some(a) = &c.alignment {
        let mis = |m: &Option<Misalignment>| match m {
            Some(m) => format!(
                "{:.2} ± {:.2}° ({:.1} ± {:.1} px; median of {} of {} sectors, rms {:.2}°)",
                m.deg, m.deg_sigma, m.px, m.px_sigma, m.sectors, m.sectors_tried, m.rms_deg
            ),
            None => "not measurable (no sector of the overlap has a clear match)".into(),
        };
        let fovs = match a.fov_fit {
            FovFit::Fixed => format!("fov {:.2}° kept", a.fov[0]),
            FovFit::Common => format!("fov {:.2} ± {:.2}° (one for both lenses)", a.fov[0], a.fov_sigma[0]),
            FovFit::PerLens => {
                format!("fov {:.2} ± {:.2}° and {:.2} ± {:.2}°", a.fov[0], a.fov_sigma[0], a.fov[1], a.fov_sigma[1])
            }
        };
        let (p, ps) = (a.pose[1], a.pose_sigma[1]);
        let _ = writeln!(
            s,
            "dual-fisheye alignment in the overlap (band {:.1}° to {:.1}°): {fovs}; lens 1 yaw {:.3} ± {:.3}°, \
             pitch {:.3} ± {:.3}°, roll {:.3} ± {:.3}° relative to lens 0{}",
            a.band_deg[0],
            a.band_deg[1],
            p.yaw,
            ps.yaw,
            p.pitch,
            ps.pitch,
            p.roll,
            ps.roll,
            if a.roll_searched {
                format!(
                    " (roll searched all round; lens 0's roll {} is which way is up: give --lens-roll or --vertical)",
                    a.pose[0].roll
                )
            } else {
                format!(" (searched within 8° of the given {})", a.roll_start)
            }
        );
        let _ = writeln!(s, "  misalignment before: {}", mis(&a.before));
        let _ = writeln!(s, "  misalignment after:  {}", mis(&a.after));
        let _ = writeln!(
            s,
            "  band correlation {:.3} before, {:.3} after (objects near the camera also differ by parallax: the lenses' centres are apart)",
            a.correlation_before, a.correlation_after
        );
    }
    match &c.tilt {
        Some(t) => {
            let _ = writeln!(
                s,
                "tilt {:.2} ± {:.2}° from {} verticals: camera_pitch {:.2} ± {:.2}°, camera_roll {:.2} ± {:.2}°, \
                 camera_yaw {:.2} ± {:.2}° (mount {})",
                t.tilt,
                t.tilt_sigma,
                t.verticals,
                t.camera_pitch,
                t.camera_pitch_sigma,
                t.camera_roll,
                t.camera_roll_sigma,
                t.camera_yaw,
                t.camera_yaw_sigma,
                c.mount.name()
            );
            if t.camera_roll_sigma >= 90.0 || t.camera_yaw_sigma >= 90.0 {
                let _ = writeln!(
                    s,
                    "  (the tilt is too small, for its uncertainty, to have a direction: yaw and roll, which turn \
                     about nearly the same axis on a {} mount, are undetermined one by one)",
                    c.mount.name()
                );
            }
        }
        None => {
            let _ =
                writeln!(s, "tilt: not measured (give --vertical U1,V1,U2,V2 along segments vertical in the world)");
        }
    }
    s
}

/// The `[[camera]]` block, with the uncertainties as comments.
pub fn camera_toml(c: &Calibration, name: &str, input: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# flat360 calibrate {} — values ± one sigma in the comments", input.display());
    let _ = writeln!(s, "[[camera]]");
    let _ = writeln!(s, "name = \"{name}\"");
    let _ = writeln!(s, "projection = \"{}\"", c.projection.name());
    let _ = writeln!(s, "mount = \"{}\"", c.mount.name());
    let fov_note = match c.fov_sigma {
        Some(sig) if c.auto_lines.as_ref().is_some_and(|l| l.used > 0) => {
            format!("# ± {:.2}° (plumb lines found automatically)", sig)
        }
        Some(sig) if c.lens_fit.is_some() => format!("# ± {:.2}° (plumb lines)", sig),
        Some(sig) => format!("# ± {:.2}°", sig),
        None => "# not measured: the default (give --line to measure it)".into(),
    };
    let lens_note = match &c.lens_fit {
        Some(f) if f.lens_distinguished || f.candidates.len() == 1 => "# chosen by the plumb lines".to_string(),
        Some(_) => "# the lines fit other models as well".to_string(),
        None => "# not measured: the default".to_string(),
    };
    if let Some(t) = &c.tilt {
        let _ = writeln!(s, "camera_yaw = {}   # ± {:.2}°", r3(t.camera_yaw), t.camera_yaw_sigma);
        let _ = writeln!(s, "camera_pitch = {}   # ± {:.2}°", r3(t.camera_pitch), t.camera_pitch_sigma);
        let _ = writeln!(s, "camera_roll = {}   # ± {:.2}°", r3(t.camera_roll), t.camera_roll_sigma);
        let _ = writeln!(s, "camera_yaw_sigma = {}", r3(t.camera_yaw_sigma));
        let _ = writeln!(s, "camera_pitch_sigma = {}", r3(t.camera_pitch_sigma));
        let _ = writeln!(s, "camera_roll_sigma = {}", r3(t.camera_roll_sigma));
    }
    // The uncertainties as values too, for `measure` to propagate (only what was measured).
    let sigmas = |s: &mut String, k: usize| {
        let ci = &c.circles[k];
        if c.circles_found {
            let _ = writeln!(s, "center_sigma = [{}, {}]", r3(ci.center_sigma[0]), r3(ci.center_sigma[1]));
            let _ = writeln!(s, "radius_sigma = {}", r3(ci.radius_sigma));
        }
        if let Some(sig) = c.fov_sigma {
            let _ = writeln!(s, "fov_sigma = {}", r3(sig));
        }
    };
    let circle_note =
        |k: usize| if c.circles_found { format!("# ± {:.2} px", c.circles[k].radius_sigma) } else { "# given".into() };
    let centre_note = |k: usize| {
        let ci = &c.circles[k];
        if c.circles_found {
            format!("# ± {:.2}, {:.2} px", ci.center_sigma[0], ci.center_sigma[1])
        } else {
            "# given".into()
        }
    };
    match c.projection {
        ProjectionKind::DualFisheye => {
            for (k, ci) in c.circles.iter().enumerate() {
                let _ = writeln!(s, "\n[[camera.lens]]");
                let _ = writeln!(s, "center = [{}, {}]   {}", r3(ci.center[0]), r3(ci.center[1]), centre_note(k));
                let _ = writeln!(s, "radius = {}   {}", r3(ci.radius), circle_note(k));
                match &c.alignment {
                    Some(al) => {
                        let (p, ps) = (al.pose[k], al.pose_sigma[k]);
                        let how = if k == 0 { "# the reference lens" } else { "# ± {:.3}° (overlap)" };
                        let note =
                            |v: f64| if k == 0 { how.to_string() } else { how.replace("{:.3}", &format!("{v:.3}")) };
                        let fov_note = match al.fov_fit {
                            FovFit::Fixed => fov_note.clone(),
                            _ => format!("# ± {:.3}° (overlap, {})", al.fov_sigma[k], fit_name(al.fov_fit)),
                        };
                        let _ = writeln!(s, "fov = {}   {fov_note}", r3(al.fov[k]));
                        let _ = writeln!(s, "lens = \"{}\"   {lens_note}", c.lens.name());
                        k_lines(&mut s, c);
                        let _ = writeln!(s, "yaw = {}   {}", r3(p.yaw), note(ps.yaw));
                        let _ = writeln!(s, "pitch = {}   {}", r3(p.pitch), note(ps.pitch));
                        let roll_note = if k == 0 {
                            if c.lens_roll == [0.0, 0.0] && !al.roll_searched {
                                "# given".to_string()
                            } else if al.roll_searched {
                                "# not measured: which way is up (give --lens-roll or --vertical)".to_string()
                            } else {
                                "# given (--lens-roll)".to_string()
                            }
                        } else {
                            note(ps.roll)
                        };
                        let _ = writeln!(s, "roll = {}   {roll_note}", r3(p.roll));
                        let ci = &c.circles[k];
                        if c.circles_found {
                            let _ =
                                writeln!(s, "center_sigma = [{}, {}]", r3(ci.center_sigma[0]), r3(ci.center_sigma[1]));
                            let _ = writeln!(s, "radius_sigma = {}", r3(ci.radius_sigma));
                        }
                        match al.fov_fit {
                            FovFit::Fixed => {
                                if let Some(sig) = c.fov_sigma {
                                    let _ = writeln!(s, "fov_sigma = {}", r3(sig));
                                }
                            }
                            _ => {
                                let _ = writeln!(s, "fov_sigma = {}", r3(al.fov_sigma[k]));
                            }
                        }
                    }
                    None => {
                        let _ = writeln!(s, "fov = {}   {fov_note}", r2(c.fov));
                        let _ = writeln!(s, "lens = \"{}\"   {lens_note}", c.lens.name());
                        k_lines(&mut s, c);
                        let _ = writeln!(s, "yaw = {}   # not aligned (--no-align)", if k == 0 { 0.0 } else { 180.0 });
                        let _ = writeln!(s, "roll = {}", c.lens_roll[k]);
                        sigmas(&mut s, k);
                    }
                }
            }
        }
        _ => {
            let ci = &c.circles[0];
            let _ = writeln!(s, "lens = \"{}\"   {lens_note}", c.lens.name());
            k_lines(&mut s, c);
            let _ = writeln!(s, "fov = {}   {fov_note}", r3(c.fov));
            let _ = writeln!(s, "center = [{}, {}]   {}", r3(ci.center[0]), r3(ci.center[1]), centre_note(0));
            let _ = writeln!(s, "radius = {}   {}", r3(ci.radius), circle_note(0));
            sigmas(&mut s, 0);
        }
    }
    s
}
