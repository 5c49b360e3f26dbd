//! Lines straight in the world found in a fisheye frame, for the plumb-line fit (`plumb`)
//! when no `--line` was clicked: the examiner's clicks along door frames and floor tiles,
//! made by the machine.
//!
//! 1. **Edges** inside the image circle (less a margin at its rim, whose own edge is not a
//!    line): a Gaussian-smoothed luma (σ from the circle's size), its gradient, non-maximum
//!    suppression across the edge with a sub-pixel position (a parabola through the gradient
//!    magnitude), hysteresis between two thresholds from the magnitudes' distribution.
//! 2. **Chains**: edge pixels linked into 8-connected chains, each step the neighbour most
//!    along the edge; chains split at corners (a turn of more than 20° over a few pixels) and
//!    kept when long enough (a tenth of the radius); concentric arcs close to the rim (a
//!    vignetting ring, the rim itself) are dropped. Each chain becomes points every few pixels
//!    (the mean of its sub-pixel edge positions over each step).
//! 3. **Candidates**: for each lens model and a fov from 150° to 230°, each chain's misfit to
//!    its best great circle, in pixels. A chain is a candidate line when some model and fov
//!    make it straight (a curved object rarely is) and when its straightness depends on the
//!    fov (a line through the image centre, or a short one, is straight for every lens and
//!    says nothing).
//! 4. **Consensus**: the model and fov that make the most candidates straight (a truncated
//!    quadratic loss over the same grid, RANSAC-like but exhaustive in one parameter); its
//!    inliers go to `plumb::fit`, exactly as clicked lines would, and the candidates are
//!    re-judged against the fitted lens until the set is stable (a chain whose misfit stays an
//!    outlier is something curved in the world, or edges of two things).
//!
//! The plumb fit takes its noise level from the residuals (no point sigma is assumed); the
//! points' spacing (at least three blur sigmas) keeps neighbouring points nearly independent.
//! Fewer than three lines agreeing is a failure, reported in one line with what to click.

use super::circle::{Brightness, Circle};
use super::plumb::{self, LensFit};
use crate::config::LensKind;
use crate::geometry::{rad, LensModel, Vec3};
use crate::measure::{smallest_eigenvector, Click};

/// What the search found: how many chains, how many candidate lines, which were used.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AutoLines {
    /// Edge chains long enough to be looked at.
    pub chains: usize,
    /// Chains that some lens makes straight and whose straightness depends on the fov.
    pub candidates: usize,
    /// Candidates used by the fit (agreeing on one lens).
    pub used: usize,
    /// The edge points' rms distance from their fitted lines, pixels (when fitted).
    pub point_rms_px: Option<f64>,
    /// The fov's one sigma from the lines' scatter (a jackknife over the lines), degrees; the
    /// fit's `fov_sigma` is the larger of this and the residuals' own.
    pub fov_sigma_lines: Option<f64>,
    /// Spacing of the points along each chain, pixels.
    pub point_step_px: f64,
    /// The candidates not used (curved in the world, or disagreeing), as points.
    pub rejected: Vec<Vec<Click>>,
    /// Why no lines were used, in one sentence (when so).
    pub failure: Option<String>,
}

/// The fov error common to all lines found (sub-pixel edge positions), degrees: on rendered
/// frames +0.1° where the lines' own scatter says some 0.03°; added to the sigma.
const EDGE_BIAS_DEG: f64 = 0.1;
/// The fewest lines a fit is made from.
const MIN_LINES: usize = 3;
/// The fov grid of the candidate test and the consensus, degrees.
const FOV_LO: f64 = 150.0;
const FOV_HI: f64 = 230.0;
const FOV_STEP: f64 = 1.0;
/// A line is straight when its points' rms distance from a great circle is below this, pixels.
const STRAIGHT_PX: f64 = 0.5;

