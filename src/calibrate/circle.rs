//! The image circle of a fisheye lens: where the lit disc meets the dark surround.
//!
//! Three stages, each more precise than the one before:
//!
//! 1. a threshold halfway into the dark surround's brightness gives, row by row and column by
//!    column, the outermost lit pixels (those on the frame's border are dropped: a circle cut
//!    off by the frame has no boundary there);
//! 2. RANSAC on those whole-pixel points gives a coarse circle that ignores burnt-in text and
//!    dark parts of the scene;
//! 3. along rays from the coarse centre, the steepest fall of the smoothed brightness is
//!    located to a fraction of a pixel (a parabola through the gradient's peak); a geometric
//!    least-squares fit with outlier rejection (Kåsa's algebraic fit to start) gives the
//!    circle, and the residuals its one-sigma covariance, widened by the residuals'
//!    correlation from ray to ray.

use crate::error::{Error, Result};
use crate::remap::Plane;

/// Brightness per pixel (the largest colour channel, or the luma of a video frame), row after
/// row, with the frame's size.
#[derive(Debug, Clone, PartialEq)]
pub struct Brightness {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height` values, 0..=255.
    pub data: Vec<f32>,
}

impl Brightness {
    /// The largest channel of each pixel of an 8-bit plane (1 to 4 channels; alpha ignored).
    pub fn of_plane(p: &Plane) -> Brightness {
        let c = p.channels.max(1) as usize;
        let colour = if c == 4 { 3 } else { c };
        let data = p.data.chunks_exact(c).map(|px| px[..colour].iter().copied().max().unwrap_or(0) as f32).collect();
        Brightness { width: p.width as usize, height: p.height as usize, data }
    }

    /// Keeps, pixel by pixel, the brighter of `self` and `other` (same size): over many frames
    /// of a video the lens's whole circle is lit even where the scene is dark for a while.
    pub fn keep_max(&mut self, other: &Brightness) {
        for (a, b) in self.data.iter_mut().zip(&other.data) {
            *a = a.max(*b);
        }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Separable binomial smoothing [1 4 6 4 1]/16 (σ ≈ 1 px), edges clamped.
    fn smoothed(&self) -> Brightness {
        let (w, h) = (self.width, self.height);
        let k = [1.0f32, 4.0, 6.0, 4.0, 1.0];
        let mut tmp = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (i, kv) in k.iter().enumerate() {
                    let xx = (x as i64 + i as i64 - 2).clamp(0, w as i64 - 1) as usize;
                    s += kv * self.data[y * w + xx];
                }
                tmp[y * w + x] = s / 16.0;
            }
        }
        let mut out = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (i, kv) in k.iter().enumerate() {
                    let yy = (y as i64 + i as i64 - 2).clamp(0, h as i64 - 1) as usize;
                    s += kv * tmp[yy * w + x];
                }
                out[y * w + x] = s / 16.0;
            }
        }
        Brightness { width: w, height: h, data: out }
    }

    /// Separable Gaussian smoothing with standard deviation `sigma` pixels (±3σ taps, edges
    /// clamped); `sigma` below 0.3 px returns a copy.
    pub(super) fn blurred(&self, sigma: f64) -> Brightness {
        if sigma < 0.3 {
            return self.clone();
        }
        let (w, h) = (self.width, self.height);
        let rad = (3.0 * sigma).ceil() as i64;
        let k: Vec<f32> = (-rad..=rad).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32).collect();
        let sum: f32 = k.iter().sum();
        let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
        let mut tmp = vec![0.0f32; w * h];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            for x in 0..w {
                let mut s = 0.0;
                for (i, kv) in k.iter().enumerate() {
                    let xx = (x as i64 + i as i64 - rad).clamp(0, w as i64 - 1) as usize;
                    s += kv * row[xx];
                }
                tmp[y * w + x] = s;
            }
        }
        let mut out = vec![0.0f32; w * h];
        for y in 0..h {
            for (i, kv) in k.iter().enumerate() {
                let yy = (y as i64 + i as i64 - rad).clamp(0, h as i64 - 1) as usize;
                let (src, dst) = (&tmp[yy * w..(yy + 1) * w], &mut out[y * w..(y + 1) * w]);
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += kv * s;
                }
            }
        }
        Brightness { width: w, height: h, data: out }
    }

    /// Bilinear sample at continuous coordinates (pixel (i, j) has its centre at (i+.5, j+.5));
    /// `None` outside the pixel centres' hull.
    pub(super) fn sample(&self, u: f64, v: f64) -> Option<f64> {
        let (x, y) = (u - 0.5, v - 0.5);
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64) {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let a = self.at(x0, y0) as f64 * (1.0 - fx) + self.at(x1, y0) as f64 * fx;
        let b = self.at(x0, y1) as f64 * (1.0 - fx) + self.at(x1, y1) as f64 * fx;
        Some(a * (1.0 - fy) + b * fy)
    }
}

/// A part of the frame that holds one image circle (the whole frame, or one half of a
/// dual-fisheye frame), in whole pixels `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Region {
    /// First column.
    pub(super) x0: usize,
    /// One past the last column.
    pub(super) x1: usize,
    /// First row.
    pub(super) y0: usize,
    /// One past the last row.
    pub(super) y1: usize,
}

/// A fitted image circle with its one-sigma uncertainties.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Circle {
    /// Centre, continuous pixel coordinates.
    pub center: [f64; 2],
    /// One-sigma uncertainty of each centre coordinate.
    pub center_sigma: [f64; 2],
    /// Radius in pixels.
    pub radius: f64,
    /// Its one-sigma uncertainty.
    pub radius_sigma: f64,
    /// Median width of the edge's fall (FWHM of the gradient), pixels: about 2.8 for a sharp
    /// rim; more for a soft, vignetted or compressed one (which widens the sigmas).
    pub edge_width: f64,
    /// Sub-pixel edge points found.
    pub edge_points: usize,
    /// Of which kept by the fit.
    pub inliers: usize,
    /// Root-mean-square distance of the kept points from the circle, pixels.
    pub rms: f64,
    /// Share of the circumference where the edge was seen (the rest is cut off by the frame,
    /// or dark, or hidden), 0..=1.
    pub coverage: f64,
}

