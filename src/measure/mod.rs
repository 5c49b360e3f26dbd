//! Height of a person or object from a single 360° image (SPEC §4): clicked pixels become
//! world directions through the image's camera model, a reference (the camera height, the
//! thesis's tripod, or a vertical object of known height) fixes the scale, and the click and
//! reference uncertainties are propagated through the whole chain to a one-sigma result.
//!
//! Geometry: with the camera level and the person upright on a flat floor, feet seen at
//! depression δ and the head at elevation ε give `D = Hc / tan δ` and `Ho = Hc + D tan ε`.
//! Segments known to be vertical in the world (door frames, studs) estimate the camera's tilt,
//! which is removed before the angles are read.
//!
//! Pure computation: no I/O.

mod annotate;
mod font;

pub use annotate::annotate;
/// The bitmap font and rectangles, for other annotated pictures (calibration).
pub(crate) use font::{draw_text, fill_rect};

use crate::config::{CameraSpec, LensField, LensSpec};
use crate::error::{Error, Result};
use crate::geometry::{deg, Camera, Mat3, Vec3};
use crate::provenance::body::Measure;

/// A clicked point in the image's pixel frame (pixel (i, j) has its centre at (i + .5, j + .5)).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Click {
    /// Column coordinate.
    pub u: f64,
    /// Row coordinate.
    pub v: f64,
}

/// What fixes the scale of the scene.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "method", rename_all = "kebab-case")]
pub enum Reference {
    /// The lens centre's height above the floor.
    CameraHeight {
        /// Height.
        height: f64,
        /// Its one-sigma uncertainty.
        sigma: f64,
    },
    /// The thesis's reference: an equilateral tripod centred under the camera.
    Tripod {
        /// Distance between two leg tips.
        spacing: f64,
        /// Its one-sigma uncertainty.
        sigma: f64,
        /// One leg tip's pixel.
        foot: Click,
    },
    /// A vertical object of known height standing on the same floor.
    Object {
        /// Where it meets the floor.
        base: Click,
        /// Its top.
        top: Click,
        /// Its height.
        height: f64,
        /// Its one-sigma uncertainty.
        sigma: f64,
    },
}

/// Everything a measurement needs besides the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Where the person touches the floor.
    pub feet: Click,
    /// The top of the head.
    pub head: Click,
    /// The scale.
    pub reference: Reference,
    /// Image segments that are vertical in the world, for levelling.
    pub verticals: Vec<(Click, Click)>,
    /// One-sigma uncertainty of each click coordinate, pixels.
    pub click_sigma: f64,
}

/// The result, in the reference's unit.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Measurement {
    /// Height of the person or object.
    pub height: f64,
    /// Its one-sigma uncertainty.
    pub height_sigma: f64,
    /// Height of the lens centre above the floor.
    pub camera_height: f64,
    /// Its one-sigma uncertainty.
    pub camera_height_sigma: f64,
    /// Horizontal distance from the point below the camera to the feet.
    pub ground_distance: f64,
    /// Its one-sigma uncertainty.
    pub ground_distance_sigma: f64,
    /// Depression of the feet below the horizon, degrees (after levelling).
    pub feet_depression: f64,
    /// Elevation of the head, degrees (after levelling).
    pub head_elevation: f64,
    /// Azimuth of the feet, degrees.
    pub azimuth: f64,
    /// Estimated camera tilt from the verticals, degrees (0 without verticals).
    pub tilt: f64,
    /// The levelled "up" direction in the camera's world frame.
    pub up: [f64; 3],
    /// Each source's share of `height_sigma` (one sigma; they add in quadrature).
    pub contributions: Contributions,
    /// The source with the largest share (None when every input was taken as exact).
    pub dominant: Option<Source>,
}

/// The scalar quantities of one evaluation.
struct Solution {
    height: f64,
    camera_height: f64,
    distance: f64,
    depression: f64,
    elevation: f64,
    azimuth: f64,
    up: Vec3,
}

