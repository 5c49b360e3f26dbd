//! Remap lookup tables: for every output pixel, where to read the source and with which
//! kernel phase, built once per (input camera, view, interpolation, antialiasing) and reused
//! for every frame.
//!
//! Layout: one 8-byte [`Entry`] per output pixel (first tap, 8-bit phases, kind, pyramid
//! level), plus a side table of [`BlendEntry`]s for the dual-fisheye overlap, where a pixel
//! mixes two samples. Entries whose taps all fall inside the source are [`Kind::Interior`]
//! and take the fast path; the few near the borders are [`Kind::Edge`] and wrap or clamp each
//! tap.

use super::kernel::Interp;
use crate::error::{Error, Result};
use crate::geometry::{Camera, Hit};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Version of the table layout and of how it is computed; part of every cache key.
pub const FORMAT_VERSION: u32 = 2;

/// Largest source width or height a table can address (entries hold 16-bit coordinates).
pub const MAX_SOURCE_SIDE: u32 = 32_000;

/// Bytes of [`Lut::to_bytes`] before the entries.
const HEADER_BYTES: usize = 36;

/// Most pyramid levels antialiasing may use.
pub const MAX_LEVELS: u8 = 6;

/// What an entry's output pixel needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Every tap inside the source: read without bounds handling.
    Interior = 0,
    /// Some tap outside: wrap (360° panoramas) or clamp each tap.
    Edge = 1,
    /// Outside the lens or the frame: the background colour.
    Background = 2,
    /// Two samples mixed; the second and the weight are in the blend table.
    Blend = 3,
}

impl Kind {
    fn from_u8(k: u8) -> Option<Kind> {
        Some(match k {
            0 => Kind::Interior,
            1 => Kind::Edge,
            2 => Kind::Background,
            3 => Kind::Blend,
            _ => return None,
        })
    }
}

/// One source sample: the first tap at (`x`, `y`) of pyramid level `level`, sub-pixel phases
/// `fx`, `fy` in 1/256 pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct Entry {
    /// Column of the first tap (may be negative near the left edge).
    pub x: i16,
    /// Row of the first tap.
    pub y: i16,
    /// Horizontal phase.
    pub fx: u8,
    /// Vertical phase.
    pub fy: u8,
    /// A [`Kind`] as `u8`.
    pub kind: u8,
    /// Antialiasing pyramid level (0 = the source itself).
    pub level: u8,
}

impl Entry {
    const BACKGROUND: Entry = Entry { x: 0, y: 0, fx: 0, fy: 0, kind: Kind::Background as u8, level: 0 };

    /// The entry's kind.
    pub fn kind(&self) -> Kind {
        Kind::from_u8(self.kind).unwrap_or(Kind::Background)
    }
}

/// The second sample of a blended output pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlendEntry {
    /// Output pixel index (row-major).
    pub index: u32,
    /// The second sample.
    pub second: Entry,
    /// Weight of the first sample in 1/256 (0..=256).
    pub weight: u16,
}

/// Whether views that shrink the source are filtered first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Antialias {
    /// Read a prefiltered pyramid level where one output pixel covers more than about 1.4
    /// source pixels.
    Auto,
    /// Point-sample the source everywhere.
    Off,
}

impl std::str::FromStr for Antialias {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(Antialias::Auto),
            "off" => Ok(Antialias::Off),
            _ => Err("expected auto or off".into()),
        }
    }
}

impl std::fmt::Display for Antialias {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Antialias::Auto => "auto",
            Antialias::Off => "off",
        })
    }
}

/// A remap table from one source size to one output size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lut {
    /// Output width.
    pub width: u32,
    /// Output height.
    pub height: u32,
    /// Source width the table was built for.
    pub src_width: u32,
    /// Source height the table was built for.
    pub src_height: u32,
    /// The kernel whose phases the entries hold.
    pub interp: Interp,
    /// True when taps wrap around the source's left and right edges.
    pub wrap: bool,
    /// Number of pyramid levels above the source the entries refer to.
    pub levels: u8,
    /// One entry per output pixel, row-major.
    pub entries: Vec<Entry>,
    /// Second samples of blended pixels, by increasing `index`.
    pub blends: Vec<BlendEntry>,
    /// `blends[blend_rows[y]..blend_rows[y + 1]]` are the blends of output row `y` (empty
    /// when there are no blends).
    pub blend_rows: Vec<u32>,
}

