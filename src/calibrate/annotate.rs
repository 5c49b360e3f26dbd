//! The picture of a calibration, drawn over the frame: each image circle and its centre
//! (green), the clicked line points (red) with the straight world line the fitted lens sees
//! through them (cyan) — lines found automatically as orange points, the candidates not used
//! as violet ones —, the clicked verticals (magenta) with the true vertical through their
//! lower end once the camera is levelled (yellow), and the values found.

use super::Calibration;
use crate::error::Result;
use crate::geometry::{Camera, Hit, Vec3};
use crate::measure::{draw_text, fill_rect, Click};
use crate::remap::Plane;

fn dot(img: &mut Plane, u: f64, v: f64, size: i64, rgb: [u8; 3]) {
    fill_rect(img, u.floor() as i64 - size / 2, v.floor() as i64 - size / 2, size, size, rgb);
}

fn cross(img: &mut Plane, u: f64, v: f64, arm: i64, t: i64, rgb: [u8; 3]) {
    let (x, y) = (u.floor() as i64, v.floor() as i64);
    fill_rect(img, x - arm, y - t / 2, 2 * arm + 1, t, rgb);
    fill_rect(img, x - t / 2, y - arm, t, 2 * arm + 1, rgb);
}

/// Where a world direction is seen (the first lens where two see it).
fn seen(camera: &Camera, d: Vec3) -> Option<(f64, f64)> {
    match camera.locate(d) {
        Hit::One(u, v) => Some((u, v)),
        Hit::Blend { first, second, weight } => Some(if weight >= 0.5 { first } else { second }),
        Hit::Miss => None,
    }
}

/// The frame as 8-bit RGB, whatever its channels.
fn rgb(src: &Plane) -> Plane {
    let c = src.channels.max(1) as usize;
    let data: Vec<u8> =
        src.data.chunks_exact(c).flat_map(|px| if c >= 3 { [px[0], px[1], px[2]] } else { [px[0]; 3] }).collect();
    Plane { width: src.width, height: src.height, channels: 3, data: data.into() }
}

/// Draws `cal` over `src` (the frame it was found in).
pub fn annotate(src: &Plane, cal: &Calibration) -> Result<Plane> {
    let mut img = rgb(src);
    let scale = (src.width.max(src.height) as f64 / 1000.0).max(1.0);
    let t = (2.0 * scale).round() as i64;
    let camera = cal.spec().build(cal.width, cal.height)?;
    for c in &cal.circles {
        let n = (std::f64::consts::TAU * c.radius / 0.7) as usize;
        for k in 0..n.max(64) {
            let a = std::f64::consts::TAU * k as f64 / n.max(64) as f64;
            dot(&mut img, c.center[0] + c.radius * a.cos(), c.center[1] + c.radius * a.sin(), t, [0, 255, 0]);
        }
        cross(&mut img, c.center[0], c.center[1], (12.0 * scale) as i64, t, [0, 255, 0]);
    }
    // Each line: the plane through the lens centre that its points fit, drawn from a little
    // before the first point to a little after the last.
    let dir = |c: &Click| camera.direction(c.u, c.v);
    let auto = cal.auto_lines.as_ref().is_some_and(|l| l.used > 0);
    if let Some(l) = &cal.auto_lines {
        for p in l.rejected.iter().flatten() {
            dot(&mut img, p.u, p.v, t + 1, [170, 60, 255]);
        }
    }
    for (_, pts) in &cal.lines {
        let dirs: Vec<Vec3> = pts.iter().filter_map(dir).collect();
        if dirs.len() >= 2 {
            let mut m = [[0.0; 3]; 3];
            for d in &dirs {
                let a = [d.x, d.y, d.z];
                for (i, row) in m.iter_mut().enumerate() {
                    for (j, cell) in row.iter_mut().enumerate() {
                        *cell += a[i] * a[j];
                    }
                }
            }
            let n = crate::measure::smallest_eigenvector(m);
            let on_plane = |d: Vec3| d.minus(n.scale(n.dot(d))).normalized();
            let (a, b) = (on_plane(dirs[0]), on_plane(dirs[dirs.len() - 1]));
            let span = a.dot(b).clamp(-1.0, 1.0).acos();
            let e = n.cross(a).normalized();
            let e = if e.dot(b) < 0.0 { e.scale(-1.0) } else { e };
            for k in 0..=800 {
                let s = -0.1 * span + 1.2 * span * k as f64 / 800.0;
                if let Some((u, v)) = seen(&camera, a.scale(s.cos()).plus(e.scale(s.sin()))) {
                    dot(&mut img, u, v, t, [0, 230, 255]);
                }
            }
        }
        for p in pts {
            if auto {
                dot(&mut img, p.u, p.v, t + 1, [255, 150, 0]);
            } else {
                cross(&mut img, p.u, p.v, (6.0 * scale) as i64, t, [255, 40, 40]);
            }
        }
    }
    let up = Vec3::new(0.0, 1.0, 0.0);
    for (a, b) in &cal.verticals {
        for k in 0..=200 {
            let s = k as f64 / 200.0;
            dot(&mut img, a.u + s * (b.u - a.u), a.v + s * (b.v - a.v), t, [255, 0, 255]);
        }
        if cal.tilt.is_some() {
            // The levelled camera's true vertical through the lower end.
            if let (Some(da), Some(db)) = (dir(a), dir(b)) {
                let low = if da.y <= db.y { da } else { db };
                let high = if da.y <= db.y { db } else { da };
                let (el, eh) = (low.y.asin(), high.y.asin());
                let h = Vec3::new(low.x, 0.0, low.z).normalized();
                for k in 0..=400 {
                    let e = el - 0.15 * (eh - el) + 1.3 * (eh - el) * k as f64 / 400.0;
                    let d = h.scale(e.cos()).plus(up.scale(e.sin()));
                    if let Some((u, v)) = seen(&camera, d) {
                        dot(&mut img, u, v, t.max(2) - 1, [255, 230, 0]);
                    }
                }
            }
        }
    }
    let mut text = Vec::new();
    for (k, c) in cal.circles.iter().enumerate() {
        text.push(format!(
            "CIRCLE {k}: {:.2},{:.2} ± {:.2},{:.2}  R {:.2} ± {:.2} PX",
            c.center[0], c.center[1], c.center_sigma[0], c.center_sigma[1], c.radius, c.radius_sigma
        ));
    }
    match cal.fov_sigma {
        Some(s) => text.push(format!("FOV {:.2} ± {:.2} DEG  LENS {}", cal.fov, s, cal.lens.name())),
        None => text.push(format!("FOV {:.1} DEG, LENS {} (NOT MEASURED)", cal.fov, cal.lens.name())),
    }
    if let Some(l) = &cal.auto_lines {
        text.push(match l.failure {
            None => format!("LINES FOUND AUTOMATICALLY: {} USED OF {} CANDIDATES", l.used, l.candidates),
            Some(_) => format!("LINES NOT FOUND AUTOMATICALLY ({} CANDIDATES)", l.candidates),
        });
    }
    if let Some(tl) = &cal.tilt {
        text.push(format!(
            "TILT {:.2} ± {:.2} DEG  PITCH {:.2} ROLL {:.2} YAW {:.2}",
            tl.tilt, tl.tilt_sigma, tl.camera_pitch, tl.camera_roll, tl.camera_yaw
        ));
    }
    let ts = (2.0 * scale).round().max(2.0) as i64;
    for (k, line) in text.iter().enumerate() {
        draw_text(&mut img, 10 * ts, 10 * ts + k as i64 * 10 * ts, ts, line, [255, 255, 255]);
    }
    Ok(img)
}
