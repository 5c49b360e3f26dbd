//! The lens's field of view and model from lines straight in the world (plumb-line method):
//! a straight line is seen along a great circle of directions, so the right lens model and
//! field of view are those that put each line's clicked points on one plane through the lens
//! centre.
//!
//! With the image circle known (centre c, radius R), a model g and a field of view F give
//! `f = R / g(F/2)`, and a point at distance r from c the angle `θ = g⁻¹(r / f)`. For each
//! line the plane is the one that fits its directions best (the smallest eigenvector of
//! `Σ d dᵀ`) and its misfit the smallest eigenvalue, `Σ sin²` of the angles off the plane. F
//! minimises the sum over lines, for each model; the model with the clearly smallest misfit
//! wins. One sigma of F from the misfit's curvature (`σ² = 2 s² / S''`, `s²` the misfit per
//! degree of freedom), with the image circle's own uncertainty added by refitting.
//!
//! Kannala–Brandt (`fit_kannala_brandt`): the fov and k1..kn by Levenberg–Marquardt on each
//! click's distance in pixels from its line's fitted great circle, a coefficient added only
//! while it lowers the misfit clearly; sigmas from `s² (JᵀJ)⁻¹` and the circle's refits.

use super::circle::Circle;
use super::overlap::{inverse, solve};
use crate::config::LensKind;
use crate::error::{Error, Result};
use crate::geometry::{deg, rad, LensModel, Vec3};
use crate::measure::{smallest_eigenvector, Click};
use std::f64::consts::PI;

/// One model's best fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// The lens model.
    pub lens: LensKind,
    /// Its best field of view, degrees.
    pub fov: f64,
    /// One-sigma uncertainty of that fov from the lines alone, degrees.
    pub fov_sigma: f64,
    /// Root-mean-square angle of the points off their lines' planes, degrees.
    pub rms_deg: f64,
}

/// The lens found from the lines.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LensFit {
    /// The model whose best fit straightens the lines most.
    pub lens: LensKind,
    /// Its field of view, degrees.
    pub fov: f64,
    /// One sigma of the fov: the lines' misfit and the image circle's uncertainty.
    pub fov_sigma: f64,
    /// Root-mean-square angle off the lines' planes at the fit, degrees.
    pub rms_deg: f64,
    /// Whether the lines tell the models apart (the runner-up's misfit is clearly larger).
    pub lens_distinguished: bool,
    /// Every model tried, best first.
    pub candidates: Vec<Candidate>,
    /// Kannala–Brandt k1..k4 (those not fitted are 0), when that model was fitted.
    pub k: Option<[f64; 4]>,
    /// Their one sigmas (0 for a coefficient held at 0).
    pub k_sigma: Option<[f64; 4]>,
    /// How many coefficients the lines support (k1..kn fitted, the rest held at 0).
    pub k_fitted: usize,
    /// Correlation matrix of (fov, k1..kn) from the fit, row by row.
    pub k_correlation: Vec<Vec<f64>>,
    /// Lines and points used.
    pub lines: usize,
    /// Points used.
    pub points: usize,
}

/// The geometry model of a lens kind (Kannala–Brandt has no coefficients to fit here).
pub(crate) fn model_of(kind: LensKind) -> LensModel {
    match kind {
        LensKind::Equidistant => LensModel::Equidistant,
        LensKind::Equisolid => LensModel::Equisolid,
        LensKind::Stereographic => LensModel::Stereographic,
        LensKind::Orthographic => LensModel::Orthographic,
        LensKind::KannalaBrandt => LensModel::KannalaBrandt { k: [0.0; 4] },
    }
}

/// Lens-frame direction of pixel (u, v) for circle (cx, cy, r), model and fov (radians);
/// `None` when the model maps no angle there.
pub(super) fn direction(m: LensModel, c: (f64, f64, f64), fov: f64, u: f64, v: f64) -> Option<Vec3> {
    let f = c.2 / m.g(fov / 2.0);
    if !(f.is_finite() && f > 0.0) {
        return None;
    }
    let (dx, dy) = ((u - c.0) / f, (c.1 - v) / f);
    let g = dx.hypot(dy);
    let theta = m.inverse_g(g, m.max_half_fov())?;
    if g == 0.0 {
        return Some(Vec3::new(0.0, 0.0, 1.0));
    }
    let s = theta.sin();
    Some(Vec3::new(s * dx / g, s * dy / g, theta.cos()))
}