/// Rows of output built together (a band also computes one row above and below for the
/// antialiasing footprint).
const BAND: usize = 32;

/// The up to two source samples of one output pixel, in source pixels.
#[derive(Clone, Copy)]
struct Samples {
    pos: [(f64, f64); 2],
    n: u8,
    weight: f64,
}

impl Samples {
    fn of(hit: Hit) -> Samples {
        match hit {
            Hit::Miss => Samples { pos: [(0.0, 0.0); 2], n: 0, weight: 0.0 },
            Hit::One(u, v) => Samples { pos: [(u, v), (0.0, 0.0)], n: 1, weight: 1.0 },
            Hit::Blend { first, second, weight } => Samples { pos: [first, second], n: 2, weight },
        }
    }
}

/// The largest pyramid level whose sides divide the source exactly and stay usable.
fn max_level(w: u32, h: u32) -> u8 {
    let mut l = 0u8;
    while l < MAX_LEVELS {
        let next = l + 1;
        let m = 1u32 << next;
        if !w.is_multiple_of(m) || !h.is_multiple_of(m) || (w >> next) < 8 || (h >> next) < 8 {
            break;
        }
        l = next;
    }
    l
}

impl Lut {
    /// The blends of output row `y`.
    pub fn row_blends(&self, y: usize) -> &[BlendEntry] {
        match (self.blend_rows.get(y), self.blend_rows.get(y + 1)) {
            (Some(&a), Some(&b)) => &self.blends[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Builds the table that renders `view` from images of `input`.
    pub fn build(input: &Camera, view: &Camera, interp: Interp, antialias: Antialias) -> Result<Lut> {
        let (sw, sh) = (input.width, input.height);
        if sw == 0 || sh == 0 || sw > MAX_SOURCE_SIDE || sh > MAX_SOURCE_SIDE {
            return Err(Error::Unsupported(format!(
                "source size {sw}x{sh}: each side must be 1..={MAX_SOURCE_SIDE} pixels"
            )));
        }
        let (w, h) = (view.width as usize, view.height as usize);
        if w == 0 || h == 0 || (w as u64) * (h as u64) > u32::MAX as u64 / 2 {
            return Err(Error::Unsupported(format!("output size {w}x{h} is out of range")));
        }
        let wrap = input.wraps_horizontally();
        let levels_allowed = if antialias == Antialias::Auto { max_level(sw, sh) } else { 0 };
        let ctx = BuildContext { input, view, interp, wrap, levels_allowed };

        let bands: Vec<(Vec<Entry>, Vec<BlendEntry>, u8)> =
            (0..h.div_ceil(BAND)).into_par_iter().map(|b| ctx.band(b * BAND, ((b + 1) * BAND).min(h))).collect();

        let mut entries = Vec::with_capacity(w * h);
        let mut blends = Vec::new();
        let mut levels = 0;
        for (e, b, l) in bands {
            entries.extend_from_slice(&e);
            blends.extend_from_slice(&b);
            levels = levels.max(l);
        }
        let blend_rows = blend_rows(&blends, view.width, view.height);
        Ok(Lut {
            width: view.width,
            height: view.height,
            src_width: sw,
            src_height: sh,
            interp,
            wrap,
            levels,
            entries,
            blends,
            blend_rows,
        })
    }

    /// Bytes of table per output pixel (entries plus blend side table).
    pub fn bytes_per_pixel(&self) -> f64 {
        let bytes =
            self.entries.len() * std::mem::size_of::<Entry>() + self.blends.len() * 14 + self.blend_rows.len() * 4;
        bytes as f64 / (self.width as f64 * self.height as f64)
    }

    /// The canonical byte serialisation of the table (little-endian), as cached on disk and
    /// hashed for the ledger.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_BYTES + self.entries.len() * 8 + self.blends.len() * 14);
        for v in [self.width, self.height, self.src_width, self.src_height] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.push(self.interp.taps() as u8);
        out.push(self.wrap as u8);
        out.push(self.levels);
        out.push(0);
        out.extend_from_slice(&(self.entries.len() as u64).to_le_bytes());
        out.extend_from_slice(&(self.blends.len() as u64).to_le_bytes());
        for e in &self.entries {
            push_entry(&mut out, e);
        }
        for b in &self.blends {
            out.extend_from_slice(&b.index.to_le_bytes());
            push_entry(&mut out, &b.second);
            out.extend_from_slice(&b.weight.to_le_bytes());
        }
        out
    }

    /// Parses [`Lut::to_bytes`]; `None` on any inconsistency.
    pub fn from_bytes(bytes: &[u8], interp: Interp) -> Option<Lut> {
        let mut r = Reader { b: bytes, at: 0 };
        let width = r.u32()?;
        let height = r.u32()?;
        let src_width = r.u32()?;
        let src_height = r.u32()?;
        let taps = r.u8()?;
        let wrap = r.u8()? != 0;
        let levels = r.u8()?;
        r.u8()?;
        let n = r.u64()? as usize;
        let nb = r.u64()? as usize;
        if taps as usize != interp.taps() || n != width as usize * height as usize || levels > MAX_LEVELS {
            return None;
        }
        if bytes.len() != HEADER_BYTES + n.checked_mul(8)? + nb.checked_mul(14)? {
            return None;
        }
        let mut entries = Vec::with_capacity(n);
        for _ in 0..n {
            entries.push(r.entry(levels)?);
        }
        let mut blends = Vec::with_capacity(nb);
        let mut last = None;
        for _ in 0..nb {
            let index = r.u32()?;
            let second = r.entry(levels)?;
            let weight = r.u16()?;
            if index as usize >= n || weight > 256 || last.is_some_and(|l| index <= l) {
                return None;
            }
            if entries[index as usize].kind() != Kind::Blend {
                return None;
            }
            last = Some(index);
            blends.push(BlendEntry { index, second, weight });
        }
        let blend_rows = blend_rows(&blends, width, height);
        Some(Lut { width, height, src_width, src_height, interp, wrap, levels, entries, blends, blend_rows })
    }

    /// SHA-256 of [`Lut::to_bytes`], the table's identity in the ledger.
    pub fn sha256(&self) -> String {
        hex::encode(Sha256::digest(self.to_bytes()))
    }
}

fn blend_rows(blends: &[BlendEntry], w: u32, h: u32) -> Vec<u32> {
    if blends.is_empty() {
        return Vec::new();
    }
    let mut rows = Vec::with_capacity(h as usize + 1);
    let mut k = 0usize;
    for y in 0..=h as usize {
        let limit = (y * w as usize) as u64;
        while k < blends.len() && (blends[k].index as u64) < limit {
            k += 1;
        }
        rows.push(k as u32);
    }
    rows
}

fn push_entry(out: &mut Vec<u8>, e: &Entry) {
    out.extend_from_slice(&e.x.to_le_bytes());
    out.extend_from_slice(&e.y.to_le_bytes());
    out.extend_from_slice(&[e.fx, e.fy, e.kind, e.level]);
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let s = self.b.get(self.at..self.at + N)?;
        self.at += N;
        s.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        Some(self.take::<1>()?[0])
    }
    fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take()?))
    }
    fn entry(&mut self, levels: u8) -> Option<Entry> {
        let x = i16::from_le_bytes(self.take()?);
        let y = i16::from_le_bytes(self.take()?);
        let [fx, fy, kind, level] = self.take::<4>()?;
        Kind::from_u8(kind)?;
        if level > levels {
            return None;
        }
        Some(Entry { x, y, fx, fy, kind, level })
    }
}