fn click_param(c: Click) -> String {
    format!("{},{}", c.u, c.v)
}

/// World direction of a click, or an error naming the option.
fn direction(camera: &Camera, name: &str, c: Click) -> Result<Vec3> {
    let (w, h) = (camera.width as f64, camera.height as f64);
    if !(c.u.is_finite() && c.v.is_finite()) || c.u < 0.0 || c.v < 0.0 || c.u > w || c.v > h {
        return Err(Error::param(
            name,
            click_param(c),
            format!("outside the {}x{} image", camera.width, camera.height),
        ));
    }
    camera.direction(c.u, c.v).ok_or_else(|| Error::param(name, click_param(c), "outside the lens"))
}

/// The rotation that takes `up` to +y (Rodrigues' formula), as a matrix.
pub fn leveller(up: Vec3) -> Mat3 {
    let y = Vec3::new(0.0, 1.0, 0.0);
    let axis = up.cross(y);
    let s = axis.norm();
    let c = up.dot(y);
    if s < 1e-15 {
        return Mat3::IDENTITY;
    }
    let k = axis.scale(1.0 / s);
    let (kx, ky, kz) = (k.x, k.y, k.z);
    let t = 1.0 - c;
    Mat3([
        [c + kx * kx * t, kx * ky * t - kz * s, kx * kz * t + ky * s],
        [ky * kx * t + kz * s, c + ky * ky * t, ky * kz * t - kx * s],
        [kz * kx * t - ky * s, kz * ky * t + kx * s, c + kz * kz * t],
    ])
}

/// The eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix (cyclic Jacobi).
pub fn smallest_eigenvector(m: [[f64; 3]; 3]) -> Vec3 {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-300 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            a[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in v.iter_mut() {
                let (vkp, vkq) = (row[p], row[q]);
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let i = (0..3).min_by(|&x, &y| a[x][x].total_cmp(&a[y][y])).unwrap_or(0);
    Vec3::new(v[0][i], v[1][i], v[2][i]).normalized()
}

/// The world's true "up" in the camera's world frame, from segments vertical in the world
/// (each segment's plane through the lens centre holds it; the one direction closest to all
/// those planes). Errors name `--vertical[k]`.
pub fn estimate_up(camera: &Camera, verticals: &[(Click, Click)]) -> Result<Vec3> {
    let (up, _) = up_of_planes(camera, verticals)?;
    if up.y < (60f64).to_radians().cos() {
        return Err(Error::param(
            "--vertical",
            format!("{} segments", verticals.len()),
            "they imply a tilt over 60°; check the clicks",
        ));
    }
    Ok(up)
}

/// [`estimate_up`] for a camera that may be turned any way (`calibrate`, a dual fisheye whose
/// roll is not known): up to a tilt of 60° the same; beyond it, which way is up comes from the
/// order of the clicks — each segment's bottom first, its top second — and needs two segments
/// or more that agree.
pub fn estimate_up_any_tilt(camera: &Camera, verticals: &[(Click, Click)]) -> Result<Vec3> {
    let (up, ends) = up_of_planes(camera, verticals)?;
    if up.y >= (60f64).to_radians().cos() {
        return Ok(up);
    }
    let along: Vec<f64> = ends.iter().map(|(a, b)| b.minus(*a).dot(up)).collect();
    let agree = along.iter().all(|&t| t > 0.0) || along.iter().all(|&t| t < 0.0);
    if verticals.len() < 2 || !agree {
        return Err(Error::param(
            "--vertical",
            format!("{} segments", verticals.len()),
            "they imply a tilt over 60°: for a camera turned that far give two or more, each clicked bottom first, top second",
        ));
    }
    Ok(if along[0] < 0.0 { up.scale(-1.0) } else { up })
}

/// The up direction the verticals' planes hold (the one closest to the camera's own up for a
/// single segment; its sign towards +y) and each segment's two end directions.
fn up_of_planes(camera: &Camera, verticals: &[(Click, Click)]) -> Result<(Vec3, Vec<(Vec3, Vec3)>)> {
    let y = Vec3::new(0.0, 1.0, 0.0);
    if verticals.is_empty() {
        return Ok((y, Vec::new()));
    }
    let mut normals = Vec::with_capacity(verticals.len());
    let mut ends = Vec::with_capacity(verticals.len());
    for (k, (a, b)) in verticals.iter().enumerate() {
        let name = format!("--vertical[{k}]");
        let (da, db) = (direction(camera, &name, *a)?, direction(camera, &name, *b)?);
        let n = da.cross(db);
        if n.norm() < 1e-9 {
            return Err(Error::param(
                name,
                format!("{},{},{},{}", a.u, a.v, b.u, b.v),
                "the two ends must be distinct points",
            ));
        }
        normals.push(n.normalized());
        ends.push((da, db));
    }
    let up = if normals.len() == 1 {
        // One segment: the up direction closest to the camera's that lies in its plane.
        let n = normals[0];
        y.minus(n.scale(n.dot(y))).normalized()
    } else {
        let mut m = [[0.0; 3]; 3];
        for n in &normals {
            let c = [n.x, n.y, n.z];
            for (i, row) in m.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell += c[i] * c[j];
                }
            }
        }
        smallest_eigenvector(m)
    };
    Ok((if up.y < 0.0 { up.scale(-1.0) } else { up }, ends))
}

