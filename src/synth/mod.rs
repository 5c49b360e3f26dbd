//! A small ray-casting renderer of a known scene — a room with a checkered floor, gridded
//! walls with straight edges, vertical poles of known height and a tripod — into any camera
//! model. It makes the project's own test fixtures and demo samples, and gives the measurement
//! code scenes whose true sizes are known.
//!
//! Units are centimetres; the world frame is SPEC §2's (x right, y up, z forward) with the
//! floor at y = 0. Rendering is deterministic (fixed supersampling grid, `libm` math).

use crate::geometry::{Camera, Hit, Vec3};
use crate::remap::Plane;
use rayon::prelude::*;
use serde::Serialize;

/// A vertical pole standing on the floor.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Pole {
    /// Position of its axis on the floor (cm).
    pub x: f64,
    /// Position of its axis on the floor (cm).
    pub z: f64,
    /// Height (cm).
    pub height: f64,
    /// Radius (cm).
    pub radius: f64,
}

/// The scene: room, camera position, poles and an optional tripod under the camera.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Scene {
    /// Room width along x (cm), centred on x = 0.
    pub room_width: f64,
    /// Room depth along z (cm), centred on z = 0.
    pub room_depth: f64,
    /// Room height (cm).
    pub room_height: f64,
    /// Lens centre (cm); `y` is the camera height.
    pub camera: Vec3,
    /// Poles.
    pub poles: Vec<Pole>,
    /// Leg spacing of an equilateral tripod centred under the camera (cm), if any.
    pub tripod_spacing: Option<f64>,
    /// Azimuth of the first tripod leg, degrees.
    pub tripod_azimuth: f64,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            room_width: 800.0,
            room_depth: 1000.0,
            room_height: 300.0,
            camera: Vec3::new(0.0, 150.0, 0.0),
            poles: vec![
                Pole { x: 0.0, z: 250.0, height: 180.0, radius: 4.0 },
                Pole { x: 200.0, z: 150.0, height: 120.0, radius: 4.0 },
                Pole { x: -250.0, z: -100.0, height: 200.0, radius: 4.0 },
            ],
            tripod_spacing: None,
            tripod_azimuth: 0.0,
        }
    }
}

/// A point of the scene whose true position is known, with where it appears in an image.
#[derive(Debug, Clone, Serialize)]
pub struct Landmark {
    /// What it is ("pole 0 foot", "tripod foot 1", …).
    pub name: String,
    /// World position (cm).
    pub world: [f64; 3],
    /// Continuous pixel position, when the camera sees it.
    pub pixel: Option<[f64; 2]>,
}

struct RayHit {
    t: f64,
    color: [f64; 3],
    normal: Vec3,
}

const TRIPOD_LEG_RADIUS: f64 = 1.2;

impl Scene {
    /// Horizontal distance of each tripod foot from the centre: `d = s / (2 cos 30°)`.
    pub fn tripod_foot_distance(&self) -> Option<f64> {
        self.tripod_spacing.map(|s| s / (2.0 * libm::cos(std::f64::consts::PI / 6.0)))
    }

    /// The tripod's feet on the floor.
    pub fn tripod_feet(&self) -> Vec<Vec3> {
        let Some(d) = self.tripod_foot_distance() else { return Vec::new() };
        (0..3)
            .map(|k| {
                let a = crate::geometry::rad(self.tripod_azimuth + 120.0 * k as f64);
                Vec3::new(self.camera.x + d * libm::sin(a), 0.0, self.camera.z + d * libm::cos(a))
            })
            .collect()
    }

    fn tripod_apex(&self) -> Vec3 {
        Vec3::new(self.camera.x, self.camera.y - 8.0, self.camera.z)
    }

