//! Knowing the camera from its own footage (SPEC §10): the image circle(s) of a fisheye or
//! dual-fisheye frame, the lens's field of view and model from lines straight in the world,
//! and the camera's tilt from segments vertical in the world — each with a one-sigma
//! uncertainty, and as a camera block the configuration accepts.
//!
//! - [`circle`](Brightness): the lit disc's boundary, sub-pixel, robust to a circle cut off by
//!   the frame, burnt-in text and dark scenes (over a video, the brightest of many frames);
//! - `plumb`: fov and model (or Kannala–Brandt coefficients) that make the clicked lines
//!   straight (great circles);
//! - `lines`: lines straight in the world found in a fisheye frame (edges, chains, those some
//!   lens makes straight and that agree), for `plumb` when none were clicked;
//! - `tilt`: `measure`'s levelling from verticals, as `camera_yaw/pitch/roll`;
//! - `overlap`: a dual fisheye's fields of view and relative orientation of its lenses, from
//!   where both see (photometric, in the overlap band), and the misalignment before and after;
//! - `annotate`: the picture of what was found.
//!
//! Pure computation on pixels already decoded: no I/O (the command does it). What this
//! module never does: guess a value it did not measure without saying so — an unmeasured fov
//! or lens model is reported as the default it is, with no sigma.

mod annotate;
mod circle;
mod lines;
mod overlap;
mod plumb;
mod tilt;

pub use annotate::annotate;
pub use circle::{Brightness, Circle};
pub use lines::AutoLines;
pub use overlap::{Alignment, FovFit, Misalignment, Pose};
pub use plumb::{Candidate, LensFit};
pub use tilt::Tilt;

use crate::config::{CameraSpec, LensField, LensKind, LensSpec, Mount, ProjectionKind};
use crate::error::{Error, Result};
use crate::measure::Click;

/// What the examiner knows or has clicked.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// `Fisheye` or `DualFisheye`.
    pub projection: ProjectionKind,
    /// A lens model known in advance (otherwise every model is tried on the lines).
    pub lens: Option<LensKind>,
    /// A field of view known in advance, degrees (then the lines do not fit it).
    pub fov: Option<f64>,
    /// How the camera is installed (default: ceiling for a fisheye, wall for a dual fisheye).
    pub mount: Option<Mount>,
    /// Image circles given instead of found: (centre, radius), one per lens.
    pub circles: Vec<([f64; 2], f64)>,
    /// Rotation of each dual-fisheye circle in the frame, degrees (a Theta S live frame: −90, 90);
    /// `None`: 0, 0 for the first lens, the second's relative roll searched all round.
    pub lens_roll: Option<[f64; 2]>,
    /// Align a dual fisheye's lenses in their overlap (fov, relative orientation).
    pub align: bool,
    /// Each lens of a dual fisheye its own fov (default: one for both).
    pub fov_per_lens: bool,
    /// Points along lines straight in the world, one list per line.
    pub lines: Vec<Vec<Click>>,
    /// Segments vertical in the world.
    pub verticals: Vec<(Click, Click)>,
    /// One-sigma uncertainty of each clicked coordinate, pixels.
    pub click_sigma: f64,
    /// A fisheye without `lines` (and without a given fov): find lines in the frame.
    pub auto_lines: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            projection: ProjectionKind::Fisheye,
            lens: None,
            fov: None,
            mount: None,
            circles: Vec::new(),
            lens_roll: None,
            align: true,
            fov_per_lens: false,
            lines: Vec::new(),
            verticals: Vec::new(),
            click_sigma: 1.0,
            auto_lines: false,
        }
    }
}

/// Everything found, with one-sigma uncertainties.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Calibration {
    /// `fisheye` or `dual-fisheye`.
    pub projection: ProjectionKind,
    /// Frame width.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// The image circle of each lens.
    pub circles: Vec<Circle>,
    /// Whether the circles were found in the picture (false: given by the user).
    pub circles_found: bool,
    /// The lens model used (measured when `lens_fit` says so, else given or the default).
    pub lens: LensKind,
    /// The field of view, degrees.
    pub fov: f64,
    /// Its one sigma, when it was measured.
    pub fov_sigma: Option<f64>,
    /// The plumb-line fit, when lines were given.
    pub lens_fit: Option<LensFit>,
    /// The levelling orientation, when verticals were given.
    pub tilt: Option<Tilt>,
    /// The mount assumed.
    pub mount: Mount,
    /// Rotation of each dual-fisheye circle in the frame, degrees (as given or 0, 0; the
    /// alignment's poses, when there is one, are what the camera block uses).
    pub lens_roll: [f64; 2],
    /// A dual fisheye's alignment in the overlap, when it was made.
    pub alignment: Option<Alignment>,
    /// The lines, each with the lens it was clicked in.
    pub lines: Vec<(usize, Vec<Click>)>,
    /// The verticals.
    pub verticals: Vec<(Click, Click)>,
    /// The automatic line search, when it was made (its lines, if used, are `lines`).
    pub auto_lines: Option<AutoLines>,
}

