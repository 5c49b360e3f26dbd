//! The in-memory form of a table's entries: each output row in groups of [`GROUP`] pixels.
//! A view moves slowly through its source, so the taps of sixteen neighbouring output pixels
//! nearly always lie in one 64-byte window of up to four neighbouring source rows. Such a
//! *window* group is stored as its window's corner and, per pixel, four bytes (column in the
//! window, phases, row in the window): 4.5 bytes per pixel instead of an 8-byte [`Entry`],
//! and what the AVX-512 VBMI kernel reads directly — a few row loads and byte permutes, no
//! gathers. Any other group (edges, background, blends, mixed levels, steep curves) is
//! *explicit*: its sixteen entries are kept as they are.
//!
//! Packing is lossless: [`Packed::entry`] gives back exactly the entry that was packed.
//!
//! Lanes are relative to their window, so two views that see the same shape of source in
//! different places — views of an equirect camera at other azimuths: the source shifted by
//! whole columns — have the same lanes group for group, and only the corners differ. Such
//! tables hold one copy of the lanes between them ([`Packed::share_lanes`]): every frame then
//! reads the lanes once from memory for all of those views, not once per view.
//!
//! Layering: this file lies above the table format (`entry.rs`) and below the table build
//! (`lut.rs`, which holds a [`Packed`]) and the kernels (which read it). It never builds a
//! table, never reads a source plane and never renders. Its AVX2 code ([`box16`], compiled
//! into [`pack_row_avx2`]) is packing compiled for AVX2, used at the [`CpuLevel`] it is given;
//! the packed form is the same at every level.

use super::cpu::CpuLevel;
use super::entry::{Entry, Kind};
use super::kernel::Interp;
use rayon::prelude::*;
use std::sync::Arc;

/// Output pixels per group.
pub(crate) const GROUP: usize = 16;

/// A group's tag bit: its entries are explicit; the low bits index them.
const EXPLICIT: u32 = 1 << 31;
/// A window group's tag: how many rows below the window's first row its pixels' first taps
/// reach (0 to [`MAX_SPAN`]), from this bit on.
const SPAN_SHIFT: u32 = 8;
/// The most rows a window's first taps may spread over, less one.
const MAX_SPAN: i64 = 3;

/// One group of [`GROUP`] output pixels of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub(crate) struct Group {
    /// Window groups: the window's first column at the group's pyramid level.
    pub x: i16,
    /// Window groups: the window's first row.
    pub y: i16,
    /// `EXPLICIT | index` of the explicit entries, or the pyramid level (low byte) and the
    /// span (`<< SPAN_SHIFT`).
    pub tag: u32,
}

