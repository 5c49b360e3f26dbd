//! Fisheye lens models: the radial mapping r(θ) between the angle off the optical axis and the
//! distance from the image-circle centre (SPEC §2), and its inverse.

use super::{math, Vec3};

/// The radial mapping of a fisheye lens, `r = f · g(θ)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum LensModel {
    /// `r = f θ`.
    Equidistant,
    /// `r = 2 f sin(θ/2)`.
    Equisolid,
    /// `r = 2 f tan(θ/2)`.
    Stereographic,
    /// `r = f sin θ`.
    Orthographic,
    /// OpenCV's fisheye model: `r = f (θ + k1 θ³ + k2 θ⁵ + k3 θ⁷ + k4 θ⁹)`.
    KannalaBrandt {
        /// The four distortion coefficients k1..k4.
        k: [f64; 4],
    },
}

impl LensModel {
    /// The names used on the command line and in the configuration.
    pub const NAMES: &'static [&'static str] =
        &["equidistant", "equisolid", "stereographic", "orthographic", "kannala-brandt"];

    /// `g(θ) = r / f`.
    pub fn g(&self, theta: f64) -> f64 {
        match self {
            LensModel::Equidistant => theta,
            LensModel::Equisolid => 2.0 * math::sin(theta / 2.0),
            LensModel::Stereographic => 2.0 * math::tan(theta / 2.0),
            LensModel::Orthographic => math::sin(theta),
            LensModel::KannalaBrandt { k } => {
                let t2 = theta * theta;
                theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
            }
        }
    }

    /// `dg/dθ`, for Newton's method and for checking monotonicity.
    pub fn dg(&self, theta: f64) -> f64 {
        match self {
            LensModel::Equidistant => 1.0,
            LensModel::Equisolid => math::cos(theta / 2.0),
            LensModel::Stereographic => {
                let c = math::cos(theta / 2.0);
                1.0 / (c * c)
            }
            LensModel::Orthographic => math::cos(theta),
            LensModel::KannalaBrandt { k } => {
                let t2 = theta * theta;
                1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))
            }
        }
    }

    /// The largest half field of view (radians) this model can represent one-to-one.
    pub fn max_half_fov(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            LensModel::Equidistant | LensModel::Equisolid => PI,
            // tan(θ/2) diverges at θ = π.
            LensModel::Stereographic => PI * 0.999,
            LensModel::Orthographic => PI / 2.0,
            LensModel::KannalaBrandt { .. } => {
                // Monotonic up to the first zero of g'(θ), searched on a fine grid.
                let mut t = 0.0;
                while t < PI {
                    if self.dg(t + 1e-3) <= 0.0 {
                        return t;
                    }
                    t += 1e-3;
                }
                PI
            }
        }
    }

    /// `θ` from `g = r / f`, for `0 ≤ θ ≤ theta_max`; `None` when no angle maps there.
    pub fn inverse_g(&self, g: f64, theta_max: f64) -> Option<f64> {
        if g.is_nan() || g < 0.0 {
            return None;
        }
        let t = match self {
            LensModel::Equidistant => g,
            LensModel::Equisolid => {
                if g > 2.0 {
                    return None;
                }
                2.0 * math::asin(g / 2.0)
            }
            LensModel::Stereographic => 2.0 * math::atan(g / 2.0),
            LensModel::Orthographic => {
                if g > 1.0 {
                    return None;
                }
                math::asin(g)
            }
            LensModel::KannalaBrandt { .. } => {
                // Newton from the equidistant guess, kept inside [0, theta_max].
                let mut t = g.min(theta_max);
                for _ in 0..50 {
                    let err = self.g(t) - g;
                    let d = self.dg(t);
                    if d <= 0.0 {
                        break;
                    }
                    let next = (t - err / d).clamp(0.0, theta_max * 1.0001);
                    if (next - t).abs() < 1e-15 {
                        t = next;
                        break;
                    }
                    t = next;
                }
                if (self.g(t) - g).abs() > 1e-9 * (1.0 + g) {
                    return None;
                }
                t
            }
        };
        Some(t)
    }
}

/// One fisheye lens as it appears in the frame: model, focal scale, image-circle centre and
/// field of view. Its optical axis is the camera frame's +z.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FisheyeLens {
    /// The radial mapping.
    pub model: LensModel,
    /// Horizontal focal scale in pixels per unit of g(θ).
    pub fx: f64,
    /// Vertical focal scale (equal to `fx` except for an anamorphic Kannala–Brandt calibration).
    pub fy: f64,
    /// Image-circle centre, continuous pixel coordinates.
    pub cx: f64,
    /// Image-circle centre, continuous pixel coordinates.
    pub cy: f64,
    /// Half the field of view, radians: rays further off-axis fall outside the lens.
    pub half_fov: f64,
}

impl FisheyeLens {
    /// A lens whose image circle has `radius` pixels at θ = fov/2 (f follows from it).
    pub fn from_radius(model: LensModel, cx: f64, cy: f64, radius: f64, fov: f64) -> Self {
        let half_fov = fov / 2.0;
        let f = radius / model.g(half_fov);
        Self { model, fx: f, fy: f, cx, cy, half_fov }
    }

    /// Pixel of the camera-frame direction `c`, with θ (the angle off-axis); `None` outside the fov.
    pub fn project(&self, c: Vec3) -> Option<(f64, f64, f64)> {
        let rho = math::hypot(c.x, c.y);
        let theta = math::atan2(rho, c.z);
        if theta.is_nan() || theta > self.half_fov {
            return None;
        }
        let g = self.model.g(theta);
        if rho == 0.0 {
            return Some((self.cx, self.cy, theta));
        }
        let u = self.cx + self.fx * g * c.x / rho;
        let v = self.cy - self.fy * g * c.y / rho;
        Some((u, v, theta))
    }

    /// Camera-frame unit direction seen at pixel (u, v); `None` outside the image circle.
    pub fn unproject(&self, u: f64, v: f64) -> Option<Vec3> {
        let dx = (u - self.cx) / self.fx;
        let dy = (self.cy - v) / self.fy;
        let g = math::hypot(dx, dy);
        let theta = self.model.inverse_g(g, self.half_fov)?;
        if theta > self.half_fov {
            return None;
        }
        if g == 0.0 {
            return Some(Vec3::new(0.0, 0.0, 1.0));
        }
        let s = math::sin(theta);
        Some(Vec3::new(s * dx / g, s * dy / g, math::cos(theta)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_matches_forward_for_every_model() {
        let models = [
            LensModel::Equidistant,
            LensModel::Equisolid,
            LensModel::Stereographic,
            LensModel::Orthographic,
            LensModel::KannalaBrandt { k: [0.02, -0.01, 0.003, -0.0005] },
        ];
        for m in models {
            let tmax = m.max_half_fov().min(1.6);
            for i in 0..=100 {
                let t = tmax * i as f64 / 100.0;
                let back = m.inverse_g(m.g(t), tmax).expect("in range");
                assert!((back - t).abs() < 1e-9, "{m:?} θ={t} back={back}");
            }
        }
    }

    #[test]
    fn orthographic_rejects_beyond_its_horizon() {
        assert!(LensModel::Orthographic.inverse_g(1.2, 1.5).is_none());
    }
}