/// The smallest misfit of a set of points over the models and the fov grid, pixels.
fn best_misfit(pts: &[Click], c: &Circle, kinds: &[LensKind], fovs: &[f64]) -> f64 {
    let one = [(0usize, pts.to_vec())];
    table(&one, c, kinds, fovs)[0].iter().flatten().copied().fold(f64::INFINITY, f64::min)
}

/// The plane (unit normal) of the points' best great circle at the reference lens.
fn plane(pts: &[Click], c: &Circle) -> Option<Vec3> {
    let geo = (c.center[0], c.center[1], c.radius);
    let mut mm = [[0.0; 3]; 3];
    for p in pts {
        let d = plumb::direction(LensModel::Equidistant, geo, rad(190.0), p.u, p.v)?;
        let a = [d.x, d.y, d.z];
        for (i, row) in mm.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell += a[i] * a[j];
            }
        }
    }
    Some(smallest_eigenvector(mm))
}

/// The largest distance between two of the points, pixels (a merged line's extent).
fn extent(pts: &[Click]) -> f64 {
    let (a, b) = (pts[0], pts[pts.len() - 1]);
    let ends = (a.u - b.u).hypot(a.v - b.v);
    pts.iter().map(|p| (p.u - a.u).hypot(p.v - a.v)).fold(ends, f64::max)
}

/// Pieces of one world line (broken at junctions, occlusions, a checkerboard's corners)
/// joined: longest first, each piece goes to the first line whose plane at the reference lens
/// is within 8° of its own (the reference lens may be far from the true one), that has a point within 0.15 radii of one of its ends (not a parallel edge on
/// the far side) and with which it stays straight for some model and fov.
fn merge(
    mut pieces: Vec<(usize, Vec<Click>)>,
    c: &Circle,
    kinds: &[LensKind],
    fovs: &[f64],
    straight: f64,
) -> Vec<(usize, Vec<Click>)> {
    pieces.sort_by_key(|p| std::cmp::Reverse(p.1.len()));
    let cos_max = rad(8.0).cos();
    let mut lines: Vec<(Vec3, Vec<Click>)> = Vec::new();
    for (_, pts) in pieces {
        let Some(n) = plane(&pts, c) else { continue };
        let mut joined = false;
        for (ln, lp) in lines.iter_mut() {
            if ln.dot(n).abs() < cos_max {
                continue;
            }
            let near = |a: &Click| lp.iter().any(|b| (a.u - b.u).hypot(a.v - b.v) < 0.15 * c.radius);
            if !(near(&pts[0]) || near(&pts[pts.len() - 1])) {
                continue;
            }
            let mut both = lp.clone();
            both.extend_from_slice(&pts);
            if best_misfit(&both, c, kinds, fovs) < straight {
                if let Some(m) = plane(&both, c) {
                    *ln = m;
                }
                *lp = both;
                joined = true;
                break;
            }
        }
        if !joined {
            lines.push((n, pts));
        }
    }
    // Each line's points in order along it (for drawing it from end to end).
    lines
        .into_iter()
        .map(|(n, mut pts)| {
            let geo = (c.center[0], c.center[1], c.radius);
            let dir = |p: &Click| plumb::direction(LensModel::Equidistant, geo, rad(190.0), p.u, p.v);
            if let Some(d0) = dir(&pts[0]) {
                let e1 = d0.minus(n.scale(n.dot(d0))).normalized();
                let e2 = n.cross(e1);
                let angle = |p: &Click| dir(p).map(|d| d.dot(e2).atan2(d.dot(e1))).unwrap_or(0.0);
                // Angles from the first point's, so a line does not wrap round ±180°.
                pts.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
                // The widest gap between neighbours is where the line "starts".
                let angles: Vec<f64> = pts.iter().map(angle).collect();
                let mut cut = 0;
                let mut widest = 0.0;
                for i in 0..angles.len() {
                    let next = if i + 1 < angles.len() { angles[i + 1] } else { angles[0] + std::f64::consts::TAU };
                    if next - angles[i] > widest {
                        widest = next - angles[i];
                        cut = (i + 1) % angles.len();
                    }
                }
                pts.rotate_left(cut);
            }
            (0, pts)
        })
        .collect()
}

