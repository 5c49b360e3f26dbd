//! Remap lookup tables: for every output pixel, where to read the source and with which
//! kernel phase, built once per (input camera, view, interpolation, antialiasing) and reused
//! for every frame.
//!
//! Layout: a grid of exact source positions every 8 (or, for strongly curved views, 4 or 2)
//! output pixels ([`GRIDS`]); cells of the grid
//! where interpolating those positions is exact to [`GRID_TOLERANCE`] store nothing else, and
//! the others one 8-byte [`Entry`] per output pixel (first tap, 8-bit phases, kind, pyramid
//! level); plus a side table of [`BlendEntry`]s for the dual-fisheye overlap, where a pixel
//! mixes two samples. [`Lut::row_entries`] turns a row back into entries for the kernels. Entries whose taps all fall inside the source are [`Kind::Interior`]
//! and take the fast path; the few near the borders are [`Kind::Edge`] and wrap or clamp each
//! tap.
//!
//! Layering: above the table format (`entry.rs`) and its packed form (`packed.rs`, which a
//! [`Lut`] holds); below the kernels and the sampler, which read tables but are never read
//! from here. This file never samples a source. Its AVX2 code ([`span8`], compiled into
//! [`row_entries_avx2`]) is the table build compiled for AVX2, used at the [`CpuLevel`] the
//! build is given ([`Lut::build_at`]; [`Lut::build`], [`Lut::from_bytes`] and
//! [`Lut::from_entries`] use the detected one): the table is the same at every level.

use super::cpu::CpuLevel;
use super::entry::{BlendEntry, Entry, Kind};
use super::kernel::Interp;
use super::packed::{Packed, Packing};
use crate::error::{Error, Result};
use crate::geometry::{Camera, Hit, Prepared};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Version of the table layout and of how it is computed; part of every cache key.
pub const FORMAT_VERSION: u32 = 3;

/// Largest source width or height a table can address (entries hold 16-bit coordinates).
pub const MAX_SOURCE_SIDE: u32 = 32_000;

/// Bytes of [`Lut::to_bytes`] before the entries.
const HEADER_BYTES: usize = 36;

/// Most pyramid levels antialiasing may use.
pub const MAX_LEVELS: u8 = 6;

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

/// Spacings of the grid of exactly computed source positions, output pixels, in the order
/// tried: a view curved enough that the coarse grid leaves many cells explicit takes a finer one.
pub const GRIDS: [usize; 3] = [8, 4, 2];

/// The build stops refining the grid once fewer than this fraction of cells fail for curvature.
const CURVED_ENOUGH: f64 = 0.05;

/// Largest error a smooth cell's interpolated position may show at the cell's centre, source
/// pixels (two phase steps; the error of bilinear interpolation of a smooth mapping peaks at
/// the centre). Checked for every cell at build time.
pub const GRID_TOLERANCE: f64 = 1.0 / 128.0;

/// The error a cell of a *preview* table may show ([`Lut::build_preview`]), source pixels:
/// invisible in a half-size picture looked at while it moves, and it lets almost every cell of
/// the coarsest grid be smooth.
pub const PREVIEW_TOLERANCE: f64 = 0.25;

/// Fixed-point unit of grid positions: 1/65536 source pixel.
const POS_BITS: u32 = 16;

/// A cell value with this bit set is smooth (its low byte is the pyramid level); otherwise it
/// is the offset of the cell's explicit entries.
const SMOOTH: u32 = 1 << 31;

/// A remap table from one source size to one output size: one [`Entry`] per output pixel,
/// row-major (held packed, see [`super::packed`]), and the blend side table.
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
    /// One entry per output pixel, row-major, packed ([`Lut::entry`], [`Lut::row_entries`]).
    packed: Packed,
    /// Second samples of blended pixels, by increasing `index`.
    pub blends: Vec<BlendEntry>,
    /// `blends[blend_rows[y]..blend_rows[y + 1]]` are the blends of output row `y` (empty
    /// when there are no blends).
    pub blend_rows: Vec<u32>,
    /// [`Lut::sha256`], computed on first use (a table is not changed once made).
    digest: TableDigest,
}

/// A table's SHA-256 once computed; not part of the table's value.
#[derive(Debug, Clone, Default)]
struct TableDigest(std::sync::OnceLock<String>);

impl PartialEq for TableDigest {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl Eq for TableDigest {}

/// How a table is built: the output is divided into square cells of `grid` pixels (one of
/// [`GRIDS`]). A *smooth* cell's source positions are interpolated, in integer arithmetic, from
/// the exact positions at its four corners ([`Grid::row_entries`]), which the build has checked
/// against the exact positions at the cell's centre and the middles of its sides. Every other
/// cell (lens edges, blends, poles, pyramid level changes, strong curvature) is computed pixel
/// by pixel. The grid is global, so the table does not depend on how work is split.
struct Grid {
    width: u32,
    interp: Interp,
    src_width: u32,
    src_height: u32,
    wrap: bool,
    /// Source positions (u, v) at the grid nodes in 1/65536 level-0 pixel, node rows after
    /// node rows (zero where a node has no single sample; no smooth cell uses those).
    nodes: Vec<[i32; 2]>,
    /// Per cell, row-major: `SMOOTH | level`, or the offset of its entries in `explicit`.
    cells: Vec<u32>,
    /// The entries of explicit cells, cell after cell, each cell's rows in order.
    explicit: Vec<Entry>,
    /// Spacing of the grid nodes, pixels.
    grid: usize,
    /// The grid along x and y.
    gx: Axis,
    gy: Axis,
}

/// The grid along one axis of `n` pixels: nodes at every `step`th pixel and at the last;
/// cell `c` spans `nodes[c]..nodes[c + 1]`, the last cell including its end node. An axis of
/// one pixel has one node and one cell, which cannot be smooth.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Axis {
    shift: u32,
    nodes: Vec<usize>,
    spans: Vec<(usize, usize)>,
}

impl Axis {
    fn new(n: usize, step: usize) -> Axis {
        let mut nodes: Vec<usize> = (0..n).step_by(step).collect();
        if nodes.last() != Some(&(n - 1)) {
            nodes.push(n - 1);
        }
        let spans = if nodes.len() == 1 {
            vec![(0, 1)]
        } else {
            (0..nodes.len() - 1)
                .map(|c| (nodes[c], if c + 2 == nodes.len() { nodes[c + 1] + 1 } else { nodes[c + 1] }))
                .collect()
        };
        Axis { shift: step.trailing_zeros(), nodes, spans }
    }

    fn cells(&self) -> usize {
        self.spans.len()
    }

    /// The cell that holds pixel `p`.
    fn cell_of(&self, p: usize) -> usize {
        (p >> self.shift).min(self.spans.len() - 1)
    }

    /// True when cells have two distinct corner nodes along this axis.
    fn interpolates(&self) -> bool {
        self.nodes.len() >= 2
    }
}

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

