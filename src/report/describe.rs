//! Recorded parameters in plain words with their units: the input camera (projection, lens,
//! image circle, orientation), each view (direction, roll, field of view, size), sampling and
//! antialiasing; one paragraph per method with its references; what a measurement's
//! uncertainty covers and what it does not.
//!
//! The ledger keeps resolved geometry in radians (a rotation matrix, SPEC §2) and the
//! parameters as given in degrees (the recipe); both are shown where both are recorded, so a
//! reader sees what was asked for and what was computed. Every member is read defensively: a
//! missing or mistyped value reads "not recorded". Trigonometry is `libm`'s, as in the
//! geometry, so the words are the same on every machine.

use super::document::Fact;
use serde_json::Value;
use std::f64::consts::PI;

const NOT_RECORDED: &str = "not recorded";

fn num(v: Option<&Value>) -> Option<f64> {
    v.and_then(Value::as_f64).filter(|x| x.is_finite())
}

/// A number in plain decimal, at most `digits` after the point, trailing zeros removed.
pub(super) fn fmt(x: f64, digits: usize) -> String {
    let s = format!("{x:.digits$}");
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
    if s == "-0" {
        "0".into()
    } else {
        s.replace('-', "−")
    }
}

fn deg(rad: f64) -> f64 {
    rad * 180.0 / PI
}

fn degrees(rad: Option<f64>) -> String {
    rad.map(|r| format!("{}°", fmt(deg(r), 2))).unwrap_or_else(|| NOT_RECORDED.into())
}

/// A 3×3 matrix, rows first, from a recorded `rotation`.
fn matrix(v: Option<&Value>) -> Option<[[f64; 3]; 3]> {
    let rows = v?.as_array()?;
    let mut m = [[0.0; 3]; 3];
    for (i, row) in rows.iter().enumerate().take(3) {
        let row = row.as_array()?;
        for (j, x) in row.iter().enumerate().take(3) {
            *m.get_mut(i)?.get_mut(j)? = x.as_f64().filter(|x| x.is_finite())?;
        }
    }
    (rows.len() == 3).then_some(m)
}

/// Azimuth, elevation and roll (radians) of the orientation `R = Ry(a)·Rx(e)·Rz(r)` (SPEC §2):
/// the forward axis R·z gives the direction, the right axis R·x the roll.
pub(super) fn angles(m: &[[f64; 3]; 3]) -> (f64, f64, f64) {
    let (dx, dy, dz) = (m[0][2], m[1][2], m[2][2]);
    let e = libm::asin(dy.clamp(-1.0, 1.0));
    let a = if dx.abs() < 1e-12 && dz.abs() < 1e-12 { 0.0 } else { libm::atan2(dx, dz) };
    let (rx, ry, rz) = (m[0][0], m[1][0], m[2][0]);
    let (sa, ca, se, ce) = (libm::sin(a), libm::cos(a), libm::sin(e), libm::cos(e));
    let x0 = (ca, 0.0, -sa);
    let y0 = (-se * sa, ce, -se * ca);
    let dot = |p: (f64, f64, f64)| p.0 * rx + p.1 * ry + p.2 * rz;
    let r = libm::atan2(dot(y0), dot(x0));
    (a, e, r)
}

fn pixels(x: Option<f64>) -> String {
    x.map(|x| format!("{} px", fmt(x, 2))).unwrap_or_else(|| NOT_RECORDED.into())
}

fn given(v: Option<&Value>, key: &str) -> Option<f64> {
    num(v.and_then(|v| v.get(key)))
}

/// A lens model's g(θ), with r = f·g(θ).
fn lens_g(model: &Value, theta: f64) -> Option<f64> {
    match model {
        Value::String(s) => match s.as_str() {
            "Equidistant" => Some(theta),
            "Equisolid" => Some(2.0 * libm::sin(theta / 2.0)),
            "Stereographic" => Some(2.0 * libm::tan(theta / 2.0)),
            "Orthographic" => Some(libm::sin(theta)),
            _ => None,
        },
        Value::Object(o) => {
            let k = o.get("KannalaBrandt")?.get("k")?.as_array()?;
            let k: Vec<f64> = k.iter().filter_map(Value::as_f64).collect();
            let t2 = theta * theta;
            let (k1, k2, k3, k4) = (*k.first()?, *k.get(1)?, *k.get(2)?, *k.get(3)?);
            Some(theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))))
        }
        _ => None,
    }
}