/// The smoothing of the luma for a circle of radius `r` pixels.
fn blur_sigma(r: f64) -> f64 {
    (r / 300.0).clamp(1.0, 3.0)
}

/// Edge chains (sub-pixel positions, in order along each) inside circle `c`.
fn chains(b: &Brightness, c: &Circle) -> Vec<Vec<[f64; 2]>> {
    let (w, h) = (b.width, b.height);
    if w < 8 || h < 8 {
        return Vec::new();
    }
    let sigma = blur_sigma(c.radius);
    let s = b.blurred(sigma);
    let limit = c.radius - (4.0 * sigma + 3.0);
    let inside = |x: usize, y: usize| {
        (x as f64 + 0.5 - c.center[0]).hypot(y as f64 + 0.5 - c.center[1]) < limit
            && x >= 2
            && y >= 2
            && x + 2 < w
            && y + 2 < h
    };
    let x0 = (c.center[0] - c.radius).floor().max(0.0) as usize;
    let x1 = ((c.center[0] + c.radius).ceil().max(0.0) as usize).min(w);
    let y0 = (c.center[1] - c.radius).floor().max(0.0) as usize;
    let y1 = ((c.center[1] + c.radius).ceil().max(0.0) as usize).min(h);
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    let mut mag = vec![0.0f32; w * h];
    for y in y0.max(1)..y1.min(h - 1) {
        for x in x0.max(1)..x1.min(w - 1) {
            let i = y * w + x;
            let (a, bb) = ((s.data[i + 1] - s.data[i - 1]) * 0.5, (s.data[i + w] - s.data[i - w]) * 0.5);
            gx[i] = a;
            gy[i] = bb;
            mag[i] = a.hypot(bb);
        }
    }
    // Non-maximum suppression across the edge; the neighbour offset along the gradient.
    let across = |i: usize| -> (isize, isize) {
        let (ax, ay) = (gx[i].abs(), gy[i].abs());
        if ay <= 0.4142 * ax {
            (1, 0)
        } else if ax <= 0.4142 * ay {
            (0, 1)
        } else if gx[i] * gy[i] > 0.0 {
            (1, 1)
        } else {
            (1, -1)
        }
    };
    let mut maxima = vec![false; w * h];
    let mut levels = Vec::new();
    for y in y0..y1 {
        for x in x0..x1 {
            if !inside(x, y) {
                continue;
            }
            let i = y * w + x;
            let m = mag[i];
            if m <= 0.0 {
                continue;
            }
            let (dx, dy) = across(i);
            let plus = ((y as isize + dy) * w as isize + x as isize + dx) as usize;
            let minus = ((y as isize - dy) * w as isize + x as isize - dx) as usize;
            if m > mag[minus] && m >= mag[plus] {
                maxima[i] = true;
                levels.push(m);
            }
        }
    }
    if levels.len() < 16 {
        return Vec::new();
    }
    levels.sort_by(f32::total_cmp);
    let high = levels[levels.len() * 7 / 10].max(4.0);
    let low = (0.4 * high).max(2.0);
    // Hysteresis: strong maxima and the weak ones connected to them.
    let mut edge = vec![false; w * h];
    let mut stack = Vec::new();
    for i in 0..w * h {
        if maxima[i] && mag[i] >= high && !edge[i] {
            edge[i] = true;
            stack.push(i);
            while let Some(j) = stack.pop() {
                let (x, y) = ((j % w) as isize, (j / w) as isize);
                for (dx, dy) in NEIGHBOURS {
                    let k = ((y + dy) * w as isize + x + dx) as usize;
                    if maxima[k] && !edge[k] && mag[k] >= low {
                        edge[k] = true;
                        stack.push(k);
                    }
                }
            }
        }
    }
    // Sub-pixel position across the edge.
    let position = |i: usize| -> [f64; 2] {
        let (dx, dy) = across(i);
        let plus = ((i / w) as isize + dy) as usize * w + ((i % w) as isize + dx) as usize;
        let minus = ((i / w) as isize - dy) as usize * w + ((i % w) as isize - dx) as usize;
        let (a, m, p) = (mag[minus] as f64, mag[i] as f64, mag[plus] as f64);
        let den = a - 2.0 * m + p;
        let t = if den < 0.0 { (0.5 * (a - p) / den).clamp(-0.5, 0.5) } else { 0.0 };
        [(i % w) as f64 + 0.5 + t * dx as f64, (i / w) as f64 + 0.5 + t * dy as f64]
    };
    let tangent = |i: usize| -> [f64; 2] {
        let (a, bb) = (gx[i] as f64, gy[i] as f64);
        let n = a.hypot(bb).max(1e-9);
        [-bb / n, a / n]
    };
    // Linking: from each unvisited edge pixel, both ways, each step to the unvisited neighbour
    // most along the edge.
    let mut visited = vec![false; w * h];
    let mut out = Vec::new();
    for start in 0..w * h {
        if !edge[start] || visited[start] {
            continue;
        }
        visited[start] = true;
        let mut halves: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
        for (side, half) in halves.iter_mut().enumerate() {
            let t0 = tangent(start);
            let mut dir = if side == 0 { t0 } else { [-t0[0], -t0[1]] };
            let mut cur = start;
            loop {
                let (x, y) = ((cur % w) as isize, (cur / w) as isize);
                let mut best: Option<(f64, usize, [f64; 2])> = None;
                for (dx, dy) in NEIGHBOURS {
                    let k = ((y + dy) * w as isize + x + dx) as usize;
                    if !edge[k] || visited[k] {
                        continue;
                    }
                    let len = ((dx * dx + dy * dy) as f64).sqrt();
                    let off = [dx as f64 / len, dy as f64 / len];
                    let score = off[0] * dir[0] + off[1] * dir[1];
                    if score > 0.3 && best.is_none_or(|(s, _, _)| score > s) {
                        best = Some((score, k, off));
                    }
                }
                let Some((_, k, off)) = best else { break };
                visited[k] = true;
                half.push(k);
                let t = tangent(k);
                dir = if t[0] * off[0] + t[1] * off[1] >= 0.0 { t } else { [-t[0], -t[1]] };
                cur = k;
            }
        }
        let [fwd, back] = halves;
        let pixels: Vec<usize> = back.into_iter().rev().chain(std::iter::once(start)).chain(fwd).collect();
        if pixels.len() >= 12 {
            out.push(pixels.into_iter().map(position).collect());
        }
    }
    out
}