/// Σ over lines of the smallest eigenvalue of `Σ d dᵀ`; `None` when a point has no direction.
pub(super) fn misfit(
    m: LensModel,
    lines: &[(usize, Vec<Click>)],
    circles: &[(f64, f64, f64)],
    fov: f64,
) -> Option<f64> {
    let mut total = 0.0;
    for (lens, pts) in lines {
        let c = circles[*lens];
        let mut dirs = Vec::with_capacity(pts.len());
        let mut mm = [[0.0; 3]; 3];
        for p in pts {
            let d = direction(m, c, fov, p.u, p.v)?;
            let a = [d.x, d.y, d.z];
            for (i, row) in mm.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell += a[i] * a[j];
                }
            }
            dirs.push(d);
        }
        let n = smallest_eigenvector(mm);
        total += dirs.iter().map(|d| n.dot(*d).powi(2)).sum::<f64>();
    }
    Some(total)
}

/// Best fov (radians) of one model within [lo, hi]: a 1° grid, then golden section.
pub(super) fn best_fov(
    m: LensModel,
    lines: &[(usize, Vec<Click>)],
    circles: &[(f64, f64, f64)],
    lo: f64,
    hi: f64,
) -> Option<(f64, f64)> {
    let cost = |f: f64| misfit(m, lines, circles, f).unwrap_or(f64::INFINITY);
    let step = rad(1.0);
    let mut best: Option<(f64, f64)> = None;
    let mut f = lo;
    while f <= hi + 1e-12 {
        let c = cost(f);
        if c.is_finite() && best.is_none_or(|(_, b)| c < b) {
            best = Some((f, c));
        }
        f += step;
    }
    let (f0, _) = best?;
    let (mut a, mut b) = ((f0 - step).max(lo), (f0 + step).min(hi));
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (b - phi * (b - a), a + phi * (b - a));
    let (mut c1, mut c2) = (cost(x1), cost(x2));
    for _ in 0..60 {
        if c1 < c2 {
            b = x2;
            x2 = x1;
            c2 = c1;
            x1 = b - phi * (b - a);
            c1 = cost(x1);
        } else {
            a = x1;
            x1 = x2;
            c1 = c2;
            x2 = a + phi * (b - a);
            c2 = cost(x2);
        }
    }
    let x = (a + b) / 2.0;
    Some((x, cost(x)))
}

/// The lens that straightens the lines. `lines` are (lens index, points); `circles` the image
/// circles; `kinds` the models to try.
pub(super) fn fit(lines: &[(usize, Vec<Click>)], circles: &[Circle], kinds: &[LensKind]) -> Result<LensFit> {
    let points: usize = lines.iter().map(|(_, p)| p.len()).sum();
    let dof = lines.iter().map(|(_, p)| p.len().saturating_sub(2)).sum::<usize>().saturating_sub(1);
    if dof < 2 {
        return Err(Error::param(
            "--line",
            format!("{} lines, {points} points", lines.len()),
            "too few points to fit a field of view: give lines of at least 3 points, 4 or more points in all",
        ));
    }
    let geo: Vec<(f64, f64, f64)> = circles.iter().map(|c| (c.center[0], c.center[1], c.radius)).collect();
    let mut cands = Vec::new();
    let mut costs = Vec::new();
    for &kind in kinds {
        let m = model_of(kind);
        let hi = (2.0 * m.max_half_fov()).min(rad(300.0));
        let Some((fov, s)) = best_fov(m, lines, &geo, rad(60.0), hi) else { continue };
        let s2 = s / dof as f64;
        let h = rad(0.25);
        let cost = |f: f64| misfit(m, lines, &geo, f);
        let sigma = match (cost(fov - h), cost(fov + h)) {
            (Some(a), Some(b)) if a + b - 2.0 * s > 0.0 => (2.0 * s2 / ((a + b - 2.0 * s) / (h * h))).sqrt(),
            _ => f64::INFINITY,
        };
        cands.push(Candidate {
            lens: kind,
            fov: deg(fov),
            fov_sigma: deg(sigma),
            rms_deg: deg((s / points as f64).sqrt()),
        });
        costs.push(s);
    }
    if cands.is_empty() {
        return Err(Error::param("--line", format!("{} lines", lines.len()), "no lens model maps these points"));
    }
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
    let best = cands[order[0]];
    // A clear winner: the runner-up's extra misfit, in units of the winner's misfit per
    // degree of freedom, is a log-likelihood ratio (Gaussian clicks); beyond 10 the odds are
    // some 150 to 1.
    let distinguished = match order.get(1) {
        Some(&second) => {
            let s2 = costs[order[0]] / dof as f64;
            (costs[second] - costs[order[0]]) > 10.0 * s2.max(1e-300)
        }
        None => true,
    };
    // The image circle's uncertainty: refit with each circle parameter moved by one sigma.
    let m = model_of(best.lens);
    let hi = (2.0 * m.max_half_fov()).min(rad(300.0));
    let mut var = best.fov_sigma.powi(2);
    for (k, c) in circles.iter().enumerate() {
        for (i, s) in [c.center_sigma[0], c.center_sigma[1], c.radius_sigma].into_iter().enumerate() {
            if !(s > 0.0 && s.is_finite()) {
                continue;
            }
            let mut moved = geo.clone();
            match i {
                0 => moved[k].0 += s,
                1 => moved[k].1 += s,
                _ => moved[k].2 += s,
            }
            let lo = (rad(best.fov) - rad(3.0)).max(rad(60.0));
            if let Some((f, _)) = best_fov(m, lines, &moved, lo, (rad(best.fov) + rad(3.0)).min(hi)) {
                var += (deg(f) - best.fov).powi(2);
            }
        }
    }
    Ok(LensFit {
        lens: best.lens,
        fov: best.fov,
        fov_sigma: var.sqrt(),
        rms_deg: best.rms_deg,
        lens_distinguished: distinguished,
        candidates: order.iter().map(|&i| cands[i]).collect(),
        k: None,
        k_sigma: None,
        k_fitted: 0,
        k_correlation: Vec::new(),
        lines: lines.len(),
        points,
    })
}

