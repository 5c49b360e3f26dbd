//! Rendered calibration cases with known truth: the synthetic room seen by a ceiling fisheye
//! whose circle, lens model, field of view and tilt are chosen; the clicks an examiner would
//! make (points along the room's straight edges, vertical corners and poles) computed from
//! the truth with Gaussian jitter; noise, JPEG, darkness and burnt-in text on demand.
//! Shared by `tests/calibrate.rs` and `examples/calibration_table.rs`.

#![allow(dead_code)]

use flat360::calibrate::{calibrate, Brightness, Calibration, Options};
use flat360::config::{CameraSpec, LensField, LensKind, LensSpec, Mount, OutputFormat, ProjectionKind};
use flat360::geometry::{Camera, Mat3, Vec3};
use flat360::measure::Click;
use flat360::media::still;
use flat360::remap::Plane;
use flat360::synth::Scene;

/// One rendered situation.
#[derive(Debug, Clone)]
pub struct Case {
    pub name: &'static str,
    pub size: [u32; 2],
    pub lens: LensKind,
    pub fov: f64,
    pub center: [f64; 2],
    pub radius: f64,
    pub pitch: f64,
    pub roll: f64,
    /// Gaussian noise, grey levels (0 = none).
    pub noise: f64,
    /// JPEG quality (None = lossless).
    pub jpeg: Option<u8>,
    /// Brightness scale of the scene (1 = as rendered).
    pub light: f64,
    /// White blocks in the top-left corner, like a burnt-in timestamp.
    pub text: bool,
    /// Jitter of each click, pixels.
    pub click_jitter: f64,
    /// Kannala–Brandt k1..k4 (with `lens` kannala-brandt).
    pub k: Option<[f64; 4]>,
    /// Also click the walls' grid lines 100 cm up and four more floor-tile edges.
    pub extra_lines: bool,
    /// No clicked lines: calibrate finds lines in the frame (`Options::auto_lines`).
    pub auto_lines: bool,
}

impl Case {
    pub fn new(name: &'static str, lens: LensKind, fov: f64) -> Case {
        Case {
            name,
            size: [960, 720],
            lens,
            fov,
            center: [478.3, 352.6],
            radius: 372.4,
            pitch: 0.0,
            roll: 0.0,
            noise: 0.0,
            jpeg: None,
            light: 1.0,
            text: false,
            click_jitter: 0.5,
            k: None,
            extra_lines: false,
            auto_lines: false,
        }
    }

    pub fn spec(&self) -> CameraSpec {
        CameraSpec {
            projection: Some(ProjectionKind::Fisheye),
            lens: Some(LensField::Model(self.lens)),
            fov: Some(self.fov),
            k: self.k,
            center: Some(self.center),
            radius: Some(self.radius),
            mount: Some(Mount::Ceiling),
            camera_pitch: Some(self.pitch),
            camera_roll: Some(self.roll),
            ..CameraSpec::default()
        }
    }

    pub fn camera(&self) -> Camera {
        self.spec().build(self.size[0], self.size[1]).expect("a valid case")
    }
}

/// A small deterministic random source (xorshift64*), Gaussian by Box–Muller.
pub struct Rng(pub u64);