/// Azimuth and elevation in the levelled frame.
fn level_angles(level: &Mat3, d: Vec3) -> (f64, f64) {
    level.apply(d).angles()
}

fn positive(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::param(name, v, "must be a positive length"))
    }
}

/// One evaluation of the whole chain from clicks and reference length.
fn solve(camera: &Camera, req: &Request) -> Result<Solution> {
    let up = estimate_up(camera, &req.verticals)?;
    let level = leveller(up);
    let (azimuth, feet_e) = level_angles(&level, direction(camera, "--feet", req.feet)?);
    let (_, head_e) = level_angles(&level, direction(camera, "--head", req.head)?);
    let depression = -feet_e;
    if depression <= 1e-6 {
        return Err(Error::param("--feet", click_param(req.feet), "the feet must be seen below the horizon"));
    }
    if head_e <= feet_e {
        return Err(Error::param("--head", click_param(req.head), "the head must be seen above the feet"));
    }
    let camera_height = match req.reference {
        Reference::CameraHeight { height, .. } => positive("--camera-height", height)?,
        Reference::Tripod { spacing, foot, .. } => {
            let s = positive("--tripod-spacing", spacing)?;
            let (_, e) = level_angles(&level, direction(camera, "--tripod-foot", foot)?);
            if -e <= 1e-6 {
                return Err(Error::param(
                    "--tripod-foot",
                    click_param(foot),
                    "the leg tip must be seen below the horizon",
                ));
            }
            // d = s / (2 cos 30°); seen at θ0 from the nadir: Hc = d / tan θ0 = d tan δ.
            let d = s / (2.0 * (std::f64::consts::PI / 6.0).cos());
            d * (-e).tan()
        }
        Reference::Object { base, top, height, .. } => {
            let h = positive("--reference-height", height)?;
            let (_, be) = level_angles(&level, direction(camera, "--reference-base", base)?);
            let (_, te) = level_angles(&level, direction(camera, "--reference-top", top)?);
            if -be <= 1e-6 {
                return Err(Error::param(
                    "--reference-base",
                    click_param(base),
                    "the base must be seen below the horizon",
                ));
            }
            if te <= be {
                return Err(Error::param("--reference-top", click_param(top), "the top must be seen above the base"));
            }
            h / (1.0 + te.tan() / (-be).tan())
        }
    };
    let distance = camera_height / depression.tan();
    let height = camera_height + distance * head_e.tan();
    Ok(Solution { height, camera_height, distance, depression, elevation: head_e, azimuth, up })
}

