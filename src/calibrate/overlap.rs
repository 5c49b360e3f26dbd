//! Dual-fisheye alignment: the fields of view and the second lens's orientation relative to
//! the first that make the two lenses agree where they both see (the overlap band around the
//! plane between them), and how far apart the same detail is seen before and after.
//!
//! The band is sampled on a fixed grid of world directions (longitude φ around the first
//! lens's axis, latitude δ from the plane between the lenses, positive towards the first
//! lens): each lens is read there through its model. The two lenses are exposed and
//! vignetted differently, so each is compared after a local normalisation — in blocks of 6°
//! of φ, a straight line in δ is removed (gain, offset, vignetting ramp) and the rest divided
//! by its spread — and the misfit is the sum of squared differences (in a block, twice one
//! minus the correlation). Coarse to fine (blur and grid step of 1°, 0.5°, then the finest
//! the pixels allow): a search over the common fov (1° steps) and the relative roll (a
//! circular shift along φ), then Levenberg–Marquardt on the fov(s) and the second lens's
//! yaw, pitch and roll. One sigma: the cluster-robust (sandwich) covariance with the φ blocks
//! as clusters — neighbouring samples see the same pixels, blocks hardly do — plus the
//! change when each image circle's centre and radius move by their sigmas (refits). The image
//! circles themselves are kept: an error of a centre looks, in the band, like a small turn of
//! the lens, which the fitted orientation absorbs, and the circle fit pins the centres better.
//!
//! The misalignment is measured independently of that misfit: in 36 sectors of φ, a patch of
//! the first lens at the inner edge of its rim is searched for in the second lens (±12° across
//! the seam, ±3° along it, normalised cross-correlation, parabolic sub-step); the angle of the
//! best shift, in degrees and in the first lens's pixels at its rim, summarised by the median
//! over the sectors whose patch has texture and whose match is clear.

use super::circle::Brightness;
use crate::error::{Error, Result};
use crate::geometry::{deg, rad, LensModel, Mat3, Vec3};
use rayon::prelude::*;

/// Share of each image circle's radius, at its rim, that is not trusted to show the scene
/// (a lens's rim is soft, and the Theta S sees its own body there).
const RIM_MARGIN: f64 = 0.035;
/// Width of a normalisation block along φ, degrees.
const BLOCK_DEG: f64 = 6.0;
/// Regularises the normalisation of blocks without texture, grey levels.
const FLAT: f64 = 2.0;

/// How the fields of view are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FovFit {
    /// Known (given, or from plumb lines): kept.
    Fixed,
    /// One fov for both lenses.
    Common,
    /// Each lens its own.
    PerLens,
}

/// Where the search starts, and what it may change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Start {
    /// The lens model of both lenses.
    pub(super) model: LensModel,
    /// Each image circle: centre x, centre y, radius (pixels).
    pub(super) circles: [[f64; 3]; 2],
    /// Their one sigmas.
    pub(super) circle_sigmas: [[f64; 3]; 2],
    /// Each lens's field of view to start from, degrees.
    pub(super) fov: [f64; 2],
    /// Each circle's rotation in the frame (`roll`), degrees.
    pub(super) roll: [f64; 2],
    /// What to do with the fields of view.
    pub(super) fov_fit: FovFit,
    /// The rolls were given: search near them only (else the relative roll is searched all round).
    pub(super) roll_given: bool,
}

/// A lens's orientation in the camera, `Ry(yaw) · Rx(pitch) · Rz(roll)`, degrees.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pose {
    /// Yaw.
    pub yaw: f64,
    /// Pitch.
    pub pitch: f64,
    /// Roll (the circle's rotation in the frame).
    pub roll: f64,
}