fn lens_words(model: Option<&Value>) -> String {
    match model {
        Some(Value::String(s)) => match s.as_str() {
            "Equidistant" => "equidistant, r = f·θ".into(),
            "Equisolid" => "equisolid-angle, r = 2f·sin(θ/2)".into(),
            "Stereographic" => "stereographic, r = 2f·tan(θ/2)".into(),
            "Orthographic" => "orthographic, r = f·sin θ".into(),
            other => format!("{other} (unknown to this report)"),
        },
        Some(Value::Object(o)) if o.contains_key("KannalaBrandt") => {
            let k: Vec<String> = o
                .get("KannalaBrandt")
                .and_then(|v| v.get("k"))
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .filter_map(Value::as_f64)
                .map(|x| fmt(x, 6))
                .collect();
            format!("Kannala–Brandt, r = f·(θ + k1θ³ + k2θ⁵ + k3θ⁷ + k4θ⁹) with k = ({})", k.join(", "))
        }
        _ => NOT_RECORDED.into(),
    }
}

/// One fisheye lens in words: model, focal scale, image circle, field of view.
fn fisheye_facts(lens: &Value, prefix: &str) -> Vec<Fact> {
    let g = |k: &str| num(lens.get(k));
    let half = g("half_fov");
    let radius = match (half, g("fx"), lens.get("model")) {
        (Some(h), Some(fx), Some(m)) => lens_g(m, h).map(|gv| fx * gv),
        _ => None,
    };
    let mut out = vec![
        Fact::plain(&format!("{prefix}lens model"), lens_words(lens.get("model"))),
        Fact::plain(
            &format!("{prefix}field of view"),
            half.map(|h| {
                format!(
                    "{}° ({}° from the optical axis to the edge of the image circle)",
                    fmt(deg(2.0 * h), 2),
                    fmt(deg(h), 2)
                )
            })
            .unwrap_or_else(|| NOT_RECORDED.into()),
        ),
        Fact::plain(
            &format!("{prefix}image circle"),
            format!(
                "centre ({}, {}) px, radius {} at the edge of the field of view",
                g("cx").map(|x| fmt(x, 2)).unwrap_or_else(|| "?".into()),
                g("cy").map(|x| fmt(x, 2)).unwrap_or_else(|| "?".into()),
                pixels(radius)
            ),
        ),
    ];
    let (fx, fy) = (g("fx"), g("fy"));
    let focal = match (fx, fy) {
        (Some(x), Some(y)) if (x - y).abs() > 1e-9 => {
            format!("fx {} px, fy {} px per unit of g(θ)", fmt(x, 3), fmt(y, 3))
        }
        (Some(x), _) => format!("f = {} px per radian of g(θ)", fmt(x, 3)),
        _ => NOT_RECORDED.into(),
    };
    out.push(Fact::plain(&format!("{prefix}focal scale"), focal));
    out
}