fn click_text(c: Click) -> String {
    format!("{},{}", c.u, c.v)
}

impl Calibration {
    /// The camera block this calibration stands for (the configuration's schema).
    pub fn spec(&self) -> CameraSpec {
        let mut s = spec_with(self, &self.params());
        // The uncertainties of what was measured, as `-o camera.toml` writes them.
        if let Some(t) = &self.tilt {
            s.camera_yaw_sigma = Some(t.camera_yaw_sigma);
            s.camera_pitch_sigma = Some(t.camera_pitch_sigma);
            s.camera_roll_sigma = Some(t.camera_roll_sigma);
        }
        let found = self.circles_found;
        match &mut s.lens {
            Some(LensField::Lenses(lenses)) => {
                for (k, (l, c)) in lenses.iter_mut().zip(&self.circles).enumerate() {
                    if found {
                        l.center_sigma = Some(c.center_sigma);
                        l.radius_sigma = Some(c.radius_sigma);
                    }
                    l.fov_sigma = match &self.alignment {
                        Some(a) if a.fov_fit != FovFit::Fixed => Some(a.fov_sigma[k]),
                        _ => self.fov_sigma,
                    };
                    l.k_sigma = self.lens_fit.as_ref().and_then(|f| f.k_sigma);
                    l.k_correlation = self.k_correlation();
                }
            }
            _ => {
                if found {
                    s.center_sigma = Some(self.circles[0].center_sigma);
                    s.radius_sigma = Some(self.circles[0].radius_sigma);
                }
                s.fov_sigma = self.fov_sigma;
                s.k_sigma = self.lens_fit.as_ref().and_then(|f| f.k_sigma);
                s.k_correlation = self.k_correlation();
            }
        }
        s
    }

    /// The parameters that carry an uncertainty: each circle's centre and radius, the fov,
    /// then (Kannala–Brandt) k1..k4.
    fn params(&self) -> Vec<f64> {
        let mut p: Vec<f64> = self.circles.iter().flat_map(|c| [c.center[0], c.center[1], c.radius]).collect();
        p.push(self.fov);
        if let Some(k) = self.k() {
            p.extend(k);
        }
        p
    }

    fn sigmas(&self) -> Vec<f64> {
        let mut s: Vec<f64> =
            self.circles.iter().flat_map(|c| [c.center_sigma[0], c.center_sigma[1], c.radius_sigma]).collect();
        s.push(self.fov_sigma.unwrap_or(0.0));
        if let Some(k) = self.lens_fit.as_ref().and_then(|f| f.k_sigma) {
            s.extend(k);
        }
        s
    }

    /// The correlation matrix of the fov and k1..kn, when the coefficients were fitted
    /// (rounded to three decimals, as the camera block writes it).
    pub fn k_correlation(&self) -> Option<Vec<Vec<f64>>> {
        let f = self.lens_fit.as_ref().filter(|f| f.k.is_some() && !f.k_correlation.is_empty())?;
        Some(f.k_correlation.iter().map(|row| row.iter().map(|v| (v * 1000.0).round() / 1000.0).collect()).collect())
    }

    /// The Kannala–Brandt coefficients, when they were fitted.
    pub fn k(&self) -> Option<[f64; 4]> {
        self.lens_fit.as_ref().and_then(|f| f.k)
    }

    /// The geometry model of the lens found (with its coefficients).
    pub fn model(&self) -> crate::geometry::LensModel {
        match (self.lens, self.k()) {
            (LensKind::KannalaBrandt, Some(k)) => crate::geometry::LensModel::KannalaBrandt { k },
            (kind, _) => plumb::model_of(kind),
        }
    }
}