/// Where a group's pixels are described.
pub(crate) enum GroupKind<'a> {
    /// Sixteen lanes `dx | fx << 8 | fy << 16 | dy << 24` relative to the window at
    /// (`x`, `y`) of `level`; `span` is the largest `dy` (0 to 3).
    Window { x: i16, y: i16, level: u8, span: u8, lanes: &'a [u32] },
    /// Sixteen entries (past the end of a row: background).
    Explicit(&'a [Entry]),
}

/// A table's entries, packed (see the module documentation). Two are equal when they give
/// the same entries, whether or not they share lanes.
///
/// Invariant, which the VBMI kernel's loads rely on: every window group (corner `x`, `y` at
/// pyramid level `level`, `span`) lies inside its level of the source — `x, y >= 0` and the
/// 64 bytes from column `x` of each row `y .. y + taps + span` are inside a plane of
/// `(src.0 >> level) × (src.1 >> level)` bytes. [`window`] makes only such groups, and
/// [`Packed::share_lanes`] keeps only groups whose lanes are unchanged.
#[derive(Debug, Clone, Default)]
pub(crate) struct Packed {
    width: usize,
    per_row: usize,
    /// The source's size and the kernel's taps the windows were checked against.
    src: (u32, u32),
    taps: usize,
    groups: Vec<Group>,
    /// [`GROUP`] lanes per group (those of explicit groups unused), perhaps shared with other
    /// tables of the same size.
    lanes: Arc<Vec<u32>>,
    explicit: Vec<Entry>,
}

impl PartialEq for Packed {
    fn eq(&self, other: &Self) -> bool {
        if (self.width, self.per_row, self.groups.len()) != (other.width, other.per_row, other.groups.len()) {
            return false;
        }
        let (mut a, mut b) = (vec![Entry::default(); self.width], vec![Entry::default(); self.width]);
        (0..self.groups.len() / self.per_row.max(1)).all(|j| {
            self.row_entries(j, &mut a);
            other.row_entries(j, &mut b);
            a == b
        })
    }
}

impl Eq for Packed {}

/// Least share of a table's window groups whose lanes must match another table's for the two
/// to share lanes (the rest become explicit).
const SHARE_AT_LEAST: f64 = 0.95;

/// What a window may span: `reach` columns for a lane's first tap (it reads `read` bytes
/// from there, all inside 64), rows for `taps` taps.
#[derive(Clone, Copy)]
pub(crate) struct Limits {
    taps: i64,
    reach: i64,
    src: (i64, i64),
}

/// Bytes each row read of the kernels touches from a pixel's first tap.
pub(crate) fn read_bytes(taps: usize) -> usize {
    if taps <= 4 {
        4
    } else {
        8
    }
}

/// Where a table's source is and how it is packed: the source's size, the kernel, and the
/// instruction set packing may use (the packed form is the same for every level).
#[derive(Clone, Copy)]
pub(crate) struct Packing {
    pub(crate) src: (u32, u32),
    pub(crate) interp: Interp,
    pub(crate) cpu: CpuLevel,
}

impl Packed {
    /// Packs `entries` (row-major, `width × height`) of a table.
    pub(crate) fn pack(entries: &[Entry], width: usize, height: usize, how: Packing) -> Packed {
        let fill = |j: usize, row: &mut [Entry]| {
            row.copy_from_slice(&entries[j * width..(j + 1) * width]);
            Some(())
        };
        Self::pack_rows(width, height, how, fill).unwrap_or_default()
    }

    /// Packs the rows that `fill(j, row)` writes (rows in parallel, each written once, so no
    /// table of full entries is ever held); `None` when `fill` refuses a row.
    pub(crate) fn pack_rows<F>(width: usize, height: usize, how: Packing, fill: F) -> Option<Packed>
    where
        F: Fn(usize, &mut [Entry]) -> Option<()> + Sync,
    {
        let Packing { src, interp, cpu } = how;
        let per_row = width.div_ceil(GROUP);
        let taps = interp.taps();
        let lim =
            Limits { taps: taps as i64, reach: (64 - read_bytes(taps)) as i64, src: (src.0 as i64, src.1 as i64) };
        let avx2 = cpu.clamped() >= CpuLevel::Avx2;
        let mut groups = vec![Group::default(); per_row * height];
        let mut lanes = vec![0u32; per_row * height * GROUP];
        // Rows in parallel, each with its own explicit entries; then the explicit indices are
        // made global.
        let explicit: Vec<Vec<Entry>> = groups
            .par_chunks_mut(per_row.max(1))
            .zip(lanes.par_chunks_mut((per_row * GROUP).max(1)))
            .enumerate()
            .map_init(
                || vec![Entry::default(); width],
                |row, (j, (groups, lanes))| {
                    fill(j, row)?;
                    let mut explicit = Vec::new();
                    pack_row_at(avx2, row, &lim, groups, lanes, &mut explicit);
                    Some(explicit)
                },
            )
            .collect::<Option<Vec<_>>>()?;
        let mut all = Vec::with_capacity(explicit.iter().map(Vec::len).sum());
        for (j, e) in explicit.into_iter().enumerate() {
            let base = (all.len() / GROUP) as u32;
            if base > 0 {
                for g in &mut groups[j * per_row..(j + 1) * per_row] {
                    if g.tag & EXPLICIT != 0 {
                        g.tag += base;
                    }
                }
            }
            all.extend_from_slice(&e);
        }
        Some(Packed { width, per_row, src, taps, groups, lanes: Arc::new(lanes), explicit: all })
    }

    /// Makes this table read `base`'s lanes when nearly all of its window groups have the same
    /// lanes as `base`'s group in the same place ([`SHARE_AT_LEAST`]); the window groups whose
    /// lanes differ become explicit, so every entry stays what it was. True when it now shares.
    pub(crate) fn share_lanes(&mut self, base: &Packed) -> bool {
        if (self.width, self.groups.len()) != (base.width, base.groups.len()) || Arc::ptr_eq(&self.lanes, &base.lanes) {
            return false;
        }
        fn lanes_of(p: &Packed, i: usize) -> &[u32] {
            &p.lanes[i * GROUP..(i + 1) * GROUP]
        }
        let window = |i: usize| self.groups[i].tag & EXPLICIT == 0;
        let windows = (0..self.groups.len()).filter(|&i| window(i)).count();
        let allowed = ((1.0 - SHARE_AT_LEAST) * windows as f64) as usize;
        // A sample first, so unrelated tables of the same size cost little to turn down.
        let sample: Vec<usize> = (0..self.groups.len()).step_by(61).filter(|&i| window(i)).collect();
        let sample_misses = sample.iter().filter(|&&i| lanes_of(self, i) != lanes_of(base, i)).count();
        if windows == 0 || sample_misses as f64 > (1.0 - SHARE_AT_LEAST) * sample.len() as f64 {
            return false;
        }
        let differ: Vec<usize> =
            (0..self.groups.len()).filter(|&i| window(i) && lanes_of(self, i) != lanes_of(base, i)).collect();
        if differ.len() > allowed {
            return false;
        }
        for i in differ {
            let (j, k) = (i / self.per_row, i % self.per_row);
            let n = (self.width - k * GROUP).min(GROUP);
            let GroupKind::Window { x, y, level, lanes, .. } = self.group(j, k) else { continue };
            let mut entries = [Entry::BACKGROUND; GROUP];
            for (e, &l) in entries[..n].iter_mut().zip(lanes) {
                *e = unwindow(x, y, level, l);
            }
            self.groups[i] = Group { x: 0, y: 0, tag: EXPLICIT | (self.explicit.len() / GROUP) as u32 };
            self.explicit.extend_from_slice(&entries);
        }
        self.lanes = base.lanes.clone();
        true
    }

    /// True when the two tables read the same lanes.
    pub(crate) fn shares_lanes_with(&self, other: &Packed) -> bool {
        Arc::ptr_eq(&self.lanes, &other.lanes)
    }

    /// The source size and the taps per axis the windows lie inside of (see [`Packed`]).
    pub(crate) fn bounds(&self) -> ((u32, u32), usize) {
        (self.src, self.taps)
    }

    /// Output pixels per row.
    pub(crate) fn width(&self) -> usize {
        self.width
    }

    /// Groups per output row.
    pub(crate) fn per_row(&self) -> usize {
        self.per_row
    }

    /// Group `k` of output row `j`.
    pub(crate) fn group(&self, j: usize, k: usize) -> GroupKind<'_> {
        let i = j * self.per_row + k;
        let g = self.groups[i];
        if g.tag & EXPLICIT != 0 {
            let at = (g.tag & !EXPLICIT) as usize * GROUP;
            GroupKind::Explicit(&self.explicit[at..at + GROUP])
        } else {
            GroupKind::Window {
                x: g.x,
                y: g.y,
                level: g.tag as u8,
                span: (g.tag >> SPAN_SHIFT) as u8 & 3,
                lanes: &self.lanes[i * GROUP..(i + 1) * GROUP],
            }
        }
    }

    /// The entry of output pixel `i` (row-major), as it was packed.
    pub(crate) fn entry(&self, i: usize) -> Entry {
        let (j, c) = (i / self.width, i % self.width);
        match self.group(j, c / GROUP) {
            GroupKind::Explicit(e) => e[c % GROUP],
            GroupKind::Window { x, y, level, lanes, .. } => unwindow(x, y, level, lanes[c % GROUP]),
        }
    }

    /// The entries of output row `j` into `out` (`out.len()` is the table's width).
    pub(crate) fn row_entries(&self, j: usize, out: &mut [Entry]) {
        for (k, dst) in out.chunks_mut(GROUP).enumerate() {
            match self.group(j, k) {
                GroupKind::Explicit(e) => dst.copy_from_slice(&e[..dst.len()]),
                GroupKind::Window { x, y, level, lanes, .. } => {
                    for (d, &l) in dst.iter_mut().zip(lanes) {
                        *d = unwindow(x, y, level, l);
                    }
                }
            }
        }
    }

    /// Bytes held.
    pub(crate) fn bytes(&self) -> usize {
        self.groups.len() * std::mem::size_of::<Group>()
            + self.lanes.len() * 4
            + self.explicit.len() * std::mem::size_of::<Entry>()
    }

    /// Share of groups stored as windows.
    pub(crate) fn window_share(&self) -> f64 {
        let windows = self.groups.iter().filter(|g| g.tag & EXPLICIT == 0).count();
        windows as f64 / self.groups.len().max(1) as f64
    }
}