/// The input camera in words, from its resolved form (`camera` of an output, radians) and the
/// parameters as given (`recipe.camera`, degrees).
pub(super) fn camera_facts(resolved: &Value, given_spec: Option<&Value>) -> Vec<Fact> {
    let mut out = Vec::new();
    let size = format!(
        "{} × {} px",
        resolved.get("width").and_then(Value::as_u64).map_or("?".into(), |w| w.to_string()),
        resolved.get("height").and_then(Value::as_u64).map_or("?".into(), |h| h.to_string())
    );
    let proj = resolved.get("projection");
    let kind = proj.and_then(Value::as_object).and_then(|o| o.keys().next().cloned()).unwrap_or_default();
    let p = proj.and_then(|p| p.get(&kind));
    match kind.as_str() {
        "Fisheye" => {
            out.push(Fact::plain("projection", "fisheye (one lens)"));
            out.push(Fact::plain("frame", size));
            if let Some(l) = p {
                out.extend(fisheye_facts(l, ""));
            }
        }
        "DualFisheye" => {
            out.push(Fact::plain("projection", "dual fisheye (two lenses in one frame, blended where both see)"));
            out.push(Fact::plain("frame", size));
            for (i, l) in p.and_then(Value::as_array).into_iter().flatten().enumerate() {
                let prefix = format!("lens {}: ", i + 1);
                if let Some(lens) = l.get("lens") {
                    out.extend(fisheye_facts(lens, &prefix));
                }
                if let Some(m) = matrix(l.get("rotation")) {
                    let (a, e, r) = angles(&m);
                    out.push(Fact::plain(
                        &format!("{prefix}faces"),
                        format!(
                            "azimuth {}, elevation {}, roll {} in the camera frame",
                            degrees(Some(a)),
                            degrees(Some(e)),
                            degrees(Some(r))
                        ),
                    ));
                }
            }
        }
        "Equirect" => {
            out.push(Fact::plain(
                "projection",
                "equirectangular (azimuth linear in columns, elevation linear in rows)",
            ));
            out.push(Fact::plain("frame", size));
            out.push(Fact::plain(
                "extent",
                format!(
                    "{} horizontally × {} vertically",
                    degrees(p.and_then(|p| num(p.get("hfov")))),
                    degrees(p.and_then(|p| num(p.get("vfov"))))
                ),
            ));
        }
        "Flat" | "Cylindrical" | "CylinderFlat" => {
            out.push(Fact::plain("projection", format!("{} (an already flattened image)", view_kind_words(&kind))));
            out.push(Fact::plain("frame", size));
            out.push(Fact::plain("horizontal field of view", degrees(p.and_then(|p| num(p.get("hfov"))))));
        }
        _ => out.push(Fact::plain("projection", NOT_RECORDED)),
    }
    if let Some(m) = matrix(resolved.get("rotation")) {
        let (a, e, r) = angles(&m);
        let mount = given_spec.and_then(|g| g.get("mount")).and_then(Value::as_str);
        let extra: Vec<String> = [("camera_yaw", "yaw"), ("camera_pitch", "pitch"), ("camera_roll", "roll")]
            .iter()
            .filter_map(|(k, w)| given(given_spec, k).map(|x| format!("{w} {}°", fmt(x, 3))))
            .collect();
        let as_given = match (mount, extra.is_empty()) {
            (Some(m), true) => format!("mount {m}; "),
            (Some(m), false) => format!("mount {m}, corrected by {}; ", extra.join(", ")),
            (None, false) => format!("corrected by {}; ", extra.join(", ")),
            (None, true) => String::new(),
        };
        out.push(Fact::plain(
            "orientation",
            format!(
                "{as_given}optical axis at azimuth {}, elevation {}, roll {} (world frame of SPEC §2: azimuth 0 forward, positive to the right; elevation positive up)",
                degrees(Some(a)),
                degrees(Some(e)),
                degrees(Some(r))
            ),
        ));
    }
    out
}

/// A view kind's name in words.
pub(super) fn view_kind_words(kind: &str) -> String {
    match kind {
        "flat" | "Flat" => "flat (rectilinear, as a pinhole camera sees)".into(),
        "cylindrical" | "Cylindrical" => {
            "cylindrical (azimuth linear in columns, tan(elevation) linear in rows)".into()
        }
        "cylinder-flat" | "CylinderFlat" => {
            "cylinder-flat (azimuth = atan(x/f), elevation = atan(y/f); vertical lines straight, not rectilinear)"
                .into()
        }
        "equirect" | "Equirect" => "equirectangular panorama".into(),
        "fisheye" | "Fisheye" => "fisheye (equidistant, circle inscribed in the frame)".into(),
        other => other.to_string(),
    }
}

fn interp_words(s: &str) -> String {
    match s {
        "nearest" => "nearest neighbour (the source pixel containing the position)".into(),
        "bilinear" => "bilinear (2 × 2 source pixels)".into(),
        "bicubic" => "bicubic convolution, Keys a = −0.5 (4 × 4 source pixels) [1]".into(),
        "lanczos3" => "Lanczos, 3 lobes (6 × 6 source pixels) [3]".into(),
        "" => NOT_RECORDED.into(),
        other => other.to_string(),
    }
}

fn antialias_words(s: &str) -> String {
    match s {
        "auto" => "on where the view shrinks the source: samples read a pre-filtered half-, quarter-, … size copy of the source (2 × 2 box pyramid) [4]".into(),
        "off" => "off: point sampling everywhere".into(),
        "" => NOT_RECORDED.into(),
        other => other.to_string(),
    }
}