/// The largest θ up to which a Kannala–Brandt `g` keeps rising (radians, at most π).
fn kb_theta_max(k: [f64; 4]) -> f64 {
    let m = LensModel::KannalaBrandt { k };
    let (mut lo, mut t) = (0.0, 0.0);
    while t < std::f64::consts::PI {
        t += 0.01;
        if m.dg(t) <= 0.0 {
            // Bisect the first zero of g′ between lo and t.
            let mut hi = t;
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if m.dg(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return lo;
        }
        lo = t;
    }
    std::f64::consts::PI
}

/// Kannala–Brandt parameters: the fov (radians) and k1..kn (the rest 0).
fn kb_model(p: &[f64]) -> (LensModel, f64) {
    let mut k = [0.0; 4];
    for (j, v) in p.iter().skip(1).take(4).enumerate() {
        k[j] = *v;
    }
    (LensModel::KannalaBrandt { k }, p[0])
}

/// Every point's signed angle (sine) off its line's best plane, for the Kannala–Brandt
/// parameters `p`; `None` when the model does not map a point or the fov.
fn kb_residuals(p: &[f64], lines: &[(usize, Vec<Click>)], circles: &[(f64, f64, f64)]) -> Option<Vec<f64>> {
    let (m, fov) = kb_model(p);
    let LensModel::KannalaBrandt { k } = m else { return None };
    let tmax = kb_theta_max(k);
    if !(fov > 0.0 && fov / 2.0 <= tmax) {
        return None;
    }
    let mut out = Vec::new();
    for (lens, pts) in lines {
        let c = circles[*lens];
        let f = c.2 / m.g(fov / 2.0);
        if !(f.is_finite() && f > 0.0) {
            return None;
        }
        let mut dirs = Vec::with_capacity(pts.len());
        let mut mm = [[0.0; 3]; 3];
        for q in pts {
            let (dx, dy) = ((q.u - c.0) / f, (c.1 - q.v) / f);
            let g = dx.hypot(dy);
            let theta = m.inverse_g(g, tmax)?;
            let d = if g == 0.0 {
                Vec3::new(0.0, 0.0, 1.0)
            } else {
                let s = theta.sin();
                Vec3::new(s * dx / g, s * dy / g, theta.cos())
            };
            let a = [d.x, d.y, d.z];
            for (i, row) in mm.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell += a[i] * a[j];
                }
            }
            dirs.push(d);
        }
        let mut n = smallest_eigenvector(mm);
        // A fixed sign (the eigenvector's is arbitrary), so residuals vary smoothly.
        let (first, last) = (dirs[0], dirs[dirs.len() - 1]);
        let ref_n = Vec3::new(
            first.y * last.z - first.z * last.y,
            first.z * last.x - first.x * last.z,
            first.x * last.y - first.y * last.x,
        );
        if n.dot(ref_n) < 0.0 {
            n = n.scale(-1.0);
        }
        // In pixels (the clicks' unit): the distance of each click from the image of the
        // great circle, across it. (On the sphere a lens squeezing the middle of the picture
        // would straighten lines there for free.)
        let pixel = |d: Vec3| {
            let rho = d.x.hypot(d.y);
            let r = f * m.g(d.z.clamp(-1.0, 1.0).acos());
            if rho < 1e-12 {
                (c.0, c.1)
            } else {
                (c.0 + r * d.x / rho, c.1 - r * d.y / rho)
            }
        };
        for (d, q) in dirs.iter().zip(pts) {
            let foot = d.minus(n.scale(n.dot(*d)));
            let len = foot.dot(foot).sqrt();
            if len < 1e-12 {
                return None;
            }
            let foot = foot.scale(1.0 / len);
            let along =
                Vec3::new(n.y * foot.z - n.z * foot.y, n.z * foot.x - n.x * foot.z, n.x * foot.y - n.y * foot.x);
            let (p0, p1) = (pixel(foot.minus(along.scale(1e-4))), pixel(foot.plus(along.scale(1e-4))));
            let (tx, ty) = (p1.0 - p0.0, p1.1 - p0.1);
            let tl = tx.hypot(ty);
            if tl.is_nan() || tl <= 0.0 {
                return None;
            }
            let pf = pixel(foot);
            out.push(((q.u - pf.0) * ty - (q.v - pf.1) * tx) / tl);
        }
    }
    Some(out)
}

