//! The AVX2 kernel for single-channel planes: eight output pixels at a time, the taps
//! gathered. The scalar reference's integer arithmetic exactly (see [`super`]).
//!
//! Reads only inside the level it is given (each gather's offsets are checked against
//! [`Level::last_first_tap`] first) and writes only into the row it is given; renders only
//! interior, level-0 pixels and leaves every other group of eight to the scalar code.

#![allow(unsafe_code)]

use super::{Level, PairTable};
use crate::remap::entry::Entry;
use std::arch::x86_64::*;

/// Renders the interior, level-0 pixels of one row (`out.len() == entries.len()`), eight at a
/// time; the groups of eight it did not write (to be done by the scalar code) are appended to
/// `fallback` as their first index, and so is the start of a remainder shorter than eight.
#[target_feature(enable = "avx2")]
pub(crate) fn row<const N: usize>(
    entries: &[Entry],
    src: &Level<'_>,
    table: &PairTable,
    out: &mut [u8],
    fallback: &mut Vec<usize>,
) {
    debug_assert_eq!(src.channels, 1);
    debug_assert_eq!(out.len(), entries.len());
    let Some(last) = src.last_first_tap(N) else {
        fallback.extend((0..entries.len()).step_by(8));
        return;
    };
    let last = _mm256_set1_epi32(last);
    let stride = _mm256_set1_epi32(src.width as i32);
    let (groups, _) = entries.as_chunks::<8>();
    let (outs, _) = out.as_chunks_mut::<8>();
    for (k, (group, dst)) in groups.iter().zip(outs).enumerate() {
        let (off, phases, plain) = decode8(group, stride, last);
        if !plain {
            fallback.push(8 * k);
            continue;
        }
        // SAFETY: `decode8` found every lane's first tap offset in 0..=`last`.
        let res = unsafe { sample8::<N>(src, off, phases, table) };
        *dst = bytes8(res).to_le_bytes();
    }
    let done = groups.len() * 8;
    if done < entries.len() {
        fallback.push(done);
    }
}

/// Eight entries as (first-tap byte offsets `y · stride + x`, phase words `fx | fy << 8 |
/// kind << 16 | level << 24`, whether all are interior at level 0 with offsets in
/// 0..=`last`).
#[target_feature(enable = "avx2")]
#[inline]
fn decode8(group: &[Entry; 8], stride: __m256i, last: __m256i) -> (__m256i, __m256i, bool) {
    let p = group.as_ptr() as *const __m256i;
    // SAFETY: eight entries of 8 bytes (`repr(C)`, plain integers) are two unaligned 32-byte
    // loads, both inside `group`.
    let (a, b) = unsafe { (_mm256_loadu_si256(p), _mm256_loadu_si256(p.add(1))) };
    // Entries are (lo, hi) u32 pairs: lo = x | y << 16, hi = the phase word.
    let idx = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
    let (a, b) = (_mm256_permutevar8x32_epi32(a, idx), _mm256_permutevar8x32_epi32(b, idx));
    let lo = _mm256_permute2x128_si256(a, b, 0x20);
    let hi = _mm256_permute2x128_si256(a, b, 0x31);
    let x = _mm256_srai_epi32(_mm256_slli_epi32(lo, 16), 16);
    let y = _mm256_srai_epi32(lo, 16);
    let off = _mm256_add_epi32(_mm256_mullo_epi32(y, stride), x);
    // Interior at level 0 (kind and level bytes zero) and every read inside the plane.
    let plain = _mm256_cmpeq_epi32(_mm256_srli_epi32(hi, 16), _mm256_setzero_si256());
    let inside = _mm256_andnot_si256(_mm256_cmpgt_epi32(off, last), _mm256_cmpgt_epi32(off, _mm256_set1_epi32(-1)));
    (off, hi, _mm256_movemask_epi8(_mm256_and_si256(plain, inside)) == -1)
}

/// Eight output values (u32 lanes, 0..=255) of an `N`-tap kernel.
///
/// # Safety
/// Every lane of `off` is in 0..=`src.last_first_tap(N)`, so every tap row's read lies
/// inside `src.data`.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn sample8<const N: usize>(src: &Level<'_>, off: __m256i, phases: __m256i, table: &PairTable) -> __m256i {
    let byte = _mm256_set1_epi32(0xFF);
    let fx = _mm256_and_si256(phases, byte);
    let fy = _mm256_and_si256(_mm256_srli_epi32(phases, 8), byte);
    let taps = Taps { base: src.data.as_ptr() as *const i32, off, stride: _mm256_set1_epi32(src.width as i32) };
    match N {
        // SAFETY: row 0, four bytes: within the caller's bounds on `off`.
        1 => _mm256_and_si256(unsafe { taps.row(0, 0) }, byte),
        // SAFETY: the caller's bounds on `off` are those `bilinear8` needs.
        2 => unsafe { bilinear8(&taps, fx, fy) },
        // SAFETY: the caller's bounds on `off` are those `taps8` needs.
        _ => unsafe { taps8::<N>(&taps, fx, fy, table) },
    }
}

/// Where eight pixels' taps are: the plane's bytes, first-tap offsets, the row stride.
struct Taps {
    base: *const i32,
    off: __m256i,
    stride: __m256i,
}

impl Taps {
    /// The four bytes from each lane's first tap in tap row `r`, `skip` bytes further.
    ///
    /// # Safety
    /// Those four bytes lie inside the plane for every lane: `r < N` and `skip + 4 <=
    /// read_bytes(N)` for offsets bounded by `last_first_tap(N)`.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn row(&self, r: i32, skip: i32) -> __m256i {
        let at = _mm256_add_epi32(self.off, _mm256_mullo_epi32(_mm256_set1_epi32(r), self.stride));
        // SAFETY: the caller's bounds.
        unsafe { _mm256_i32gather_epi32::<1>(self.base, _mm256_add_epi32(at, _mm256_set1_epi32(skip))) }
    }
}