/// A view in words, from its resolved plan (radians) and the view as given (`recipe.view`,
/// degrees), with the remap table's hashes.
pub(super) fn view_facts(
    plan: &Value,
    given_view: Option<&Value>,
    lut: Option<&str>,
    chroma_lut: Option<&str>,
) -> Vec<Fact> {
    let mut out = Vec::new();
    let text = |k: &str| plan.get(k).and_then(Value::as_str).unwrap_or_default().to_string();
    out.push(Fact::plain("view type", view_kind_words(&text("kind"))));
    let cam = plan.get("camera");
    let (w, h) = (
        cam.and_then(|c| c.get("width")).and_then(Value::as_u64),
        cam.and_then(|c| c.get("height")).and_then(Value::as_u64),
    );
    out.push(Fact::plain(
        "size",
        match (w, h) {
            (Some(w), Some(h)) => format!("{w} × {h} px"),
            _ => NOT_RECORDED.into(),
        },
    ));
    let proj = cam.and_then(|c| c.get("projection"));
    let kind = proj.and_then(Value::as_object).and_then(|o| o.keys().next().cloned()).unwrap_or_default();
    let p = proj.and_then(|p| p.get(&kind));
    let hfov = p.and_then(|p| num(p.get("hfov")));
    let mut fov = degrees(hfov);
    if let (Some(hf), Some(w), Some(h), "Flat") = (hfov, w, h, kind.as_str()) {
        if w > 0 {
            let vf = 2.0 * libm::atan((h as f64 / w as f64) * libm::tan(hf / 2.0));
            fov = format!("{fov} horizontally, {} vertically", degrees(Some(vf)));
        }
    }
    out.push(Fact::plain("field of view", fov));
    if let Some(m) = matrix(cam.and_then(|c| c.get("rotation"))) {
        let (a, mut e, r) = angles(&m);
        if let Some(pe) = p.and_then(|p| num(p.get("elevation"))) {
            e += pe;
        }
        let asked: Vec<String> = [("azimuth", "azimuth"), ("elevation", "elevation"), ("roll", "roll")]
            .iter()
            .filter_map(|(k, w)| given(given_view, k).map(|x| format!("{w} {}°", fmt(x, 3))))
            .collect();
        let asked = if asked.is_empty() { String::new() } else { format!(" (given as {})", asked.join(", ")) };
        out.push(Fact::plain(
            "direction",
            format!(
                "centre at azimuth {}, elevation {}, roll {}{asked}",
                degrees(Some(a)),
                degrees(Some(e)),
                degrees(Some(r))
            ),
        ));
    }
    out.push(Fact::plain("interpolation", interp_words(&text("interp"))));
    out.push(Fact::plain("antialiasing", antialias_words(&text("antialias"))));
    let bg: Vec<String> =
        plan.get("background").and_then(Value::as_array).into_iter().flatten().map(|v| v.to_string()).collect();
    if bg.len() == 3 {
        out.push(Fact::plain("outside the lens", format!("filled with RGB ({})", bg.join(", "))));
    }
    let every = plan.get("every").and_then(Value::as_u64).filter(|&e| e > 1);
    let format = text("output");
    if !format.is_empty() {
        let q = plan.get("quality").and_then(Value::as_u64);
        let mut f = match format.as_str() {
            "png" => "PNG (lossless)".to_string(),
            "jpeg" | "jpg" => format!("JPEG, quality {}", q.unwrap_or(0)),
            other => other.to_string(),
        };
        if let Some(e) = every {
            f.push_str(&format!(", every {e}th frame of a recording"));
        }
        out.push(Fact::plain("written as", f));
    }
    if let Some(l) = lut {
        out.push(Fact::mono("remap table SHA-256", l));
    }
    if let Some(l) = chroma_lut {
        out.push(Fact::mono("chroma table SHA-256", l));
    }
    out
}

