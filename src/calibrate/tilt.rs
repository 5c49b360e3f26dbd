//! The camera's tilt from segments vertical in the world, as the configuration's
//! `camera_yaw`/`camera_pitch`/`camera_roll`: `measure`'s levelling (the world's up from the
//! verticals' planes) turned into the orientation `Ry(yaw) · Rx(mount + pitch) · Rz(roll)`
//! that makes the camera level, the heading kept as it was (the smallest rotation).
//!
//! One sigma by first-order propagation (numerical Jacobian) of the clicks' uncertainty and of
//! whatever camera parameters the caller gives with their own sigmas (the image circle, the
//! fov). Near a ceiling or floor mount, yaw and roll turn about nearly the same axis: the
//! direction of a small tilt is then poorly fixed and their sigmas are large, while the
//! tilt's size (`tilt`) stays well fixed.

use crate::config::CameraSpec;
use crate::error::Result;
use crate::geometry::{deg, Mat3};
use crate::measure::{estimate_up_any_tilt, leveller, Click};

/// The orientation that levels the camera, degrees, with one-sigma uncertainties.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tilt {
    /// Extra yaw to write into the configuration.
    pub camera_yaw: f64,
    /// Its one sigma (at most 180: undetermined).
    pub camera_yaw_sigma: f64,
    /// Extra pitch (beyond the mount's).
    pub camera_pitch: f64,
    /// Its one sigma.
    pub camera_pitch_sigma: f64,
    /// Extra roll.
    pub camera_roll: f64,
    /// Its one sigma.
    pub camera_roll_sigma: f64,
    /// Angle between the mount's assumed vertical and the true one.
    pub tilt: f64,
    /// Its one sigma.
    pub tilt_sigma: f64,
    /// Segments used.
    pub verticals: usize,
}

/// `Ry(yaw) · Rx(pitch) · Rz(roll)` angles of a rotation matrix, radians.
pub(crate) fn yaw_pitch_roll(m: &Mat3) -> (f64, f64, f64) {
    let m = &m.0;
    let pitch = m[1][2].clamp(-1.0, 1.0).asin();
    let roll = m[1][0].atan2(m[1][1]);
    let yaw = m[0][2].atan2(m[2][2]);
    (yaw, pitch, roll)
}

fn mount_pitch(spec: &CameraSpec) -> f64 {
    use crate::config::{Mount, ProjectionKind};
    let default = if spec.projection_kind() == ProjectionKind::Fisheye { Mount::Ceiling } else { Mount::Wall };
    match spec.mount.unwrap_or(default) {
        Mount::Ceiling => -90.0,
        Mount::Floor => 90.0,
        Mount::Wall => 0.0,
    }
}

/// [yaw, pitch, roll, tilt] in degrees for one camera and set of verticals.
fn angles(spec: &CameraSpec, w: u32, h: u32, verticals: &[(Click, Click)]) -> Result<[f64; 4]> {
    let camera = spec.build(w, h)?;
    let up = estimate_up_any_tilt(&camera, verticals)?;
    let level = leveller(up).mul(&camera.rotation);
    let (yaw, pitch, roll) = yaw_pitch_roll(&level);
    Ok([deg(yaw), deg(pitch) - mount_pitch(spec), deg(roll), deg(up.y.clamp(-1.0, 1.0).acos())])
}

fn wrapped(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
}

/// The levelling orientation. `spec_of(p)` builds the camera for parameters `p` (nominal
/// values `p0`, one-sigma `sigmas`); each vertical's ends carry `click_sigma` per coordinate.
pub(super) fn fit(
    spec_of: &dyn Fn(&[f64]) -> CameraSpec,
    p0: &[f64],
    sigmas: &[f64],
    size: (u32, u32),
    verticals: &[(Click, Click)],
    click_sigma: f64,
) -> Result<Tilt> {
    let (w, h) = size;
    let base = angles(&spec_of(p0), w, h, verticals)?;
    let mut var = [0.0f64; 4];
    let mut add = |grad: [f64; 4], s: f64| {
        for k in 0..4 {
            var[k] += (grad[k] * s).powi(2);
        }
    };
    let diff = |a: [f64; 4], b: [f64; 4], h: f64| [0, 1, 2, 3].map(|k| wrapped(a[k] - b[k]) / h);
    for (i, &s) in sigmas.iter().enumerate() {
        if !(s > 0.0 && s.is_finite()) {
            continue;
        }
        let step = (s * 0.1).max(1e-6);
        let eval = |d: f64| {
            let mut p = p0.to_vec();
            p[i] += d;
            angles(&spec_of(&p), w, h, verticals).ok()
        };
        match (eval(step), eval(-step)) {
            (Some(a), Some(b)) => add(diff(a, b, 2.0 * step), s),
            (Some(a), None) => add(diff(a, base, step), s),
            (None, Some(b)) => add(diff(base, b, step), s),
            (None, None) => {}
        }
    }
    if click_sigma > 0.0 {
        let spec = spec_of(p0);
        let step = 1e-3;
        for k in 0..verticals.len() * 4 {
            let eval = |d: f64| {
                let mut v = verticals.to_vec();
                let (a, b) = &mut v[k / 4];
                let c = if k % 4 < 2 { a } else { b };
                if k % 2 == 0 {
                    c.u += d;
                } else {
                    c.v += d;
                }
                angles(&spec, w, h, &v).ok()
            };
            match (eval(step), eval(-step)) {
                (Some(a), Some(b)) => add(diff(a, b, 2.0 * step), click_sigma),
                (Some(a), None) => add(diff(a, base, step), click_sigma),
                (None, Some(b)) => add(diff(base, b, step), click_sigma),
                (None, None) => {}
            }
        }
    }
    let [yaw, pitch, roll, tilt] = base;
    // An angle uncertain by more than a half turn is simply undetermined.
    let sd = |v: f64| v.sqrt().min(180.0);
    Ok(Tilt {
        camera_yaw: yaw,
        camera_yaw_sigma: sd(var[0]),
        camera_pitch: pitch,
        camera_pitch_sigma: sd(var[1]),
        camera_roll: roll,
        camera_roll_sigma: sd(var[2]),
        tilt,
        tilt_sigma: var[3].sqrt(),
        verticals: verticals.len(),
    })
}
