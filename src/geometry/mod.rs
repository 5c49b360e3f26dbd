//! Pure geometry: directions, rotations and the camera models of SPEC §2.
//!
//! Everything here is deterministic math on `f64` with trigonometry from the pure-Rust `libm`
//! crate (never the platform's libm), so a remap table built on one machine is bit-identical to
//! one built on another. Nothing in this module does I/O.
//!
//! Conventions (SPEC §2): x = right, y = up, z = forward; azimuth 0 = forward, positive to the
//! right; elevation positive up. Angles are radians inside the library and degrees at its edges
//! (command line, configuration, ledger).

mod camera;
mod lens;
mod projection;

pub use camera::{Camera, Hit, Orientation};
pub use lens::{FisheyeLens, LensModel};
pub use projection::{DualLens, Prepared, Projection};

/// The `f64` math used by the geometry, routed through `libm` for cross-machine determinism.
pub(crate) mod math {
    pub(crate) fn sin(x: f64) -> f64 {
        libm::sin(x)
    }
    pub(crate) fn cos(x: f64) -> f64 {
        libm::cos(x)
    }
    pub(crate) fn tan(x: f64) -> f64 {
        libm::tan(x)
    }
    pub(crate) fn atan(x: f64) -> f64 {
        libm::atan(x)
    }
    pub(crate) fn atan2(y: f64, x: f64) -> f64 {
        libm::atan2(y, x)
    }
    pub(crate) fn asin(x: f64) -> f64 {
        libm::asin(x.clamp(-1.0, 1.0))
    }
    pub(crate) fn sqrt(x: f64) -> f64 {
        libm::sqrt(x)
    }
    pub(crate) fn hypot(x: f64, y: f64) -> f64 {
        libm::hypot(x, y)
    }
}

/// Degrees to radians.
pub fn rad(deg: f64) -> f64 {
    deg * (std::f64::consts::PI / 180.0)
}

/// Radians to degrees.
pub fn deg(rad: f64) -> f64 {
    rad * (180.0 / std::f64::consts::PI)
}

/// A 3-vector (a direction or a point), x right, y up, z forward.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Vec3 {
    /// Right.
    pub x: f64,
    /// Up.
    pub y: f64,
    /// Forward.
    pub z: f64,
}

impl Vec3 {
    /// A vector from its components.
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }

    /// The unit direction with azimuth `a` and elevation `e` (radians), SPEC §2.
    pub fn from_angles(a: f64, e: f64) -> Self {
        let ce = math::cos(e);
        Self::new(ce * math::sin(a), math::sin(e), ce * math::cos(a))
    }

    /// Azimuth in (−π, π] and elevation in [−π/2, π/2] of this (not necessarily unit) vector.
    pub fn angles(self) -> (f64, f64) {
        let a = math::atan2(self.x, self.z);
        let e = math::atan2(self.y, math::hypot(self.x, self.z));
        (a, e)
    }

    /// Euclidean length.
    pub fn norm(self) -> f64 {
        math::sqrt(self.dot(self))
    }

    /// This vector scaled to unit length.
    pub fn normalized(self) -> Self {
        let n = self.norm();
        Self::new(self.x / n, self.y / n, self.z / n)
    }

    /// Dot product.
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// Cross product.
    pub fn cross(self, o: Self) -> Self {
        Self::new(self.y * o.z - self.z * o.y, self.z * o.x - self.x * o.z, self.x * o.y - self.y * o.x)
    }

    /// Component-wise sum.
    pub fn plus(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }

    /// Component-wise difference.
    pub fn minus(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }

    /// Scalar multiple.
    pub fn scale(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k, self.z * k)
    }

    /// True when every component is finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
}

/// A 3×3 rotation matrix, row-major.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    /// The identity.
    pub const IDENTITY: Mat3 = Mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// `Ry(t)`: adds `t` to the azimuth (SPEC §2).
    pub fn ry(t: f64) -> Self {
        let (s, c) = (math::sin(t), math::cos(t));
        Mat3([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    }

    /// `Rx(t)`: adds `t` to the elevation at azimuth 0 (SPEC §2).
    pub fn rx(t: f64) -> Self {
        let (s, c) = (math::sin(t), math::cos(t));
        Mat3([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])
    }

    /// `Rz(t)`: roll about the forward axis (SPEC §2).
    pub fn rz(t: f64) -> Self {
        let (s, c) = (math::sin(t), math::cos(t));
        Mat3([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    }

    /// `Ry(yaw) · Rx(pitch) · Rz(roll)`, radians.
    pub fn from_ypr(yaw: f64, pitch: f64, roll: f64) -> Self {
        Self::ry(yaw).mul(&Self::rx(pitch)).mul(&Self::rz(roll))
    }

    /// Matrix product `self · o`.
    pub fn mul(&self, o: &Mat3) -> Mat3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell = self.0[i][0] * o.0[0][j] + self.0[i][1] * o.0[1][j] + self.0[i][2] * o.0[2][j];
            }
        }
        Mat3(r)
    }

    /// The transpose (the inverse of a rotation).
    pub fn transpose(&self) -> Mat3 {
        let m = &self.0;
        Mat3([[m[0][0], m[1][0], m[2][0]], [m[0][1], m[1][1], m[2][1]], [m[0][2], m[1][2], m[2][2]]])
    }

    /// `self · v`.
    pub fn apply(&self, v: Vec3) -> Vec3 {
        let m = &self.0;
        Vec3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }

    /// `selfᵀ · v`.
    pub fn apply_transpose(&self, v: Vec3) -> Vec3 {
        let m = &self.0;
        Vec3::new(
            m[0][0] * v.x + m[1][0] * v.y + m[2][0] * v.z,
            m[0][1] * v.x + m[1][1] * v.y + m[2][1] * v.z,
            m[0][2] * v.x + m[1][2] * v.y + m[2][2] * v.z,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: Vec3) -> bool {
        a.minus(b).norm() < 1e-12
    }

    #[test]
    fn rotations_follow_the_spec() {
        let fwd = Vec3::new(0.0, 0.0, 1.0);
        // Ry adds to the azimuth: forward turned by 90° looks right.
        assert!(close(Mat3::ry(rad(90.0)).apply(fwd), Vec3::new(1.0, 0.0, 0.0)));
        // Rx adds to the elevation at azimuth 0.
        assert!(close(Mat3::rx(rad(90.0)).apply(fwd), Vec3::new(0.0, 1.0, 0.0)));
        // Rz rolls the up vector towards −x for positive angles.
        assert!(close(Mat3::rz(rad(90.0)).apply(Vec3::new(0.0, 1.0, 0.0)), Vec3::new(-1.0, 0.0, 0.0)));
    }

    #[test]
    fn angles_round_trip() {
        for &(a, e) in &[(0.3, 0.2), (-2.0, -1.1), (3.0, 1.5), (-0.1, 0.0)] {
            let (a2, e2) = Vec3::from_angles(a, e).angles();
            assert!((a - a2).abs() < 1e-12 && (e - e2).abs() < 1e-12);
        }
    }

    #[test]
    fn transpose_inverts() {
        let m = Mat3::from_ypr(0.4, -0.7, 1.2);
        let v = Vec3::new(0.2, -0.5, 0.8);
        assert!(close(m.apply_transpose(m.apply(v)), v));
        assert!(close(m.transpose().apply(m.apply(v)), v));
    }
}