/// The camera block for parameters `p` (see [`Calibration::params`]).
fn spec_with(c: &Calibration, p: &[f64]) -> CameraSpec {
    let at = 3 * c.circles.len();
    let fov = p[at];
    let kb = (p.len() >= at + 5).then(|| [p[at + 1], p[at + 2], p[at + 3], p[at + 4]]);
    let (yaw, pitch, roll) = match &c.tilt {
        Some(t) => (Some(t.camera_yaw), Some(t.camera_pitch), Some(t.camera_roll)),
        None => (None, None, None),
    };
    let base = CameraSpec { projection: Some(c.projection), mount: Some(c.mount), ..CameraSpec::default() };
    let base = CameraSpec { camera_yaw: yaw, camera_pitch: pitch, camera_roll: roll, ..base };
    match c.projection {
        ProjectionKind::DualFisheye => {
            let lens = |k: usize| {
                let (fov, pose) = match &c.alignment {
                    // The aligned fovs, moved with the common value (for the tilt's propagation).
                    Some(a) => (a.fov[k] + (fov - c.fov), a.pose[k]),
                    None => (fov, Pose { yaw: if k == 0 { 0.0 } else { 180.0 }, pitch: 0.0, roll: c.lens_roll[k] }),
                };
                LensSpec {
                    center: Some([p[3 * k], p[3 * k + 1]]),
                    radius: Some(p[3 * k + 2]),
                    fov: Some(fov),
                    lens: Some(c.lens),
                    k: kb,
                    yaw: Some(pose.yaw),
                    pitch: (pose.pitch != 0.0).then_some(pose.pitch),
                    roll: Some(pose.roll),
                    ..LensSpec::default()
                }
            };
            CameraSpec { lens: Some(LensField::Lenses(vec![lens(0), lens(1)])), ..base }
        }
        _ => CameraSpec {
            lens: Some(LensField::Model(c.lens)),
            fov: Some(fov),
            k: kb,
            center: Some([p[0], p[1]]),
            radius: Some(p[2]),
            ..base
        },
    }
}

/// Checks the clicks against the frame.
fn check_clicks(o: &Options, w: u32, h: u32) -> Result<()> {
    let inside = |c: &Click| {
        c.u.is_finite() && c.v.is_finite() && c.u >= 0.0 && c.v >= 0.0 && c.u <= w as f64 && c.v <= h as f64
    };
    for (k, line) in o.lines.iter().enumerate() {
        if line.len() < 3 {
            return Err(Error::param(
                format!("--line[{k}]"),
                line.iter().map(|c| click_text(*c)).collect::<Vec<_>>().join(":"),
                "a line needs at least 3 points (U,V:U,V:U,V…) to show its curvature",
            ));
        }
        if let Some(c) = line.iter().find(|c| !inside(c)) {
            return Err(Error::param(format!("--line[{k}]"), click_text(*c), format!("outside the {w}x{h} image")));
        }
    }
    for (k, (a, b)) in o.verticals.iter().enumerate() {
        if let Some(c) = [a, b].into_iter().find(|c| !inside(c)) {
            return Err(Error::param(format!("--vertical[{k}]"), click_text(*c), format!("outside the {w}x{h} image")));
        }
    }
    if !(o.click_sigma.is_finite() && o.click_sigma >= 0.0) {
        return Err(Error::param("--click-sigma", o.click_sigma, "must be zero or a positive number of pixels"));
    }
    if let Some(f) = o.fov {
        if !(f.is_finite() && f > 0.0 && f <= 360.0) {
            return Err(Error::param("--fov", f, "must be a field of view in degrees, 0 < fov ≤ 360"));
        }
        if !o.lines.is_empty() {
            return Err(Error::param(
                "--fov",
                f,
                "the lines are there to measure the fov: give --fov or --line, not both",
            ));
        }
    }
    if o.lens == Some(LensKind::KannalaBrandt) && o.lines.is_empty() {
        return Err(Error::param(
            "--lens",
            "kannala-brandt",
            "Kannala–Brandt coefficients are fitted from lines straight in the world: give --line U,V:U,V:… (or another --lens)",
        ));
    }
    Ok(())
}

/// The lens (index) whose circle holds a point most centrally.
fn lens_of(circles: &[Circle], c: Click) -> usize {
    let off = |k: usize| (c.u - circles[k].center[0]).hypot(c.v - circles[k].center[1]) / circles[k].radius;
    (0..circles.len()).min_by(|&a, &b| off(a).total_cmp(&off(b))).unwrap_or(0)
}

