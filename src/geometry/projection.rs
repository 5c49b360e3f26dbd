//! Projections: the mapping between pixels and camera-frame directions for every image kind of
//! SPEC §2 (equirectangular, fisheye, dual fisheye, flat, cylindrical, cylinder-flat).
//!
//! A projection knows nothing of the camera's orientation; [`super::Camera`] adds that.

use super::{math, FisheyeLens, Mat3, Vec3};
use std::f64::consts::{PI, TAU};

/// One lens of a dual-fisheye camera: its lens and its orientation relative to the camera.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DualLens {
    /// Where its circle lies in the frame and how it maps angles.
    pub lens: FisheyeLens,
    /// Turns this lens's frame into the camera frame (`Ry(yaw) · Rx(pitch) · Rz(roll)`).
    pub rotation: Mat3,
}

/// The pixel ↔ camera-direction mapping of one image kind. Angles in radians.
// A plain `Copy` value built once per camera; boxing the dual-lens variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Projection {
    /// Equirectangular, `hfov` × `vfov` centred on the optical axis; a full panorama is 2π × π.
    Equirect {
        /// Horizontal extent.
        hfov: f64,
        /// Vertical extent.
        vfov: f64,
    },
    /// A single fisheye lens.
    Fisheye(FisheyeLens),
    /// Two fisheye lenses in one frame, blended where both see a direction.
    DualFisheye([DualLens; 2]),
    /// Rectilinear (pinhole) with horizontal field of view `hfov`.
    Flat {
        /// Horizontal field of view, < π.
        hfov: f64,
    },
    /// Cylindrical: azimuth linear in u, tan(elevation) linear in v.
    Cylindrical {
        /// Horizontal extent (2π for a full cylinder).
        hfov: f64,
        /// Elevation of the image's centre row.
        elevation: f64,
    },
    /// The thesis's cylinder-to-flat step: azimuth = atan(x/f), elevation = atan(y/f).
    CylinderFlat {
        /// Horizontal field of view, < π.
        hfov: f64,
        /// Elevation of the image's centre row.
        elevation: f64,
    },
}

/// Where a camera-frame direction lands in a projection's image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum ProjHit {
    /// Not seen.
    Miss,
    /// Seen at one place.
    One(f64, f64),
    /// Seen by both lenses of a dual fisheye: positions and the first's weight in [0, 1].
    Two((f64, f64), (f64, f64), f64),
}

fn in_frame(u: f64, v: f64, w: f64, h: f64) -> bool {
    (0.0..w).contains(&u) && (0.0..h).contains(&v)
}

fn wrap_u(u: f64, w: f64) -> f64 {
    let r = u % w;
    let r = if r < 0.0 { r + w } else { r };
    // `r` can round up to exactly w for tiny negative inputs.
    if r >= w {
        0.0
    } else {
        r
    }
}

/// Per-image constants of [`Projection::unproject`] ([`Projection::prepare`]).
#[derive(Debug, Clone, Copy)]
pub struct Prepared {
    tan_half_hfov: f64,
    tan_elevation: f64,
}

impl Projection {
    /// True when the image wraps around horizontally (a full 360° panorama or cylinder).
    pub fn wraps_horizontally(&self) -> bool {
        match self {
            Projection::Equirect { hfov, .. } | Projection::Cylindrical { hfov, .. } => (*hfov - TAU).abs() < 1e-12,
            _ => false,
        }
    }

    /// Camera-frame unit direction seen at continuous pixel (u, v) of a w×h image.
    pub fn unproject(&self, u: f64, v: f64, w: f64, h: f64) -> Option<Vec3> {
        self.unproject_prepared(&self.prepare(), u, v, w, h)
    }

    /// The constants [`Projection::unproject`] needs for every pixel of an image, computed once
    /// (a table build asks for hundreds of thousands of pixels of one view).
    pub fn prepare(&self) -> Prepared {
        match *self {
            Projection::Flat { hfov } => Prepared { tan_half_hfov: math::tan(hfov / 2.0), tan_elevation: 0.0 },
            Projection::Cylindrical { elevation, .. } => {
                Prepared { tan_half_hfov: 0.0, tan_elevation: math::tan(elevation) }
            }
            Projection::CylinderFlat { hfov, elevation } => {
                Prepared { tan_half_hfov: math::tan(hfov / 2.0), tan_elevation: math::tan(elevation) }
            }
            _ => Prepared { tan_half_hfov: 0.0, tan_elevation: 0.0 },
        }
    }