/// The references cited by the method paragraphs, numbered as they cite them.
pub(super) const REFERENCES: &[&str] = &[
    "[1] R. G. Keys, \"Cubic convolution interpolation for digital image processing\", IEEE Transactions on Acoustics, Speech, and Signal Processing 29(6), 1153–1160, 1981.",
    "[2] J. Kannala, S. S. Brandt, \"A generic camera model and calibration method for conventional, wide-angle, and fish-eye lenses\", IEEE Transactions on Pattern Analysis and Machine Intelligence 28(8), 1335–1340, 2006.",
    "[3] C. E. Duchon, \"Lanczos filtering in one and two dimensions\", Journal of Applied Meteorology 18(8), 1016–1022, 1979.",
    "[4] P. J. Burt, E. H. Adelson, \"The Laplacian pyramid as a compact image code\", IEEE Transactions on Communications 31(4), 532–540, 1983.",
    "[5] K. Miyamoto, \"Fish eye lens\", Journal of the Optical Society of America 54(8), 1060–1061, 1964.",
    "[6] J. P. Snyder, Map Projections — A Working Manual, U.S. Geological Survey Professional Paper 1395, 1987.",
    "[7] A. Criminisi, I. Reid, A. Zisserman, \"Single view metrology\", International Journal of Computer Vision 40(2), 123–148, 2000.",
    "[8] JCGM 100:2008, Evaluation of measurement data — Guide to the expression of uncertainty in measurement (GUM), §5.1 (law of propagation of uncertainty).",
    "[9] NIST FIPS 180-4, Secure Hash Standard (SHA-256), 2015; IETF RFC 8032, Edwards-Curve Digital Signature Algorithm (Ed25519), 2017; IETF RFC 9162, Certificate Transparency Version 2.0, §2.1 (Merkle tree hash), 2021.",
    "[10] flat360's own specifications, shipped with the program: SPEC §2 (geometry conventions), docs/geometry.md (tables, sampling, antialiasing, blending), docs/ledger.md (the ledger format and its verification).",
];

/// Which methods a ledger used, to describe each once.
#[derive(Debug, Default, Clone)]
pub(super) struct Methods {
    /// Input projections seen (`Fisheye`, `DualFisheye`, `Equirect`, …).
    pub(super) projections: std::collections::BTreeSet<String>,
    /// View kinds seen (`flat`, `cylindrical`, …).
    pub(super) views: std::collections::BTreeSet<String>,
    /// Interpolation kernels seen.
    pub(super) kernels: std::collections::BTreeSet<String>,
    /// True when antialiasing was on for some view.
    pub(super) antialias: bool,
    /// True when video frames were remapped (luma and chroma tables).
    pub(super) video: bool,
    /// True when a measurement is recorded.
    pub(super) measurement: bool,
}