/// Bilinear with the scalar code's weights 8(256 − f), 8f: identical to
/// ((p00(256−fx) + p01 fx)(256−fy) + (p10(256−fx) + p11 fx) fy + 2¹⁵) >> 16.
///
/// # Safety
/// `taps` may read two rows (see [`Taps::row`]).
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn bilinear8(taps: &Taps, fx: __m256i, fy: __m256i) -> __m256i {
    let byte = _mm256_set1_epi32(0xFF);
    // SAFETY: rows 0 and 1, four bytes each: the caller's bounds.
    let (top, bot) = unsafe { (taps.row(0, 0), taps.row(1, 0)) };
    let c256 = _mm256_set1_epi32(256);
    let wx0 = _mm256_sub_epi32(c256, fx);
    let wy0 = _mm256_sub_epi32(c256, fy);
    let h = |g: __m256i| {
        let p0 = _mm256_and_si256(g, byte);
        let p1 = _mm256_and_si256(_mm256_srli_epi32(g, 8), byte);
        _mm256_add_epi32(_mm256_mullo_epi32(p0, wx0), _mm256_mullo_epi32(p1, fx))
    };
    let r = _mm256_add_epi32(_mm256_mullo_epi32(h(top), wy0), _mm256_mullo_epi32(h(bot), fy));
    _mm256_srli_epi32(_mm256_add_epi32(r, _mm256_set1_epi32(1 << 15)), 16)
}

/// 4 or 6 taps: pixel pairs times weight pairs with madd, then the vertical sum, one
/// rounding at the end.
///
/// # Safety
/// `taps` may read `N` rows of `read_bytes(N)` bytes (see [`Taps::row`]).
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn taps8<const N: usize>(taps: &Taps, fx: __m256i, fy: __m256i, table: &PairTable) -> __m256i {
    let (wxp, wyp) = (weight_pairs8(fx, table), weight_pairs8(fy, table));
    let mut acc = _mm256_setzero_si256();
    for r in 0..N {
        // SAFETY: row r < N, bytes 0..4 of `read_bytes(N)`: the caller's bounds.
        let g0 = unsafe { taps.row(r as i32, 0) };
        let (p01, p23) = byte_pairs(g0);
        let mut h = _mm256_add_epi32(_mm256_madd_epi16(p01, wxp[0]), _mm256_madd_epi16(p23, wxp[1]));
        if N == 6 {
            // SAFETY: row r < N, bytes 4..8 of `read_bytes(6)` = 8: the caller's bounds.
            let (p45, _) = byte_pairs(unsafe { taps.row(r as i32, 4) });
            h = _mm256_add_epi32(h, _mm256_madd_epi16(p45, wxp[2]));
        }
        // The row's vertical weight: the low or high half of its pair, sign-extended.
        let pair = wyp[r / 2];
        let wy =
            if r % 2 == 0 { _mm256_srai_epi32(_mm256_slli_epi32(pair, 16), 16) } else { _mm256_srai_epi32(pair, 16) };
        acc = _mm256_add_epi32(acc, _mm256_mullo_epi32(h, wy));
    }
    let rounded = _mm256_srai_epi32(_mm256_add_epi32(acc, _mm256_set1_epi32(1 << 21)), 22);
    _mm256_min_epi32(_mm256_max_epi32(rounded, _mm256_setzero_si256()), _mm256_set1_epi32(0xFF))
}

/// The weight pairs of each lane's phase `f` (0..=255): `table.per_phase` of them.
#[target_feature(enable = "avx2")]
#[inline]
fn weight_pairs8(f: __m256i, table: &PairTable) -> [__m256i; 3] {
    let first = _mm256_mullo_epi32(f, _mm256_set1_epi32(table.per_phase as i32));
    let mut out = [_mm256_setzero_si256(); 3];
    for (k, w) in out.iter_mut().enumerate().take(table.per_phase) {
        let at = _mm256_add_epi32(first, _mm256_set1_epi32(k as i32));
        // SAFETY: phase · per_phase + k < 256 · per_phase = `table.pairs.len()` for phases in
        // 0..=255 (the lanes of `f` are bytes) and k < per_phase.
        *w = unsafe { _mm256_i32gather_epi32::<4>(table.pairs.as_ptr(), at) };
    }
    out
}

/// Bytes b0 b1 b2 b3 of each lane as the 16-bit pairs (b0, b1) and (b2, b3).
#[target_feature(enable = "avx2")]
#[inline]
fn byte_pairs(g: __m256i) -> (__m256i, __m256i) {
    let lo_pair = _mm256_setr_epi8(
        0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13, -1, 0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13,
        -1,
    );
    let hi_pair = _mm256_setr_epi8(
        2, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1, 14, -1, 15, -1, 2, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1, 14, -1,
        15, -1,
    );
    (_mm256_shuffle_epi8(g, lo_pair), _mm256_shuffle_epi8(g, hi_pair))
}

/// Eight u32 lanes (each 0..=255) to eight bytes.
#[target_feature(enable = "avx2")]
#[inline]
fn bytes8(res: __m256i) -> u64 {
    let w16 = _mm256_packus_epi32(res, res);
    let w8 = _mm256_packus_epi16(w16, w16);
    let lo4 = _mm256_extract_epi32::<0>(w8) as u32;
    let hi4 = _mm256_extract_epi32::<4>(w8) as u32;
    (lo4 as u64) | ((hi4 as u64) << 32)
}