const NEIGHBOURS: [(isize, isize); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)];

/// A chain split where it turns by more than 20° over `arm` points either side (a corner, or
/// where the linking crossed into another edge).
fn split_at_corners(p: &[[f64; 2]], arm: usize) -> Vec<Vec<[f64; 2]>> {
    let n = p.len();
    let mut corner = vec![false; n];
    let cos_max = rad(20.0).cos();
    for i in arm..n.saturating_sub(arm) {
        let a = [p[i][0] - p[i - arm][0], p[i][1] - p[i - arm][1]];
        let b = [p[i + arm][0] - p[i][0], p[i + arm][1] - p[i][1]];
        let (la, lb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
        if la > 0.0 && lb > 0.0 && (a[0] * b[0] + a[1] * b[1]) / (la * lb) < cos_max {
            corner[i] = true;
        }
    }
    for i in 1..n {
        if (p[i][0] - p[i - 1][0]).hypot(p[i][1] - p[i - 1][1]) > 2.5 {
            corner[i] = true;
        }
    }
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for (i, q) in p.iter().enumerate() {
        if corner[i] {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
        } else {
            cur.push(*q);
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

fn arc_length(p: &[[f64; 2]]) -> f64 {
    p.windows(2).map(|s| (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1])).sum()
}

/// Points every `step` pixels along the chain: the mean of its edge positions over each step.
fn sample(p: &[[f64; 2]], step: f64) -> Vec<Click> {
    let mut out = Vec::new();
    let (mut acc, mut n, mut run) = ([0.0, 0.0], 0usize, 0.0);
    for (i, q) in p.iter().enumerate() {
        if i > 0 {
            run += (q[0] - p[i - 1][0]).hypot(q[1] - p[i - 1][1]);
        }
        acc[0] += q[0];
        acc[1] += q[1];
        n += 1;
        if run >= step {
            out.push(Click { u: acc[0] / n as f64, v: acc[1] / n as f64 });
            (acc, n, run) = ([0.0, 0.0], 0, 0.0);
        }
    }
    if n * 2 >= (step as usize).max(1) {
        out.push(Click { u: acc[0] / n as f64, v: acc[1] / n as f64 });
    }
    out
}

/// The misfit table: for each chain, model and fov on the grid, the rms distance of its points
/// from their best great circle in pixels (at the equidistant scale R / (F/2), the same for every
/// model); infinite where the model maps no direction.
fn table(lines: &[(usize, Vec<Click>)], c: &Circle, kinds: &[LensKind], fovs: &[f64]) -> Vec<Vec<Vec<f64>>> {
    let geo = [(c.center[0], c.center[1], c.radius)];
    lines
        .iter()
        .map(|l| {
            let one = std::slice::from_ref(l);
            kinds
                .iter()
                .map(|&k| {
                    let m = plumb::model_of(k);
                    fovs.iter()
                        .map(|&f| match plumb::misfit(m, one, &geo, rad(f)) {
                            // (An orthographic lens sees at most 180°.)
                            Some(s) if rad(f / 2.0) <= m.max_half_fov() + 1e-9 => {
                                (s / l.1.len() as f64).sqrt() * c.radius / rad(f / 2.0)
                            }
                            _ => f64::INFINITY,
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// The rms pixel misfit of each line under the fitted lens.
fn misfits(lines: &[(usize, Vec<Click>)], c: &Circle, fit: &LensFit) -> Vec<f64> {
    let geo = [(c.center[0], c.center[1], c.radius)];
    let m = plumb::model_of(fit.lens);
    lines
        .iter()
        .map(|l| match plumb::misfit(m, std::slice::from_ref(l), &geo, rad(fit.fov)) {
            Some(s) => (s / l.1.len() as f64).sqrt() * c.radius / rad(fit.fov / 2.0),
            None => f64::INFINITY,
        })
        .collect()
}

/// The jackknife one sigma of the fitted fov over the lines, degrees (`None` below 4 lines).
fn jackknife(set: &[(usize, Vec<Click>)], c: &Circle, fit: &LensFit) -> Option<f64> {
    let n = set.len();
    if n < 4 {
        return None;
    }
    let geo = [(c.center[0], c.center[1], c.radius)];
    let m = plumb::model_of(fit.lens);
    let hi = (2.0 * m.max_half_fov()).min(rad(300.0));
    let mut fovs = Vec::with_capacity(n);
    for i in 0..n {
        let rest: Vec<(usize, Vec<Click>)> =
            set.iter().enumerate().filter(|(k, _)| *k != i).map(|(_, l)| l.clone()).collect();
        let (lo, top) = ((rad(fit.fov) - rad(4.0)).max(rad(60.0)), (rad(fit.fov) + rad(4.0)).min(hi));
        let (f, _) = plumb::best_fov(m, &rest, &geo, lo, top)?;
        fovs.push(f.to_degrees());
    }
    let mean = fovs.iter().sum::<f64>() / n as f64;
    Some(((n - 1) as f64 / n as f64 * fovs.iter().map(|f| (f - mean).powi(2)).sum::<f64>()).sqrt())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// Finds lines straight in the world inside circle `c` and fits the lens to them (`kinds`: the
/// models to try). The lines used (as points) and the fit, or the reason there is none.
pub(super) fn find(b: &Brightness, c: &Circle, kinds: &[LensKind]) -> (AutoLines, Vec<Vec<Click>>, Option<LensFit>) {
    let sigma = blur_sigma(c.radius);
    let step = (3.0 * sigma).max(3.0);
    let min_len = (0.1 * c.radius).max(25.0);
    // Thresholds in pixels grow with a large circle (a real lens is not quite any model, and
    // its long lines show it).
    let scale = (c.radius / 600.0).max(1.0);
    let min_piece = (0.04 * c.radius).max(15.0);
    let mut pieces = Vec::new();
    for ch in chains(b, c) {
        for piece in split_at_corners(&ch, 5) {
            if arc_length(&piece) < min_piece {
                continue;
            }
            // A concentric arc near the rim: the rim's own shading, not a line.
            let radii: Vec<f64> =
                piece.iter().map(|p| (p[0] - c.center[0]).hypot(p[1] - c.center[1]) / c.radius).collect();
            let (lo, hi) = radii.iter().fold((f64::INFINITY, 0.0f64), |(a, z), r| (a.min(*r), z.max(*r)));
            if lo > 0.9 && hi - lo < 0.01 {
                continue;
            }
            let pts = sample(&piece, step);
            if pts.len() >= 6 {
                pieces.push((0usize, pts));
            }
        }
    }
    let kinds: Vec<LensKind> = kinds.iter().copied().filter(|k| *k != LensKind::KannalaBrandt).collect();
    let fovs: Vec<f64> =
        (0..=((FOV_HI - FOV_LO) / FOV_STEP).round() as usize).map(|i| FOV_LO + i as f64 * FOV_STEP).collect();
    let pieces = merge(pieces, c, &kinds, &fovs, STRAIGHT_PX * scale);
    let pieces: Vec<(usize, Vec<Click>)> = pieces.into_iter().filter(|p| extent(&p.1) >= min_len).collect();
    let chains_n = pieces.len();
    let tab = table(&pieces, c, &kinds, &fovs);
    // Candidates: straight (to a fraction of a pixel) for some model and fov, and bent clearly
    // when the fov moves 20° from there: the rise of its misfit over its points, in units of
    // its own noise (at least 0.2 px), is a chi-square of at least 100 (the line alone would
    // fix the fov to a few degrees).
    let straight_px = STRAIGHT_PX * scale;
    let span = (20.0 / FOV_STEP).round() as usize;
    let mut cand = Vec::new();
    for (j, rows) in tab.iter().enumerate() {
        let mut best = (f64::INFINITY, 0, 0);
        for (m, row) in rows.iter().enumerate() {
            for (i, v) in row.iter().enumerate() {
                if *v < best.0 {
                    best = (*v, m, i);
                }
            }
        }
        if best.0 >= straight_px {
            continue;
        }
        let row = &rows[best.1];
        let at = |i: usize| row.get(i).copied().unwrap_or(f64::INFINITY);
        let lo = if best.2 >= span { at(best.2 - span) } else { f64::INFINITY };
        let hi = at(best.2 + span);
        let bend = match (lo.is_finite(), hi.is_finite()) {
            (true, true) => lo.min(hi),
            (true, false) => lo,
            (false, true) => hi,
            _ => 0.0,
        };
        let noise = best.0.max(0.2);
        if pieces[j].1.len() as f64 * (bend * bend - best.0 * best.0) / (noise * noise) >= 100.0 {
            cand.push(j);
        }
    }
    let mut auto = AutoLines {
        chains: chains_n,
        candidates: cand.len(),
        used: 0,
        point_rms_px: None,
        fov_sigma_lines: None,
        point_step_px: step,
        rejected: Vec::new(),
        failure: None,
    };
    let how = "give --line U,V:U,V:… along lines straight in the world (door frames, shelf and floor-tile edges)";
    if cand.len() < MIN_LINES || kinds.is_empty() {
        auto.rejected = cand.iter().map(|&j| pieces[j].1.clone()).collect();
        auto.failure = Some(format!(
            "{} of {chains_n} edge chains are lines that some lens makes straight and that curve enough to tell the fov ({MIN_LINES} needed); {how}",
            cand.len()
        ));
        return (auto, Vec::new(), None);
    }
    // Consensus: the model and fov that make the most candidate points straight (each line's
    // squared misfit truncated at 0.6 px, more for a large circle), and the inliers those
    // within it, judged again after each fit. Tight: with 1.6 px the lines a wrong lens
    // leaves a little bent (the rim of a 220° equidistant lens taken for a stereographic
    // one, 0.3–1 px) outvoted, and then pulled the fit from, the lines the right lens makes
    // straight.
    let tau: f64 = 0.6 * scale;
    let mut best = (f64::INFINITY, 0, 0);
    for (m, i) in (0..kinds.len()).flat_map(|m| (0..fovs.len()).map(move |i| (m, i))) {
        let t: f64 = cand.iter().map(|&j| pieces[j].1.len() as f64 * tab[j][m][i].powi(2).min(tau * tau)).sum();
        if t < best.0 {
            best = (t, m, i);
        }
    }
    let mut inliers: Vec<usize> = cand.iter().copied().filter(|&j| tab[j][best.1][best.2] < tau).collect();
    let mut fit = None;
    for _ in 0..8 {
        if inliers.len() < MIN_LINES {
            break;
        }
        let lines: Vec<(usize, Vec<Click>)> = inliers.iter().map(|&j| pieces[j].clone()).collect();
        let Ok(f) = plumb::fit(&lines, std::slice::from_ref(c), &kinds) else { break };
        let cands: Vec<(usize, Vec<Click>)> = cand.iter().map(|&j| pieces[j].clone()).collect();
        let r = misfits(&cands, c, &f);
        let mut inl: Vec<f64> = cand.iter().zip(&r).filter(|(j, _)| inliers.contains(j)).map(|(_, v)| *v).collect();
        let limit = (2.5 * median(&mut inl)).max(0.25 * scale).min(tau);
        let next: Vec<usize> = cand.iter().zip(&r).filter(|(_, v)| **v < limit).map(|(j, _)| *j).collect();
        let stable = next == inliers;
        fit = Some(f);
        inliers = next;
        if stable {
            break;
        }
    }
    let lines: Vec<Vec<Click>> = inliers.iter().map(|&j| pieces[j].1.clone()).collect();
    auto.rejected = cand.iter().filter(|j| !inliers.contains(j)).map(|&j| pieces[j].1.clone()).collect();
    match fit {
        Some(f) if inliers.len() >= MIN_LINES => {
            // The fit of the final set.
            let set: Vec<(usize, Vec<Click>)> = lines.iter().map(|l| (0, l.clone())).collect();
            let mut f = plumb::fit(&set, std::slice::from_ref(c), &kinds).unwrap_or(f);
            // The lines' scatter: a jackknife over the lines (each left out in turn) covers
            // what the residuals' level does not — neighbouring points that share pixels,
            // a line slightly off straight.
            let jack = jackknife(&set, c, &f);
            auto.fov_sigma_lines = jack;
            if let Some(j) = jack {
                f.fov_sigma = f.fov_sigma.max(j);
            }
            // And the edges' common bias, seen on rendered frames (docs/calibration.md).
            f.fov_sigma = f.fov_sigma.hypot(EDGE_BIAS_DEG);
            let r = misfits(&set, c, &f);
            let n: usize = set.iter().map(|l| l.1.len()).sum();
            let ss: f64 = set.iter().zip(&r).map(|(l, v)| l.1.len() as f64 * v * v).sum();
            auto.point_rms_px = Some((ss / n.max(1) as f64).sqrt());
            auto.used = inliers.len();
            (auto, lines, Some(f))
        }
        _ => {
            auto.failure = Some(format!(
                "{} candidate lines of {chains_n} edge chains, but fewer than {MIN_LINES} agree on one lens; {how}",
                cand.len()
            ));
            (auto, Vec::new(), None)
        }
    }
}