/// One paragraph per method used: the geometry of SPEC §2 and the sampling.
pub(super) fn method_paragraphs(m: &Methods) -> Vec<(String, String)> {
    let mut out = vec![(
        "Remapping (every view)".to_string(),
        "Each view is computed backwards, one output pixel at a time: the centre of output pixel (i, j), at continuous \
         coordinates (i + 0.5, j + 0.5), is turned by the view's projection into a ray in the view's own frame, rotated \
         into the world frame by the view's orientation R = Ry(azimuth)·Rx(elevation)·Rz(roll), rotated into the input \
         camera's frame by the transpose of the camera's orientation, and projected by the input camera's model to a \
         position in the source image; the output pixel is the source sampled at that position. The positions of all \
         output pixels form a remap table computed once per camera and view with deterministic double-precision \
         arithmetic (the pure-Rust libm), so the same parameters give the same table — and the same output bytes — on \
         any machine; the table's SHA-256 is recorded with every output. No pixel is invented: a ray outside the lens \
         gets the background colour. [10]"
            .to_string(),
    )];
    for p in &m.projections {
        let words = match p.as_str() {
            "Fisheye" => "Fisheye input: the angle θ between a ray and the optical axis maps to the distance r from the \
                image-circle centre by the lens model (equidistant r = fθ, equisolid r = 2f sin(θ/2), stereographic \
                r = 2f tan(θ/2), orthographic r = f sin θ [5], or the Kannala–Brandt polynomial \
                r = f(θ + k1θ³ + k2θ⁵ + k3θ⁷ + k4θ⁹) [2]), and the ray's direction around the axis to the direction from \
                the centre; f follows from the image circle's radius at the edge of the field of view. A ray further \
                than half the field of view from the axis falls outside the lens."
                .to_string(),
            "DualFisheye" => "Dual-fisheye input: two fisheye lenses in one frame, each with its own centre, radius, \
                field of view, model and orientation. Where both lenses see a direction, the two samples are blended \
                with the first lens's weight smoothstep(m₁/(m₁ + m₂)), m₁ and m₂ being the angular margins to each \
                lens's edge, so each weight falls to zero at its lens's edge and no seam appears. [10]"
                .to_string(),
            "Equirect" => "Equirectangular input: azimuth is linear in the column and elevation in the row \
                (a = 2π(u/W − 0.5), e = π(0.5 − v/H)), the plate carrée of cartography [6]; sampling wraps across the \
                left and right edges of a full panorama and clamps at the poles."
                .to_string(),
            other => format!("{other} input: an already flattened image, described by the same model as a view (below)."),
        };
        out.push((format!("Input camera model: {}", p.to_lowercase()), words));
    }
    for v in &m.views {
        let words = match v.as_str() {
            "flat" => "Flat (rectilinear) view: a pinhole camera with f = (W/2)/tan(hfov/2); pixel (i, j) looks along \
                ((i + 0.5 − W/2)/f, (H/2 − (j + 0.5))/f, 1). Straight lines in the scene stay straight; objects near \
                the edges of a wide view are stretched, as in any rectilinear photograph."
                .to_string(),
            "cylindrical" => "Cylindrical view: s = W/hfov pixels per radian; a = azimuth + (i + 0.5 − W/2)/s and \
                e = atan((H/2 − (j + 0.5))/s + tan(elevation)) [6]. Vertical lines stay straight and vertical; \
                horizontal lines other than the horizon curve."
                .to_string(),
            "cylinder-flat" => "Cylinder-flat view: f as for a flat view; a = azimuth + atan((i + 0.5 − W/2)/f), \
                e = atan((H/2 − (j + 0.5))/f). Vertical lines stay straight; the view is not rectilinear."
                .to_string(),
            "equirect" => "Equirectangular view: the input re-projected to a full or partial equirectangular panorama \
                (as for an equirectangular input, above)."
                .to_string(),
            other => format!("{other} view."),
        };
        out.push((format!("View: {v}"), words));
    }
    let mut sampling = "Sampling: a source position u becomes its first tap floor(u − 0.5) − (taps/2 − 1) and an \
        8-bit sub-pixel phase; each kernel has a table of 256 phases of integer weights that sum exactly to 2048 per \
        axis, and a sample is the weighted sum of the taps in integer arithmetic, rounded once and clamped to 0–255. \
        Kernels used: "
        .to_string();
    let k: Vec<String> = m.kernels.iter().map(|k| interp_words(k)).collect();
    sampling.push_str(if k.is_empty() { NOT_RECORDED } else { "" });
    sampling.push_str(&k.join("; "));
    sampling.push('.');
    out.push(("Sampling".to_string(), sampling));
    if m.antialias {
        out.push((
            "Antialiasing".to_string(),
            "Where a view shrinks the source (the distance, in source pixels, between the positions of neighbouring \
             output pixels is s ≥ √2), the sample reads level floor(log2(s·√2)) of a pyramid of the source halved by a \
             2 × 2 box filter [4], so that fine detail does not alias; elsewhere the source itself is sampled."
                .to_string(),
        ));
    }
    if m.video {
        out.push((
            "Video frames".to_string(),
            "Frames of a recording are decoded by FFmpeg to their Y, U and V planes (4:2:0) and remapped plane by plane, \
             the chroma planes through a half-size table of their own (recorded as the chroma table's SHA-256); still \
             pictures are converted to RGB by FFmpeg's scaler. Each decoded frame's SHA-256 (of its packed Y, U and V \
             planes, as FFmpeg's framehash muxer computes it) is committed, per recording, by a Merkle tree over the \
             frames [9], so any single frame can be proven without disclosing the others."
                .to_string(),
        ));
    }
    if m.measurement {
        out.push((
            "Height measurement".to_string(),
            "Clicked pixels become world directions through the image's camera model. With the camera level and the \
             person upright on a flat floor, feet seen at depression δ and the head at elevation ε give the horizontal \
             distance D = Hc/tan δ and the height Ho = Hc + D·tan ε = Hc(1 + tan ε/tan δ), Hc being the camera's height \
             [7]; a reference fixes Hc: the camera height itself, an equilateral tripod of known leg spacing under the \
             camera, or a vertical object of known height on the same floor. Segments known to be vertical estimate the \
             camera's tilt, which is removed first. The one-sigma uncertainty propagates each click's uncertainty and \
             the reference's through the whole chain to first order [8]."
                .to_string(),
        ));
    }
    out.push((
        "Provenance".to_string(),
        "Every input, frame, output and measurement is a record of an append-only ledger: each record holds the \
         SHA-256 of the one before it, so changing, removing, inserting or reordering a record breaks the chain; \
         checkpoints hold the Merkle tree head over all records before them and, when a key is configured, an \
         Ed25519 signature of it [9]. Files are recorded with their size and SHA-256. [10]"
            .to_string(),
    ));
    out
}