    /// The closest surface along the ray from the camera in direction `d` (unit).
    fn trace(&self, d: Vec3) -> Option<RayHit> {
        let o = self.camera;
        let mut best: Option<RayHit> = None;
        let mut consider = |h: RayHit| {
            if h.t > 1e-6 && best.as_ref().is_none_or(|b| h.t < b.t) {
                best = Some(h);
            }
        };
        let (hw, hd) = (self.room_width / 2.0, self.room_depth / 2.0);
        // Floor and ceiling.
        if d.y < 0.0 {
            let t = -o.y / d.y;
            let p = o.plus(d.scale(t));
            let c = if (libm::floor(p.x / 50.0) + libm::floor(p.z / 50.0)) as i64 % 2 == 0 { 0.85 } else { 0.25 };
            consider(RayHit { t, color: [c, c * 0.95, c * 0.9], normal: Vec3::new(0.0, 1.0, 0.0) });
        } else if d.y > 0.0 {
            let t = (self.room_height - o.y) / d.y;
            let p = o.plus(d.scale(t));
            let line = grid_line(p.x, 100.0, 1.5) || grid_line(p.z, 100.0, 1.5);
            let c = if line { 0.5 } else { 0.95 };
            consider(RayHit { t, color: [c, c, c], normal: Vec3::new(0.0, -1.0, 0.0) });
        }
        // Walls: each its own colour, with a 50 cm grid and a darker skirting band.
        let walls: [(f64, f64, bool, [f64; 3]); 4] = [
            (hd, d.z, false, [0.80, 0.55, 0.45]),
            (-hd, d.z, false, [0.45, 0.60, 0.80]),
            (hw, d.x, true, [0.55, 0.78, 0.50]),
            (-hw, d.x, true, [0.82, 0.78, 0.45]),
        ];
        for (plane, dc, is_x, base) in walls {
            if dc == 0.0 {
                continue;
            }
            let oc = if is_x { o.x } else { o.z };
            let t = (plane - oc) / dc;
            let p = o.plus(d.scale(t));
            let along = if is_x { p.z } else { p.x };
            let mut color = base;
            if grid_line(along, 50.0, 1.0) || grid_line(p.y, 50.0, 1.0) {
                color = [0.15, 0.15, 0.15];
            } else if p.y < 10.0 {
                color = base.map(|c| c * 0.5);
            }
            let n = if is_x { Vec3::new(-plane.signum(), 0.0, 0.0) } else { Vec3::new(0.0, 0.0, -plane.signum()) };
            consider(RayHit { t, color, normal: n });
        }
        // Poles: vertical cylinders with a 10 cm ruler pattern and a white top cap.
        for pole in &self.poles {
            if let Some(h) = ray_vertical_cylinder(o, d, pole) {
                consider(h);
            }
        }
        // Tripod legs (thin capsules from the apex to each foot).
        let apex = self.tripod_apex();
        for foot in self.tripod_feet() {
            if let Some(t) = ray_capsule(o, d, apex, foot, TRIPOD_LEG_RADIUS) {
                consider(RayHit { t, color: [0.1, 0.1, 0.12], normal: d.scale(-1.0) });
            }
        }
        best
    }