/// [`pack_row`], compiled for AVX2 when `avx2` (which the caller has lowered to what the CPU
/// has).
fn pack_row_at(
    avx2: bool,
    row: &[Entry],
    lim: &Limits,
    groups: &mut [Group],
    lanes: &mut [u32],
    explicit: &mut Vec<Entry>,
) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is true only when the CPU has AVX2 (see `pack_rows`).
        #[allow(unsafe_code)]
        unsafe {
            pack_row_avx2(row, lim, groups, lanes, explicit)
        };
        return;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = avx2;
    pack_row::<false>(row, lim, groups, lanes, explicit)
}

/// [`pack_row`] compiled for AVX2, with [`box16`] for the bounding boxes.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn pack_row_avx2(
    row: &[Entry],
    lim: &Limits,
    groups: &mut [Group],
    lanes: &mut [u32],
    explicit: &mut Vec<Entry>,
) {
    pack_row::<true>(row, lim, groups, lanes, explicit)
}

/// Packs one row's entries into its groups and lanes, explicit groups appended to `explicit`
/// (indices local to the row). Inlined where it is compiled (also for AVX2, in
/// [`pack_row_avx2`]).
#[inline(always)]
fn pack_row<const AVX2: bool>(
    row: &[Entry],
    lim: &Limits,
    groups: &mut [Group],
    lanes: &mut [u32],
    explicit: &mut Vec<Entry>,
) {
    for (k, chunk) in row.chunks(GROUP).enumerate() {
        groups[k] = match window::<AVX2>(chunk, lim, &mut lanes[k * GROUP..(k + 1) * GROUP]) {
            Some(g) => g,
            None => {
                let index = (explicit.len() / GROUP) as u32;
                explicit.extend_from_slice(chunk);
                explicit.resize(explicit.len() + GROUP - chunk.len(), Entry::BACKGROUND);
                Group { x: 0, y: 0, tag: EXPLICIT | index }
            }
        };
    }
}