/// Where an input's uncertainty comes from, for the contributions to the height's sigma.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// The clicked pixels (feet, head, reference points, verticals).
    Clicks,
    /// The image circle: centre and radius.
    Circle,
    /// The lens: field of view and Kannala–Brandt coefficients.
    Lens,
    /// The camera's installation angles (yaw, pitch, roll).
    Tilt,
    /// The reference length (camera height, tripod spacing, object height).
    Reference,
}

impl Source {
    /// Every source, in report order.
    pub const ALL: [Source; 5] = [Source::Clicks, Source::Circle, Source::Lens, Source::Tilt, Source::Reference];

    /// Its name in words.
    pub fn words(self) -> &'static str {
        match self {
            Source::Clicks => "the clicks",
            Source::Circle => "the image circle (centre, radius)",
            Source::Lens => "the lens (field of view, coefficients)",
            Source::Tilt => "the camera's tilt",
            Source::Reference => "the reference length",
        }
    }
}

/// Each source's one-sigma share of the height; they add in quadrature to `height_sigma`.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Contributions {
    /// From the clicks.
    pub clicks: f64,
    /// From the image circle's centre and radius.
    pub circle: f64,
    /// From the field of view and lens coefficients.
    pub lens: f64,
    /// From the camera's pitch and roll (and yaw).
    pub tilt: f64,
    /// From the reference length.
    pub reference: f64,
}

impl Contributions {
    /// The share of one source.
    pub fn of(&self, s: Source) -> f64 {
        match s {
            Source::Clicks => self.clicks,
            Source::Circle => self.circle,
            Source::Lens => self.lens,
            Source::Tilt => self.tilt,
            Source::Reference => self.reference,
        }
    }

    fn slot(&mut self, s: Source) -> &mut f64 {
        match s {
            Source::Clicks => &mut self.clicks,
            Source::Circle => &mut self.circle,
            Source::Lens => &mut self.lens,
            Source::Tilt => &mut self.tilt,
            Source::Reference => &mut self.reference,
        }
    }

    /// The largest share, if any is above zero.
    pub fn dominant(&self) -> Option<Source> {
        Source::ALL.into_iter().filter(|&s| self.of(s) > 0.0).max_by(|&a, &b| self.of(a).total_cmp(&self.of(b)))
    }
}

/// One uncertain value of the camera model, varied in its configuration field.
#[derive(Debug, Clone, Copy)]
enum Knob {
    /// Centre x, y of the single lens (None) or of lens i.
    CenterX(Option<usize>),
    CenterY(Option<usize>),
    Radius(Option<usize>),
    Fov(Option<usize>),
    K(Option<usize>, usize),
    Yaw,
    Pitch,
    Roll,
}

impl Knob {
    fn source(self) -> Source {
        match self {
            Knob::CenterX(_) | Knob::CenterY(_) | Knob::Radius(_) => Source::Circle,
            Knob::Fov(_) | Knob::K(..) => Source::Lens,
            Knob::Yaw | Knob::Pitch | Knob::Roll => Source::Tilt,
        }
    }

    fn name(self) -> String {
        let at = |l: Option<usize>| l.map(|i| format!("lens[{i}].")).unwrap_or_default();
        match self {
            Knob::CenterX(l) | Knob::CenterY(l) => format!("{}center_sigma", at(l)),
            Knob::Radius(l) => format!("{}radius_sigma", at(l)),
            Knob::Fov(l) => format!("{}fov_sigma", at(l)),
            Knob::K(l, _) => format!("{}k_sigma", at(l)),
            Knob::Yaw => "camera_yaw_sigma".into(),
            Knob::Pitch => "camera_pitch_sigma".into(),
            Knob::Roll => "camera_roll_sigma".into(),
        }
    }