struct BuildContext<'a> {
    input: &'a Camera,
    view: &'a Camera,
    interp: Interp,
    wrap: bool,
    levels_allowed: u8,
}

impl BuildContext<'_> {
    /// The exact source samples of output pixel (i, j).
    fn exact(&self, i: usize, j: usize) -> Samples {
        match self.view.direction(i as f64 + 0.5, j as f64 + 0.5) {
            Some(d) => Samples::of(self.input.locate(d)),
            None => Samples::of(Hit::Miss),
        }
    }

    /// Grid node coordinates along an axis of `n` pixels: every [`GRID`]th pixel and the last.
    fn nodes(n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).step_by(GRID).collect();
        if v.last() != Some(&(n - 1)) {
            v.push(n - 1);
        }
        v
    }

    /// Source samples of rows `first..last`. Positions are computed exactly on a grid of
    /// nodes every [`GRID`] pixels and interpolated bilinearly inside each cell whose corners
    /// and centre are single samples and whose centre the interpolation reproduces within
    /// [`GRID_TOLERANCE`] pixels; every other cell (lens edges, seams, blends, poles) is
    /// computed pixel by pixel. The grid is global, so the result does not depend on how rows
    /// are split between threads.
    fn rows(&self, first: usize, last: usize) -> Vec<Vec<Samples>> {
        let (w, h) = (self.view.width as usize, self.view.height as usize);
        let xs = Self::nodes(w);
        let ys = Self::nodes(h);
        // Node rows bracketing [first, last).
        let gy0 = ys.partition_point(|&y| y <= first).saturating_sub(1);
        let gy1 = ys.partition_point(|&y| y < last.saturating_sub(1)).min(ys.len() - 1);
        let node_rows: Vec<Vec<Samples>> =
            (gy0..=gy1).map(|g| xs.iter().map(|&x| self.exact(x, ys[g])).collect()).collect();
        let sw = self.input.width as f64;
        let mut out = Vec::with_capacity(last - first);
        // Per cell: whether it interpolates, decided once per cell row.
        let mut smooth_cache: Vec<Option<Vec<bool>>> = vec![None; gy1 - gy0 + 1];
        for j in first..last {
            let g = (ys.partition_point(|&y| y <= j).saturating_sub(1)).clamp(gy0, gy1.saturating_sub(1).max(gy0));
            let (ya, yb) = (ys[g], ys[(g + 1).min(ys.len() - 1)]);
            if ya == yb {
                out.push((0..w).map(|i| self.exact(i, j)).collect());
                continue;
            }
            let (ra, rb) = (&node_rows[g - gy0], &node_rows[g + 1 - gy0]);
            let smooth = smooth_cache[g - gy0].get_or_insert_with(|| {
                (0..xs.len() - 1).map(|c| self.cell_is_smooth(&xs, c, ya, yb, ra, rb, sw)).collect()
            });
            let t = (j - ya) as f64 / (yb - ya) as f64;
            let mut row = Vec::with_capacity(w);
            for c in 0..xs.len() - 1 {
                let (xa, xb) = (xs[c], xs[c + 1]);
                let end = if c + 2 == xs.len() { xb + 1 } else { xb };
                if !smooth[c] {
                    row.extend((xa..end).map(|i| self.exact(i, j)));
                    continue;
                }
                // The cell's left and right edges at this row, then equal steps across.
                let l = interpolate(ra[c], ra[c + 1], rb[c], rb[c + 1], 0.0, t, self.wrap, sw).pos[0];
                let r = interpolate(ra[c], ra[c + 1], rb[c], rb[c + 1], 1.0, t, self.wrap, sw).pos[0];
                let mut du = r.0 - l.0;
                if self.wrap {
                    du -= sw * (du / sw).round();
                }
                let n = (xb - xa) as f64;
                let (su, sv) = (du / n, (r.1 - l.1) / n);
                for k in 0..end - xa {
                    let mut u = l.0 + su * k as f64;
                    if self.wrap {
                        if u < 0.0 {
                            u += sw;
                        } else if u >= sw {
                            u -= sw;
                        }
                    }
                    row.push(Samples { pos: [(u, l.1 + sv * k as f64), (0.0, 0.0)], n: 1, weight: 1.0 });
                }
            }
            out.push(row);
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn cell_is_smooth(
        &self,
        xs: &[usize],
        c: usize,
        ya: usize,
        yb: usize,
        ra: &[Samples],
        rb: &[Samples],
        sw: f64,
    ) -> bool {
        let corners = [ra[c], ra[c + 1], rb[c], rb[c + 1]];
        if corners.iter().any(|s| s.n != 1) {
            return false;
        }
        let (xa, xb) = (xs[c], xs[c + 1]);
        // The exact sample at the cell centre (or as near as pixels allow) must agree.
        let (ic, jc) = ((xa + xb) / 2, (ya + yb) / 2);
        let centre = self.exact(ic, jc);
        if centre.n != 1 {
            return false;
        }
        let s = if xb > xa { (ic - xa) as f64 / (xb - xa) as f64 } else { 0.0 };
        let t = (jc - ya) as f64 / (yb - ya) as f64;
        let guess = interpolate(corners[0], corners[1], corners[2], corners[3], s, t, self.wrap, sw);
        let mut du = guess.pos[0].0 - centre.pos[0].0;
        if self.wrap {
            du -= sw * (du / sw).round();
        }
        let dv = guess.pos[0].1 - centre.pos[0].1;
        du.abs() <= GRID_TOLERANCE && dv.abs() <= GRID_TOLERANCE
    }

    /// Entries and blends of output rows `j0..j1`, and the highest level used.
    fn band(&self, j0: usize, j1: usize) -> (Vec<Entry>, Vec<BlendEntry>, u8) {
        let w = self.view.width as usize;
        let h = self.view.height as usize;
        let aa = self.levels_allowed > 0;
        // Rows j0−1 ..= j1 (clamped) when the footprint is needed.
        let first = if aa { j0.saturating_sub(1) } else { j0 };
        let last = if aa { (j1 + 1).min(h) } else { j1 };
        let rows: Vec<Vec<Samples>> = self.rows(first, last);
        let mut entries = Vec::with_capacity((j1 - j0) * w);
        let mut blends = Vec::new();
        let mut top_level = 0;
        for j in j0..j1 {
            let row = &rows[j - first];
            for (i, s) in row.iter().enumerate() {
                if s.n == 0 {
                    entries.push(Entry::BACKGROUND);
                    continue;
                }
                let mut sample_entry = |k: usize| {
                    let (u, v) = s.pos[k];
                    let level = if aa {
                        let neigh = |di: isize, dj: isize| -> Option<&Samples> {
                            let ii = i as isize + di;
                            let jj = j as isize + dj;
                            if ii < 0 || jj < 0 || ii >= w as isize || jj >= h as isize {
                                return None;
                            }
                            let jj = jj as usize;
                            if jj < first || jj >= last {
                                return None;
                            }
                            Some(&rows[jj - first][ii as usize])
                        };
                        let sx = self.step(s.pos[k], neigh(1, 0), neigh(-1, 0));
                        let sy = self.step(s.pos[k], neigh(0, 1), neigh(0, -1));
                        level_for(sx.max(sy), self.levels_allowed)
                    } else {
                        0
                    };
                    top_level = top_level.max(level);
                    self.entry(u, v, level)
                };
                if s.n == 1 {
                    entries.push(sample_entry(0));
                } else {
                    let mut e1 = sample_entry(0);
                    let e2 = sample_entry(1);
                    let weight = (s.weight * 256.0).round().clamp(0.0, 256.0) as u16;
                    match weight {
                        256 => entries.push(e1),
                        0 => entries.push(e2),
                        _ => {
                            e1.kind = Kind::Blend as u8;
                            entries.push(e1);
                            blends.push(BlendEntry { index: (j * w + i) as u32, second: e2, weight });
                        }
                    }
                }
            }
        }
        (entries, blends, top_level)
    }

    /// Source distance covered by one output pixel step, from the neighbour on one side
    /// (or, missing that, the other).
    fn step(&self, at: (f64, f64), ahead: Option<&Samples>, behind: Option<&Samples>) -> f64 {
        let sw = self.input.width as f64;
        let nearest = |n: &Samples| -> Option<f64> {
            (0..n.n as usize)
                .map(|k| {
                    let mut du = n.pos[k].0 - at.0;
                    if self.wrap {
                        du -= sw * (du / sw).round();
                    }
                    let dv = n.pos[k].1 - at.1;
                    (du * du + dv * dv).sqrt()
                })
                .min_by(f64::total_cmp)
        };
        let limit = (self.input.width.max(self.input.height) / 8) as f64;
        ahead
            .and_then(nearest)
            .filter(|d| *d < limit)
            .or_else(|| behind.and_then(nearest).filter(|d| *d < limit))
            .unwrap_or(0.0)
    }

    fn entry(&self, u: f64, v: f64, level: u8) -> Entry {
        let scale = (1u32 << level) as f64;
        let (lw, lh) = ((self.input.width >> level) as i64, (self.input.height >> level) as i64);
        let (x, fx) = self.interp.split(u / scale);
        let (y, fy) = self.interp.split(v / scale);
        let n = self.interp.taps() as i64;
        let interior = x >= 0 && y >= 0 && x + n <= lw && y + n <= lh;
        Entry {
            x: x.clamp(i16::MIN as i64, i16::MAX as i64) as i16,
            y: y.clamp(i16::MIN as i64, i16::MAX as i64) as i16,
            fx,
            fy,
            kind: if interior { Kind::Interior as u8 } else { Kind::Edge as u8 },
            level,
        }
    }
}

/// Spacing of the exactly computed grid nodes, pixels.
const GRID: usize = 8;

/// Largest interpolation error a cell may show at its centre, pixels (two phase steps; the
/// error of bilinear interpolation of a smooth mapping peaks at the centre).
const GRID_TOLERANCE: f64 = 1.0 / 128.0;

/// Bilinear interpolation of four single-sample corners (a b / c d), unwrapping the seam of
/// a 360° source relative to corner a.
#[allow(clippy::too_many_arguments)]
fn interpolate(a: Samples, b: Samples, c: Samples, d: Samples, s: f64, t: f64, wrap: bool, sw: f64) -> Samples {
    let unwrap = |u: f64| {
        if wrap {
            let du = u - a.pos[0].0;
            u - sw * (du / sw).round()
        } else {
            u
        }
    };
    let (ua, ub, uc, ud) = (a.pos[0].0, unwrap(b.pos[0].0), unwrap(c.pos[0].0), unwrap(d.pos[0].0));
    let top = (ua + (ub - ua) * s, a.pos[0].1 + (b.pos[0].1 - a.pos[0].1) * s);
    let bot = (uc + (ud - uc) * s, c.pos[0].1 + (d.pos[0].1 - c.pos[0].1) * s);
    let mut u = top.0 + (bot.0 - top.0) * t;
    let v = top.1 + (bot.1 - top.1) * t;
    if wrap {
        u = u.rem_euclid(sw);
        if u >= sw {
            u = 0.0;
        }
    }
    Samples { pos: [(u, v), (0.0, 0.0)], n: 1, weight: 1.0 }
}

/// The pyramid level for a pixel that covers `scale` source pixels: the nearest power of two,
/// so the remaining shrink stays within [0.7, 1.4].
fn level_for(scale: f64, allowed: u8) -> u8 {
    if scale.is_nan() || scale < std::f64::consts::SQRT_2 {
        return 0;
    }
    let l = libm::log2(scale * std::f64::consts::SQRT_2).floor();
    (l as u8).min(allowed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entry_is_eight_bytes() {
        assert_eq!(std::mem::size_of::<Entry>(), 8);
    }

    #[test]
    fn levels_follow_the_scale() {
        assert_eq!(level_for(1.0, 6), 0);
        assert_eq!(level_for(1.5, 6), 1);
        assert_eq!(level_for(2.0, 6), 1);
        assert_eq!(level_for(3.0, 6), 2);
        assert_eq!(level_for(100.0, 3), 3);
        assert_eq!(level_for(f64::NAN, 3), 0);
    }

    #[test]
    fn max_level_needs_exact_halving() {
        assert_eq!(max_level(3840, 1920), 6);
        assert_eq!(max_level(1920, 1080), 3);
        assert_eq!(max_level(801, 400), 0);
    }
}