/// A measurement in words: value, uncertainty, what it covers and not, the reference used.
/// The sources of a measurement's recorded contributions that are above zero, largest first,
/// as (words, share).
fn contributions(body: &Value) -> Option<Vec<(&'static str, f64)>> {
    let c = body.get("result")?.get("contributions")?;
    let mut v: Vec<(&'static str, f64)> = [
        ("clicks", "the clicks"),
        ("circle", "the image circle's centre and radius"),
        ("lens", "the lens's field of view or coefficients"),
        ("tilt", "the camera's tilt"),
        ("reference", "the reference length"),
    ]
    .into_iter()
    .filter_map(|(k, words)| num(c.get(k)).filter(|x| *x > 0.0).map(|x| (words, x)))
    .collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    Some(v)
}

fn covered_words(body: &Value) -> String {
    let generic =
        "the stated uncertainty of every click (feet, head, the reference's clicks and the vertical segments) and of \
                   the reference length, propagated to first order through the camera model and the levelling";
    match contributions(body) {
        Some(v) if !v.is_empty() => {
            let parts: Vec<String> = v.iter().map(|(w, x)| format!("{w} ± {}", fmt(*x, 2))).collect();
            format!(
                "the stated uncertainties, propagated to first order through the camera model and the levelling; \
                 each source's share of the height's standard deviation: {}; the largest is {}",
                parts.join(", "),
                v[0].0
            )
        }
        _ => generic.into(),
    }
}

fn uncovered_words(body: &Value) -> String {
    let model_covered =
        contributions(body).is_some_and(|v| v.iter().any(|(w, _)| w.contains("circle") || w.contains("lens")));
    let model = if model_covered {
        "errors of the camera model beyond its stated uncertainties (a wrong lens model, a circle or field of view \
         off by more than their sigmas; a part of the model given without an uncertainty is taken as exact)"
    } else {
        "errors of the lens model and of the camera's calibration (image-circle centre and radius, field of view), \
         which are taken as exact"
    };
    format!(
        "{model}; a camera height or reference length wrong beyond its stated uncertainty; the \
         person's stance and posture (bent knees, head tilt, hair, headwear, footwear) and whether the feet and \
         the reference stand on the same flat, level floor; whether the clicked points are the true feet and top \
         of the head (the click uncertainty is the examiner's estimate)"
    )
}

