//! Measurement scenes with known geometry: the thesis's grid (equirect 5376×2688, a 180 cm
//! pole, a tripod) and ceiling fisheye rooms; exact, whole-pixel and jittered clicks.

use flat360::config::{CameraSpec, LensField, LensKind, ProjectionKind};
use flat360::geometry::{Camera, Vec3};
use flat360::measure::{Click, Reference, Request};
use flat360::synth::{Pole, Scene};

/// A small deterministic random source (xorshift64*), with Gaussian draws by Box–Muller.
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

/// One measurement situation: the scene, the camera as it truly is, the subject pole.
pub struct Situation {
    pub scene: Scene,
    pub camera: Camera,
    pub subject: Pole,
}

pub const THESIS_HEIGHTS: [f64; 3] = [120.0, 150.0, 180.0];
pub const THESIS_DEPTHS: [f64; 4] = [30.0, 60.0, 90.0, 120.0];
pub const THESIS_OFFSETS: [f64; 5] = [-60.0, -30.0, 0.0, 30.0, 60.0];
pub const TRIPOD_SPACING: f64 = 60.0;

/// The thesis grid: a Theta S equirect camera on a tripod, a 180 cm manikin (pole).
pub fn thesis(camera_height: f64, depth: f64, offset: f64) -> Situation {
    let subject = Pole { x: offset, z: depth, height: 180.0, radius: 3.0 };
    let scene = Scene {
        camera: Vec3::new(0.0, camera_height, 0.0),
        poles: vec![subject],
        tripod_spacing: Some(TRIPOD_SPACING),
        tripod_azimuth: 150.0,
        ..Scene::default()
    };
    Situation { scene, camera: CameraSpec::default().build(5376, 2688).unwrap(), subject }
}

/// A ceiling fisheye (2048², equidistant 180°) at `camera_height`, a person-sized pole at
/// `distance` and `azimuth` (degrees).
pub fn ceiling(camera_height: f64, distance: f64, azimuth: f64, height: f64) -> Situation {
    let a = azimuth.to_radians();
    let subject = Pole { x: distance * a.sin(), z: distance * a.cos(), height, radius: 3.0 };
    let scene = Scene { camera: Vec3::new(0.0, camera_height, 0.0), poles: vec![subject], ..Scene::default() };
    let spec = CameraSpec {
        projection: Some(ProjectionKind::Fisheye),
        lens: Some(LensField::Model(LensKind::Equidistant)),
        fov: Some(180.0),
        ..CameraSpec::default()
    };
    Situation { scene, camera: spec.build(2048, 2048).unwrap(), subject }
}

/// How clicks are made from the true pixel positions.
#[derive(Clone, Copy)]
pub enum Clicking {
    Exact,
    WholePixel,
    Jitter(f64),
}

pub fn click(s: &Situation, p: Vec3, how: Clicking, rng: &mut Rng) -> Click {
    let [u, v] = s.scene.pixel_of(&s.camera, p).expect("landmark visible");
    match how {
        Clicking::Exact => Click { u, v },
        Clicking::WholePixel => Click { u: u.floor() + 0.5, v: v.floor() + 0.5 },
        Clicking::Jitter(sigma) => Click { u: u + sigma * rng.gauss(), v: v + sigma * rng.gauss() },
    }
}

pub fn feet(s: &Situation) -> Vec3 {
    Vec3::new(s.subject.x, 0.0, s.subject.z)
}

pub fn head(s: &Situation) -> Vec3 {
    Vec3::new(s.subject.x, s.subject.height, s.subject.z)
}

/// A request with the camera-height reference.
pub fn by_camera_height(s: &Situation, how: Clicking, sigma: f64, rng: &mut Rng) -> Request {
    Request {
        feet: click(s, feet(s), how, rng),
        head: click(s, head(s), how, rng),
        reference: Reference::CameraHeight { height: s.scene.camera.y, sigma: 0.0 },
        verticals: vec![],
        click_sigma: sigma,
    }
}

/// A request with the thesis's tripod reference (the first leg tip).
pub fn by_tripod(s: &Situation, how: Clicking, sigma: f64, rng: &mut Rng) -> Request {
    let foot = s.scene.tripod_feet()[0];
    Request {
        feet: click(s, feet(s), how, rng),
        head: click(s, head(s), how, rng),
        reference: Reference::Tripod { spacing: TRIPOD_SPACING, sigma: 0.0, foot: click(s, foot, how, rng) },
        verticals: vec![],
        click_sigma: sigma,
    }
}

/// One-sigma uncertainties of every input of a Monte-Carlo case.
#[derive(Clone, Copy)]
pub struct Sigmas {
    pub click: f64,
    pub center: f64,
    pub radius: f64,
    pub fov: f64,
    pub tilt: f64,
    pub reference: f64,
}