/// A point on the boundary, with the ray angle it was found on.
#[derive(Debug, Clone, Copy)]
struct EdgePoint {
    x: f64,
    y: f64,
    angle: f64,
    /// Width of the fall at half its steepest gradient (FWHM), pixels.
    width: f64,
}

/// A small deterministic random source (xorshift64*), so that a fit is repeatable.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 33) as usize) % n.max(1)
    }
}

/// Solves the 3×3 system `a x = b` (Gaussian elimination with partial pivoting).
pub(crate) fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    for col in 0..3 {
        let p = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[p][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, p);
        b.swap(col, p);
        for r in col + 1..3 {
            let f = a[r][col] / a[col][col];
            let pivot = a[col];
            for (cell, pv) in a[r].iter_mut().zip(pivot).skip(col) {
                *cell -= f * pv;
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for r in (0..3).rev() {
        let s: f64 = (r + 1..3).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The inverse of a symmetric positive 3×3 matrix, by solving for each unit vector.
fn inverse3(a: [[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let mut inv = [[0.0; 3]; 3];
    for k in 0..3 {
        let mut e = [0.0; 3];
        e[k] = 1.0;
        let col = solve3(a, e)?;
        for r in 0..3 {
            inv[r][k] = col[r];
        }
    }
    Some(inv)
}

/// Kåsa's algebraic circle fit: minimises Σ (x² + y² + D x + E y + F)².
fn kasa(points: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    // Centred coordinates keep the normal equations well conditioned.
    let n = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let mut m = [[0.0; 3]; 3];
    let mut rhs = [0.0; 3];
    for &(x, y) in points {
        let (x, y) = (x - mx, y - my);
        let row = [x, y, 1.0];
        let z = -(x * x + y * y);
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            rhs[i] += row[i] * z;
        }
    }
    let [d, e, f] = solve3(m, rhs)?;
    let (cx, cy) = (-d / 2.0, -e / 2.0);
    let r2 = cx * cx + cy * cy - f;
    (r2 > 0.0).then(|| (cx + mx, cy + my, r2.sqrt()))
}

/// The circle through three points.
fn circumcircle(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> Option<(f64, f64, f64)> {
    let d = 2.0 * (a.0 * (b.1 - c.1) + b.0 * (c.1 - a.1) + c.0 * (a.1 - b.1));
    if d.abs() < 1e-9 {
        return None;
    }
    let (a2, b2, c2) = (a.0 * a.0 + a.1 * a.1, b.0 * b.0 + b.1 * b.1, c.0 * c.0 + c.1 * c.1);
    let ux = (a2 * (b.1 - c.1) + b2 * (c.1 - a.1) + c2 * (a.1 - b.1)) / d;
    let uy = (a2 * (c.0 - b.0) + b2 * (a.0 - c.0) + c2 * (b.0 - a.0)) / d;
    Some((ux, uy, (a.0 - ux).hypot(a.1 - uy)))
}

/// RANSAC: the circle that most points lie within `tol` of, refitted (Kåsa) on those points.
fn ransac(points: &[(f64, f64)], tol: f64, min_r: f64, max_r: f64) -> Option<((f64, f64, f64), Vec<bool>)> {
    if points.len() < 3 {
        return None;
    }
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ points.len() as u64);
    let mut best: Option<(usize, (f64, f64, f64))> = None;
    for _ in 0..600 {
        let (i, j, k) = (rng.below(points.len()), rng.below(points.len()), rng.below(points.len()));
        if i == j || j == k || i == k {
            continue;
        }
        let Some(c) = circumcircle(points[i], points[j], points[k]) else { continue };
        if !(min_r..=max_r).contains(&c.2) {
            continue;
        }
        let n = points.iter().filter(|p| ((p.0 - c.0).hypot(p.1 - c.1) - c.2).abs() < tol).count();
        if best.is_none_or(|(b, _)| n > b) {
            best = Some((n, c));
        }
    }
    let (_, c) = best?;
    let inl: Vec<bool> = points.iter().map(|p| ((p.0 - c.0).hypot(p.1 - c.1) - c.2).abs() < tol).collect();
    let kept: Vec<(f64, f64)> = points.iter().zip(&inl).filter(|(_, k)| **k).map(|(p, _)| *p).collect();
    let refit = kasa(&kept).unwrap_or(c);
    let inl = points.iter().map(|p| ((p.0 - refit.0).hypot(p.1 - refit.1) - refit.2).abs() < tol).collect();
    Some((refit, inl))
}

/// The dark surround's brightness and a threshold between it and the lit disc.
fn threshold(b: &Brightness, r: Region) -> (f64, f64) {
    let mut hist = [0usize; 257];
    let mut n = 0usize;
    for y in r.y0..r.y1 {
        for x in r.x0..r.x1 {
            hist[(b.at(x, y).round() as usize).min(256)] += 1;
            n += 1;
        }
    }
    let pct = |q: f64| {
        let want = (q * n as f64) as usize;
        let mut acc = 0;
        for (v, c) in hist.iter().enumerate() {
            acc += c;
            if acc > want {
                return v as f64;
            }
        }
        256.0
    };
    let (dark, median) = (pct(0.02), pct(0.5));
    (dark, dark + (0.25 * (median - dark)).max(8.0))
}

/// Outermost lit pixels, row by row and column by column, away from the region's border.
fn coarse_points(b: &Brightness, r: Region, t: f64) -> Vec<(f64, f64)> {
    let lit = |x: usize, y: usize| b.at(x, y) as f64 > t;
    // Three lit pixels in a row: single noisy pixels are not the disc.
    let run = |x: usize, y: usize, dx: i64, dy: i64| {
        (0..3).all(|k| {
            let (xx, yy) = (x as i64 + k * dx, y as i64 + k * dy);
            xx >= r.x0 as i64
                && yy >= r.y0 as i64
                && xx < r.x1 as i64
                && yy < r.y1 as i64
                && lit(xx as usize, yy as usize)
        })
    };
    let mut pts = Vec::new();
    for y in r.y0..r.y1 {
        if let Some(x) = (r.x0..r.x1).find(|&x| run(x, y, 1, 0)) {
            if x > r.x0 + 1 {
                pts.push((x as f64, y as f64 + 0.5));
            }
        }
        if let Some(x) = (r.x0..r.x1).rev().find(|&x| run(x, y, -1, 0)) {
            if x + 2 < r.x1 {
                pts.push((x as f64 + 1.0, y as f64 + 0.5));
            }
        }
    }
    for x in r.x0..r.x1 {
        if let Some(y) = (r.y0..r.y1).find(|&y| run(x, y, 0, 1)) {
            if y > r.y0 + 1 {
                pts.push((x as f64 + 0.5, y as f64));
            }
        }
        if let Some(y) = (r.y0..r.y1).rev().find(|&y| run(x, y, 0, -1)) {
            if y + 2 < r.y1 {
                pts.push((x as f64 + 0.5, y as f64 + 1.0));
            }
        }
    }
    pts
}

/// Sub-pixel boundary points along rays from the coarse circle's centre: within `±window` of
/// the coarse radius, the outermost place brighter than `lit` (the surround dark beyond it),
/// then the steepest fall of brightness near it, by a parabola through the gradient's peak.
fn edge_points(s: &Brightness, c: (f64, f64, f64), window: f64, lit: f64, min_drop: f64) -> Vec<EdgePoint> {
    let (cx, cy, r0) = c;
    let rays = ((std::f64::consts::TAU * r0 / 1.5) as usize).clamp(360, 4096);
    let step = 0.25;
    let n = (2.0 * window / step) as usize + 1;
    let mut out = Vec::with_capacity(rays);
    let mut prof = vec![0.0; n];
    'ray: for k in 0..rays {
        let angle = std::f64::consts::TAU * k as f64 / rays as f64;
        let (dx, dy) = (angle.cos(), angle.sin());
        for (i, p) in prof.iter_mut().enumerate() {
            let rr = r0 - window + i as f64 * step;
            match s.sample(cx + rr * dx, cy + rr * dy) {
                Some(v) => *p = v,
                None => continue 'ray,
            }
        }
        // The outermost lit sample: beyond it the surround must stay dark to the window's end
        // (where it does not, the circle runs out of the frame or into something lit there).
        let Some(last) = prof.iter().rposition(|v| *v > lit) else { continue };
        if last + 1 >= n {
            continue;
        }
        // Gradient over ±0.5 px; its steepest fall within 3 px of that crossing.
        let g: Vec<f64> = (2..n - 2).map(|i| (prof[i + 2] - prof[i - 2]) / (4.0 * step)).collect();
        let (lo, hi) = (last.saturating_sub(14), (last + 12).min(g.len()));
        let Some((imin, gmin)) = (lo..hi).map(|i| (i, g[i])).min_by(|a, b| a.1.total_cmp(&b.1)) else {
            continue;
        };
        if imin == 0 || imin + 1 >= g.len() || -gmin < min_drop {
            continue;
        }
        let (a, b, cc) = (g[imin - 1], gmin, g[imin + 1]);
        let den = a - 2.0 * b + cc;
        let off = if den.abs() > 1e-12 { (0.5 * (a - cc) / den).clamp(-0.5, 0.5) } else { 0.0 };
        let rr = r0 - window + (imin as f64 + 2.0 + off) * step;
        // The fall's width where the gradient is half its steepest (linear between samples).
        let half = 0.5 * gmin;
        let side = |dir: i64| {
            let mut i = imin as i64;
            loop {
                let j = i + dir;
                if j < 0 || j >= g.len() as i64 {
                    return (i - imin as i64).abs() as f64;
                }
                if g[j as usize] >= half {
                    let (a, b) = (g[i as usize], g[j as usize]);
                    let t = if b > a { (half - a) / (b - a) } else { 0.0 };
                    return (i - imin as i64).abs() as f64 + t;
                }
                i = j;
            }
        };
        let width = (side(-1) + side(1)) * step;
        out.push(EdgePoint { x: cx + rr * dx, y: cy + rr * dy, angle, width });
    }
    out
}

/// Geometric least squares (Gauss–Newton on `|p − c| − r`) from `start`.
fn geometric(points: &[(f64, f64)], start: (f64, f64, f64)) -> (f64, f64, f64) {
    let (mut cx, mut cy, mut r) = start;
    for _ in 0..20 {
        let mut jtj = [[0.0; 3]; 3];
        let mut jtr = [0.0; 3];
        for &(x, y) in points {
            let d = (x - cx).hypot(y - cy).max(1e-12);
            let res = d - r;
            let j = [-(x - cx) / d, -(y - cy) / d, -1.0];
            for a in 0..3 {
                for b in 0..3 {
                    jtj[a][b] += j[a] * j[b];
                }
                jtr[a] += j[a] * res;
            }
        }
        let Some(step) = solve3(jtj, jtr.map(|v| -v)) else { break };
        cx += step[0];
        cy += step[1];
        r += step[2];
        if step.iter().map(|s| s.abs()).fold(0.0, f64::max) < 1e-9 {
            break;
        }
    }
    (cx, cy, r)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The width (FWHM of the gradient) of an ideal sharp edge as this search sees it: the pixels,
/// the [1 4 6 4 1] smoothing and the gradient over ±0.5 px (measured on rendered discs), px.
const SHARP_FWHM: f64 = 2.8;

/// How far a soft edge's found position moves with the scene and compression, as a share of
/// its width beyond a sharp one's (the rendered trials of `calibration_table --circle-coverage`
/// give about 0.04: JPEG's ringing, clipped at black, pulls the edge inwards).
const SOFT_SHARE: f64 = 0.05;

/// Arcs of the circumference the systematic term compares (22.5° each).
const ARCS: usize = 16;

/// The systematic part of the circle's uncertainty, pixels (centre x, y, radius), from how the
/// edge differs from arc to arc of the circumference: what the scene does at the rim (a dark
/// wall, a vignetted or soft rim, JPEG blocks along the edge) moves whole arcs of edge points
/// together, which the per-ray residuals, correlated over a few rays only, do not show.
///
/// - centre and radius: the delete-one-arc jackknife, `(G − 1)/G Σ (θ₋ₐ − θ̄)²` over the G
///   arcs holding at least 8 points (each left out in turn and the circle refitted);
/// - each also: the spread (standard deviation) of the arcs' mean residuals, beyond what
///   their per-ray noise explains — the size of a bias the arcs could share (a rim dark all
///   round moves every arc inwards, and the jackknife, seeing them agree, would not show it)
///   or that varies smoothly round the rim (a tilted camera's rim sees the ceiling on one
///   side and the floor on the other: a bias like cos φ moves the centre by its amplitude,
///   which the fit absorbs and no residual shows).
fn systematic(kept: &[(EdgePoint, (f64, f64))], fit: (f64, f64, f64)) -> [f64; 3] {
    let arc_of = |p: &(f64, f64)| {
        let a = (p.1 - fit.1).atan2(p.0 - fit.0).rem_euclid(std::f64::consts::TAU);
        ((a / std::f64::consts::TAU * ARCS as f64) as usize).min(ARCS - 1)
    };
    let arcs: Vec<usize> = kept.iter().map(|(_, p)| arc_of(p)).collect();
    let mut count = [0usize; ARCS];
    for a in &arcs {
        count[*a] += 1;
    }
    let used: Vec<usize> = (0..ARCS).filter(|a| count[*a] >= 8).collect();
    let g = used.len();
    if g < 3 {
        return [0.0; 3];
    }
    // Jackknife over the arcs.
    let mut est = Vec::with_capacity(g);
    for &a in &used {
        let rest: Vec<(f64, f64)> = kept.iter().zip(&arcs).filter(|(_, k)| **k != a).map(|((_, p), _)| *p).collect();
        let f = geometric(&rest, fit);
        est.push([f.0, f.1, f.2]);
    }
    let mut jk = [0.0; 3];
    for (i, v) in jk.iter_mut().enumerate() {
        let mean = est.iter().map(|e| e[i]).sum::<f64>() / g as f64;
        let ss: f64 = est.iter().map(|e| (e[i] - mean).powi(2)).sum();
        *v = ((g as f64 - 1.0) / g as f64 * ss).sqrt();
    }
    // The arcs' mean residuals and their spread beyond the per-ray noise.
    let mut sum = [0.0; ARCS];
    let mut sq = [0.0; ARCS];
    for ((_, p), a) in kept.iter().zip(&arcs) {
        let r = (p.0 - fit.0).hypot(p.1 - fit.1) - fit.2;
        sum[*a] += r;
        sq[*a] += r * r;
    }
    let means: Vec<f64> = used.iter().map(|a| sum[*a] / count[*a] as f64).collect();
    let noise: f64 = used
        .iter()
        .map(|a| {
            let (n, m) = (count[*a] as f64, sum[*a] / count[*a] as f64);
            // Neighbouring rays are correlated: count a third of them as independent.
            (sq[*a] / n - m * m).max(0.0) / (n / 3.0).max(1.0)
        })
        .sum::<f64>()
        / g as f64;
    let spread = means.iter().map(|m| m * m).sum::<f64>() / (g as f64 - 1.0);
    let common = (spread - noise).max(0.0).sqrt();
    [jk[0].hypot(common), jk[1].hypot(common), jk[2].hypot(common)]
}

/// What to tell the user when no circle can be found.
fn not_found(what: &str, why: impl std::fmt::Display) -> Error {
    Error::param(
        what,
        "not found",
        format!("{why}; give the circle yourself with --center X,Y --radius PX (pixels, SPEC §2 frame)"),
    )
}

/// Finds the image circle in `region` of the frame's brightness `b`.
pub(super) fn find(b: &Brightness, region: Region, what: &str) -> Result<Circle> {
    let (rw, rh) = (region.x1.saturating_sub(region.x0), region.y1.saturating_sub(region.y0));
    if rw < 32 || rh < 32 {
        return Err(not_found(what, format!("the frame ({rw}x{rh} pixels) is too small to find a circle in")));
    }
    let (dark, t) = threshold(b, region);
    if t >= 250.0 {
        return Err(not_found(
            what,
            "the frame has no dark surround (is it a fisheye frame, or does the circle fill it?)",
        ));
    }
    let coarse = coarse_points(b, region, t);
    let min_r = 0.1 * rw.min(rh) as f64;
    let max_r = 2.0 * rw.max(rh) as f64;
    let Some(((cx, cy, r0), inl)) = ransac(&coarse, 2.5, min_r, max_r) else {
        return Err(not_found(what, "no boundary between a lit disc and a dark surround"));
    };
    let n_in = inl.iter().filter(|k| **k).count();
    if n_in < 40 {
        return Err(not_found(
            what,
            format!("only {n_in} boundary pixels agree on a circle (dark level {dark:.0}, threshold {t:.0})"),
        ));
    }
    // The fall at the edge must stand out from the surround's noise.
    let smooth = b.smoothed();
    let window = (0.03 * r0).clamp(8.0, 30.0);
    let min_drop = ((t - dark) * 0.15).max(1.0);
    let pts = edge_points(&smooth, (cx, cy, r0), window, t, min_drop);
    if pts.len() < 30 {
        return Err(not_found(what, format!("the lit disc's edge is sharp at only {} places", pts.len())));
    }
    let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.x, p.y)).collect();
    let Some(((kx, ky, kr), _)) = ransac(&xy, 1.0, min_r, max_r) else {
        return Err(not_found(what, "the sub-pixel edge points agree on no circle"));
    };
    let mut fit = geometric(&xy, (kx, ky, kr));
    let mut keep: Vec<bool> = xy.iter().map(|p| ((p.0 - kx).hypot(p.1 - ky) - kr).abs() < 1.0).collect();
    for _ in 0..6 {
        let kept: Vec<(f64, f64)> = xy.iter().zip(&keep).filter(|(_, k)| **k).map(|(p, _)| *p).collect();
        if kept.len() < 10 {
            break;
        }
        fit = geometric(&kept, fit);
        let mut abs: Vec<f64> = kept.iter().map(|p| ((p.0 - fit.0).hypot(p.1 - fit.1) - fit.2).abs()).collect();
        let mad = median(&mut abs) * 1.4826;
        let cut = (3.0 * mad).max(0.15);
        let next: Vec<bool> = xy.iter().map(|p| ((p.0 - fit.0).hypot(p.1 - fit.1) - fit.2).abs() < cut).collect();
        if next == keep {
            break;
        }
        keep = next;
    }
    let kept: Vec<(EdgePoint, (f64, f64))> =
        pts.iter().zip(&xy).zip(&keep).filter(|(_, k)| **k).map(|((e, p), _)| (*e, *p)).collect();
    let n = kept.len();
    if n < 20 {
        return Err(not_found(what, format!("only {n} edge points fit one circle")));
    }
    let (cx, cy, r) = fit;
    let res: Vec<f64> = kept.iter().map(|(_, p)| (p.0 - cx).hypot(p.1 - cy) - r).collect();
    let ss: f64 = res.iter().map(|v| v * v).sum();
    let s2 = ss / (n as f64 - 3.0);
    // Neighbouring rays see the same pixels: their residuals are correlated, and n points
    // carry the information of fewer (n (1 − ρ) / (1 + ρ), ρ the lag-one correlation).
    let rho = if ss > 0.0 { (res.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / ss).clamp(0.0, 0.95) } else { 0.0 };
    let inflate = (1.0 + rho) / (1.0 - rho);
    // A ray every 1.5 px along the edge, sampled from a picture smoothed over about 2 px.
    let inflate = inflate.max(1.5);
    let mut jtj = [[0.0; 3]; 3];
    for (_, p) in &kept {
        let d = (p.0 - cx).hypot(p.1 - cy).max(1e-12);
        let j = [-(p.0 - cx) / d, -(p.1 - cy) / d, -1.0];
        for a in 0..3 {
            for bb in 0..3 {
                jtj[a][bb] += j[a] * j[bb];
            }
        }
    }
    let cov = inverse3(jtj).ok_or_else(|| not_found(what, "the edge points do not fix a circle"))?;
    let stat = |i: usize| (cov[i][i] * s2 * inflate).max(0.0).sqrt();
    let sys = systematic(&kept, fit);
    let mut widths: Vec<f64> = kept.iter().map(|(e, _)| e.width).collect();
    let edge_width = median(&mut widths);
    let soft = SOFT_SHARE * (edge_width * edge_width - SHARP_FWHM * SHARP_FWHM).max(0.0).sqrt();
    let sig = |i: usize| stat(i).hypot(sys[i]).hypot(soft);
    // Coverage: share of 1° sectors holding a kept point.
    let mut sectors = [false; 360];
    for (e, _) in &kept {
        sectors[((e.angle.to_degrees().rem_euclid(360.0)) as usize).min(359)] = true;
    }
    let coverage = sectors.iter().filter(|s| **s).count() as f64 / 360.0;
    if coverage < 0.1 {
        return Err(not_found(what, format!("the edge was seen on only {:.0}% of the circle", coverage * 100.0)));
    }
    Ok(Circle {
        center: [cx, cy],
        center_sigma: [sig(0), sig(1)],
        radius: r,
        radius_sigma: sig(2),
        edge_points: pts.len(),
        inliers: n,
        rms: (ss / n as f64).sqrt(),
        coverage,
        edge_width,
    })
}

/// The whole frame as one region.
pub(super) fn whole(b: &Brightness) -> Region {
    Region { x0: 0, x1: b.width, y0: 0, y1: b.height }
}

/// The two halves of a dual-fisheye frame: side by side when it is wider than tall, else one
/// above the other.
pub(super) fn halves(b: &Brightness) -> [Region; 2] {
    let (w, h) = (b.width, b.height);
    if w >= h {
        [Region { x0: 0, x1: w / 2, y0: 0, y1: h }, Region { x0: w / 2, x1: w, y0: 0, y1: h }]
    } else {
        [Region { x0: 0, x1: w, y0: 0, y1: h / 2 }, Region { x0: 0, x1: w, y0: h / 2, y1: h }]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc of brightness 200 on black, its edge pixels covered in proportion (16×16 samples).
    fn disc(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> Brightness {
        let mut data = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut n = 0;
                for sy in 0..16 {
                    for sx in 0..16 {
                        let (u, v) = (x as f64 + (sx as f64 + 0.5) / 16.0, y as f64 + (sy as f64 + 0.5) / 16.0);
                        if (u - cx).hypot(v - cy) <= r {
                            n += 1;
                        }
                    }
                }
                data[y * w + x] = 200.0 * n as f32 / 256.0;
            }
        }
        Brightness { width: w, height: h, data }
    }

    #[test]
    fn a_disc_cut_off_by_the_frame_is_found_to_a_tenth_of_a_pixel() {
        let b = disc(400, 300, 205.3, 148.7, 170.0);
        let c = find(&b, whole(&b), "circle").unwrap();
        assert!((c.center[0] - 205.3).abs() < 0.1 && (c.center[1] - 148.7).abs() < 0.1, "{c:?}");
        assert!((c.radius - 170.0).abs() < 0.1, "{c:?}");
        assert!(c.coverage < 0.9);
    }

    #[test]
    fn a_frame_without_a_dark_surround_says_what_to_give() {
        let b = Brightness { width: 100, height: 80, data: vec![255.0; 8000] };
        let e = find(&b, whole(&b), "circle").unwrap_err().to_string();
        assert!(e.contains("--center") && e.contains("--radius"), "{e}");
    }

    #[test]
    fn kasa_and_circumcircle_agree_on_exact_points() {
        let pts: Vec<(f64, f64)> =
            (0..10).map(|k| (3.0 + 5.0 * (k as f64).cos(), -2.0 + 5.0 * (k as f64).sin())).collect();
        let (x, y, r) = kasa(&pts).unwrap();
        assert!((x - 3.0).abs() < 1e-9 && (y + 2.0).abs() < 1e-9 && (r - 5.0).abs() < 1e-9);
        let (x, y, r) = circumcircle(pts[0], pts[3], pts[7]).unwrap();
        assert!((x - 3.0).abs() < 1e-9 && (y + 2.0).abs() < 1e-9 && (r - 5.0).abs() < 1e-9);
    }
}