fn sum_sq(r: &[f64]) -> f64 {
    r.iter().map(|x| x * x).sum()
}

/// The Jacobian's columns (central differences) of the residuals at `p`.
fn kb_jacobian(p: &[f64], lines: &[(usize, Vec<Click>)], circles: &[(f64, f64, f64)]) -> Option<Vec<Vec<f64>>> {
    (0..p.len())
        .map(|j| {
            let h = if j == 0 { 1e-5 } else { 1e-6 };
            let (mut a, mut b) = (p.to_vec(), p.to_vec());
            a[j] += h;
            b[j] -= h;
            let (ra, rb) = (kb_residuals(&a, lines, circles)?, kb_residuals(&b, lines, circles)?);
            Some(ra.iter().zip(&rb).map(|(x, y)| (x - y) / (2.0 * h)).collect())
        })
        .collect()
}

fn normal_matrix(jac: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = jac.len();
    (0..n).map(|a| (0..n).map(|b| jac[a].iter().zip(&jac[b]).map(|(x, y)| x * y).sum()).collect()).collect()
}

/// Levenberg–Marquardt on the Kannala–Brandt parameters from `p`; the result and its cost.
fn kb_refine(mut p: Vec<f64>, lines: &[(usize, Vec<Click>)], circles: &[(f64, f64, f64)]) -> Option<(Vec<f64>, f64)> {
    let mut r = kb_residuals(&p, lines, circles)?;
    let mut cost = sum_sq(&r);
    let mut lambda = 1e-3;
    for _ in 0..100 {
        let Some(jac) = kb_jacobian(&p, lines, circles) else { break };
        let a = normal_matrix(&jac);
        let g: Vec<f64> = jac.iter().map(|col| -col.iter().zip(&r).map(|(x, y)| x * y).sum::<f64>()).collect();
        let mut improved = false;
        while lambda < 1e12 {
            let mut damped = a.clone();
            for (i, row) in damped.iter_mut().enumerate() {
                row[i] += lambda * a[i][i].max(1e-12);
            }
            let Some(step) = solve(damped, g.clone()) else {
                lambda *= 10.0;
                continue;
            };
            let q: Vec<f64> = p.iter().zip(&step).map(|(x, d)| x + d).collect();
            match kb_residuals(&q, lines, circles) {
                Some(rq) if sum_sq(&rq) < cost => {
                    let done = cost - sum_sq(&rq) < 1e-12 * cost.max(1e-300);
                    p = q;
                    r = rq;
                    cost = sum_sq(&r);
                    lambda = (lambda / 10.0).max(1e-9);
                    improved = !done;
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    Some((p, cost))
}

/// One Kannala–Brandt fit with `n` coefficients: parameters, cost, covariance.
struct KbSolution {
    p: Vec<f64>,
    cost: f64,
    cov: Vec<Vec<f64>>,
}

fn kb_solve(
    n: usize,
    start: &[f64],
    lines: &[(usize, Vec<Click>)],
    circles: &[(f64, f64, f64)],
    dof: usize,
) -> Option<KbSolution> {
    let mut p0 = start.to_vec();
    p0.resize(n + 1, 0.0);
    let (p, cost) = kb_refine(p0, lines, circles)?;
    let jac = kb_jacobian(&p, lines, circles)?;
    let inv = inverse(&normal_matrix(&jac))?;
    let s2 = cost / dof.max(1) as f64;
    let cov: Vec<Vec<f64>> = inv.iter().map(|row| row.iter().map(|v| v * s2).collect()).collect();
    (0..=n).all(|i| cov[i][i] > 0.0 && cov[i][i].is_finite()).then_some(KbSolution { p, cost, cov })
}

/// Kannala–Brandt: the fov and as many of k1..k4 as the lines support (each added one must
/// lower the misfit by more than 10 s², the test the models are told apart by), by
/// Levenberg–Marquardt on the plumb-line residuals; one sigma from the covariance
/// `s² (JᵀJ)⁻¹` plus the change when the image circle moves by its sigmas.
pub(super) fn fit_kannala_brandt(lines: &[(usize, Vec<Click>)], circles: &[Circle]) -> Result<LensFit> {
    let points: usize = lines.iter().map(|(_, p)| p.len()).sum();
    let dof_of = |n: usize| lines.iter().map(|(_, p)| p.len().saturating_sub(2)).sum::<usize>().saturating_sub(n + 1);
    if dof_of(2) < 2 {
        return Err(Error::param(
            "--line",
            format!("{} lines, {points} points", lines.len()),
            "too few points to fit Kannala–Brandt coefficients: give lines of at least 3 points, 6 or more points in all",
        ));
    }
    let geo: Vec<(f64, f64, f64)> = circles.iter().map(|c| (c.center[0], c.center[1], c.radius)).collect();
    // Start from the equidistant fit (k = 0).
    let start = best_fov(LensModel::Equidistant, lines, &geo, rad(60.0), rad(300.0)).map(|(f, _)| f).unwrap_or(PI);
    let Some(mut best) = kb_solve(1, &[start], lines, &geo, dof_of(1)) else {
        return Err(Error::param(
            "--line",
            format!("{} lines", lines.len()),
            "no Kannala–Brandt lens maps these points: the lines may be too short or too close to the centre",
        ));
    };
    let mut n = 1;
    for m in 2..=4 {
        if dof_of(m) < 2 {
            break;
        }
        let Some(next) = kb_solve(m, &best.p, lines, &geo, dof_of(m)) else { break };
        let s2 = next.cost / dof_of(m) as f64;
        if best.cost - next.cost > 10.0 * s2.max(1e-300) {
            best = next;
            n = m;
        } else {
            break;
        }
    }
    // The image circle's uncertainty: refit with each of its values moved by one sigma.
    let mut var: Vec<f64> = (0..=n).map(|i| best.cov[i][i]).collect();
    for (c_idx, c) in circles.iter().enumerate() {
        for (i, s) in [c.center_sigma[0], c.center_sigma[1], c.radius_sigma].into_iter().enumerate() {
            if !(s > 0.0 && s.is_finite()) {
                continue;
            }
            let mut moved = geo.clone();
            match i {
                0 => moved[c_idx].0 += s,
                1 => moved[c_idx].1 += s,
                _ => moved[c_idx].2 += s,
            }
            if let Some((q, _)) = kb_refine(best.p.clone(), lines, &moved) {
                for (v, (a, b)) in var.iter_mut().zip(q.iter().zip(&best.p)) {
                    *v += (a - b).powi(2);
                }
            }
        }
    }
    let sd: Vec<f64> = (0..=n).map(|i| best.cov[i][i].sqrt()).collect();
    let corr = (0..=n).map(|i| (0..=n).map(|j| best.cov[i][j] / (sd[i] * sd[j])).collect()).collect();
    let mut k = [0.0; 4];
    let mut k_sigma = [0.0; 4];
    for j in 0..n {
        k[j] = best.p[j + 1];
        k_sigma[j] = var[j + 1].sqrt();
    }
    let fov = deg(best.p[0]);
    let fov_sigma = deg(var[0].sqrt());
    let (model, fov_rad) = kb_model(&best.p);
    let angular = misfit(model, lines, &geo, fov_rad).unwrap_or(f64::NAN);
    let rms_deg = deg((angular / points as f64).sqrt());
    Ok(LensFit {
        lens: LensKind::KannalaBrandt,
        fov,
        fov_sigma,
        rms_deg,
        lens_distinguished: true,
        candidates: vec![Candidate { lens: LensKind::KannalaBrandt, fov, fov_sigma: deg(sd[0]), rms_deg }],
        k: Some(k),
        k_sigma: Some(k_sigma),
        k_fitted: n,
        k_correlation: corr,
        lines: lines.len(),
        points,
    })
}