/// A probe of a candidate grid: the exact position of a pixel with a single sample, kept
/// compact (the plans hold hundreds of thousands); `NaN` where no probe was taken or the pixel
/// does not have exactly one sample (positions of a hit are finite).
#[derive(Clone, Copy)]
struct Probe(f64, f64);

impl Probe {
    fn of(s: Option<Samples>) -> Probe {
        match s {
            Some(s) if s.n == 1 && !s.pos[0].0.is_nan() => Probe(s.pos[0].0, s.pos[0].1),
            _ => Probe(f64::NAN, f64::NAN),
        }
    }

    fn samples(self) -> Option<Samples> {
        (!self.0.is_nan()).then(|| Samples::of(Hit::One(self.0, self.1)))
    }

    /// The position in fixed point, as the kernels see it.
    fn fixed(self) -> Option<(i64, i64)> {
        (!self.0.is_nan()).then(|| (fixed(self.0) as i64, fixed(self.1) as i64))
    }
}

/// `du` moved by whole source widths to within half a width of zero (360° sources); the
/// same as `du - sw * (du / sw).round()` without a library call for the usual small `du`.
#[inline(always)]
fn unwrap_width(du: f64, sw: f64) -> f64 {
    let k = du / sw;
    if k.abs() < 0.5 {
        du
    } else {
        du - sw * k.round()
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

/// `num / den` rounded half up (`den > 0`), a shift when `den` is a power of two.
#[inline(always)]
fn div_round(num: i64, den: i64) -> i64 {
    if den & (den - 1) == 0 {
        (num + (den >> 1)) >> den.trailing_zeros()
    } else {
        (num * 2 + den).div_euclid(2 * den)
    }
}

/// How entries are made from fixed-point positions: the pieces of [`Lut`] the row generator
/// needs, copied out once per frame.
#[derive(Clone, Copy)]
struct Maker {
    taps: i64,
    nearest: bool,
    wrap: bool,
    /// Source width in fixed point (the wrap period).
    period: i64,
    src: (i64, i64),
}

impl Maker {
    fn of(grid: &Grid) -> Maker {
        Maker::of_sizes(grid.src_width, grid.src_height, grid.interp, grid.wrap)
    }

    fn of_sizes(src_width: u32, src_height: u32, interp: Interp, wrap: bool) -> Maker {
        Maker {
            taps: interp.taps() as i64,
            nearest: interp == Interp::Nearest,
            wrap,
            period: (src_width as i64) << POS_BITS,
            src: (src_width as i64, src_height as i64),
        }
    }

    /// `d` moved by whole periods to within half a period of zero (360° sources).
    #[inline(always)]
    fn unwrap(&self, d: i64) -> i64 {
        let half = self.period / 2;
        let p = if self.wrap { self.period } else { 0 };
        d - p * (d > half) as i64 + p * (d < -half) as i64
    }

    /// The generator of a smooth cell's row: level-0 start position and step per pixel in
    /// fixed point, read from pyramid level `level`.
    #[inline(always)]
    fn span(&self, (u, v): (i64, i64), (su, sv): (i64, i64), level: u8) -> Span {
        // In the level's pixels; the first tap of position p is floor((p − bias) / 65536) − off
        // and its phase the next 8 bits (see [`Interp::split`]: centres at +0.5, rounded half up).
        let (bias, off, mask) = if self.nearest {
            (0, 0, 0)
        } else {
            ((1 << (POS_BITS - 1)) - (1 << (POS_BITS - 9)), self.taps / 2 - 1, 0xFF)
        };
        let scale = 1i64 << level;
        let (pu, pv) = ((u >> level) - bias, (v >> level) - bias);
        let step = |d: i64| div_round(d, scale).clamp(-MAX_STEP, MAX_STEP) as i32;
        let base = |p: i64| ((p >> POS_BITS) - off).clamp(-(1 << 20), 1 << 20) as i32;
        let (lw, lh) = (self.src.0 >> level, self.src.1 >> level);
        Span {
            base: (base(pu), base(pv)),
            frac: ((pu & 0xFFFF) as i32, (pv & 0xFFFF) as i32),
            step: (step(su), step(sv)),
            mask,
            last: ((lw - self.taps).max(0) as i32, (lh - self.taps).max(0) as i32),
            interior: lw >= self.taps && lh >= self.taps,
            level,
        }
    }
}

/// Largest step between neighbouring pixels a smooth cell may have, fixed point (16 source
/// pixels); steeper cells are explicit, so a span's arithmetic stays within `i32`.
const MAX_STEP: i64 = 16 << POS_BITS;

/// One row of a smooth cell, ready to be expanded into entries: the first pixel's tap and
/// phase position split into whole pixels (`base`, already less the kernel's offset) and a
/// 16-bit fraction, the step per pixel, the phase mask (0 for nearest), and the last interior
/// tap position of the level.
#[derive(Debug, Clone, Copy)]
struct Span {
    base: (i32, i32),
    frac: (i32, i32),
    step: (i32, i32),
    mask: i32,
    last: (i32, i32),
    /// False when the level is smaller than the kernel, so no tap position is interior.
    interior: bool,
    level: u8,
}

/// Writes the entries of a smooth span: integer arithmetic, no branches, so the compiler
/// vectorises it ([`span8`] is the same for eight pixels in AVX2).
#[inline(always)]
fn smooth_span(dst: &mut [Entry], s: &Span) {
    let (mut tu, mut tv) = s.frac;
    for e in dst.iter_mut() {
        let x = s.base.0 + (tu >> POS_BITS);
        let y = s.base.1 + (tv >> POS_BITS);
        let inside = (x as u32 <= s.last.0 as u32) & (y as u32 <= s.last.1 as u32) & s.interior;
        *e = Entry {
            x: x as i16,
            y: y as i16,
            fx: ((tu >> 8) & s.mask) as u8,
            fy: ((tv >> 8) & s.mask) as u8,
            kind: (!inside) as u8,
            level: s.level,
        };
        tu += s.step.0;
        tv += s.step.1;
    }
}

impl Lut {
    /// The blends of output row `y`.
    pub fn row_blends(&self, y: usize) -> &[BlendEntry] {
        match (self.blend_rows.get(y), self.blend_rows.get(y + 1)) {
            (Some(&a), Some(&b)) => &self.blends[a as usize..b as usize],
            _ => &[],
        }
    }

    /// A table with the given entry for every output pixel (row-major) and no blends. For
    /// tests of the kernels on arbitrary tables.
    #[allow(clippy::too_many_arguments)]
    pub fn from_entries(
        width: u32,
        height: u32,
        src_width: u32,
        src_height: u32,
        interp: Interp,
        wrap: bool,
        levels: u8,
        entries: &[Entry],
    ) -> Option<Lut> {
        (entries.len() == width as usize * height as usize).then(|| {
            let how = Packing { src: (src_width, src_height), interp, cpu: CpuLevel::detect() };
            let packed = Packed::pack(entries, width as usize, height as usize, how);
            Lut::assemble((width, height), (src_width, src_height), interp, wrap, levels, packed, Vec::new())
        })
    }

    /// A table from its parts; the blends' row index is derived here.
    fn assemble(
        (width, height): (u32, u32),
        (src_width, src_height): (u32, u32),
        interp: Interp,
        wrap: bool,
        levels: u8,
        packed: Packed,
        blends: Vec<BlendEntry>,
    ) -> Lut {
        let blend_rows = blend_rows(&blends, width, height);
        Lut {
            width,
            height,
            src_width,
            src_height,
            interp,
            wrap,
            levels,
            packed,
            blends,
            blend_rows,
            digest: TableDigest::default(),
        }
    }

    /// Builds the table that renders `view` from images of `input`, with the best instruction
    /// set this CPU has ([`Lut::build_at`]).
    pub fn build(input: &Camera, view: &Camera, interp: Interp, antialias: Antialias) -> Result<Lut> {
        Self::build_at(input, view, interp, antialias, CpuLevel::detect())
    }

    /// [`Lut::build`] using instructions up to `cpu` (lowered to what this CPU has,
    /// [`CpuLevel::clamped`]); the table is the same at every level.
    pub fn build_at(input: &Camera, view: &Camera, interp: Interp, antialias: Antialias, cpu: CpuLevel) -> Result<Lut> {
        Self::build_within(input, view, interp, antialias, cpu, GRID_TOLERANCE, &GRIDS)
    }

    /// A table for a preview while a view moves (`flat360 serve`): the coarsest grid only,
    /// its cells smooth within [`PREVIEW_TOLERANCE`] instead of [`GRID_TOLERANCE`], so a
    /// few thousand exact samples make it. Never cached, exported or hashed: what is kept is
    /// always rendered with [`Lut::build`]'s table.
    pub fn build_preview(input: &Camera, view: &Camera, interp: Interp, antialias: Antialias) -> Result<Lut> {
        Self::build_within(input, view, interp, antialias, CpuLevel::detect(), PREVIEW_TOLERANCE, &GRIDS[..1])
    }

    fn build_within(
        input: &Camera,
        view: &Camera,
        interp: Interp,
        antialias: Antialias,
        cpu: CpuLevel,
        tolerance: f64,
        grids: &[usize],
    ) -> Result<Lut> {
        let cpu = cpu.clamped();
        let (sw, sh) = (input.width, input.height);
        if sw == 0 || sh == 0 || sw > MAX_SOURCE_SIDE || sh > MAX_SOURCE_SIDE {
            return Err(Error::param(
                "source size",
                format!("{sw}x{sh}"),
                format!("each side must be 1..={MAX_SOURCE_SIDE} pixels"),
            ));
        }
        let (w, h) = (view.width as usize, view.height as usize);
        if w == 0 || h == 0 || (w as u64) * (h as u64) > u32::MAX as u64 / 2 {
            return Err(Error::param("size", format!("{w}x{h}"), "out of range for a remap table"));
        }
        let wrap = input.wraps_horizontally();
        let levels_allowed = if antialias == Antialias::Auto { max_level(sw, sh) } else { 0 };
        let ctx =
            BuildContext { input, view, interp, wrap, levels_allowed, prepared: view.projection.prepare(), tolerance };

        // 1. For each grid spacing in turn: the exact samples at the nodes and which cells are
        //    smooth; stop at the first spacing where few cells fail for curvature, keep the
        //    spacing that gives the smallest table. A finer spacing whose table could not be
        //    smaller even with every cell smooth is not planned (the same table, and planning
        //    it would cost more exact samples than the whole view has pixels).
        //    Each plan samples its nodes and probes once and reuses what the coarser plans
        //    sampled (a coarser grid's probes are a finer grid's nodes); the explicit cells
        //    reuse them all. Reused samples are the same numbers, so the table is too.
        let mut plans: Vec<Plan> = Vec::new();
        let mut best = None;
        for &grid in grids {
            if best.is_some_and(|b: usize| Plan::least_bytes(w, h, grid) >= plans[b].bytes()) {
                tracing::debug!(grid, "remap table grid not planned: it cannot give a smaller table");
                break;
            }
            let plan = ctx.plan(grid, &plans);
            let curved = plan.cells.iter().filter(|c| matches!(c, Smoothness::Curved)).count();
            let done = (curved as f64) < CURVED_ENOUGH * plan.cells.len() as f64;
            tracing::debug!(grid, cells = plan.cells.len(), curved, bytes = plan.bytes(), "remap table grid");
            if best.is_none_or(|b| plan.bytes() < plans[b].bytes()) {
                best = Some(plans.len());
            }
            plans.push(plan);
            if done {
                break;
            }
        }
        let Some(best) = best else {
            return Err(Error::Internal("remap table: no grid spacing".into()));
        };
        let plan = &plans[best];
        let nodes: Vec<[i32; 2]> = plan
            .nodes
            .iter()
            .flatten()
            .map(|s| if s.n == 1 { [fixed(s.pos[0].0), fixed(s.pos[0].1)] } else { [0, 0] })
            .collect();

        // 2. Per cell row: the entries of the explicit cells.
        let ncx = plan.gx.cells();
        let bands: Vec<CellRow> = (0..plan.gy.cells())
            .into_par_iter()
            .map(|g| ctx.cell_row(&plans, &plan.gx, plan.gy.spans[g], &plan.cells[g * ncx..(g + 1) * ncx]))
            .collect();
        let mut grid = Grid {
            width: view.width,
            interp,
            src_width: sw,
            src_height: sh,
            wrap,
            nodes,
            cells: Vec::with_capacity(plan.cells.len()),
            explicit: Vec::new(),
            grid: plan.grid,
            gx: plan.gx.clone(),
            gy: plan.gy.clone(),
        };
        drop(plans);
        let mut levels = 0;
        let mut blends = Vec::new();
        for row in bands {
            for cell in row.cells {
                grid.cells.push(match cell {
                    Cell::Smooth(level) => SMOOTH | level as u32,
                    Cell::Explicit(entries) => {
                        let at = grid.explicit.len() as u32;
                        grid.explicit.extend_from_slice(&entries);
                        at
                    }
                });
            }
            blends.extend_from_slice(&row.blends);
            levels = levels.max(row.top_level);
        }
        blends.sort_by_key(|b| b.index);
        tracing::debug!(grid = grid.grid, explicit = grid.explicit.len(), pixels = w * h, "remap table built");

        // 3. Every row's entries, from the grid, packed as they are made.
        let fill = |j: usize, row: &mut [Entry]| {
            grid.row_entries(j, row, cpu);
            Some(())
        };
        let packed = Packed::pack_rows(w, h, Packing { src: (sw, sh), interp, cpu }, fill)
            .ok_or_else(|| Error::Internal("remap table: a row could not be made".into()))?;
        Ok(Lut::assemble((view.width, view.height), (sw, sh), interp, wrap, levels, packed, blends))
    }

    /// The entry of output pixel `i` (row-major).
    pub fn entry(&self, i: usize) -> Entry {
        self.packed.entry(i)
    }

    /// The entries of output row `j` into `out` (`out.len() == width`).
    pub fn row_entries(&self, j: usize, out: &mut [Entry]) {
        self.packed.row_entries(j, out)
    }

    /// The packed entries.
    pub(crate) fn packed(&self) -> &Packed {
        &self.packed
    }

    /// Makes this table read `base`'s per-pixel window data where the two have the same
    /// (views of one equirect camera at other azimuths nearly always do: their source is the
    /// same shifted by whole columns); its entries do not change. True when it now shares.
    pub fn share_lanes(&mut self, base: &Lut) -> bool {
        (self.width, self.height) == (base.width, base.height) && self.packed.share_lanes(&base.packed)
    }

    /// True when this table and `other` read the same per-pixel window data.
    pub fn shares_lanes_with(&self, other: &Lut) -> bool {
        self.packed.shares_lanes_with(&other.packed)
    }

    /// Share of the groups of sixteen pixels whose taps share a 64-byte window of the source
    /// (the fast path of the AVX-512 VBMI kernels).
    pub fn window_share(&self) -> f64 {
        self.packed.window_share()
    }

    /// Bytes of table per output pixel (entries plus blend side table).
    pub fn bytes_per_pixel(&self) -> f64 {
        let bytes = self.packed.bytes() + self.blends.len() * 14 + self.blend_rows.len() * 4;
        bytes as f64 / (self.width as f64 * self.height as f64)
    }

    /// The canonical byte serialisation of the table (little-endian), as cached on disk and
    /// hashed for the ledger.
    pub fn to_bytes(&self) -> Vec<u8> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut out = Vec::with_capacity(HEADER_BYTES + w * h * 8 + self.blends.len() * 14);
        for v in [self.width, self.height, self.src_width, self.src_height] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.push(self.interp.taps() as u8);
        out.push(self.wrap as u8);
        out.push(self.levels);
        out.push(0);
        out.extend_from_slice(&((w * h) as u64).to_le_bytes());
        out.extend_from_slice(&(self.blends.len() as u64).to_le_bytes());
        let mut row = vec![Entry::default(); w];
        for j in 0..h {
            self.packed.row_entries(j, &mut row);
            for e in &row {
                push_entry(&mut out, e);
            }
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
        if src_width == 0 || src_height == 0 || src_width > MAX_SOURCE_SIDE || src_height > MAX_SOURCE_SIDE {
            return None;
        }
        // The sizes a table can be built for (see `build_at`); nothing is allocated for more.
        if width == 0
            || height == 0
            || width > MAX_SOURCE_SIDE
            || height > MAX_SOURCE_SIDE
            || n as u64 > u32::MAX as u64 / 2
        {
            return None;
        }
        if bytes.len() != HEADER_BYTES.checked_add(n.checked_mul(8)?)?.checked_add(nb.checked_mul(14)?)? {
            return None;
        }
        let m = Maker::of_sizes(src_width, src_height, interp, wrap);
        let body = bytes.get(HEADER_BYTES..HEADER_BYTES + n * 8)?;
        let (w, h) = (width as usize, height as usize);
        let fill = |j: usize, row: &mut [Entry]| {
            for (e, b) in row.iter_mut().zip(body.get(j * w * 8..(j + 1) * w * 8)?.chunks_exact(8)) {
                *e = checked_entry(&<[u8; 8]>::try_from(b).ok()?, levels, &m)?;
            }
            Some(())
        };
        let how = Packing { src: (src_width, src_height), interp, cpu: CpuLevel::detect() };
        let packed = Packed::pack_rows(w, h, how, fill)?;
        r.at = HEADER_BYTES + n * 8;
        let mut blends = Vec::with_capacity(nb);
        let mut last = None;
        for _ in 0..nb {
            let index = r.u32()?;
            let second = r.entry(levels, &m)?;
            let weight = r.u16()?;
            if index as usize >= n || weight > 256 || last.is_some_and(|l| index <= l) {
                return None;
            }
            if packed.entry(index as usize).kind() != Kind::Blend {
                return None;
            }
            last = Some(index);
            blends.push(BlendEntry { index, second, weight });
        }
        Some(Lut::assemble((width, height), (src_width, src_height), interp, wrap, levels, packed, blends))
    }

    /// SHA-256 of [`Lut::to_bytes`], the table's identity in the ledger (computed once).
    pub fn sha256(&self) -> String {
        self.digest.0.get_or_init(|| hex::encode(Sha256::digest(self.to_bytes()))).clone()
    }
}

impl Grid {
    /// Writes the entries of output row `j` into `out` (one per output pixel): copied for
    /// explicit cells, generated from the corner nodes for smooth ones. This is the per-frame
    /// decoding of the table; it costs far less than reading a full table from memory. AVX2
    /// is used when `cpu` (already lowered to what this CPU has) allows it.
    fn row_entries(&self, j: usize, out: &mut [Entry], cpu: CpuLevel) {
        #[cfg(target_arch = "x86_64")]
        if cpu >= CpuLevel::Avx2 {
            // SAFETY: `cpu` was clamped to the detected level (`Lut::build_at`), so the CPU
            // has AVX2.
            #[allow(unsafe_code)]
            unsafe {
                row_entries_avx2(self, j, out)
            };
            return;
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = cpu;
        self.row_entries_with::<false>(j, out)
    }

    /// [`Grid::row_entries`], with the AVX2 span writer [`span8`] when `SIMD` (the caller
    /// compiles this for AVX2 then: [`row_entries_avx2`]).
    #[inline(always)]
    fn row_entries_with<const SIMD: bool>(&self, j: usize, out: &mut [Entry]) {
        let w = self.width as usize;
        debug_assert_eq!(out.len(), w);
        let m = Maker::of(self);
        let g = self.gy.cell_of(j);
        let ncx = self.gx.cells();
        let nx = self.gx.nodes.len();
        let ya = self.gy.spans[g].0;
        // Row-interpolated positions at the node columns, for smooth cells.
        let (t, height) = if self.gy.interpolates() {
            ((j - self.gy.nodes[g]) as i64, (self.gy.nodes[g + 1] - self.gy.nodes[g]) as i64)
        } else {
            (0, 1)
        };
        let (a_row, b_row) =
            (&self.nodes[g * nx..(g + 1) * nx], &self.nodes[(g + 1).min(self.gy.nodes.len() - 1) * nx..]);
        // The row's position at every node column (meaningless at nodes no smooth cell uses).
        let cols: Vec<(i64, i64)> = a_row
            .iter()
            .zip(b_row)
            .map(|(a, b)| {
                let (au, av) = (a[0] as i64, a[1] as i64);
                (au + div_round(m.unwrap(b[0] as i64 - au) * t, height), av + div_round((b[1] as i64 - av) * t, height))
            })
            .collect();
        for c in 0..ncx {
            let (xa, xb) = self.gx.spans[c];
            let cell = self.cells[g * ncx + c];
            let dst = &mut out[xa..xb];
            if cell & SMOOTH == 0 {
                let cw = xb - xa;
                let o = cell as usize + (j - ya) * cw;
                dst.copy_from_slice(&self.explicit[o..o + cw]);
                continue;
            }
            let level = (cell & 0xFF) as u8;
            let ((lu, lv), (ru, rv)) = (cols[c], cols[c + 1]);
            let n = (self.gx.nodes[c + 1] - self.gx.nodes[c]) as i64;
            // The common case (level 0, a full cell) with its constants folded in.
            let span = if level == 0 && n == GRIDS[0] as i64 {
                let (su, sv) = (div_round(m.unwrap(ru - lu), GRIDS[0] as i64), div_round(rv - lv, GRIDS[0] as i64));
                m.span((lu, lv), (su, sv), 0)
            } else {
                m.span((lu, lv), (div_round(m.unwrap(ru - lu), n), div_round(rv - lv, n)), level)
            };
            if SIMD && dst.len() == 8 {
                // SAFETY: `SIMD` is true only in the AVX2 build of this function, which runs
                // when the CPU has AVX2; `dst` has the eight entries `span8` writes.
                #[cfg(target_arch = "x86_64")]
                #[allow(unsafe_code)]
                unsafe {
                    span8(dst, &span)
                };
            } else {
                smooth_span(dst, &span);
            }
        }
    }
}

/// [`Grid::row_entries`] compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn row_entries_avx2(grid: &Grid, j: usize, out: &mut [Entry]) {
    grid.row_entries_with::<true>(j, out)
}

/// [`smooth_span`] for a span of eight pixels in AVX2: the same integer arithmetic, so the
/// same entries.
///
/// # Safety
/// Only to be inlined into a function compiled for AVX2 (on a CPU that has it);
/// `dst.len() == 8`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(unsafe_code)]
unsafe fn span8(dst: &mut [Entry], s: &Span) {
    debug_assert_eq!(dst.len(), 8);
    use std::arch::x86_64::*;
    let k = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let tu = _mm256_add_epi32(_mm256_set1_epi32(s.frac.0), _mm256_mullo_epi32(_mm256_set1_epi32(s.step.0), k));
    let tv = _mm256_add_epi32(_mm256_set1_epi32(s.frac.1), _mm256_mullo_epi32(_mm256_set1_epi32(s.step.1), k));
    let x = _mm256_add_epi32(_mm256_set1_epi32(s.base.0), _mm256_srai_epi32(tu, 16));
    let y = _mm256_add_epi32(_mm256_set1_epi32(s.base.1), _mm256_srai_epi32(tv, 16));
    // Unsigned x <= last: min(x, last) == x.
    let inx = _mm256_cmpeq_epi32(_mm256_min_epu32(x, _mm256_set1_epi32(s.last.0)), x);
    let iny = _mm256_cmpeq_epi32(_mm256_min_epu32(y, _mm256_set1_epi32(s.last.1)), y);
    let inside = _mm256_and_si256(_mm256_and_si256(inx, iny), _mm256_set1_epi32(if s.interior { -1 } else { 0 }));
    let kind = _mm256_andnot_si256(inside, _mm256_set1_epi32(1 << 16));
    let mask = _mm256_set1_epi32(s.mask);
    let fx = _mm256_and_si256(_mm256_srai_epi32(tu, 8), mask);
    let fy = _mm256_and_si256(_mm256_srai_epi32(tv, 8), mask);
    let lo = _mm256_or_si256(_mm256_and_si256(x, _mm256_set1_epi32(0xFFFF)), _mm256_slli_epi32(y, 16));
    let hi = _mm256_or_si256(
        _mm256_or_si256(fx, _mm256_slli_epi32(fy, 8)),
        _mm256_or_si256(kind, _mm256_set1_epi32((s.level as i32) << 24)),
    );
    // Entry i is the pair (lo[i], hi[i]): x | y << 16, fx | fy << 8 | kind << 16 | level << 24.
    let a = _mm256_unpacklo_epi32(lo, hi);
    let b = _mm256_unpackhi_epi32(lo, hi);
    let p = dst.as_mut_ptr() as *mut __m256i;
    // SAFETY: `dst` holds eight 8-byte entries (`repr(C)`, plain integers, any bit pattern
    // valid): two unaligned 32-byte stores, both inside it.
    unsafe {
        _mm256_storeu_si256(p, _mm256_permute2x128_si256(a, b, 0x20));
        _mm256_storeu_si256(p.add(1), _mm256_permute2x128_si256(a, b, 0x31));
    }
}

/// A position in source pixels as fixed point.
fn fixed(u: f64) -> i32 {
    let x = u * (1u32 << POS_BITS) as f64;
    // Rounded half away from zero (`f64::round`), without its library call: truncation and
    // the exact remainder decide, for every |x| < 2^52 (the rest clamp anyway).
    let r = if x.abs() < (1u64 << 52) as f64 {
        let t = x as i64;
        let rest = x - t as f64;
        (t + (rest >= 0.5) as i64 - (rest <= -0.5) as i64) as f64
    } else {
        x.round()
    };
    r.clamp(i32::MIN as f64, i32::MAX as f64) as i32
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
    /// An entry (see [`checked_entry`]).
    fn entry(&mut self, levels: u8, m: &Maker) -> Option<Entry> {
        checked_entry(&self.take::<8>()?, levels, m)
    }
}

/// An entry from its 8 bytes, refused when its level is beyond the table's or it claims to be
/// interior while a tap falls outside its level.
fn checked_entry(b: &[u8; 8], levels: u8, m: &Maker) -> Option<Entry> {
    let x = i16::from_le_bytes([b[0], b[1]]);
    let y = i16::from_le_bytes([b[2], b[3]]);
    let [fx, fy, kind, level] = [b[4], b[5], b[6], b[7]];
    let k = Kind::from_u8(kind)?;
    if level > levels {
        return None;
    }
    let (lw, lh) = (m.src.0 >> level, m.src.1 >> level);
    let (xi, yi) = (x as i64, y as i64);
    if k == Kind::Interior && !(xi >= 0 && yi >= 0 && xi + m.taps <= lw && yi + m.taps <= lh) {
        return None;
    }
    Some(Entry { x, y, fx, fy, kind, level })
}

/// What a cell of a candidate grid can be.
#[derive(Clone, Copy)]
enum Smoothness {
    /// Interpolated from its corners, read at this pyramid level.
    Smooth(u8),
    /// Explicit because the mapping bends too much across it: a finer grid may help.
    Curved,
    /// Explicit for another reason (a corner outside the lens, a blend, a level change).
    Irregular,
}

/// A candidate grid.
struct Plan {
    grid: usize,
    gx: Axis,
    gy: Axis,
    nodes: Vec<Vec<Samples>>,
    /// The probes: the middle of each cell's top side, by node row then cell column
    /// (`None` where the side's two nodes are not both single samples, so no cell needs it)…
    across: Vec<Vec<Probe>>,
    /// …the middle of each cell's left side, by cell row then node column…
    down: Vec<Vec<Probe>>,
    /// …and each cell's centre, by cell row then cell column.
    centres: Vec<Vec<Probe>>,
    cells: Vec<Smoothness>,
}

/// Where a pixel coordinate sits on one axis of a plan.
enum AxisAt {
    Node(usize),
    Middle(usize),
}

impl Axis {
    /// The middle of cell `c` (the probes' coordinate).
    fn middle(&self, c: usize) -> usize {
        (self.nodes[c] + self.nodes[c + 1]) / 2
    }

    /// Whether `p` is a node or the middle of a cell of this axis.
    fn at(&self, p: usize) -> Option<AxisAt> {
        if !self.interpolates() {
            return (self.nodes[0] == p).then_some(AxisAt::Node(0));
        }
        let c = self.cell_of(p);
        if self.nodes[c] == p {
            Some(AxisAt::Node(c))
        } else if self.nodes[c + 1] == p {
            Some(AxisAt::Node(c + 1))
        } else if self.middle(c) == p {
            Some(AxisAt::Middle(c))
        } else {
            None
        }
    }
}

/// The exact samples of pixel (`x`, `y`) if one of `plans` has them.
fn sampled(plans: &[Plan], x: usize, y: usize) -> Option<Samples> {
    plans.iter().rev().find_map(|p| p.sampled(x, y))
}

impl Plan {
    /// The exact samples of pixel (`x`, `y`) if this plan took them (a node or a probe).
    fn sampled(&self, x: usize, y: usize) -> Option<Samples> {
        match (self.gx.at(x)?, self.gy.at(y)?) {
            (AxisAt::Node(c), AxisAt::Node(g)) => Some(self.nodes[g][c]),
            (AxisAt::Middle(c), AxisAt::Node(g)) => self.across.get(g)?.get(c)?.samples(),
            (AxisAt::Node(c), AxisAt::Middle(g)) => self.down.get(g)?.get(c)?.samples(),
            (AxisAt::Middle(c), AxisAt::Middle(g)) => self.centres.get(g)?.get(c)?.samples(),
        }
    }

    /// The smallest table a grid of spacing `grid` can give a `w`×`h` view: every cell smooth.
    fn least_bytes(w: usize, h: usize, grid: usize) -> usize {
        let (gx, gy) = (Axis::new(w, grid), Axis::new(h, grid));
        gx.nodes.len() * gy.nodes.len() * 8 + gx.cells() * gy.cells() * 4
    }

    /// The table size this grid gives, bytes (without blends, the same for every grid).
    fn bytes(&self) -> usize {
        let nx = self.gx.cells();
        let explicit: usize = self
            .cells
            .iter()
            .enumerate()
            .filter(|(_, c)| !matches!(c, Smoothness::Smooth(_)))
            .map(|(k, _)| {
                let (xa, xb) = self.gx.spans[k % nx];
                let (ya, yb) = self.gy.spans[k / nx];
                (xb - xa) * (yb - ya)
            })
            .sum();
        self.gx.nodes.len() * self.gy.nodes.len() * 8 + self.cells.len() * 4 + explicit * 8
    }
}

/// What the build decided for one cell.
enum Cell {
    Smooth(u8),
    Explicit(Vec<Entry>),
}

/// One row of cells as built.
struct CellRow {
    cells: Vec<Cell>,
    blends: Vec<BlendEntry>,
    top_level: u8,
}

struct BuildContext<'a> {
    input: &'a Camera,
    view: &'a Camera,
    interp: Interp,
    wrap: bool,
    levels_allowed: u8,
    /// The view projection's per-image constants.
    prepared: Prepared,
    /// The error a smooth cell may show, source pixels ([`GRID_TOLERANCE`]).
    tolerance: f64,
}

impl BuildContext<'_> {
    /// The exact source samples of output pixel (i, j).
    fn exact(&self, i: usize, j: usize) -> Samples {
        match self.view.direction_prepared(&self.prepared, i as f64 + 0.5, j as f64 + 0.5) {
            Some(d) => Samples::of(self.input.locate(d)),
            None => Samples::of(Hit::Miss),
        }
    }

    /// The grid of spacing `grid`: its nodes' exact samples and what each cell can be.
    fn plan(&self, grid: usize, earlier: &[Plan]) -> Plan {
        let (gx, gy) = (Axis::new(self.view.width as usize, grid), Axis::new(self.view.height as usize, grid));
        let sample = |x: usize, y: usize| sampled(earlier, x, y).unwrap_or_else(|| self.exact(x, y));
        let nodes: Vec<Vec<Samples>> =
            gy.nodes.par_iter().map(|&y| gx.nodes.iter().map(|&x| sample(x, y)).collect()).collect();
        let (mut across, mut down, mut centres) = (Vec::new(), Vec::new(), Vec::new());
        if gx.interpolates() && gy.interpolates() {
            // A probe only where a cell could still be smooth: its nodes are single samples.
            let one = |g: usize, c: usize| nodes[g][c].n == 1;
            across = (0..gy.nodes.len())
                .into_par_iter()
                .map(|g| {
                    (0..gx.cells())
                        .map(|c| Probe::of((one(g, c) && one(g, c + 1)).then(|| sample(gx.middle(c), gy.nodes[g]))))
                        .collect()
                })
                .collect();
            down = (0..gy.cells())
                .into_par_iter()
                .map(|g| {
                    (0..gx.nodes.len())
                        .map(|c| Probe::of((one(g, c) && one(g + 1, c)).then(|| sample(gx.nodes[c], gy.middle(g)))))
                        .collect()
                })
                .collect();
            centres = (0..gy.cells())
                .into_par_iter()
                .map(|g| {
                    (0..gx.cells())
                        .map(|c| {
                            let corners = one(g, c) && one(g, c + 1) && one(g + 1, c) && one(g + 1, c + 1);
                            Probe::of(corners.then(|| sample(gx.middle(c), gy.middle(g))))
                        })
                        .collect()
                })
                .collect();
        }
        let mut plan = Plan { grid, gx, gy, nodes, across, down, centres, cells: Vec::new() };
        plan.cells = (0..plan.gy.cells())
            .into_par_iter()
            .flat_map_iter(|g| (0..plan.gx.cells()).map(|c| self.smoothness(&plan, c, g)).collect::<Vec<_>>())
            .collect();
        plan
    }

    /// Builds the entries of the explicit cells of one cell row spanning rows `ya..yb`.
    fn cell_row(&self, plans: &[Plan], gx: &Axis, (ya, yb): (usize, usize), plan: &[Smoothness]) -> CellRow {
        let mut out = CellRow { cells: Vec::with_capacity(gx.cells()), blends: Vec::new(), top_level: 0 };
        // Explicit cells next to each other share the exact samples of this cell row (and
        // one row above and below for the antialiasing footprint), computed on demand.
        let mut window: Option<Window> = None;
        for (c, cell) in plan.iter().enumerate() {
            if let Smoothness::Smooth(level) = *cell {
                out.top_level = out.top_level.max(level);
                out.cells.push(Cell::Smooth(level));
                continue;
            }
            let win = window.get_or_insert_with(|| self.window((ya, yb)));
            let (entries, blends, top) = self.explicit_cell(plans, win, gx.spans[c], (ya, yb));
            out.top_level = out.top_level.max(top);
            out.blends.extend(blends);
            out.cells.push(Cell::Explicit(entries));
        }
        out
    }

    /// Whether cell (`c`, `g`) may be interpolated from its corners: all four are single
    /// samples, they ask for the same pyramid level, and the interpolated positions at the
    /// cell's centre and the middles of its sides are within [`GRID_TOLERANCE`] of the exact ones.
    fn smoothness(&self, plan: &Plan, c: usize, g: usize) -> Smoothness {
        let (gx, gy, nodes) = (&plan.gx, &plan.gy, &plan.nodes);
        if !gx.interpolates() || !gy.interpolates() {
            return Smoothness::Irregular;
        }
        let corners = [nodes[g][c], nodes[g][c + 1], nodes[g + 1][c], nodes[g + 1][c + 1]];
        if corners.iter().any(|s| s.n != 1) {
            return Smoothness::Irregular;
        }
        let (xa, xb) = (gx.nodes[c], gx.nodes[c + 1]);
        let (ya, yb) = (gy.nodes[g], gy.nodes[g + 1]);
        let level = if self.levels_allowed == 0 {
            0
        } else {
            // The footprint of an output pixel from the cell's sides, at each corner.
            let sw = self.input.width as f64;
            let dist = |a: &Samples, b: &Samples, n: usize| {
                let mut du = b.pos[0].0 - a.pos[0].0;
                if self.wrap {
                    du = unwrap_width(du, sw);
                }
                let dv = b.pos[0].1 - a.pos[0].1;
                (du * du + dv * dv).sqrt() / n as f64
            };
            let [a, b, cc, d] = corners;
            let (top, bottom) = (dist(&a, &b, xb - xa), dist(&cc, &d, xb - xa));
            let (left, right) = (dist(&a, &cc, yb - ya), dist(&b, &d, yb - ya));
            let at = [top.max(left), top.max(right), bottom.max(left), bottom.max(right)]
                .map(|s| level_for(s, self.levels_allowed));
            if at.iter().any(|&l| l != at[0]) {
                return Smoothness::Irregular;
            }
            at[0]
        };
        // Probes — the centre and the middle of each side, where the error of interpolating
        // a smooth mapping peaks — generated exactly as the kernels will, against the exact
        // positions.
        let m = Maker::of_sizes(self.input.width, self.input.height, self.interp, self.wrap);
        let q = |s: &Samples| (fixed(s.pos[0].0) as i64, fixed(s.pos[0].1) as i64);
        let [a, b, cc, d] = corners.map(|s| q(&s));
        let hgt = (yb - ya) as i64;
        let n = (xb - xa) as i64;
        // Steps the spans' 32-bit arithmetic can hold.
        let steep = |p: (i64, i64), r: (i64, i64), len: i64| {
            m.unwrap(r.0 - p.0).abs() > MAX_STEP * len || (r.1 - p.1).abs() > MAX_STEP * len
        };
        if steep(a, b, n) || steep(cc, d, n) || steep(a, cc, hgt) || steep(b, d, hgt) {
            return Smoothness::Irregular;
        }
        let tol = self.tolerance * (1u32 << POS_BITS) as f64;
        let (ic, jc) = ((xa + xb) / 2, (ya + yb) / 2);
        let mut ok = true;
        let probes = [
            (ic, jc, plan.centres[g][c]),
            (ic, ya, plan.across[g][c]),
            (ic, yb, plan.across[g + 1][c]),
            (xa, jc, plan.down[g][c]),
            (xb, jc, plan.down[g][c + 1]),
        ];
        for (i, j, probe) in probes {
            let Some(exact) = probe.fixed() else {
                return Smoothness::Irregular;
            };
            let t = (j - ya) as i64;
            let lerp = |p: (i64, i64), r: (i64, i64)| {
                (p.0 + div_round(m.unwrap(r.0 - p.0) * t, hgt), p.1 + div_round((r.1 - p.1) * t, hgt))
            };
            let (l, r) = (lerp(a, cc), lerp(b, d));
            let k = (i - xa) as i64;
            let u = l.0 + div_round(m.unwrap(r.0 - l.0), n) * k;
            let v = l.1 + div_round(r.1 - l.1, n) * k;
            ok &= (m.unwrap(u - exact.0) as f64).abs() <= tol && ((v - exact.1) as f64).abs() <= tol;
        }
        if ok {
            Smoothness::Smooth(level)
        } else {
            Smoothness::Curved
        }
    }

    /// The exact samples of the rows of one cell row and, with antialiasing, one row above and
    /// below.
    fn window(&self, (ya, yb): (usize, usize)) -> Window {
        let h = self.view.height as usize;
        let w = self.view.width as usize;
        let aa = self.levels_allowed > 0;
        let first = if aa { ya.saturating_sub(1) } else { ya };
        let last = if aa { (yb + 1).min(h) } else { yb };
        Window { first, rows: vec![None; last - first], width: w }
    }

    /// Entries and blends of the pixels of one cell, and the highest level used.
    fn explicit_cell(
        &self,
        plans: &[Plan],
        win: &mut Window,
        (xa, xb): (usize, usize),
        (ya, yb): (usize, usize),
    ) -> (Vec<Entry>, Vec<BlendEntry>, u8) {
        let w = self.view.width as usize;
        let aa = self.levels_allowed > 0;
        // Columns whose samples this cell reads: its own and, with antialiasing, one each side.
        let (c0, c1) = if aa { (xa.saturating_sub(1), (xb + 1).min(w)) } else { (xa, xb) };
        for r in 0..win.rows.len() {
            let j = win.first + r;
            let row = win.rows[r].get_or_insert_with(|| vec![None; w]);
            for (i, slot) in row.iter_mut().enumerate().take(c1).skip(c0) {
                if slot.is_none() {
                    *slot = Some(sampled(plans, i, j).unwrap_or_else(|| self.exact(i, j)));
                }
            }
        }
        let mut entries = Vec::with_capacity((xb - xa) * (yb - ya));
        let mut blends = Vec::new();
        let mut top_level = 0;
        for j in ya..yb {
            for i in xa..xb {
                let Some(s) = win.get(i, j) else {
                    entries.push(Entry::BACKGROUND);
                    continue;
                };
                if s.n == 0 {
                    entries.push(Entry::BACKGROUND);
                    continue;
                }
                let mut sample_entry = |k: usize| {
                    let (u, v) = s.pos[k];
                    let level = if aa {
                        let neigh = |di: isize, dj: isize| -> Option<Samples> {
                            let ii = i as isize + di;
                            let jj = j as isize + dj;
                            if ii < 0 || jj < 0 || ii >= w as isize {
                                return None;
                            }
                            win.get(ii as usize, jj as usize)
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
    fn step(&self, at: (f64, f64), ahead: Option<Samples>, behind: Option<Samples>) -> f64 {
        let sw = self.input.width as f64;
        let nearest = |n: Samples| -> Option<f64> {
            (0..n.n as usize)
                .map(|k| {
                    let mut du = n.pos[k].0 - at.0;
                    if self.wrap {
                        du = unwrap_width(du, sw);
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

/// Exact samples of a few output rows, filled cell by cell as explicit cells need them.
struct Window {
    first: usize,
    rows: Vec<Option<Vec<Option<Samples>>>>,
    width: usize,
}

impl Window {
    fn get(&self, i: usize, j: usize) -> Option<Samples> {
        if i >= self.width || j < self.first {
            return None;
        }
        self.rows.get(j - self.first)?.as_ref()?.get(i).copied().flatten()
    }
}

/// The pyramid level for a pixel that covers `scale` source pixels: the nearest power of two,
/// so the remaining shrink stays within [0.7, 1.4].
fn level_for(scale: f64, allowed: u8) -> u8 {
    if scale.is_nan() || scale < std::f64::consts::SQRT_2 {
        return 0;
    }
    let x = scale * std::f64::consts::SQRT_2;
    // floor(log2 x) is the binary exponent, except that `log2` may round to the next whole
    // number just below a power of two: there (and near one) ask `log2` itself.
    let bits = x.to_bits();
    let mantissa = bits & ((1 << 52) - 1);
    const NEAR: u64 = 1 << 32;
    let l = if x.is_finite() && mantissa > NEAR && mantissa < (1 << 52) - NEAR {
        ((bits >> 52) as i64 - 1023) as f64
    } else {
        libm::log2(x).floor()
    };
    (l as u8).min(allowed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Orientation, Projection};
    use crate::remap::PHASES;

    #[test]
    fn a_preview_table_is_within_its_tolerance() {
        use std::f64::consts::PI;
        let input = Camera::new(Projection::Equirect { hfov: 2.0 * PI, vfov: PI }, Orientation::LEVEL, 3840, 1920);
        let aim = Orientation { yaw: 0.6, pitch: 25f64.to_radians(), roll: 0.0 };
        let view = Camera::new(Projection::Flat { hfov: 110f64.to_radians() }, aim, 640, 360);
        let exact = Lut::build(&input, &view, Interp::Bilinear, Antialias::Off).unwrap();
        let preview = Lut::build_preview(&input, &view, Interp::Bilinear, Antialias::Off).unwrap();
        let pos = |e: Entry| (e.x as f64 + e.fx as f64 / PHASES as f64, e.y as f64 + e.fy as f64 / PHASES as f64);
        let mut worst: f64 = 0.0;
        for i in 0..(640 * 360) {
            let (a, b) = (exact.entry(i), preview.entry(i));
            assert_eq!(a.kind, b.kind, "pixel {i}");
            let ((ax, ay), (bx, by)) = (pos(a), pos(b));
            let dx = (ax - bx) - 3840.0 * ((ax - bx) / 3840.0).round();
            worst = worst.max(dx.abs()).max((ay - by).abs());
        }
        // Two phase steps of rounding on top of the tolerance.
        assert!(worst <= PREVIEW_TOLERANCE + 2.0 / PHASES as f64, "worst {worst} px");
        assert!(worst > 0.0, "the preview is the exact table: nothing was saved");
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

    proptest::proptest! {
        /// The table build's shortcuts give what the library calls they stand for, so a
        /// table is the same bytes as before them: rounding to fixed point, unwrapping a
        /// 360° step, the pyramid level (also next to powers of two, where `log2` rounds).
        #[test]
        fn shortcuts_agree_with_the_library(u in -70000.0f64..70000.0, du in -20000.0f64..20000.0,
                                            s in 1.0f64..300.0, k in 0u32..12, ulps in -8i64..8) {
            let reference = (u * 65536.0).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32;
            proptest::prop_assert_eq!(fixed(u), reference);
            let half = (u.trunc() + 0.5) / 65536.0;
            proptest::prop_assert_eq!(fixed(half), (half * 65536.0).round() as i32);
            let sw = 3840.0;
            proptest::prop_assert_eq!(unwrap_width(du, sw).to_bits(), (du - sw * (du / sw).round()).to_bits());
            let level = |x: f64| (libm::log2(x * std::f64::consts::SQRT_2).floor() as u8).min(MAX_LEVELS);
            proptest::prop_assert_eq!(level_for(s, MAX_LEVELS), if s < std::f64::consts::SQRT_2 { 0 } else { level(s) });
            let edge = f64::from_bits(((2f64.powi(k as i32 + 1) / std::f64::consts::SQRT_2).to_bits() as i64 + ulps) as u64);
            let want = if edge < std::f64::consts::SQRT_2 { 0 } else { level(edge) };
            proptest::prop_assert_eq!(level_for(edge, MAX_LEVELS), want);
        }
    }

    /// The AVX2 span writer gives exactly the scalar entries, for spans of every shape: steps
    /// both ways, nearest (no phases), levels too small for the kernel, taps beyond the edges.
    #[test]
    fn the_avx2_span_writer_gives_the_scalar_entries() {
        if CpuLevel::detect() < CpuLevel::Avx2 {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            #[allow(unsafe_code)]
            unsafe fn avx2(dst: &mut [Entry], s: &Span) {
                // SAFETY: compiled for AVX2 and called when the CPU has it; `dst` has eight entries.
                unsafe { span8(dst, s) }
            }
            let mut seed = 0x9e37_79b9_7f4a_7c15u64;
            let mut next = move |m: i64| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                (seed % m as u64) as i64
            };
            for _ in 0..20_000 {
                let s = Span {
                    base: (next(4000) as i32 - 500, next(4000) as i32 - 500),
                    frac: (next(1 << 16) as i32, next(1 << 16) as i32),
                    step: ((next(2 * MAX_STEP) - MAX_STEP) as i32, (next(2 * MAX_STEP) - MAX_STEP) as i32),
                    mask: if next(4) == 0 { 0 } else { 0xFF },
                    last: (next(3000) as i32, next(3000) as i32),
                    interior: next(8) != 0,
                    level: next(MAX_LEVELS as i64 + 1) as u8,
                };
                let (mut a, mut b) = ([Entry::default(); 8], [Entry::default(); 8]);
                smooth_span(&mut a, &s);
                // SAFETY: the CPU has AVX2 (checked above).
                #[allow(unsafe_code)]
                unsafe {
                    avx2(&mut b, &s)
                };
                assert_eq!(a, b, "{s:?}");
            }
        }
    }

    #[test]
    fn max_level_needs_exact_halving() {
        assert_eq!(max_level(3840, 1920), 6);
        assert_eq!(max_level(1920, 1080), 3);
        assert_eq!(max_level(801, 400), 0);
    }
}