    /// The spec with this value moved by `delta` (the spec has its defaults written out).
    fn nudge(self, spec: &CameraSpec, delta: f64) -> CameraSpec {
        let mut s = spec.clone();
        let bump = |v: &mut Option<f64>| *v = Some(v.unwrap_or(0.0) + delta);
        let bump2 = |v: &mut Option<[f64; 2]>, i: usize| {
            let mut a = v.unwrap_or([0.0; 2]);
            a[i] += delta;
            *v = Some(a);
        };
        let bump4 = |v: &mut Option<[f64; 4]>, i: usize| {
            let mut a = v.unwrap_or([0.0; 4]);
            a[i] += delta;
            *v = Some(a);
        };
        let lens = |s: &mut CameraSpec, i: usize, f: &mut dyn FnMut(&mut LensSpec)| {
            if let Some(LensField::Lenses(l)) = &mut s.lens {
                if let Some(l) = l.get_mut(i) {
                    f(l);
                }
            }
        };
        match self {
            Knob::CenterX(None) => bump2(&mut s.center, 0),
            Knob::CenterY(None) => bump2(&mut s.center, 1),
            Knob::Radius(None) => bump(&mut s.radius),
            Knob::Fov(None) => bump(&mut s.fov),
            Knob::K(None, j) => bump4(&mut s.k, j),
            Knob::CenterX(Some(i)) => lens(&mut s, i, &mut |l| bump2(&mut l.center, 0)),
            Knob::CenterY(Some(i)) => lens(&mut s, i, &mut |l| bump2(&mut l.center, 1)),
            Knob::Radius(Some(i)) => lens(&mut s, i, &mut |l| bump(&mut l.radius)),
            Knob::Fov(Some(i)) => lens(&mut s, i, &mut |l| bump(&mut l.fov)),
            Knob::K(Some(i), j) => lens(&mut s, i, &mut |l| bump4(&mut l.k, j)),
            Knob::Yaw => bump(&mut s.camera_yaw),
            Knob::Pitch => bump(&mut s.camera_pitch),
            Knob::Roll => bump(&mut s.camera_roll),
        }
        s
    }

    /// The finite-difference step, in the value's unit.
    fn step(self) -> f64 {
        match self {
            Knob::K(..) => 1e-5,
            _ => 1e-3,
        }
    }
}

/// The camera model's uncertain values with their sigmas (those above zero).
fn knobs(spec: &CameraSpec) -> Vec<(Knob, f64)> {
    let mut out = Vec::new();
    let mut lens = |l: Option<usize>, c: Option<[f64; 2]>, r: Option<f64>, f: Option<f64>, k: Option<[f64; 4]>| {
        if let Some(c) = c {
            out.push((Knob::CenterX(l), c[0]));
            out.push((Knob::CenterY(l), c[1]));
        }
        if let Some(r) = r {
            out.push((Knob::Radius(l), r));
        }
        if let Some(f) = f {
            out.push((Knob::Fov(l), f));
        }
        if let Some(k) = k {
            out.extend((0..4).map(|j| (Knob::K(l, j), k[j])));
        }
    };
    match &spec.lens {
        Some(LensField::Lenses(list)) => {
            for (i, l) in list.iter().enumerate() {
                lens(Some(i), l.center_sigma, l.radius_sigma, l.fov_sigma, l.k_sigma);
            }
        }
        _ => lens(None, spec.center_sigma, spec.radius_sigma, spec.fov_sigma, spec.k_sigma),
    }
    for (knob, sig) in [
        (Knob::Yaw, spec.camera_yaw_sigma),
        (Knob::Pitch, spec.camera_pitch_sigma),
        (Knob::Roll, spec.camera_roll_sigma),
    ] {
        if let Some(sig) = sig {
            out.push((knob, sig));
        }
    }
    out.retain(|(_, s)| *s > 0.0);
    out
}

