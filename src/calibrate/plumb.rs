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

use super::circle::Circle;
use crate::config::LensKind;
use crate::error::{Error, Result};
use crate::geometry::{deg, rad, LensModel, Vec3};
use crate::measure::{smallest_eigenvector, Click};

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
fn direction(m: LensModel, c: (f64, f64, f64), fov: f64, u: f64, v: f64) -> Option<Vec3> {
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
fn misfit(m: LensModel, lines: &[(usize, Vec<Click>)], circles: &[(f64, f64, f64)], fov: f64) -> Option<f64> {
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
fn best_fov(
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
        lines: lines.len(),
        points,
    })
}