fn unwindow(x: i16, y: i16, level: u8, lane: u32) -> Entry {
    Entry {
        x: x.wrapping_add((lane & 0xFF) as i16),
        y: y.wrapping_add((lane >> 24) as i16),
        fx: (lane >> 8) as u8,
        fy: (lane >> 16) as u8,
        kind: Kind::Interior as u8,
        level,
    }
}

/// Whether every entry is interior at `level`, and the box of their first taps, as
/// (plain, x0, x1, y0, y1).
fn bounding_box(chunk: &[Entry], level: u8) -> (bool, i16, i16, i16, i16) {
    let (mut plain, mut x0, mut y0, mut x1, mut y1) = (true, i16::MAX, i16::MAX, i16::MIN, i16::MIN);
    for e in chunk {
        plain &= e.kind == Kind::Interior as u8 && e.level == level;
        x0 = x0.min(e.x);
        x1 = x1.max(e.x);
        y0 = y0.min(e.y);
        y1 = y1.max(e.y);
    }
    (plain, x0, x1, y0, y1)
}

/// [`bounding_box`] of sixteen entries in AVX2.
///
/// # Safety
/// Only to be inlined into a function compiled for AVX2 (on a CPU that has it);
/// `chunk.len() == 16`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(unsafe_code)]
unsafe fn box16(chunk: &[Entry], level: u8) -> (bool, i16, i16, i16, i16) {
    use std::arch::x86_64::*;
    debug_assert_eq!(chunk.len(), 16);
    // Each entry is four 16-bit words: x, y, fx | fy << 8, kind | level << 8.
    let p = chunk.as_ptr() as *const __m256i;
    // SAFETY: sixteen entries of 8 bytes (`Entry` is `repr(C)`, plain integers) are four
    // unaligned 32-byte loads, all inside `chunk`.
    let v = unsafe {
        [
            _mm256_loadu_si256(p),
            _mm256_loadu_si256(p.add(1)),
            _mm256_loadu_si256(p.add(2)),
            _mm256_loadu_si256(p.add(3)),
        ]
    };
    let lo = _mm256_min_epi16(_mm256_min_epi16(v[0], v[1]), _mm256_min_epi16(v[2], v[3]));
    let hi = _mm256_max_epi16(_mm256_max_epi16(v[0], v[1]), _mm256_max_epi16(v[2], v[3]));
    // Across the four entries of a register: swap 64-bit halves, then 128-bit halves.
    let lo = _mm256_min_epi16(lo, _mm256_permute4x64_epi64::<0b10_11_00_01>(lo));
    let lo = _mm256_min_epi16(lo, _mm256_permute4x64_epi64::<0b01_00_11_10>(lo));
    let hi = _mm256_max_epi16(hi, _mm256_permute4x64_epi64::<0b10_11_00_01>(hi));
    let hi = _mm256_max_epi16(hi, _mm256_permute4x64_epi64::<0b01_00_11_10>(hi));
    let (l, h) = (_mm256_extract_epi64::<0>(lo) as u64, _mm256_extract_epi64::<0>(hi) as u64);
    // Word 3 must be exactly `level << 8` (kind interior) in every entry.
    let want = _mm256_set1_epi64x(((level as i64) << 8) << 48);
    let mask = _mm256_set1_epi64x(-1i64 << 48);
    let same = |x: __m256i| _mm256_cmpeq_epi64(_mm256_and_si256(x, mask), want);
    let all = _mm256_and_si256(_mm256_and_si256(same(v[0]), same(v[1])), _mm256_and_si256(same(v[2]), same(v[3])));
    let plain = _mm256_movemask_epi8(all) == -1;
    (plain, l as i16, h as i16, (l >> 16) as i16, (h >> 16) as i16)
}