/// How far apart the two lenses see the same detail in the overlap.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Misalignment {
    /// Median over the sectors of the angle between the two sightings, degrees.
    pub deg: f64,
    /// One sigma of that median.
    pub deg_sigma: f64,
    /// The same in pixels of the first lens at its rim.
    pub px: f64,
    /// Its one sigma.
    pub px_sigma: f64,
    /// Root mean square of the angles, degrees.
    pub rms_deg: f64,
    /// Mean shift across the seam (towards the first lens's axis), degrees.
    pub across_deg: f64,
    /// Mean shift along the seam, degrees.
    pub along_deg: f64,
    /// Sectors with a clear match.
    pub sectors: usize,
    /// Sectors tried.
    pub sectors_tried: usize,
}

/// The alignment found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Alignment {
    /// Each lens's field of view, degrees.
    pub fov: [f64; 2],
    /// Their one sigmas (0 when kept).
    pub fov_sigma: [f64; 2],
    /// How they were found.
    pub fov_fit: FovFit,
    /// Each lens's orientation (the first's yaw and pitch are 0 by definition).
    pub pose: [Pose; 2],
    /// Their one sigmas (the first lens's are 0: the second is relative to it).
    pub pose_sigma: [Pose; 2],
    /// The second lens's roll the search started from, degrees.
    pub roll_start: f64,
    /// Whether the relative roll was searched all round (no `--lens-roll`).
    pub roll_searched: bool,
    /// Misalignment with the values the search started from (`None`: no sector matched).
    pub before: Option<Misalignment>,
    /// Misalignment with the values found.
    pub after: Option<Misalignment>,
    /// Mean normalised correlation of the two lenses over the band, before.
    pub correlation_before: f64,
    /// The same, after.
    pub correlation_after: f64,
    /// The band compared, δ from and to, degrees.
    pub band_deg: [f64; 2],
    /// Samples in the band at the finest level.
    pub samples: usize,
}

/// One lens as the fit sees it.
#[derive(Debug, Clone, Copy)]
struct Geo {
    model: LensModel,
    /// Camera frame → lens frame is `rot`ᵀ.
    rot: Mat3,
    f: f64,
    cx: f64,
    cy: f64,
    /// Largest trusted angle off the axis, radians.
    theta_valid: f64,
}

impl Geo {
    fn pixel(&self, d: Vec3) -> Option<(f64, f64)> {
        let c = self.rot.apply_transpose(d);
        let rho = c.x.hypot(c.y);
        let theta = rho.atan2(c.z);
        if theta.is_nan() || theta > self.theta_valid || rho == 0.0 {
            return None;
        }
        let g = self.f * self.model.g(theta) / rho;
        Some((self.cx + g * c.x, self.cy - g * c.y))
    }

    /// Pixels per degree across the rim.
    fn px_per_deg(&self) -> f64 {
        self.f * self.model.dg(self.theta_valid) * std::f64::consts::PI / 180.0
    }
}

/// Parameters, degrees: fov of lens 0, fov of lens 1, lens 1's yaw − 180, pitch, roll change.
type Params = [f64; 5];

fn geo(s: &Start, circles: &[[f64; 3]; 2], x: &Params, k: usize) -> Option<Geo> {
    let m = s.model;
    let [cx, cy, r] = circles[k];
    let half = rad(x[k]) / 2.0;
    if !(half > rad(30.0) && half <= m.max_half_fov()) {
        return None;
    }
    let f = r / m.g(half);
    if !(f.is_finite() && f > 0.0) {
        return None;
    }
    let theta_valid = m.inverse_g(r * (1.0 - RIM_MARGIN) / f, m.max_half_fov())?;
    let rot = if k == 0 {
        Mat3::rz(rad(s.roll[0]))
    } else {
        Mat3::from_ypr(rad(180.0 + x[2]), rad(x[3]), rad(s.roll[1] + x[4]))
    };
    Some(Geo { model: m, rot, f, cx, cy, theta_valid })
}

/// The band's latitude range where both lenses are trusted, degrees (lo may exceed hi: none).
fn band(g: &[Geo; 2]) -> (f64, f64) {
    (90.0 - deg(g[0].theta_valid), deg(g[1].theta_valid) - 90.0)
}

/// The direction at longitude φ, latitude δ (degrees) of the band.
fn direction(phi: f64, delta: f64) -> Vec3 {
    let (sd, cd) = rad(delta).sin_cos();
    let (sp, cp) = rad(phi).sin_cos();
    Vec3::new(cd * cp, cd * sp, sd)
}

