//! A camera: a projection, an image size and an orientation in the world (SPEC §2). Inputs and
//! output views are both cameras, which is what makes a flattened view a valid input again.

use super::projection::{Prepared, ProjHit};
use super::{Mat3, Projection, Vec3};

/// Orientation `R = Ry(yaw) · Rx(pitch) · Rz(roll)` (radians), turning camera-frame directions
/// into world directions.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Orientation {
    /// Turns right (azimuth), radians.
    pub yaw: f64,
    /// Tilts up (elevation), radians.
    pub pitch: f64,
    /// Rolls about the forward axis, radians.
    pub roll: f64,
}

impl Orientation {
    /// No rotation.
    pub const LEVEL: Orientation = Orientation { yaw: 0.0, pitch: 0.0, roll: 0.0 };

    /// The rotation matrix.
    pub fn matrix(&self) -> Mat3 {
        Mat3::from_ypr(self.yaw, self.pitch, self.roll)
    }
}

/// Where a world direction is seen in a camera's image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hit {
    /// Outside the lens or the frame: the background colour.
    Miss,
    /// Seen at continuous pixel (u, v).
    One(f64, f64),
    /// Seen by both lenses of a dual fisheye: blend `w · first + (1 − w) · second`.
    Blend {
        /// Position in the first lens.
        first: (f64, f64),
        /// Position in the second lens.
        second: (f64, f64),
        /// Weight of the first sample, in [0, 1].
        weight: f64,
    },
}

/// A projection of a `width` × `height` image with an orientation in the world.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Camera {
    /// Pixel ↔ camera-frame direction mapping.
    pub projection: Projection,
    /// Camera frame → world frame.
    pub rotation: Mat3,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Camera {
    /// A camera from its parts.
    pub fn new(projection: Projection, orientation: Orientation, width: u32, height: u32) -> Self {
        Self { projection, rotation: orientation.matrix(), width, height }
    }

    /// World unit direction seen at continuous pixel (u, v), if any.
    pub fn direction(&self, u: f64, v: f64) -> Option<Vec3> {
        self.direction_prepared(&self.projection.prepare(), u, v)
    }

    /// [`Camera::direction`] with the projection's constants computed once
    /// ([`super::Projection::prepare`]): the same numbers, for many pixels of one image.
    pub fn direction_prepared(&self, p: &Prepared, u: f64, v: f64) -> Option<Vec3> {
        let c = self.projection.unproject_prepared(p, u, v, self.width as f64, self.height as f64)?;
        let d = self.rotation.apply(c);
        d.is_finite().then_some(d)
    }

    /// Where the world direction `d` is seen in this camera's image (`c = Rᵀ d`).
    pub fn locate(&self, d: Vec3) -> Hit {
        let c = self.rotation.apply_transpose(d);
        match self.projection.project(c, self.width as f64, self.height as f64) {
            ProjHit::Miss => Hit::Miss,
            ProjHit::One(u, v) => Hit::One(u, v),
            ProjHit::Two(first, second, weight) => Hit::Blend { first, second, weight },
        }
    }

    /// The same camera for an image scaled by `k` (for example the half-size chroma planes of
    /// 4:2:0 video): pixel sizes and pixel-valued lens parameters scale, angles do not.
    pub fn scaled(&self, k: f64, width: u32, height: u32) -> Camera {
        let lens =
            |l: super::FisheyeLens| super::FisheyeLens { fx: l.fx * k, fy: l.fy * k, cx: l.cx * k, cy: l.cy * k, ..l };
        let projection = match self.projection {
            Projection::Fisheye(l) => Projection::Fisheye(lens(l)),
            Projection::DualFisheye([a, b]) => Projection::DualFisheye([
                super::DualLens { lens: lens(a.lens), ..a },
                super::DualLens { lens: lens(b.lens), ..b },
            ]),
            other => other,
        };
        Camera { projection, rotation: self.rotation, width, height }
    }

    /// True when sampling wraps around the left and right edges.
    pub fn wraps_horizontally(&self) -> bool {
        self.projection.wraps_horizontally()
    }
}
