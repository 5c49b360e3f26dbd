//! The AVX-512 VBMI kernel for single-channel planes: renders a row of a packed table
//! ([`crate::remap::packed`]) into one or more planes of the same size (the U and V planes
//! share a table). A window group loads the rows of its window once and picks each pixel's
//! bytes with a byte permute — no gathers — its lanes and weights read once for all the
//! planes; an explicit group goes through the AVX-512 kernel. The bytes read are the same as
//! the gathers', so the output is too: the scalar reference's (see [`super`]).
//!
//! Reads only inside the levels it is given: a packed table's windows lie inside the levels
//! of its source's size (packing checks each, see [`Packed`]), and the kernel checks once per
//! row that the levels have that size (levels of another size leave the whole row to the
//! scalar code). Writes only into the rows it is given.

#![allow(unsafe_code)]

use super::avx512::{apply16, weights16};
use super::{Level, PairTable, ONE_PIXEL};
use crate::remap::entry::Entry;
use crate::remap::packed::{GroupKind, Packed, GROUP};
use std::arch::x86_64::*;

/// Renders output row `j` of `packed` into `outs[p]` from `levels[p]`. Each `outs[p]` must
/// have the table's width and the levels must be a pyramid of the table's source (level `l`
/// is `(src_width >> l) × (src_height >> l)`, one channel, rows packed); if not, the whole
/// row is left to the scalar code. Appends to `fallbacks[p]` what of plane `p` the scalar code
/// must do (see [`super::avx512::row`]).
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
pub(crate) fn row<const N: usize, const P: usize>(
    packed: &Packed,
    j: usize,
    levels: [&[Level<'_>]; P],
    table: &PairTable,
    outs: &mut [&mut [u8]; P],
    fallbacks: &mut [Vec<usize>; P],
) {
    let w = packed.width();
    if !outs.iter().all(|o| o.len() == w) || !levels.iter().all(|lv| fits::<N>(packed, lv)) {
        for (f, o) in fallbacks.iter_mut().zip(outs.iter()) {
            f.extend((0..o.len()).step_by(8));
        }
        return;
    }
    for k in 0..packed.per_row() {
        // Groups start before the end of the row: at < w, and at + n <= w.
        let at = k * GROUP;
        let n = (w - at).min(GROUP);
        match packed.group(j, k) {
            GroupKind::Explicit(e) => explicit::<N, P>(&e[..n], at, levels, table, outs, fallbacks),
            GroupKind::Window { x, y, level, span, lanes } => {
                let g = Window { x, y, level, span, lanes, at, n };
                window::<N, P>(&g, levels, table, outs, fallbacks)
            }
        }
    }
}

/// True when every window of `packed` lies inside `levels` for an `N`-tap kernel: the levels
/// have the size the windows were checked against, for at least as many taps.
fn fits<const N: usize>(packed: &Packed, levels: &[Level<'_>]) -> bool {
    let ((sw, sh), taps) = packed.bounds();
    N <= taps
        && levels.iter().enumerate().all(|(l, p)| {
            p.width == sw >> l && p.height == sh >> l && p.data.len() >= p.width as usize * p.height as usize
        })
}

/// An explicit group's `entries`, output pixels `at..` of each plane, with the AVX-512 kernel.
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
#[inline]
fn explicit<const N: usize, const P: usize>(
    entries: &[Entry],
    at: usize,
    levels: [&[Level<'_>]; P],
    table: &PairTable,
    outs: &mut [&mut [u8]; P],
    fallbacks: &mut [Vec<usize>; P],
) {
    for p in 0..P {
        let fallback = &mut fallbacks[p];
        let mark = fallback.len();
        super::avx512::row::<N>(entries, &levels[p][0], table, &mut outs[p][at..at + entries.len()], fallback);
        for f in &mut fallback[mark..] {
            *f += at;
        }
    }
}

/// A window group of a row: the window's corner (`x`, `y`) in pyramid level `level`, the
/// rows below the first its first taps reach (`span`), its sixteen lanes; output pixels
/// `at..at + n`.
struct Window<'a> {
    x: i16,
    y: i16,
    level: u8,
    span: u8,
    lanes: &'a [u32],
    at: usize,
    n: usize,
}

impl Window<'_> {
    /// Every pixel of the group, to the scalar code.
    fn fall_back(&self, fallback: &mut Vec<usize>) {
        fallback.extend((self.at..self.at + self.n).map(|i| i | ONE_PIXEL));
    }
}

/// Renders a window group into every plane: its lanes and weights decoded once, then per
/// plane the window's rows loaded and each pixel's bytes permuted out of them. The caller
/// checked that the levels [`fits`] the table.
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
#[inline]
fn window<const N: usize, const P: usize>(
    g: &Window<'_>,
    levels: [&[Level<'_>]; P],
    table: &PairTable,
    outs: &mut [&mut [u8]; P],
    fallbacks: &mut [Vec<usize>; P],
) {
    let Ok(lanes) = <&[u32; GROUP]>::try_from(g.lanes) else {
        fallbacks.iter_mut().for_each(|f| g.fall_back(f));
        return;
    };
    let l = Lanes::of(lanes);
    let weights = weights16!(N, l.fx, l.fy, table);
    for p in 0..P {
        let lv = &levels[p][g.level as usize];
        let lw = lv.width as usize;
        let corner = g.y as usize * lw + g.x as usize;
        // SAFETY: the window lies inside a level of the source's size (the invariant of
        // `Packed`: x, y >= 0, and 64 bytes from column x of every row y .. y + taps + span
        // are inside it), `lv` has that size (`fits`) and N <= taps: the rows loaded, r + d
        // for r < N and d <= span, are inside `lv.data`.
        let row = |r: usize| unsafe { _mm512_loadu_si512(lv.data.as_ptr().add(corner + r * lw) as *const __m512i) };
        let fetch = |r: usize, skip: i32| -> __m512i {
            let id = if skip == 0 { l.idx } else { l.idx4 };
            let mut v = _mm512_permutexvar_epi8(id, row(r));
            if g.span >= 1 {
                v = _mm512_mask_blend_epi32(l.one_down, v, _mm512_permutexvar_epi8(id, row(r + 1)));
            }
            if g.span >= 2 {
                v = _mm512_mask_blend_epi32(l.two_down, v, _mm512_permutexvar_epi8(id, row(r + 2)));
            }
            if g.span >= 3 {
                v = _mm512_mask_blend_epi32(l.three_down, v, _mm512_permutexvar_epi8(id, row(r + 3)));
            }
            v
        };
        let res = apply16!(N, fetch, weights);
        // SAFETY: g.at + g.n <= the table's width, which `row` checked is `outs[p].len()`.
        unsafe { store16(outs[p].as_mut_ptr().add(g.at), g.n, res) };
    }
}

/// A window group's sixteen lanes `dx | fx << 8 | fy << 16 | dy << 24`, decoded.
struct Lanes {
    /// Bytes dx .. dx + 4 of a window row, per lane (the indices of a byte permute).
    idx: __m512i,
    /// Bytes dx + 4 .. dx + 8.
    idx4: __m512i,
    /// The lanes whose first tap is 1, 2 and 3 rows below the window's first row.
    one_down: __mmask16,
    two_down: __mmask16,
    three_down: __mmask16,
    fx: __m512i,
    fy: __m512i,
}

impl Lanes {
    #[target_feature(enable = "avx512f,avx512bw")]
    #[inline]
    fn of(lanes: &[u32; GROUP]) -> Lanes {
        // SAFETY: sixteen u32 lanes are one unaligned 64-byte load, inside `lanes`.
        let v = unsafe { _mm512_loadu_si512(lanes.as_ptr() as *const __m512i) };
        // Byte 0 of each lane (the column in the window) to all four bytes, plus 0, 1, 2, 3.
        let spread = _mm512_broadcast_i32x4(_mm_setr_epi8(0, 0, 0, 0, 4, 4, 4, 4, 8, 8, 8, 8, 12, 12, 12, 12));
        let idx = _mm512_add_epi32(_mm512_shuffle_epi8(v, spread), _mm512_set1_epi32(0x0302_0100));
        let idx4 = _mm512_add_epi32(idx, _mm512_set1_epi32(0x0404_0404));
        let dy = _mm512_srli_epi32(v, 24);
        let down = |d: i32| _mm512_cmpeq_epi32_mask(dy, _mm512_set1_epi32(d));
        let byte = _mm512_set1_epi32(0xFF);
        let fx = _mm512_and_si512(_mm512_srli_epi32(v, 8), byte);
        let fy = _mm512_and_si512(_mm512_srli_epi32(v, 16), byte);
        Lanes { idx, idx4, one_down: down(1), two_down: down(2), three_down: down(3), fx, fy }
    }
}

/// The first `n` of sixteen u32 lanes (each 0..=255) as bytes to `dst`.
///
/// # Safety
/// `n <= 16`, and `n` bytes from `dst` are writable.
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
unsafe fn store16(dst: *mut u8, n: usize, res: __m512i) {
    let bytes = _mm512_cvtepi32_epi8(res);
    if n == GROUP {
        // SAFETY: sixteen writable bytes (the caller's).
        unsafe { _mm_storeu_si128(dst as *mut __m128i, bytes) };
    } else {
        // SAFETY: the mask writes the first n < 16 bytes, which are writable (the caller's).
        unsafe { _mm_mask_storeu_epi8(dst as *mut i8, ((1u32 << n) - 1) as u16, bytes) };
    }
}