    /// Renders the scene as seen by `camera`, `ss`×`ss` rays per pixel.
    pub fn render(&self, camera: &Camera, ss: u32) -> Plane {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let ss = ss.max(1);
        let light = Vec3::new(0.3, 0.8, -0.4).normalized();
        let mut data = vec![0u8; w * h * 3];
        data.par_chunks_mut(w * 3).enumerate().for_each(|(j, row)| {
            for i in 0..w {
                let mut acc = [0.0f64; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        let u = i as f64 + (sx as f64 + 0.5) / ss as f64;
                        let v = j as f64 + (sy as f64 + 0.5) / ss as f64;
                        let Some(d) = camera.direction(u, v) else { continue };
                        if let Some(hit) = self.trace(d) {
                            let shade = 0.65 + 0.35 * hit.normal.dot(light).abs();
                            for (a, c) in acc.iter_mut().zip(hit.color) {
                                *a += c * shade;
                            }
                        }
                    }
                }
                let n = (ss * ss) as f64;
                for (dst, a) in row[i * 3..i * 3 + 3].iter_mut().zip(acc) {
                    *dst = (a / n * 255.0).round().clamp(0.0, 255.0) as u8;
                }
            }
        });
        Plane { width: camera.width, height: camera.height, channels: 3, data: data.into() }
    }

    /// Where `p` (world, cm) appears in `camera`'s image (the first lens for a dual fisheye).
    pub fn pixel_of(&self, camera: &Camera, p: Vec3) -> Option<[f64; 2]> {
        match camera.locate(p.minus(self.camera).normalized()) {
            Hit::Miss => None,
            Hit::One(u, v) => Some([u, v]),
            Hit::Blend { first, .. } => Some([first.0, first.1]),
        }
    }

    /// The known points of the scene (pole feet and tops, tripod feet) and their pixels.
    pub fn landmarks(&self, camera: &Camera) -> Vec<Landmark> {
        let mut out = Vec::new();
        let mut add = |name: String, p: Vec3| {
            out.push(Landmark { name, world: [p.x, p.y, p.z], pixel: self.pixel_of(camera, p) });
        };
        for (k, pole) in self.poles.iter().enumerate() {
            add(format!("pole {k} foot"), Vec3::new(pole.x, 0.0, pole.z));
            add(format!("pole {k} top"), Vec3::new(pole.x, pole.height, pole.z));
        }
        for (k, f) in self.tripod_feet().into_iter().enumerate() {
            add(format!("tripod foot {k}"), f);
        }
        out
    }
}

fn grid_line(x: f64, period: f64, half_width: f64) -> bool {
    let r = x.rem_euclid(period);
    r < half_width || r > period - half_width
}

fn ray_vertical_cylinder(o: Vec3, d: Vec3, pole: &Pole) -> Option<RayHit> {
    let (ox, oz) = (o.x - pole.x, o.z - pole.z);
    let a = d.x * d.x + d.z * d.z;
    let mut best: Option<RayHit> = None;
    if a > 1e-15 {
        let b = 2.0 * (ox * d.x + oz * d.z);
        let c = ox * ox + oz * oz - pole.radius * pole.radius;
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let t = (-b - libm::sqrt(disc)) / (2.0 * a);
            let y = o.y + t * d.y;
            if t > 0.0 && (0.0..=pole.height).contains(&y) {
                let band = (libm::floor(y / 10.0) as i64) % 2 == 0;
                let color = if band { [0.9, 0.35, 0.1] } else { [0.95, 0.9, 0.2] };
                let n = Vec3::new(ox + t * d.x, 0.0, oz + t * d.z).normalized();
                best = Some(RayHit { t, color, normal: n });
            }
        }
    }
    // Top cap.
    if d.y != 0.0 {
        let t = (pole.height - o.y) / d.y;
        if t > 0.0 {
            let (px, pz) = (ox + t * d.x, oz + t * d.z);
            if px * px + pz * pz <= pole.radius * pole.radius && best.as_ref().is_none_or(|b| t < b.t) {
                best = Some(RayHit { t, color: [1.0, 1.0, 1.0], normal: Vec3::new(0.0, 1.0, 0.0) });
            }
        }
    }
    best
}

/// Distance along the ray to a capsule of radius `r` around segment a–b (approximate: the
/// point of closest approach when within `r`).
fn ray_capsule(o: Vec3, d: Vec3, a: Vec3, b: Vec3, r: f64) -> Option<f64> {
    let ab = b.minus(a);
    let ao = o.minus(a);
    let (dd, de, ee) = (d.dot(d), d.dot(ab), ab.dot(ab));
    let (dw, ew) = (d.dot(ao), ab.dot(ao));
    let den = dd * ee - de * de;
    let (mut t, mut s) =
        if den.abs() > 1e-12 { ((de * ew - ee * dw) / den, (dd * ew - de * dw) / den) } else { (0.0, 0.0) };
    s = s.clamp(0.0, 1.0);
    if den.abs() > 1e-12 {
        t = (a.plus(ab.scale(s)).minus(o)).dot(d) / dd;
    }
    if t <= 0.0 {
        return None;
    }
    let p = o.plus(d.scale(t));
    let q = a.plus(ab.scale(s));
    (p.minus(q).norm() <= r).then_some(t)
}