/// The request's inputs as a flat vector (clicks, then the reference length), with their
/// sigmas and sources, and back.
fn params(req: &Request) -> (Vec<f64>, Vec<f64>, Vec<Source>) {
    let mut p = vec![req.feet.u, req.feet.v, req.head.u, req.head.v];
    let mut s = vec![req.click_sigma; 4];
    let mut src = vec![Source::Clicks; 4];
    match req.reference {
        Reference::CameraHeight { height, sigma } => {
            p.push(height);
            s.push(sigma);
            src.push(Source::Reference);
        }
        Reference::Tripod { spacing, sigma, foot } => {
            p.extend([foot.u, foot.v, spacing]);
            s.extend([req.click_sigma, req.click_sigma, sigma]);
            src.extend([Source::Clicks, Source::Clicks, Source::Reference]);
        }
        Reference::Object { base, top, height, sigma } => {
            p.extend([base.u, base.v, top.u, top.v, height]);
            s.extend([req.click_sigma, req.click_sigma, req.click_sigma, req.click_sigma, sigma]);
            src.extend([Source::Clicks, Source::Clicks, Source::Clicks, Source::Clicks, Source::Reference]);
        }
    }
    for (a, b) in &req.verticals {
        p.extend([a.u, a.v, b.u, b.v]);
        s.extend([req.click_sigma; 4]);
        src.extend([Source::Clicks; 4]);
    }
    (p, s, src)
}

fn with_params(req: &Request, p: &[f64]) -> Request {
    let c = |i: usize| Click { u: p[i], v: p[i + 1] };
    let mut r = req.clone();
    r.feet = c(0);
    r.head = c(2);
    let mut at = 4;
    r.reference = match req.reference {
        Reference::CameraHeight { sigma, .. } => {
            at += 1;
            Reference::CameraHeight { height: p[4], sigma }
        }
        Reference::Tripod { sigma, .. } => {
            at += 3;
            Reference::Tripod { spacing: p[6], sigma, foot: c(4) }
        }
        Reference::Object { sigma, .. } => {
            at += 5;
            Reference::Object { base: c(4), top: c(6), height: p[8], sigma }
        }
    };
    for k in 0..r.verticals.len() {
        r.verticals[k] = (c(at + 4 * k), c(at + 4 * k + 2));
    }
    r
}

fn check_click_sigma(req: &Request) -> Result<()> {
    if !(req.click_sigma.is_finite() && req.click_sigma >= 0.0) {
        return Err(Error::param("--click-sigma", req.click_sigma, "must be zero or a positive number of pixels"));
    }
    Ok(())
}

/// The gradient of (height, camera height, distance) along one input by central differences,
/// one-sided where a step leaves the image or the lens; None when neither side evaluates.
fn gradient(centre: [f64; 3], h: f64, eval: impl Fn(f64) -> Option<[f64; 3]>) -> Option<[f64; 3]> {
    match (eval(h), eval(-h)) {
        (Some(a), Some(b)) => Some([0, 1, 2].map(|k| (a[k] - b[k]) / (2.0 * h))),
        (Some(a), None) => Some([0, 1, 2].map(|k| (a[k] - centre[k]) / h)),
        (None, Some(b)) => Some([0, 1, 2].map(|k| (centre[k] - b[k]) / h)),
        (None, None) => None,
    }
}

fn triple(s: &Solution) -> [f64; 3] {
    [s.height, s.camera_height, s.distance]
}

/// Measures with a known camera, propagating the clicks' and the reference's uncertainty to
/// first order (numerical Jacobian).
pub fn measure(camera: &Camera, req: &Request) -> Result<Measurement> {
    check_click_sigma(req)?;
    let base = solve(camera, req)?;
    let mut acc = Accumulator::default();
    request_terms(req, &base, &mut acc, |r| solve(camera, r).ok());
    Ok(acc.finish(&base))
}

