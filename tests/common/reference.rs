//! An independent reference implementation of SPEC §2, written separately from the library
//! and differently: every view pixel's ray is computed straight from the formulas with
//! `std` trigonometry, and sampled by floating-point bilinear interpolation (no tables, no
//! fixed point, no pyramid). Agreement with it checks the library's conventions and sampling.

use flat360::remap::Plane;
use std::f64::consts::PI;

/// A source model as the reference understands it.
pub enum Source {
    /// Full equirectangular panorama.
    Equirect,
    /// Equidistant fisheye lens(es): centre, radius at fov/2, fov (degrees), and the lens
    /// orientation (yaw, pitch, roll in degrees) relative to the world.
    Fisheyes(Vec<FisheyeRef>),
}

/// One equidistant fisheye lens.
pub struct FisheyeRef {
    pub cx: f64,
    pub cy: f64,
    pub radius: f64,
    pub fov: f64,
    pub yaw: f64,
    pub pitch: f64,
    pub roll: f64,
}

fn d2r(d: f64) -> f64 {
    d * PI / 180.0
}

/// R = Ry(yaw) Rx(pitch) Rz(roll), written out as three successive rotations of a vector.
fn rotate(v: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> [f64; 3] {
    let [x, y, z] = v;
    let (s, c) = d2r(roll).sin_cos();
    let (x, y) = (x * c - y * s, x * s + y * c);
    let (s, c) = d2r(pitch).sin_cos();
    let (y, z) = (y * c + z * s, -y * s + z * c);
    let (s, c) = d2r(yaw).sin_cos();
    let (x, z) = (x * c + z * s, -x * s + z * c);
    [x, y, z]
}

/// The inverse of [`rotate`].
fn unrotate(v: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> [f64; 3] {
    let [x, y, z] = v;
    let (s, c) = d2r(-yaw).sin_cos();
    let (x, z) = (x * c + z * s, -x * s + z * c);
    let (s, c) = d2r(-pitch).sin_cos();
    let (y, z) = (y * c + z * s, -y * s + z * c);
    let (s, c) = d2r(-roll).sin_cos();
    let (x, y) = (x * c - y * s, x * s + y * c);
    [x, y, z]
}

fn bilinear(img: &Plane, u: f64, v: f64, wrap: bool) -> [f64; 3] {
    let (w, h) = (img.width as i64, img.height as i64);
    let x = u - 0.5;
    let y = v - 0.5;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let px = |i: i64, j: i64| -> [f64; 3] {
        let i = if wrap { i.rem_euclid(w) } else { i.clamp(0, w - 1) };
        let j = j.clamp(0, h - 1);
        let k = ((j * w + i) * 3) as usize;
        [img.data[k] as f64, img.data[k + 1] as f64, img.data[k + 2] as f64]
    };
    let (x0, y0) = (x0 as i64, y0 as i64);
    let (a, b, c, d) = (px(x0, y0), px(x0 + 1, y0), px(x0, y0 + 1), px(x0 + 1, y0 + 1));
    let mut out = [0.0; 3];
    for k in 0..3 {
        out[k] = (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy;
    }
    out
}

/// Renders a flat view (SPEC §2 "Flat view") of `src` with bilinear sampling.
pub fn flat_view(src: &Plane, model: &Source, w: u32, h: u32, hfov: f64, azimuth: f64, elevation: f64) -> Plane {
    let f = (w as f64 / 2.0) / (d2r(hfov) / 2.0).tan();
    let mut data = Vec::with_capacity((w * h * 3) as usize);
    for j in 0..h {
        for i in 0..w {
            let ray = [(i as f64 + 0.5 - w as f64 / 2.0) / f, (h as f64 / 2.0 - (j as f64 + 0.5)) / f, 1.0];
            let n = (ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]).sqrt();
            let d = rotate([ray[0] / n, ray[1] / n, ray[2] / n], azimuth, elevation, 0.0);
            let px = sample(src, model, d);
            data.extend(px.iter().map(|c| c.round().clamp(0.0, 255.0) as u8));
        }
    }
    Plane { width: w, height: h, channels: 3, data: data.into() }
}

fn sample(src: &Plane, model: &Source, d: [f64; 3]) -> [f64; 3] {
    match model {
        Source::Equirect => {
            let a = d[0].atan2(d[2]);
            let e = d[1].asin();
            let u = (a / (2.0 * PI) + 0.5) * src.width as f64;
            let v = (0.5 - e / PI) * src.height as f64;
            bilinear(src, u.rem_euclid(src.width as f64), v, true)
        }
        Source::Fisheyes(lenses) => {
            let mut acc = [0.0; 3];
            let mut wsum = 0.0;
            let mut margins = Vec::new();
            for l in lenses {
                let c = unrotate(d, l.yaw, l.pitch, l.roll);
                let theta = c[2].clamp(-1.0, 1.0).acos();
                let half = d2r(l.fov) / 2.0;
                if theta > half {
                    continue;
                }
                let r = l.radius * theta / half;
                let rho = (c[0] * c[0] + c[1] * c[1]).sqrt();
                let (u, v) = if rho == 0.0 { (l.cx, l.cy) } else { (l.cx + r * c[0] / rho, l.cy - r * c[1] / rho) };
                if u < 0.0 || v < 0.0 || u >= src.width as f64 || v >= src.height as f64 {
                    continue;
                }
                margins.push((half - theta, bilinear(src, u, v, false)));
            }
            match margins.len() {
                0 => return [0.0; 3],
                1 => return margins[0].1,
                _ => {}
            }
            // Two lenses: smoothstep of the relative margin to each lens's edge.
            let t = margins[0].0 / (margins[0].0 + margins[1].0);
            let w0 = t * t * (3.0 - 2.0 * t);
            for (k, (_, px)) in margins.iter().enumerate() {
                let wk = if k == 0 { w0 } else { 1.0 - w0 };
                for c in 0..3 {
                    acc[c] += wk * px[c];
                }
                wsum += wk;
            }
            acc.map(|a| a / wsum)
        }
    }
}