/// A grid over the band: `cols` longitudes (all round) × `rows` latitudes from `lo`.
#[derive(Debug, Clone)]
struct Grid {
    step: f64,
    cols: usize,
    rows: usize,
    lo: f64,
    dirs: Vec<Vec3>,
}

impl Grid {
    /// The grid over [lo, hi] kept half a step inside it (so that a small change of the
    /// parameters does not move a row across a lens's trusted rim).
    fn inside(step: f64, lo: f64, hi: f64) -> Grid {
        Grid::new(step, lo + step / 2.0, hi - step / 2.0)
    }

    fn new(step: f64, lo: f64, hi: f64) -> Grid {
        let cols = (360.0 / step).round() as usize;
        let rows = (((hi - lo) / step).floor() as usize + 1).max(1);
        let mut dirs = Vec::with_capacity(cols * rows);
        for i in 0..cols {
            for j in 0..rows {
                dirs.push(direction(i as f64 * step, lo + j as f64 * step));
            }
        }
        Grid { step, cols, rows, lo, dirs }
    }

    fn delta(&self, j: usize) -> f64 {
        self.lo + j as f64 * self.step
    }
}

/// Lens `g` read at every grid direction (NaN where it is not trusted or off the frame).
fn read(b: &Brightness, g: &Geo, grid: &Grid) -> Vec<f64> {
    grid.dirs.par_iter().map(|d| g.pixel(*d).and_then(|(u, v)| b.sample(u, v)).unwrap_or(f64::NAN)).collect()
}

/// The normalised differences (see the module's notes); `shift` turns the second lens's
/// samples by that many columns. Returns the residuals (zero where not compared), the block of
/// each, and the number compared.
fn residuals(grid: &Grid, a: &[f64], b: &[f64], shift: usize) -> (Vec<f64>, usize) {
    let (cols, rows) = (grid.cols, grid.rows);
    let per_block = ((BLOCK_DEG / grid.step).round() as usize).clamp(1, cols);
    let mut out = vec![0.0; a.len()];
    let mut used = 0;
    let mut c0 = 0;
    while c0 < cols {
        let c1 = (c0 + per_block).min(cols);
        let idx = |i: usize, j: usize| i * rows + j;
        let bidx = |i: usize, j: usize| ((i + shift) % cols) * rows + j;
        // Sums for the straight line in δ of each lens over the pairs seen by both.
        let (mut n, mut sd, mut sdd) = (0.0, 0.0, 0.0);
        let (mut sa, mut sad, mut sb, mut sbd) = (0.0, 0.0, 0.0, 0.0);
        for i in c0..c1 {
            for j in 0..rows {
                let (va, vb) = (a[idx(i, j)], b[bidx(i, j)]);
                if va.is_nan() || vb.is_nan() {
                    continue;
                }
                let d = grid.delta(j);
                n += 1.0;
                sd += d;
                sdd += d * d;
                sa += va;
                sad += va * d;
                sb += vb;
                sbd += vb * d;
            }
        }
        if n >= 12.0 {
            let md = sd / n;
            let vd = (sdd / n - md * md).max(0.0);
            let line = |s: f64, sx: f64| {
                let m = s / n;
                let slope = if vd > 1e-9 { (sx / n - m * md) / vd } else { 0.0 };
                (m, slope)
            };
            let (ma, ka) = line(sa, sad);
            let (mb, kb) = line(sb, sbd);
            let (mut ea, mut eb) = (0.0, 0.0);
            for i in c0..c1 {
                for j in 0..rows {
                    let (va, vb) = (a[idx(i, j)], b[bidx(i, j)]);
                    if va.is_nan() || vb.is_nan() {
                        continue;
                    }
                    let d = grid.delta(j) - md;
                    ea += (va - ma - ka * d).powi(2);
                    eb += (vb - mb - kb * d).powi(2);
                }
            }
            let na = (ea / n + FLAT * FLAT).sqrt();
            let nb = (eb / n + FLAT * FLAT).sqrt();
            for i in c0..c1 {
                for j in 0..rows {
                    let (va, vb) = (a[idx(i, j)], b[bidx(i, j)]);
                    if va.is_nan() || vb.is_nan() {
                        continue;
                    }
                    let d = grid.delta(j) - md;
                    out[idx(i, j)] = (va - ma - ka * d) / na - (vb - mb - kb * d) / nb;
                    used += 1;
                }
            }
        }
        c0 = c1;
    }
    (out, used)
}