/// Measures on an image of `width` × `height` pixels whose camera is `spec`, propagating to
/// first order every uncertainty: the clicks', the reference's, and the camera model's
/// (`center_sigma`, `radius_sigma`, `fov_sigma`, `k_sigma`, `camera_yaw_sigma`,
/// `camera_pitch_sigma`, `camera_roll_sigma` of the spec, or of its lenses). The result says
/// how much each source contributes.
pub fn measure_with_model(spec: &CameraSpec, width: u32, height: u32, req: &Request) -> Result<Measurement> {
    check_click_sigma(req)?;
    let spec = spec.with_defaults(width, height);
    let camera = spec.build(width, height)?;
    let base = solve(&camera, req)?;
    let mut acc = Accumulator::default();
    request_terms(req, &base, &mut acc, |r| solve(&camera, r).ok());
    let centre = triple(&base);
    let mut lens_terms: Vec<(Knob, [f64; 3], f64)> = Vec::new();
    for (knob, sigma) in knobs(&spec) {
        let h = knob.step();
        let eval = |delta: f64| {
            let cam = knob.nudge(&spec, delta).build(width, height).ok()?;
            solve(&cam, req).ok().map(|s| triple(&s))
        };
        let grad = gradient(centre, h, eval).ok_or_else(|| {
            Error::param(
                knob.name(),
                sigma,
                "varying the camera by it puts the clicks outside the lens; check the camera model",
            )
        })?;
        acc.add(knob.source(), grad, sigma);
        lens_terms.push((knob, grad, sigma));
    }
    // The lens's values are fitted together: their correlations (fov with k1 strongly) add
    // the cross terms 2 ρ σᵢ σⱼ gᵢ gⱼ of the full covariance.
    for (a, (ka, ga, sa)) in lens_terms.iter().enumerate() {
        for (kb, gb, sb) in &lens_terms[a + 1..] {
            if let Some(rho) = correlation(&spec, *ka, *kb) {
                acc.add_cross(Source::Lens, *ga, *gb, rho * sa * sb);
            }
        }
    }
    Ok(acc.finish(&base))
}

/// The correlation between two of the lens's values (fov, k1..kn of the same lens) from the
/// camera's `k_correlation`, when it has one covering both.
fn correlation(spec: &CameraSpec, a: Knob, b: Knob) -> Option<f64> {
    let index = |k: Knob| match k {
        Knob::Fov(l) => Some((l, 0)),
        Knob::K(l, j) => Some((l, j + 1)),
        _ => None,
    };
    let ((la, i), (lb, j)) = (index(a)?, index(b)?);
    if la != lb {
        return None;
    }
    let m = match (&spec.lens, la) {
        (Some(LensField::Lenses(list)), Some(l)) => list.get(l)?.k_correlation.as_ref()?,
        _ => spec.k_correlation.as_ref()?,
    };
    m.get(i)?.get(j).copied()
}

/// The clicks' and the reference length's terms.
fn request_terms(req: &Request, base: &Solution, acc: &mut Accumulator, solve: impl Fn(&Request) -> Option<Solution>) {
    let (p, sig, src) = params(req);
    let centre = triple(base);
    for i in 0..p.len() {
        if sig[i] == 0.0 {
            continue;
        }
        let h = if src[i] == Source::Reference { 1e-4 * p[i].abs().max(1.0) } else { 1e-3 };
        let eval = |delta: f64| {
            let mut q = p.clone();
            q[i] += delta;
            solve(&with_params(req, &q)).map(|s| triple(&s))
        };
        acc.add(src[i], gradient(centre, h, eval).unwrap_or([0.0; 3]), sig[i]);
    }
}

/// Sums of squared first-order terms.
#[derive(Default)]
struct Accumulator {
    var: [f64; 3],
    height_by_source: [f64; 5],
}

impl Accumulator {
    fn add(&mut self, source: Source, grad: [f64; 3], sigma: f64) {
        for (v, g) in self.var.iter_mut().zip(grad) {
            *v += (g * sigma).powi(2);
        }
        let i = Source::ALL.iter().position(|&s| s == source).unwrap_or(0);
        self.height_by_source[i] += (grad[0] * sigma).powi(2);
    }