pub(super) fn measurement_facts(body: &Value) -> Vec<Fact> {
    let r = body.get("result");
    let g = |k: &str| num(r.and_then(|r| r.get(k)));
    let pm = |v: &str, s: &str| match (g(v), g(s)) {
        (Some(x), Some(sx)) => format!("{} ± {} (one standard deviation)", fmt(x, 1), fmt(sx, 1)),
        (Some(x), None) => fmt(x, 1),
        _ => NOT_RECORDED.into(),
    };
    let reference = body.get("reference");
    let method = reference.and_then(|v| v.get("method")).and_then(Value::as_str).unwrap_or_default();
    let rg = |k: &str| num(reference.and_then(|v| v.get(k)));
    let ref_words = match method {
        "camera-height" => format!(
            "the camera's height above the floor, {} ± {}",
            rg("height").map_or("?".into(), |x| fmt(x, 2)),
            rg("sigma").map_or("?".into(), |x| fmt(x, 2))
        ),
        "tripod" => format!(
            "an equilateral tripod centred under the camera, leg spacing {} ± {}, one leg tip clicked",
            rg("spacing").map_or("?".into(), |x| fmt(x, 2)),
            rg("sigma").map_or("?".into(), |x| fmt(x, 2))
        ),
        "object" => format!(
            "a vertical object of known height {} ± {} standing on the same floor, its base and top clicked",
            rg("height").map_or("?".into(), |x| fmt(x, 2)),
            rg("sigma").map_or("?".into(), |x| fmt(x, 2))
        ),
        _ => NOT_RECORDED.into(),
    };
    let click = |k: &str| {
        let c = body.get(k);
        match (num(c.and_then(|c| c.get("u"))), num(c.and_then(|c| c.get("v")))) {
            (Some(u), Some(v)) => format!("({}, {}) px", fmt(u, 2), fmt(v, 2)),
            _ => NOT_RECORDED.into(),
        }
    };
    let verticals = body.get("verticals").and_then(Value::as_array).map_or(0, Vec::len);
    let cs = num(body.get("click_sigma"));
    vec![
        Fact::plain("height", pm("height", "height_sigma")),
        Fact::plain("camera height", pm("camera_height", "camera_height_sigma")),
        Fact::plain("ground distance", pm("ground_distance", "ground_distance_sigma")),
        Fact::plain("units", "those of the reference length (flat360's command line takes centimetres)"),
        Fact::plain("reference", ref_words),
        Fact::plain("clicks", format!("feet {}, head {}; each click ± {} px", click("feet"), click("head"), cs.map_or("?".into(), |x| fmt(x, 2)))),
        Fact::plain(
            "angles",
            format!(
                "feet {}° below the horizon, head {}° {} it, azimuth {}°; camera tilt {}° estimated from {verticals} vertical segment(s)",
                g("feet_depression").map_or("?".into(), |x| fmt(x, 2)),
                g("head_elevation").map_or("?".into(), |x| fmt(x.abs(), 2)),
                if g("head_elevation").unwrap_or(0.0) >= 0.0 { "above" } else { "below" },
                g("azimuth").map_or("?".into(), |x| fmt(x, 2)),
                g("tilt").map_or("?".into(), |x| fmt(x, 2)),
            ),
        ),
        Fact::plain("the uncertainty covers", covered_words(body)),
        Fact::plain("it does not cover", uncovered_words(body)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rad, Mat3};

    #[test]
    fn angles_recover_azimuth_elevation_and_roll_of_spec_rotations() {
        for (a, e, r) in
            [(0.0, 0.0, 0.0), (30.0, -25.0, 0.0), (-120.0, 40.0, 12.0), (179.0, -89.0, -30.0), (90.0, -30.0, 5.0)]
        {
            let m = Mat3::from_ypr(rad(a), rad(e), rad(r)).0;
            let (ga, ge, gr) = angles(&m);
            for (want, got) in [(a, ga), (e, ge), (r, gr)] {
                assert!((want - deg(got)).abs() < 1e-9, "({a}, {e}, {r}): {want} vs {}", deg(got));
            }
        }
        // Straight down (a ceiling mount): azimuth is taken as 0, the roll still comes out.
        let (_, e, _) = angles(&Mat3::from_ypr(0.0, rad(-90.0), 0.0).0);
        assert!((deg(e) + 90.0).abs() < 1e-9);
    }

    #[test]
    fn numbers_are_plain_decimals_with_a_true_minus_sign() {
        assert_eq!(fmt(-25.0, 2), "−25");
        assert_eq!(fmt(58.7156, 2), "58.72");
        assert_eq!(fmt(-0.0001, 2), "0");
        assert_eq!(fmt(150.0, 1), "150");
    }

    #[test]
    fn a_hostile_camera_reads_not_recorded_rather_than_failing() {
        let junk = serde_json::json!({"projection": {"Fisheye": {"model": 7, "fx": "x"}}, "rotation": [[1, 2], "no"]});
        let facts = camera_facts(&junk, Some(&serde_json::json!({"mount": ["ceiling"]})));
        assert!(facts.iter().any(|f| f.value.as_str().contains(NOT_RECORDED)));
        let plan = serde_json::json!({"camera": {"projection": "Flat", "width": -1}, "interp": {"a": 1}});
        assert!(!view_facts(&plan, None, None, None).is_empty());
        assert!(!measurement_facts(&serde_json::json!({"result": "none"})).is_empty());
    }
}