impl Rng {
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn gauss(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

pub fn scene() -> Scene {
    Scene::default()
}

/// The frame as the camera would deliver it.
pub fn render(c: &Case) -> Plane {
    let camera = c.camera();
    let mut img = scene().render(&camera, 2);
    let mut rng = Rng(0x5EED ^ (c.fov * 1000.0) as u64);
    let w = img.width as usize;
    {
        let data: &mut [u8] = &mut img.data;
        for (i, px) in data.iter_mut().enumerate() {
            let mut v = *px as f64 * c.light;
            if c.noise > 0.0 {
                v += c.noise * rng.gauss();
            }
            if c.text {
                let (x, y) = ((i / 3) % w, (i / 3) / w);
                // Blocks of "digits" 14×20 px with 6 px gaps along the top-left corner.
                if (8..28).contains(&y) && (8..260).contains(&x) && (x - 8) % 20 < 14 && (y + x) % 7 < 5 {
                    v = 255.0;
                }
            }
            *px = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    match c.jpeg {
        Some(q) => {
            let bytes = still::encode(&img, OutputFormat::Jpeg, q).expect("JPEG");
            still::decode(&bytes, std::path::Path::new("case.jpg")).expect("JPEG back")
        }
        None => img,
    }
}

fn pixel(camera: &Camera, p: Vec3) -> Option<[f64; 2]> {
    scene().pixel_of(camera, p)
}

/// In the frame and well inside the image circle (a click is not made on the lens's very edge).
fn inside(c: &Case, camera: &Camera, p: [f64; 2]) -> bool {
    p[0] >= 1.0
        && p[1] >= 1.0
        && p[0] <= camera.width as f64 - 1.0
        && p[1] <= camera.height as f64 - 1.0
        && (p[0] - c.center[0]).hypot(p[1] - c.center[1]) < 0.98 * c.radius
}

/// Points along the room's straight edges where the floor meets the walls, and two floor
/// lines, as clicks (jittered), each line at least 4 points.
pub fn lines(c: &Case, rng: &mut Rng) -> Vec<Vec<Click>> {
    let camera = c.camera();
    let s = scene();
    let (hw, hd) = (s.room_width / 2.0, s.room_depth / 2.0);
    let segments = [
        (Vec3::new(-hw, 0.0, hd), Vec3::new(hw, 0.0, hd)),
        (Vec3::new(-hw, 0.0, -hd), Vec3::new(hw, 0.0, -hd)),
        (Vec3::new(hw, 0.0, -hd), Vec3::new(hw, 0.0, hd)),
        (Vec3::new(-hw, 0.0, -hd), Vec3::new(-hw, 0.0, hd)),
        (Vec3::new(-hw, 0.0, 250.0), Vec3::new(hw, 0.0, 250.0)),
        (Vec3::new(150.0, 0.0, -hd), Vec3::new(150.0, 0.0, hd)),
    ];
    let mut segments = segments.to_vec();
    if c.extra_lines {
        segments.extend([
            (Vec3::new(-hw, 100.0, hd), Vec3::new(hw, 100.0, hd)),
            (Vec3::new(-hw, 100.0, -hd), Vec3::new(hw, 100.0, -hd)),
            (Vec3::new(hw, 100.0, -hd), Vec3::new(hw, 100.0, hd)),
            (Vec3::new(-hw, 100.0, -hd), Vec3::new(-hw, 100.0, hd)),
            (Vec3::new(-100.0, 0.0, -hd), Vec3::new(-100.0, 0.0, hd)),
            (Vec3::new(-hw, 0.0, 100.0), Vec3::new(hw, 0.0, 100.0)),
            (Vec3::new(-hw, 0.0, -150.0), Vec3::new(hw, 0.0, -150.0)),
            (Vec3::new(300.0, 0.0, -hd), Vec3::new(300.0, 0.0, hd)),
        ]);
    }
    let mut out = Vec::new();
    for (a, b) in segments {
        let mut pts = Vec::new();
        for k in 0..=24 {
            let p = a.plus(b.minus(a).scale(k as f64 / 24.0));
            if let Some(px) = pixel(&camera, p).filter(|px| inside(c, &camera, *px)) {
                pts.push(Click { u: px[0] + c.click_jitter * rng.gauss(), v: px[1] + c.click_jitter * rng.gauss() });
            }
        }
        // Every other visible point: about a dozen clicks per line.
        let pts: Vec<Click> = pts.into_iter().step_by(2).collect();
        if pts.len() >= 4 {
            out.push(pts);
        }
    }
    out
}

/// Vertical segments: the room's four corners and the poles, from the floor up to 140 cm.
pub fn verticals(c: &Case, rng: &mut Rng) -> Vec<(Click, Click)> {
    let camera = c.camera();
    let s = scene();
    let (hw, hd) = (s.room_width / 2.0, s.room_depth / 2.0);
    let mut feet: Vec<(f64, f64)> = vec![(hw, hd), (-hw, hd), (hw, -hd), (-hw, -hd)];
    feet.extend(s.poles.iter().map(|p| (p.x, p.z)));
    let mut out = Vec::new();
    for (x, z) in feet {
        let a = pixel(&camera, Vec3::new(x, 0.0, z)).filter(|p| inside(c, &camera, *p));
        // The highest point the lens sees of the first 140 cm.
        let b = [140.0, 100.0, 60.0, 30.0]
            .iter()
            .find_map(|y| pixel(&camera, Vec3::new(x, *y, z)).filter(|p| inside(c, &camera, *p)));
        if let (Some(a), Some(b)) = (a, b) {
            let j = |v: f64, rng: &mut Rng| v + c.click_jitter * rng.gauss();
            out.push((Click { u: j(a[0], rng), v: j(a[1], rng) }, Click { u: j(b[0], rng), v: j(b[1], rng) }));
        }
    }
    out
}

/// What calibrate found against the truth.
#[derive(Debug, Clone)]
pub struct Errors {
    pub center_px: f64,
    pub radius_pct: f64,
    pub fov_deg: f64,
    pub fov_sigma: f64,
    pub lens_found: LensKind,
    pub lens_distinguished: bool,
    pub tilt_true: f64,
    pub tilt_deg: f64,
    pub tilt_sigma: f64,
    pub center_sigma: f64,
    pub radius_sigma_pct: f64,
    /// Largest error of the angle off the axis, θ(r), the found lens gives over the image
    /// circle (0…0.98 R), degrees.
    pub theta_deg: f64,
}

/// The camera's up direction in its own frame.
fn up_in_camera(r: &Mat3) -> Vec3 {
    r.apply_transpose(Vec3::new(0.0, 1.0, 0.0))
}

/// Largest |θ_found(r) − θ_true(r)| over 0…0.98 R of the true circle, degrees.
pub fn theta_error(truth: &Camera, found: &Camera, c: &Case) -> f64 {
    use flat360::geometry::Projection;
    let (Projection::Fisheye(a), Projection::Fisheye(b)) = (&truth.projection, &found.projection) else {
        return f64::NAN;
    };
    let mut worst: f64 = 0.0;
    for i in 1..=98 {
        let r = c.radius * i as f64 / 100.0;
        let (u, v) = (c.center[0] + r, c.center[1]);
        let theta = |d: Vec3| d.z.clamp(-1.0, 1.0).acos().to_degrees();
        match (a.unproject(u, v), b.unproject(u, v)) {
            (Some(x), Some(y)) => worst = worst.max((theta(x) - theta(y)).abs()),
            _ => return f64::NAN,
        }
    }
    worst
}

/// Runs calibrate on the rendered case with its clicks.
pub fn run(c: &Case, with_lines: bool, with_verticals: bool) -> (Calibration, Errors) {
    let img = render(c);
    let mut rng = Rng(0xC0FFEE ^ (c.fov * 100.0) as u64 ^ ((c.pitch * 10.0) as i64 as u64));
    let opts = Options {
        lens: (c.lens == LensKind::KannalaBrandt).then_some(LensKind::KannalaBrandt),
        lines: if with_lines && !c.auto_lines { lines(c, &mut rng) } else { Vec::new() },
        auto_lines: c.auto_lines,
        verticals: if with_verticals { verticals(c, &mut rng) } else { Vec::new() },
        click_sigma: c.click_jitter,
        ..Options::default()
    };
    let cal = calibrate(&Brightness::of_plane(&img), &opts).expect("calibrates");
    let ci = &cal.circles[0];
    let truth = c.camera();
    let level = CameraSpec { camera_pitch: None, camera_roll: None, ..c.spec() }.build(c.size[0], c.size[1]).unwrap();
    let ut = up_in_camera(&truth.rotation);
    let tilt_true = ut.dot(up_in_camera(&level.rotation)).clamp(-1.0, 1.0).acos().to_degrees();
    let (tilt_deg, tilt_sigma) = match &cal.tilt {
        Some(t) => {
            let est = cal.spec().build(c.size[0], c.size[1]).unwrap();
            (ut.dot(up_in_camera(&est.rotation)).clamp(-1.0, 1.0).acos().to_degrees(), t.tilt_sigma)
        }
        None => (f64::NAN, f64::NAN),
    };
    let e = Errors {
        center_px: (ci.center[0] - c.center[0]).hypot(ci.center[1] - c.center[1]),
        radius_pct: (ci.radius - c.radius).abs() / c.radius * 100.0,
        fov_deg: cal.fov - c.fov,
        fov_sigma: cal.fov_sigma.unwrap_or(f64::NAN),
        lens_found: cal.lens,
        lens_distinguished: cal.lens_fit.as_ref().is_some_and(|f| f.lens_distinguished),
        tilt_true,
        tilt_deg,
        tilt_sigma,
        center_sigma: ci.center_sigma[0].hypot(ci.center_sigma[1]),
        radius_sigma_pct: ci.radius_sigma / c.radius * 100.0,
        theta_deg: theta_error(&truth, &cal.spec().build(c.size[0], c.size[1]).expect("builds"), c),
    };
    (cal, e)
}

/// A dual-fisheye frame of the room with a known layout: both circles, a common or per-lens
/// fov, and the second lens turned off its nominal 180° by a known yaw, pitch and roll.
#[derive(Debug, Clone)]
pub struct DualCase {
    pub name: &'static str,
    pub size: [u32; 2],
    pub circles: [([f64; 2], f64); 2],
    pub fov: [f64; 2],
    /// Each lens's roll in the frame (Theta S live layout: −90, 90).
    pub roll: [f64; 2],
    /// Lens 1's yaw − 180, pitch and roll change.
    pub turn: [f64; 3],
    pub noise: f64,
    pub jpeg: Option<u8>,
}

impl DualCase {
    pub fn new(name: &'static str, fov: f64, turn: [f64; 3]) -> DualCase {
        DualCase {
            name,
            size: [960, 480],
            circles: [([240.6, 239.2], 232.0), ([719.3, 241.7], 229.5)],
            fov: [fov, fov],
            roll: [-90.0, 90.0],
            turn,
            noise: 0.0,
            jpeg: None,
        }
    }

    pub fn spec(&self) -> CameraSpec {
        let lens = |k: usize| LensSpec {
            center: Some(self.circles[k].0),
            radius: Some(self.circles[k].1),
            fov: Some(self.fov[k]),
            yaw: Some(if k == 0 { 0.0 } else { 180.0 + self.turn[0] }),
            pitch: Some(if k == 0 { 0.0 } else { self.turn[1] }),
            roll: Some(self.roll[k] + if k == 0 { 0.0 } else { self.turn[2] }),
            ..LensSpec::default()
        };
        CameraSpec {
            projection: Some(ProjectionKind::DualFisheye),
            lens: Some(LensField::Lenses(vec![lens(0), lens(1)])),
            ..CameraSpec::default()
        }
    }

    pub fn render(&self) -> Plane {
        let camera = self.spec().build(self.size[0], self.size[1]).expect("a valid dual case");
        let mut img = scene().render(&camera, 2);
        if self.noise > 0.0 {
            let mut rng = Rng(0xD0A1 ^ (self.fov[0] * 1000.0) as u64);
            let data: &mut [u8] = &mut img.data;
            for px in data.iter_mut() {
                *px = (*px as f64 + self.noise * rng.gauss()).round().clamp(0.0, 255.0) as u8;
            }
        }
        match self.jpeg {
            Some(q) => {
                let bytes = still::encode(&img, OutputFormat::Jpeg, q).expect("JPEG");
                still::decode(&bytes, std::path::Path::new("case.jpg")).expect("JPEG back")
            }
            None => img,
        }
    }
}

/// What the alignment found against the truth: fov errors, lens 1's yaw/pitch/roll errors
/// (degrees), their sigmas, and the misalignment before and after (pixels).
#[derive(Debug, Clone)]
pub struct DualErrors {
    pub fov: [f64; 2],
    pub fov_sigma: [f64; 2],
    pub turn: [f64; 3],
    pub turn_sigma: [f64; 3],
    pub before_px: f64,
    pub after_px: f64,
    pub after_px_sigma: f64,
    /// Angle between the true and the found rotation from lens 0 to lens 1, degrees.
    pub turn_angle: f64,
}

/// The angle between the relative orientations (lens 0 → lens 1) of two dual-fisheye cameras.
pub fn relative_turn_error(truth: &CameraSpec, found: &CameraSpec, size: [u32; 2]) -> f64 {
    use flat360::geometry::Projection;
    let rel = |s: &CameraSpec| match s.build(size[0], size[1]).expect("builds").projection {
        Projection::DualFisheye([a, b]) => a.rotation.transpose().mul(&b.rotation),
        other => panic!("not a dual fisheye: {other:?}"),
    };
    let q = rel(truth).transpose().mul(&rel(found));
    let tr = q.0[0][0] + q.0[1][1] + q.0[2][2];
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Calibrates the rendered dual case (circles found, alignment from the overlap).
pub fn run_dual(c: &DualCase, roll_given: bool, per_lens: bool) -> (Calibration, DualErrors) {
    let img = c.render();
    let opts = Options {
        projection: ProjectionKind::DualFisheye,
        lens_roll: roll_given.then_some(c.roll),
        fov_per_lens: per_lens,
        ..Options::default()
    };
    let cal = calibrate(&Brightness::of_plane(&img), &opts).expect("calibrates");
    let a = cal.alignment.clone().expect("aligned");
    // Without the given roll, lens 0 keeps roll 0: lens 1's roll is then relative to that.
    let r1 = if roll_given { c.roll[1] } else { c.roll[1] + c.roll[0] };
    let wrap = |d: f64| (d + 180.0).rem_euclid(360.0) - 180.0;
    let e = DualErrors {
        fov: [a.fov[0] - c.fov[0], a.fov[1] - c.fov[1]],
        fov_sigma: a.fov_sigma,
        turn: [
            wrap(a.pose[1].yaw - 180.0 - c.turn[0]),
            a.pose[1].pitch - c.turn[1],
            wrap(a.pose[1].roll - r1 - c.turn[2]),
        ],
        turn_sigma: [a.pose_sigma[1].yaw, a.pose_sigma[1].pitch, a.pose_sigma[1].roll],
        before_px: a.before.map(|m| m.px).unwrap_or(f64::NAN),
        after_px: a.after.map(|m| m.px).unwrap_or(f64::NAN),
        after_px_sigma: a.after.map(|m| m.px_sigma).unwrap_or(f64::NAN),
        turn_angle: relative_turn_error(&c.spec(), &cal.spec(), c.size),
    };
    (cal, e)
}

/// A random image-circle trial `i` (deterministic): frame size, circle centre and radius (a
/// third of them cut off by the frame), lens model, fov 160–220° (a quarter exactly 180°, whose
/// rim sees the walls at the camera's height), tilt, light (down to a dark scene), noise, JPEG
/// and burnt-in text drawn at random. `small`: frames of 640×480 (fast, for a test).
pub fn circle_trial(i: u64, small: bool) -> Case {
    use LensKind::*;
    let mut rng = Rng(0xC1C1_E5ED ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    for _ in 0..4 {
        rng.uniform();
    }
    let mut u = || rng.uniform();
    let size = if small { [640, 480] } else { [[960, 720], [800, 600], [1280, 720]][(u() * 3.0) as usize % 3] };
    let (w, h) = (size[0] as f64, size[1] as f64);
    let lens = [Equidistant, Equisolid, Stereographic, Orthographic][(u() * 4.0) as usize % 4];
    let fov = if u() < 0.25 { 180.0 } else { 160.0 + 60.0 * u() };
    // Orthographic lenses reach 180° at most.
    let fov = if lens == Orthographic { fov.min(180.0) } else { fov };
    let center = [w / 2.0 + 30.0 * (u() - 0.5), h / 2.0 + 30.0 * (u() - 0.5)];
    let cut = u() < 0.33;
    let radius = if cut { h * (0.55 + 0.1 * u()) } else { h * (0.40 + 0.08 * u()) };
    let light = if u() < 0.3 { 0.25 + 0.2 * u() } else { 0.6 + 0.4 * u() };
    let noise = 4.0 * u();
    let jpeg = if u() < 0.5 { Some(50 + (u() * 45.0) as u8) } else { None };
    let text = u() < 0.3;
    let pitch = 8.0 * (u() - 0.5);
    let roll = 8.0 * (u() - 0.5);
    Case { size, center, radius, pitch, roll, noise, jpeg, light, text, ..Case::new("circle trial", lens, fov) }
}

/// One circle trial's errors (found − true: centre x, y, radius) and one-sigmas, pixels.
#[derive(Debug, Clone, Copy)]
pub struct CircleTrial {
    pub error: [f64; 3],
    pub sigma: [f64; 3],
}

/// Finds the circle of a rendered trial (`None` when it is not found; the trial's case is
/// then in the message).
pub fn run_circle(c: &Case) -> Result<CircleTrial, String> {
    let img = render(c);
    let cal = calibrate(&Brightness::of_plane(&img), &Options::default()).map_err(|e| format!("{c:?}: {e}"))?;
    let ci = &cal.circles[0];
    Ok(CircleTrial {
        error: [ci.center[0] - c.center[0], ci.center[1] - c.center[1], ci.radius - c.radius],
        sigma: [ci.center_sigma[0], ci.center_sigma[1], ci.radius_sigma],
    })
}