    /// The cross term of two correlated inputs of one source (`cov` = ρ σa σb).
    fn add_cross(&mut self, source: Source, ga: [f64; 3], gb: [f64; 3], cov: f64) {
        for (v, (a, b)) in self.var.iter_mut().zip(ga.iter().zip(gb)) {
            *v += 2.0 * a * b * cov;
        }
        let i = Source::ALL.iter().position(|&s| s == source).unwrap_or(0);
        self.height_by_source[i] += 2.0 * ga[0] * gb[0] * cov;
    }

    fn finish(&self, base: &Solution) -> Measurement {
        let mut contributions = Contributions::default();
        for (i, s) in Source::ALL.into_iter().enumerate() {
            *contributions.slot(s) = self.height_by_source[i].max(0.0).sqrt();
        }
        Measurement {
            height: base.height,
            height_sigma: self.var[0].max(0.0).sqrt(),
            camera_height: base.camera_height,
            camera_height_sigma: self.var[1].max(0.0).sqrt(),
            ground_distance: base.distance,
            ground_distance_sigma: self.var[2].max(0.0).sqrt(),
            feet_depression: deg(base.depression),
            head_elevation: deg(base.elevation),
            azimuth: deg(base.azimuth),
            tilt: deg(base.up.y.clamp(-1.0, 1.0).acos()),
            up: [base.up.x, base.up.y, base.up.z],
            contributions,
            dominant: contributions.dominant(),
        }
    }
}

/// The camera model as given, in the configuration's field names and units (degrees), with
/// its uncertainties (name, source and views left out).
pub fn model_json(spec: &CameraSpec) -> serde_json::Value {
    let mut c = spec.clone();
    c.view.clear();
    c.name = None;
    c.source = None;
    serde_json::to_value(c).unwrap_or_default()
}

/// What a measurement was made on, for its ledger record: the clicked image, the
/// configuration and camera it names (absolute path, or None when given by options).
pub struct Clicked<'a> {
    /// The clicked image's path.
    pub image: String,
    /// `--config`'s path.
    pub config: Option<String>,
    /// `--camera`.
    pub config_camera: Option<&'a str>,
}

/// The ledger record of a measurement: the clicks, the reference, the camera resolved and as
/// given, and the result.
pub fn record(
    src: Clicked<'_>,
    camera: &Camera,
    model: Option<&CameraSpec>,
    req: &Request,
    m: &Measurement,
) -> Measure {
    Measure {
        image: src.image,
        camera: value(camera),
        feet: value(&req.feet),
        head: value(&req.head),
        verticals: value(&req.verticals),
        reference: value(&req.reference),
        click_sigma: req.click_sigma,
        camera_model: model.map(model_json),
        config: src.config,
        config_camera: src.config_camera.map(String::from),
        view: None,
        result: value(m),
    }
}

/// A value as JSON.
fn value<T: serde::Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or_default()
}

/// The document `measure --json` prints (and `serve`'s `/api/measure` answers); `image`
/// names the clicked picture.
pub fn json_document(
    image: serde_json::Value,
    model: Option<&CameraSpec>,
    req: &Request,
    m: &Measurement,
) -> serde_json::Value {
    serde_json::json!({
        "height_sigma_contributions": m.contributions,
        "dominant": m.dominant,
        "camera_model": model.map(model_json),
        "image": image,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvector_of_a_diagonal_matrix() {
        let v = smallest_eigenvector([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        assert!((v.y.abs() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn leveller_takes_up_to_y() {
        let up = Vec3::new(0.1, 0.98, -0.05).normalized();
        let r = leveller(up).apply(up);
        assert!((r.y - 1.0).abs() < 1e-12 && r.x.abs() < 1e-12 && r.z.abs() < 1e-12);
    }
}