/// One level of the pyramid: the blurred frame and the band's grid.
struct Level {
    b: Brightness,
    step: f64,
}

/// What one evaluation needs.
struct Problem<'a> {
    s: &'a Start,
    circles: [[f64; 3]; 2],
    level: &'a Level,
    grid: Grid,
}

impl Problem<'_> {
    fn geos(&self, x: &Params) -> Option<[Geo; 2]> {
        Some([geo(self.s, &self.circles, x, 0)?, geo(self.s, &self.circles, x, 1)?])
    }

    fn residuals(&self, x: &Params) -> Option<(Vec<f64>, usize)> {
        let g = self.geos(x)?;
        let a = read(&self.level.b, &g[0], &self.grid);
        let b = read(&self.level.b, &g[1], &self.grid);
        let (r, n) = residuals(&self.grid, &a, &b, 0);
        (n >= 200).then_some((r, n))
    }

    fn cost(&self, x: &Params) -> f64 {
        match self.residuals(x) {
            Some((r, _)) => r.iter().map(|v| v * v).sum(),
            None => f64::INFINITY,
        }
    }
}

/// Which parameters move.
fn free(s: &Start) -> Vec<usize> {
    match s.fov_fit {
        FovFit::Fixed => vec![2, 3, 4],
        // Index 0 stands for both fovs.
        FovFit::Common => vec![0, 2, 3, 4],
        FovFit::PerLens => vec![0, 1, 2, 3, 4],
    }
}

fn moved(s: &Start, x: &Params, p: usize, h: f64) -> Params {
    let mut y = *x;
    y[p] += h;
    if p == 0 && s.fov_fit == FovFit::Common {
        y[1] += h;
    }
    y
}