/// The examiner's belief about a camera: the truth moved by one draw of each uncertainty,
/// with the uncertainties written in the spec as `calibrate` writes them.
pub fn believed(truth: &CameraSpec, sg: &Sigmas, rng: &mut Rng) -> CameraSpec {
    let mut b = truth.clone();
    if truth.projection == Some(ProjectionKind::Fisheye) {
        let c = truth.center.unwrap();
        b.center = Some([c[0] + sg.center * rng.gauss(), c[1] + sg.center * rng.gauss()]);
        b.radius = Some(truth.radius.unwrap() + sg.radius * rng.gauss());
        b.fov = Some(truth.fov.unwrap() + sg.fov * rng.gauss());
        b.center_sigma = Some([sg.center; 2]);
        b.radius_sigma = Some(sg.radius);
        b.fov_sigma = Some(sg.fov);
    }
    b.camera_pitch = Some(truth.camera_pitch.unwrap_or(0.0) + sg.tilt * rng.gauss());
    b.camera_roll = Some(truth.camera_roll.unwrap_or(0.0) + sg.tilt * rng.gauss());
    b.camera_pitch_sigma = Some(sg.tilt);
    b.camera_roll_sigma = Some(sg.tilt);
    b
}

/// A request whose clicks and reference length are drawn from their uncertainties.
pub fn jittered_request(s: &Situation, sg: &Sigmas, rng: &mut Rng) -> Request {
    let mut req = if s.scene.tripod_spacing.is_some() {
        by_tripod(s, Clicking::Jitter(sg.click), sg.click, rng)
    } else {
        by_camera_height(s, Clicking::Jitter(sg.click), sg.click, rng)
    };
    req.reference = match req.reference {
        Reference::CameraHeight { height, .. } => {
            Reference::CameraHeight { height: height + sg.reference * rng.gauss(), sigma: sg.reference }
        }
        Reference::Tripod { spacing, foot, .. } => {
            Reference::Tripod { spacing: spacing + sg.reference * rng.gauss(), sigma: sg.reference, foot }
        }
        other => other,
    };
    req
}

/// A ceiling fisheye whose true camera is off-centre, 190°, tilted (2°, −1.5°), with that spec.
pub fn tilted_ceiling(hc: f64, dist: f64, az: f64, h: f64) -> (Situation, CameraSpec) {
    let truth = CameraSpec {
        projection: Some(ProjectionKind::Fisheye),
        lens: Some(LensField::Model(LensKind::Equidistant)),
        fov: Some(190.0),
        center: Some([1031.0, 1012.0]),
        radius: Some(1005.0),
        camera_pitch: Some(2.0),
        camera_roll: Some(-1.5),
        ..CameraSpec::default()
    };
    let mut s = ceiling(hc, dist, az, h);
    s.camera = truth.build(2048, 2048).unwrap();
    (s, truth)
}

/// A ceiling Kannala–Brandt camera (170°, k1 0.02, otherwise as [`tilted_ceiling`]).
pub fn kb_ceiling(hc: f64, dist: f64, az: f64, h: f64) -> (Situation, CameraSpec) {
    let (mut s, tilted) = tilted_ceiling(hc, dist, az, h);
    let truth = CameraSpec {
        lens: Some(LensField::Model(LensKind::KannalaBrandt)),
        fov: Some(170.0),
        k: Some([0.02, 0.0, 0.0, 0.0]),
        ..tilted
    };
    s.camera = truth.build(2048, 2048).unwrap();
    (s, truth)
}

/// The examiner's belief about a Kannala–Brandt camera whose fov (σ `fov`°) and k1 (σ `k1`)
/// were fitted together with correlation `rho`: drawn jointly around the truth, the rest as
/// [`believed`]; the block carries `k_correlation` when `with_correlation`.
pub fn believed_kb(
    truth: &CameraSpec,
    sg: &Sigmas,
    k1: f64,
    rho: f64,
    with_correlation: bool,
    rng: &mut Rng,
) -> CameraSpec {
    let mut b = believed(truth, &Sigmas { fov: 0.0, ..*sg }, rng);
    let (z1, z2) = (rng.gauss(), rng.gauss());
    b.fov = Some(truth.fov.unwrap() + sg.fov * z1);
    let mut k = truth.k.unwrap();
    k[0] += k1 * (rho * z1 + (1.0 - rho * rho).sqrt() * z2);
    b.k = Some(k);
    b.fov_sigma = Some(sg.fov);
    b.k_sigma = Some([k1, 0.0, 0.0, 0.0]);
    b.k_correlation = with_correlation.then(|| vec![vec![1.0, rho], vec![rho, 1.0]]);
    b
}