/// The window group of `chunk` (up to [`GROUP`] entries; `lanes` gets sixteen, the missing
/// ones repeating the last), or `None` when it must be explicit.
#[inline(always)]
fn window<const AVX2: bool>(chunk: &[Entry], lim: &Limits, lanes: &mut [u32]) -> Option<Group> {
    let level = chunk.first()?.level;
    // All interior at one level, and the bounding box.
    #[cfg(target_arch = "x86_64")]
    let (plain, x0, x1, y0, y1) = if AVX2 && chunk.len() == GROUP {
        // SAFETY: `AVX2` is true only inside `pack_row_avx2`, compiled for AVX2 and called
        // when the CPU has it; the chunk has sixteen entries, as `box16` needs.
        #[allow(unsafe_code)]
        unsafe {
            box16(chunk, level)
        }
    } else {
        bounding_box(chunk, level)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let (plain, x0, x1, y0, y1) = bounding_box(chunk, level);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let span = y1 as i64 - y0;
    if !plain || x1 as i64 - x0 > lim.reach || span > MAX_SPAN {
        return None;
    }
    // Every row the kernel loads — 64 bytes from the window's corner, in rows y0 .. y0 + taps
    // + span — must lie inside the level's plane.
    let (lw, lh) = (lim.src.0 >> level, lim.src.1 >> level);
    let rows = lim.taps + span;
    if x0 < 0 || y0 < 0 || (y0 + rows - 1) * lw + x0 + 64 > lw * lh {
        return None;
    }
    let (bx, by) = (x0 as i32, y0 as i32);
    let lane = |e: &Entry| {
        ((e.x as i32 - bx) as u32) | (e.fx as u32) << 8 | (e.fy as u32) << 16 | ((e.y as i32 - by) as u32) << 24
    };
    for (dst, e) in lanes.iter_mut().zip(chunk) {
        *dst = lane(e);
    }
    // Past the end of a row the last pixel repeats (its output is not stored).
    let last = lane(&chunk[chunk.len() - 1]);
    for dst in lanes.iter_mut().skip(chunk.len()) {
        *dst = last;
    }
    Some(Group { x: x0 as i16, y: y0 as i16, tag: level as u32 | (span as u32) << SPAN_SHIFT })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table of a view moving slowly through its source (most groups fit a window), with
    /// a few edges, background pixels and entries of another level scattered in.
    fn entries(w: usize, h: usize) -> Vec<Entry> {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        (0..w * h)
            .map(|k| {
                let (i, j, r) = (k % w, k / w, next());
                let mut e = Entry {
                    x: (i + j % 5) as i16,
                    y: (j / 2 + (i / 40) % 2) as i16,
                    fx: r as u8,
                    fy: (r >> 8) as u8,
                    kind: Kind::Interior as u8,
                    level: 0,
                };
                match (r >> 16) % 60 {
                    0 => e.kind = Kind::Edge as u8,
                    1 => e = Entry::BACKGROUND,
                    2 => (e.level, e.x, e.y) = (1, e.x / 2, e.y / 2),
                    _ => {}
                }
                e
            })
            .collect()
    }

    /// The AVX2 packing (bounding boxes in SIMD) gives exactly the scalar packing, group for
    /// group, and packing gives back every entry.
    #[test]
    fn packing_is_the_same_at_every_level_and_lossless() {
        let (w, h) = (203, 37);
        let es = entries(w, h);
        let how = |cpu| Packing { src: (301, 157), interp: Interp::Bicubic, cpu };
        let scalar = Packed::pack(&es, w, h, how(CpuLevel::Scalar));
        for cpu in CpuLevel::ALL {
            let p = Packed::pack(&es, w, h, how(cpu));
            assert_eq!(p.groups, scalar.groups, "{cpu}: groups");
            assert_eq!(p.lanes, scalar.lanes, "{cpu}: lanes");
            assert_eq!(p.explicit, scalar.explicit, "{cpu}: explicit entries");
        }
        for (i, e) in es.iter().enumerate() {
            assert_eq!(scalar.entry(i), *e, "entry {i}");
        }
        let share = scalar.window_share();
        assert!(share > 0.3 && share < 1.0, "both kinds of group should occur ({share})");
    }
}
