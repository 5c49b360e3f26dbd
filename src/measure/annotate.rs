//! The annotated picture of a measurement: a level, rectilinear view centred on the person,
//! with the clicked points, the world vertical through the feet up to the measured height,
//! and the result written on it.

use super::font::{draw_text, fill_rect};
use super::{leveller, Measurement, Request};
use crate::error::Result;
use crate::geometry::{rad, Camera, Hit, Orientation, Projection, Vec3};
use crate::remap::{remap, Antialias, Interp, Lut, Plane, Pyramid};

const W: u32 = 900;
const H: u32 = 1000;

fn mark(img: &mut Plane, p: (f64, f64), rgb: [u8; 3]) {
    let (x, y) = (p.0.floor() as i64, p.1.floor() as i64);
    fill_rect(img, x - 12, y - 1, 25, 3, rgb);
    fill_rect(img, x - 1, y - 12, 3, 25, rgb);
}

/// Renders the annotation for `m` measured on `src` seen by `camera`.
pub fn annotate(src: &Plane, camera: &Camera, req: &Request, m: &Measurement) -> Result<Plane> {
    let up = Vec3::new(m.up[0], m.up[1], m.up[2]);
    let level = leveller(up);
    // The view: level, centred on the person's azimuth and between feet and head.
    let span = (m.head_elevation + m.feet_depression).max(5.0);
    let vfov = (span * 1.35).clamp(10.0, 150.0);
    let hfov = 2.0 * ((rad(vfov) / 2.0).tan() * W as f64 / H as f64).atan();
    let centre_e = (m.head_elevation - m.feet_depression) / 2.0;
    let orient = Orientation { yaw: rad(m.azimuth), pitch: rad(centre_e), roll: 0.0 };
    let view = Camera {
        projection: Projection::Flat { hfov },
        rotation: level.transpose().mul(&orient.matrix()),
        width: W,
        height: H,
    };
    let lut = Lut::build(camera, &view, Interp::Bicubic, Antialias::Auto)?;
    let mut img = remap(&lut, &Pyramid::new(src, lut.levels), &[0, 0, 0])?;

    let at = |d: Vec3| match view.locate(d) {
        Hit::One(u, v) => Some((u, v)),
        _ => None,
    };
    // The vertical through the feet, from the floor to the measured height.
    let a = rad(m.azimuth);
    let floor = Vec3::new(m.ground_distance * a.sin(), -m.camera_height, m.ground_distance * a.cos());
    for k in 0..=400 {
        let p = floor.plus(Vec3::new(0.0, m.height * k as f64 / 400.0, 0.0));
        if let Some((u, v)) = at(level.apply_transpose(p.normalized())) {
            fill_rect(&mut img, u as i64 - 1, v as i64 - 1, 3, 3, [0, 220, 255]);
        }
    }
    let clicked = |c: super::Click| camera.direction(c.u, c.v).and_then(at);
    if let Some(p) = clicked(req.feet) {
        mark(&mut img, p, [255, 60, 60]);
    }
    if let Some(p) = clicked(req.head) {
        mark(&mut img, p, [60, 255, 60]);
    }
    let lines = [
        format!("HEIGHT {:.1} ± {:.1} (1 SIGMA)", m.height, m.height_sigma),
        format!(
            "CAMERA {:.1} ± {:.1}  DISTANCE {:.1} ± {:.1}",
            m.camera_height, m.camera_height_sigma, m.ground_distance, m.ground_distance_sigma
        ),
        format!("TILT {:.2} DEG  CLICK SIGMA {} PX", m.tilt, req.click_sigma),
    ];
    for (k, line) in lines.iter().enumerate() {
        draw_text(&mut img, 16, 16 + k as i64 * 30, 3, line, [255, 255, 255]);
    }
    Ok(img)
}