    /// [`Projection::unproject`] with the constants of [`Projection::prepare`]: the same
    /// numbers, bit for bit.
    pub fn unproject_prepared(&self, p: &Prepared, u: f64, v: f64, w: f64, h: f64) -> Option<Vec3> {
        match *self {
            Projection::Equirect { hfov, vfov } => {
                let a = hfov * (u / w - 0.5);
                let e = vfov * (0.5 - v / h);
                if e.abs() > PI / 2.0 + 1e-12 {
                    return None;
                }
                Some(Vec3::from_angles(a, e))
            }
            Projection::Fisheye(lens) => lens.unproject(u, v),
            Projection::DualFisheye(lenses) => {
                // The lens whose circle holds the pixel most centrally.
                let mut best: Option<(f64, Vec3)> = None;
                for l in &lenses {
                    if let Some(d) = l.lens.unproject(u, v) {
                        let off = math::atan2(math::hypot(d.x, d.y), d.z) / l.lens.half_fov;
                        if best.is_none_or(|(b, _)| off < b) {
                            best = Some((off, l.rotation.apply(d)));
                        }
                    }
                }
                best.map(|(_, d)| d)
            }
            Projection::Flat { .. } => {
                let f = (w / 2.0) / p.tan_half_hfov;
                Some(Vec3::new((u - w / 2.0) / f, (h / 2.0 - v) / f, 1.0).normalized())
            }
            Projection::Cylindrical { hfov, .. } => {
                let s = w / hfov;
                let a = (u - w / 2.0) / s;
                let e = math::atan((h / 2.0 - v) / s + p.tan_elevation);
                Some(Vec3::from_angles(a, e))
            }
            Projection::CylinderFlat { .. } => {
                let f = (w / 2.0) / p.tan_half_hfov;
                let a = math::atan((u - w / 2.0) / f);
                let e = math::atan((h / 2.0 - v) / f + p.tan_elevation);
                Some(Vec3::from_angles(a, e))
            }
        }
    }

    /// Where the camera-frame direction `c` lands in a w×h image.
    pub(crate) fn project(&self, c: Vec3, w: f64, h: f64) -> ProjHit {
        let one = |u: f64, v: f64| {
            if in_frame(u, v, w, h) {
                ProjHit::One(u, v)
            } else {
                ProjHit::Miss
            }
        };
        match *self {
            Projection::Equirect { hfov, vfov } => {
                let (a, e) = c.angles();
                let v = h * (0.5 - e / vfov);
                if self.wraps_horizontally() {
                    let u = wrap_u(w * (a / hfov + 0.5), w);
                    // Vertically the full panorama clamps (SPEC §2): the poles are its edges.
                    ProjHit::One(u, v.clamp(0.0, h * (1.0 - f64::EPSILON)))
                } else {
                    one(w * (a / hfov + 0.5), v)
                }
            }
            Projection::Fisheye(lens) => match lens.project(c) {
                Some((u, v, _)) => one(u, v),
                None => ProjHit::Miss,
            },
            Projection::DualFisheye(lenses) => {
                let mut hits = [None, None];
                for (k, l) in lenses.iter().enumerate() {
                    if let Some((u, v, theta)) = l.lens.project(l.rotation.apply_transpose(c)) {
                        if in_frame(u, v, w, h) {
                            hits[k] = Some((u, v, l.lens.half_fov - theta));
                        }
                    }
                }
                match hits {
                    [None, None] => ProjHit::Miss,
                    [Some((u, v, _)), None] | [None, Some((u, v, _))] => ProjHit::One(u, v),
                    [Some((u1, v1, m1)), Some((u2, v2, m2))] => {
                        // Weights fall to zero at each lens's edge; smoothstep across the overlap.
                        let t = if m1 + m2 > 0.0 { m1 / (m1 + m2) } else { 0.5 };
                        let w1 = t * t * (3.0 - 2.0 * t);
                        ProjHit::Two((u1, v1), (u2, v2), w1)
                    }
                }
            }
            Projection::Flat { hfov } => {
                if c.z <= 0.0 {
                    return ProjHit::Miss;
                }
                let f = (w / 2.0) / math::tan(hfov / 2.0);
                one(w / 2.0 + f * c.x / c.z, h / 2.0 - f * c.y / c.z)
            }
            Projection::Cylindrical { hfov, elevation } => {
                let (a, e) = c.angles();
                if e.abs() >= PI / 2.0 {
                    return ProjHit::Miss;
                }
                let s = w / hfov;
                let v = h / 2.0 - (math::tan(e) - math::tan(elevation)) * s;
                let u = w / 2.0 + a * s;
                if self.wraps_horizontally() {
                    if (0.0..h).contains(&v) {
                        ProjHit::One(wrap_u(u, w), v)
                    } else {
                        ProjHit::Miss
                    }
                } else {
                    one(u, v)
                }
            }
            Projection::CylinderFlat { hfov, elevation } => {
                let (a, e) = c.angles();
                if a.abs() >= PI / 2.0 || e.abs() >= PI / 2.0 {
                    return ProjHit::Miss;
                }
                let f = (w / 2.0) / math::tan(hfov / 2.0);
                one(w / 2.0 + f * math::tan(a), h / 2.0 - f * (math::tan(e) - math::tan(elevation)))
            }
        }
    }
}