/// Calibrates from the frame's brightness (one still, or the brightest of a video's frames).
pub fn calibrate(b: &Brightness, o: &Options) -> Result<Calibration> {
    let (w, h) = (b.width as u32, b.height as u32);
    let lenses = match o.projection {
        ProjectionKind::Fisheye => 1,
        ProjectionKind::DualFisheye => 2,
        other => {
            return Err(Error::param("--projection", other, "calibrate knows fisheye and dual-fisheye frames"));
        }
    };
    check_clicks(o, w, h)?;
    let (circles, found) = if o.circles.is_empty() {
        let regions = match lenses {
            1 => vec![circle::whole(b)],
            _ => circle::halves(b).to_vec(),
        };
        let names =
            if lenses == 1 { vec!["image circle"] } else { vec!["image circle of lens 0", "image circle of lens 1"] };
        let found: Result<Vec<Circle>> = regions.iter().zip(names).map(|(r, n)| circle::find(b, *r, n)).collect();
        (found?, true)
    } else {
        if o.circles.len() != lenses {
            return Err(Error::param(
                "--center/--radius",
                format!("{} circles", o.circles.len()),
                format!("a {} frame has {lenses}", o.projection),
            ));
        }
        let given = o
            .circles
            .iter()
            .map(|&(c, r)| Circle {
                center: c,
                center_sigma: [0.0; 2],
                radius: r,
                radius_sigma: 0.0,
                edge_points: 0,
                inliers: 0,
                rms: 0.0,
                coverage: 0.0,
                edge_width: 0.0,
            })
            .collect();
        (given, false)
    };
    let mut lines: Vec<(usize, Vec<Click>)> = o.lines.iter().map(|l| (lens_of(&circles, l[0]), l.clone())).collect();
    let kinds: Vec<LensKind> = match o.lens {
        Some(k) => vec![k],
        None => vec![LensKind::Equidistant, LensKind::Equisolid, LensKind::Stereographic, LensKind::Orthographic],
    };
    // No lines clicked: look for some (a single fisheye whose fov is not given).
    let mut auto_lines = None;
    let mut auto_fit = None;
    if lines.is_empty() && o.auto_lines && lenses == 1 && o.fov.is_none() && o.lens != Some(LensKind::KannalaBrandt) {
        let (found, used, fit) = lines::find(b, &circles[0], &kinds);
        lines = used.into_iter().map(|l| (0, l)).collect();
        auto_lines = Some(found);
        auto_fit = fit;
    }
    let (lens, fov, fov_sigma, lens_fit) = if let Some(fit) = auto_fit {
        (fit.lens, fit.fov, Some(fit.fov_sigma), Some(fit))
    } else if lines.is_empty() {
        let default = if lenses == 1 { 180.0 } else { 190.0 };
        (o.lens.unwrap_or(LensKind::Equidistant), o.fov.unwrap_or(default), None, None)
    } else {
        let fit = if o.lens == Some(LensKind::KannalaBrandt) {
            plumb::fit_kannala_brandt(&lines, &circles)?
        } else {
            plumb::fit(&lines, &circles, &kinds)?
        };
        (fit.lens, fit.fov, Some(fit.fov_sigma), Some(fit))
    };
    let mount = o.mount.unwrap_or(if lenses == 1 { Mount::Ceiling } else { Mount::Wall });
    let mut cal = Calibration {
        projection: o.projection,
        width: w,
        height: h,
        circles,
        circles_found: found,
        lens,
        fov,
        fov_sigma,
        lens_fit,
        tilt: None,
        mount,
        lens_roll: o.lens_roll.unwrap_or([0.0, 0.0]),
        alignment: None,
        lines,
        verticals: o.verticals.clone(),
        auto_lines,
    };
    if lenses == 2 && o.align {
        let c = &cal.circles;
        let start = overlap::Start {
            model: cal.model(),
            circles: [0, 1].map(|k| [c[k].center[0], c[k].center[1], c[k].radius]),
            circle_sigmas: [0, 1].map(|k| [c[k].center_sigma[0], c[k].center_sigma[1], c[k].radius_sigma]),
            fov: [cal.fov; 2],
            roll: cal.lens_roll,
            fov_fit: if o.fov.is_some() || cal.lens_fit.is_some() {
                FovFit::Fixed
            } else if o.fov_per_lens {
                FovFit::PerLens
            } else {
                FovFit::Common
            },
            roll_given: o.lens_roll.is_some(),
        };
        let a = overlap::align(b, &start)?;
        if a.fov_fit != FovFit::Fixed {
            cal.fov = (a.fov[0] + a.fov[1]) / 2.0;
            cal.fov_sigma = Some(if a.fov_fit == FovFit::Common {
                a.fov_sigma[0]
            } else {
                0.5 * a.fov_sigma[0].hypot(a.fov_sigma[1])
            });
        }
        cal.alignment = Some(a);
    }
    // The camera must build (a fov the model cannot cover, a centre outside the frame).
    cal.spec().build(w, h)?;
    if !o.verticals.is_empty() {
        let (p0, sigmas) = (cal.params(), cal.sigmas());
        let plain = cal.clone();
        let spec_of = move |p: &[f64]| spec_with(&plain, p);
        cal.tilt = Some(tilt::fit(&spec_of, &p0, &sigmas, (w, h), &o.verticals, o.click_sigma)?);
    }
    Ok(cal)
}