/// Solves `a x = b` for a small symmetric system (Gaussian elimination, partial pivoting).
pub(super) fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let p = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[p][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, p);
        b.swap(col, p);
        for r in col + 1..n {
            let f = a[r][col] / a[col][col];
            let pivot = a[col].clone();
            for (cell, pv) in a[r].iter_mut().zip(pivot).skip(col) {
                *cell -= f * pv;
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

pub(super) fn inverse(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut inv = vec![vec![0.0; n]; n];
    for k in 0..n {
        let mut e = vec![0.0; n];
        e[k] = 1.0;
        let col = solve(a.to_vec(), e)?;
        for r in 0..n {
            inv[r][k] = col[r];
        }
    }
    Some(inv)
}

/// The Jacobian's columns (central differences), one per free parameter.
fn jacobian(pr: &Problem, x: &Params, free: &[usize], h: f64) -> Option<Vec<Vec<f64>>> {
    free.iter()
        .map(|&p| {
            let (a, _) = pr.residuals(&moved(pr.s, x, p, h))?;
            let (b, _) = pr.residuals(&moved(pr.s, x, p, -h))?;
            Some(a.iter().zip(&b).map(|(a, b)| (a - b) / (2.0 * h)).collect())
        })
        .collect()
}

/// Levenberg–Marquardt from `x`.
fn refine(pr: &Problem, mut x: Params, iters: usize) -> Params {
    let free = free(pr.s);
    let h = (pr.level.step * 0.1).max(0.01);
    let mut lambda = 1e-3;
    let mut cost = pr.cost(&x);
    for _ in 0..iters {
        let Some((r, _)) = pr.residuals(&x) else { break };
        let Some(j) = jacobian(pr, &x, &free, h) else { break };
        let n = free.len();
        let a: Vec<Vec<f64>> =
            (0..n).map(|p| (0..n).map(|q| j[p].iter().zip(&j[q]).map(|(u, v)| u * v).sum()).collect()).collect();
        let g: Vec<f64> = (0..n).map(|p| j[p].iter().zip(&r).map(|(u, v)| u * v).sum()).collect();
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = a.clone();
            for (p, row) in damped.iter_mut().enumerate() {
                row[p] += lambda * a[p][p].max(1e-12);
            }
            let Some(step) = solve(damped, g.iter().map(|v| -v).collect()) else { break };
            // At most one grid step at a time: the blur's basin is about that wide.
            let big = step.iter().map(|v| v.abs()).fold(0.0, f64::max);
            let k = if big > 2.0 * pr.level.step { 2.0 * pr.level.step / big } else { 1.0 };
            let mut y = x;
            for (i, &p) in free.iter().enumerate() {
                y = moved(pr.s, &y, p, k * step[i]);
            }
            let c = pr.cost(&y);
            if c < cost {
                x = y;
                cost = c;
                lambda = (lambda / 3.0).max(1e-7);
                improved = true;
                if big * k < 1e-4 {
                    return x;
                }
                break;
            }
            lambda *= 5.0;
        }
        if !improved {
            break;
        }
    }
    x
}

/// The coarse search: every common fov in 1° steps (or the given ones), and every relative
/// roll (a circular shift along φ: the second lens turning about its axis turns the band).
fn search(pr: &Problem, x0: Params) -> Option<Params> {
    let s = pr.s;
    let fovs: Vec<f64> = match s.fov_fit {
        FovFit::Fixed => vec![x0[0]],
        _ => {
            let hi = (2.0 * deg(s.model.max_half_fov())).min(240.0);
            (181..=hi.floor() as i64).map(|f| f as f64).collect()
        }
    };
    let cols = pr.grid.cols;
    let range: Vec<i64> = if s.roll_given {
        let k = (8.0 / pr.grid.step).round() as i64;
        (-k..=k).collect()
    } else {
        (0..cols as i64).collect()
    };
    let mut best: Option<(f64, Params)> = None;
    for f in fovs {
        let mut x = x0;
        if s.fov_fit != FovFit::Fixed {
            x[0] = f;
            x[1] = f;
        }
        let Some(g) = pr.geos(&x) else { continue };
        let (lo, hi) = band(&g);
        if hi - lo < 2.0 * pr.grid.step {
            continue;
        }
        // Only the band this fov trusts.
        let grid = Grid::inside(pr.grid.step, lo, hi);
        let a = read(&pr.level.b, &g[0], &grid);
        let b = read(&pr.level.b, &g[1], &grid);
        for &k in &range {
            let shift = k.rem_euclid(cols as i64) as usize;
            let (r, n) = residuals(&grid, &a, &b, shift);
            if n < 200 {
                continue;
            }
            let c = r.iter().map(|v| v * v).sum::<f64>() / n as f64;
            if best.is_none_or(|(b, _)| c < b) {
                let mut y = x;
                let turn = k as f64 * grid.step;
                y[4] = x0[4] + if turn > 180.0 { turn - 360.0 } else { turn };
                best = Some((c, y));
            }
        }
    }
    best.map(|(_, x)| x)
}

/// Mean block correlation over the band (1 − misfit / 2 per compared sample).
fn correlation(pr: &Problem, x: &Params) -> f64 {
    match pr.residuals(x) {
        Some((r, n)) => 1.0 - r.iter().map(|v| v * v).sum::<f64>() / (2.0 * n as f64),
        None => f64::NAN,
    }
}

/// The sandwich covariance of the free parameters, blocks along φ as clusters.
fn covariance(pr: &Problem, x: &Params) -> Option<Vec<Vec<f64>>> {
    let free = free(pr.s);
    let (r, _) = pr.residuals(x)?;
    let j = jacobian(pr, x, &free, (pr.level.step * 0.1).max(0.01))?;
    let n = free.len();
    let a: Vec<Vec<f64>> =
        (0..n).map(|p| (0..n).map(|q| j[p].iter().zip(&j[q]).map(|(u, v)| u * v).sum()).collect()).collect();
    let ai = inverse(&a)?;
    let per = ((BLOCK_DEG / pr.grid.step).round() as usize).max(1) * pr.grid.rows;
    let mut meat = vec![vec![0.0; n]; n];
    let mut clusters = 0usize;
    for start in (0..r.len()).step_by(per) {
        let end = (start + per).min(r.len());
        let s: Vec<f64> = (0..n).map(|p| (start..end).map(|i| j[p][i] * r[i]).sum()).collect();
        if s.iter().all(|v| *v == 0.0) {
            continue;
        }
        clusters += 1;
        for p in 0..n {
            for q in 0..n {
                meat[p][q] += s[p] * s[q];
            }
        }
    }
    if clusters < n + 2 {
        return None;
    }
    let k = clusters as f64 / (clusters - 1) as f64;
    let mut cov = vec![vec![0.0; n]; n];
    for p in 0..n {
        for q in 0..n {
            let mut v = 0.0;
            for u in 0..n {
                for w in 0..n {
                    v += ai[p][u] * meat[u][w] * ai[w][q];
                }
            }
            cov[p][q] = v * k;
        }
    }
    Some(cov)
}

/// The misalignment of the two lenses with parameters `x` (see the module's notes).
fn misalignment(b: &Brightness, s: &Start, x: &Params) -> Option<Misalignment> {
    let g = [geo(s, &s.circles, x, 0)?, geo(s, &s.circles, x, 1)?];
    let (lo, hi) = band(&g);
    let step = 0.25;
    let (patch_rows, patch_half, reach_across, reach_along) = (16usize, 16usize, 48usize, 12usize);
    // The first lens's patch: just inside its trusted rim. The second lens: from far inside
    // it (towards its axis) to its own rim.
    let p0 = lo + step;
    let grid0 = Grid::new(step, p0, p0 + (patch_rows - 1) as f64 * step);
    let from = p0 - reach_across as f64 * step;
    let grid1 = Grid::new(step, from, hi.max(from + step));
    let a = read(b, &g[0], &grid0);
    let c = read(b, &g[1], &grid1);
    let (cols, r0, r1) = (grid0.cols, grid0.rows, grid1.rows);
    let sectors = 36;
    let mut found: Vec<(f64, f64)> = Vec::new();
    for sct in 0..sectors {
        let centre = sct * cols / sectors;
        let col = |i: i64| (centre as i64 + i).rem_euclid(cols as i64) as usize;
        let mut pa = Vec::with_capacity((2 * patch_half + 1) * r0);
        for i in -(patch_half as i64)..=patch_half as i64 {
            for j in 0..r0 {
                pa.push(a[col(i) * r0 + j]);
            }
        }
        if pa.iter().any(|v| v.is_nan()) {
            continue;
        }
        let m = pa.iter().sum::<f64>() / pa.len() as f64;
        let sa = (pa.iter().map(|v| (v - m).powi(2)).sum::<f64>()).sqrt();
        if sa / (pa.len() as f64).sqrt() < 3.0 {
            continue;
        }
        // Shift (t along, s across) in grid steps: patch row j lies at δ = p0 + j·step, in
        // the second lens's grid at row j + reach_across + s.
        let along = 2 * reach_along + 1;
        let across = 2 * reach_across + 1;
        let mut score = vec![f64::NAN; along * across];
        for (ti, t) in (-(reach_along as i64)..=reach_along as i64).enumerate() {
            for (si, sh) in (-(reach_across as i64)..=reach_across as i64).enumerate() {
                let row0 = reach_across as i64 + sh;
                if row0 < 0 || row0 as usize + r0 > r1 {
                    continue;
                }
                let (mut sx, mut sxx, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0);
                let mut ok = true;
                let mut k = 0;
                for i in -(patch_half as i64)..=patch_half as i64 {
                    let base = col(i + t) * r1 + row0 as usize;
                    for j in 0..r0 {
                        let v = c[base + j];
                        if v.is_nan() {
                            ok = false;
                            break;
                        }
                        let u = pa[k] - m;
                        k += 1;
                        sx += v;
                        sxx += v * v;
                        sxy += u * v;
                        n += 1.0;
                    }
                    if !ok {
                        break;
                    }
                }
                if !ok {
                    continue;
                }
                let var = sxx - sx * sx / n;
                if var > 1e-9 {
                    score[ti * across + si] = sxy / (sa * var.sqrt());
                }
            }
        }
        let Some((best, &z)) = score.iter().enumerate().filter(|(_, v)| !v.is_nan()).max_by(|a, b| a.1.total_cmp(b.1))
        else {
            continue;
        };
        let (ti, si) = (best / across, best % across);
        if z < 0.6 || ti == 0 || ti + 1 == along || si == 0 || si + 1 == across {
            continue;
        }
        // A clear match only: nothing more than 2° away may match nearly as well (a patch of
        // stripes across the seam matches all along them).
        let near = (2.0 / step).round() as usize;
        let rival = score
            .iter()
            .enumerate()
            .filter(|(i, v)| !v.is_nan() && ((i / across).abs_diff(ti) > near || (i % across).abs_diff(si) > near))
            .map(|(_, v)| *v)
            .fold(f64::NEG_INFINITY, f64::max);
        if 1.0 - rival < 2.0 * (1.0 - z) {
            continue;
        }
        let at = |ti: usize, si: usize| score[ti * across + si];
        let sub = |l: f64, c: f64, r: f64| {
            let den = l - 2.0 * c + r;
            if den.is_finite() && den < 0.0 {
                (0.5 * (l - r) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        };
        let dt = sub(at(ti - 1, si), z, at(ti + 1, si));
        let ds = sub(at(ti, si - 1), z, at(ti, si + 1));
        let t = (ti as f64 - reach_along as f64 + dt) * step;
        let sh = (si as f64 - reach_across as f64 + ds) * step;
        found.push((t * rad(p0).cos(), sh));
    }
    if found.is_empty() {
        return None;
    }
    let mut angles: Vec<f64> = found.iter().map(|(t, s)| t.hypot(*s)).collect();
    angles.sort_by(f64::total_cmp);
    let n = angles.len() as f64;
    let median = angles[angles.len() / 2];
    let mean = angles.iter().sum::<f64>() / n;
    let sd = (angles.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let sigma = 1.2533 * sd / n.sqrt();
    let ppd = g[0].px_per_deg();
    Some(Misalignment {
        deg: median,
        deg_sigma: sigma,
        px: median * ppd,
        px_sigma: sigma * ppd,
        rms_deg: (angles.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        across_deg: found.iter().map(|p| p.1).sum::<f64>() / n,
        along_deg: found.iter().map(|p| p.0).sum::<f64>() / n,
        sectors: found.len(),
        sectors_tried: sectors,
    })
}

fn problem<'a>(s: &'a Start, circles: [[f64; 3]; 2], level: &'a Level, x: &Params) -> Option<Problem<'a>> {
    let g = [geo(s, &circles, x, 0)?, geo(s, &circles, x, 1)?];
    let (lo, hi) = band(&g);
    (hi - lo >= 2.0 * level.step).then(|| Problem { s, circles, level, grid: Grid::inside(level.step, lo, hi) })
}

fn no_overlap(why: impl std::fmt::Display) -> Error {
    Error::param(
        "dual-fisheye alignment",
        "failed",
        format!("{why}; give --fov (over 180°) and --lens-roll R0,R1, or --no-align to keep the layout as it is"),
    )
}

/// Aligns the two lenses of a dual-fisheye frame.
pub(super) fn align(b: &Brightness, s: &Start) -> Result<Alignment> {
    let x0: Params = [s.fov[0], s.fov[1], 0.0, 0.0, 0.0];
    // Pixels per degree at a lens's rim, for the pyramid's blur.
    let ppd = {
        let g = geo(s, &s.circles, &[200.0, 200.0, 0.0, 0.0, 0.0], 0)
            .ok_or_else(|| no_overlap("the lens model cannot cover 200°"))?;
        g.px_per_deg()
    };
    let finest = (0.8 / ppd).max(0.25);
    let steps = [1.0f64.max(finest), 0.5f64.max(finest), finest];
    let levels: Vec<Level> = steps.iter().map(|&st| Level { b: b.blurred(0.7 * st * ppd), step: st }).collect();
    // The coarse search runs on a grid wide enough for any fov it tries.
    let coarse = Problem { s, circles: s.circles, level: &levels[0], grid: Grid::new(levels[0].step, -1.0, 1.0) };
    let mut x = search(&coarse, x0)
        .ok_or_else(|| no_overlap("no field of view over 180° makes the two lenses agree anywhere in their overlap"))?;
    for (li, level) in levels.iter().enumerate() {
        let Some(pr) = problem(s, s.circles, level, &x) else {
            return Err(no_overlap(format!("the lenses do not overlap at fov {:.1}°", x[0])));
        };
        x = refine(&pr, x, if li == 0 { 25 } else { 12 });
    }
    let fine = &levels[levels.len() - 1];
    let pr = problem(s, s.circles, fine, &x).ok_or_else(|| no_overlap("the overlap vanished at the finest level"))?;
    let free = free(s);
    let mut var = [0.0f64; 5];
    if let Some(cov) = covariance(&pr, &x) {
        for (i, &p) in free.iter().enumerate() {
            var[p] += cov[i][i].max(0.0);
        }
    } else {
        var = [f64::INFINITY; 5];
    }
    if s.fov_fit == FovFit::Common {
        var[1] = var[0];
    }
    // The image circles' uncertainty: refit with each moved by one sigma.
    for k in 0..2 {
        for i in 0..3 {
            let sg = s.circle_sigmas[k][i];
            if !(sg > 0.0 && sg.is_finite()) {
                continue;
            }
            let mut c = s.circles;
            c[k][i] += sg;
            let Some(p) = problem(s, c, fine, &x) else { continue };
            let y = refine(&p, x, 6);
            for q in 0..5 {
                var[q] += (y[q] - x[q]).powi(2);
            }
        }
    }
    let sd = |v: f64| if v.is_finite() { v.sqrt() } else { f64::INFINITY };
    let corr_after = correlation(&pr, &x);
    let corr_before = problem(s, s.circles, fine, &x0).map(|p| correlation(&p, &x0)).unwrap_or(f64::NAN);
    let g = pr.geos(&x).ok_or_else(|| no_overlap("the fit left the lens model's range"))?;
    let (lo, hi) = band(&g);
    let fov_sigma = match s.fov_fit {
        FovFit::Fixed => [0.0, 0.0],
        _ => [sd(var[0]), sd(var[1])],
    };
    Ok(Alignment {
        fov: [x[0], x[1]],
        fov_sigma,
        fov_fit: s.fov_fit,
        pose: [
            Pose { yaw: 0.0, pitch: 0.0, roll: s.roll[0] },
            Pose { yaw: 180.0 + x[2], pitch: x[3], roll: wrap(s.roll[1] + x[4]) },
        ],
        pose_sigma: [
            Pose { yaw: 0.0, pitch: 0.0, roll: 0.0 },
            Pose { yaw: sd(var[2]), pitch: sd(var[3]), roll: sd(var[4]) },
        ],
        roll_start: s.roll[1],
        roll_searched: !s.roll_given,
        before: misalignment(&levels[levels.len() - 1].b, s, &x0),
        after: misalignment(&levels[levels.len() - 1].b, s, &x),
        correlation_before: corr_before,
        correlation_after: corr_after,
        band_deg: [lo, hi],
        samples: pr.grid.dirs.len(),
    })
}

/// An angle in (−180, 180].
fn wrap(d: f64) -> f64 {
    let r = (d + 180.0).rem_euclid(360.0) - 180.0;
    if r == -180.0 {
        180.0
    } else {
        r
    }
}
