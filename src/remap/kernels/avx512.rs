//! The AVX-512 (F and BW) kernel for single-channel planes: sixteen output pixels at a time,
//! the taps gathered; and the arithmetic of sixteen lanes ([`weights16`], [`apply16`]) that
//! the VBMI kernel shares. The scalar reference's integer arithmetic exactly (see [`super`]).
//!
//! Reads only inside the level it is given (gathers are masked to the lanes whose offsets
//! were checked against [`Level::last_first_tap`]) and writes only into the row it is given;
//! lanes that need bounds handling are left to the scalar code one by one.

#![allow(unsafe_code)]

use super::{Level, PairTable, ONE_PIXEL};
use crate::remap::entry::Entry;
use std::arch::x86_64::*;

/// The weights of sixteen lanes for an `$n`-tap kernel from their phases `$fx`, `$fy` (u32
/// lanes, each 0..=255): the phases themselves for one and two taps, gathered 16-bit pairs
/// (x, y) for more. Expanded inside the AVX-512 kernels (so compiled for them).
macro_rules! weights16 {
    ($n:expr, $fx:expr, $fy:expr, $table:expr) => {{
        let (fx, fy, table): (__m512i, __m512i, &PairTable) = ($fx, $fy, $table);
        let zero = _mm512_setzero_si512();
        let mut wxp = [zero; 3];
        let mut wyp = [zero; 3];
        if $n > 2 {
            let pairs = table.pairs.as_ptr();
            // Index of a phase's first pair: phase × per_phase (2 or 3), by shift and add.
            debug_assert_eq!(table.per_phase, ($n as usize).div_ceil(2));
            let scaled = |f: __m512i| {
                let twice = _mm512_slli_epi32(f, 1);
                if $n > 4 {
                    _mm512_add_epi32(twice, f)
                } else {
                    twice
                }
            };
            let (wxi, wyi) = (scaled(fx), scaled(fy));
            // Pairs 0 and 1 of a phase are adjacent: one 8-byte gather element fetches both
            // (half the elements of two 4-byte gathers), then even and odd dwords are split.
            let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
            let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
            let both = |idx: __m512i| -> (__m512i, __m512i) {
                // SAFETY: for phases 0..=255, pairs phase · per_phase and the one after lie
                // within the table's 256 · per_phase pairs.
                let (lo, hi) = unsafe {
                    (
                        _mm512_i32gather_epi64::<4>(_mm512_castsi512_si256(idx), pairs as *const i64),
                        _mm512_i32gather_epi64::<4>(_mm512_extracti64x4_epi64::<1>(idx), pairs as *const i64),
                    )
                };
                (_mm512_permutex2var_epi32(lo, even, hi), _mm512_permutex2var_epi32(lo, odd, hi))
            };
            (wxp[0], wxp[1]) = both(wxi);
            (wyp[0], wyp[1]) = both(wyi);
            if $n > 4 {
                let two = _mm512_set1_epi32(2);
                // SAFETY: pair phase · 3 + 2 < 256 · 3, the table's length, for phases 0..=255.
                unsafe {
                    wxp[2] = _mm512_i32gather_epi32::<4>(_mm512_add_epi32(wxi, two), pairs);
                    wyp[2] = _mm512_i32gather_epi32::<4>(_mm512_add_epi32(wyi, two), pairs);
                }
            }
        }
        (fx, fy, wxp, wyp)
    }};
}

/// Sixteen output values (u32 lanes, 0..=255) of an `$n`-tap kernel, from `$fetch(r, skip)`
/// — the four bytes from each lane's first tap in tap row `r`, `skip` bytes further — and the
/// lanes' weights from [`weights16`]. The scalar reference's arithmetic: the same products and
/// sums, one rounding at the end. Expanded inside the AVX-512 kernels (so compiled for them).
macro_rules! apply16 {
    ($n:expr, $fetch:expr, $w:expr) => {{
        let (fx, fy, wxp, wyp) = $w;
        let zero = _mm512_setzero_si512();
        let byte = _mm512_set1_epi32(0xFF);
        let lo_pair = _mm512_broadcast_i32x4(_mm_setr_epi8(0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13, -1));
        let hi_pair = _mm512_broadcast_i32x4(_mm_setr_epi8(2, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1, 14, -1, 15, -1));
        if $n == 1 {
            _mm512_and_si512($fetch(0, 0), byte)
        } else if $n == 2 {
            let top = $fetch(0, 0);
            let bot = $fetch(1, 0);
            let c256 = _mm512_set1_epi32(256);
            // (256 − f) | f << 16 as 16-bit pairs, times pixel pairs (p0 | p1 << 16): madd.
            let wx = _mm512_or_si512(_mm512_sub_epi32(c256, fx), _mm512_slli_epi32(fx, 16));
            let h = |g: __m512i| _mm512_madd_epi16(_mm512_shuffle_epi8(g, lo_pair), wx);
            // top·(256 − fy) + bottom·fy, as top·256 + (bottom − top)·fy: one multiply.
            let (t, b) = (h(top), h(bot));
            let r = _mm512_add_epi32(_mm512_slli_epi32(t, 8), _mm512_mullo_epi32(_mm512_sub_epi32(b, t), fy));
            _mm512_srli_epi32(_mm512_add_epi32(r, _mm512_set1_epi32(1 << 15)), 16)
        } else {
            let mut acc = zero;
            for r in 0..$n {
                let g0 = $fetch(r, 0);
                let mut h = _mm512_add_epi32(
                    _mm512_madd_epi16(_mm512_shuffle_epi8(g0, lo_pair), wxp[0]),
                    _mm512_madd_epi16(_mm512_shuffle_epi8(g0, hi_pair), wxp[1]),
                );
                if $n == 6 {
                    let g1 = $fetch(r, 4);
                    h = _mm512_add_epi32(h, _mm512_madd_epi16(_mm512_shuffle_epi8(g1, lo_pair), wxp[2]));
                }
                let pair = wyp[r / 2];
                let wy = if r % 2 == 0 {
                    _mm512_srai_epi32(_mm512_slli_epi32(pair, 16), 16)
                } else {
                    _mm512_srai_epi32(pair, 16)
                };
                acc = _mm512_add_epi32(acc, _mm512_mullo_epi32(h, wy));
            }
            let rounded = _mm512_srai_epi32(_mm512_add_epi32(acc, _mm512_set1_epi32(1 << 21)), 22);
            _mm512_min_epi32(_mm512_max_epi32(rounded, zero), byte)
        }
    }};
}

pub(super) use {apply16, weights16};

/// The AVX-512 version of [`super::avx2::row`] (`out.len() == entries.len()`): sixteen output
/// pixels per step with gathers, the same arithmetic. A group with some pixels that need
/// bounds handling renders the others and leaves those one by one (`ONE_PIXEL` entries in
/// `fallback`); a remainder shorter than sixteen goes to the AVX2 kernel.
#[target_feature(enable = "avx512f,avx512bw")]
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
    let (last, stride) = (_mm512_set1_epi32(last), _mm512_set1_epi32(src.width as i32));
    let (base, zero, byte) = (src.data.as_ptr() as *const i32, _mm512_setzero_si512(), _mm512_set1_epi32(0xFF));
    let (groups, _) = entries.as_chunks::<16>();
    let (outs, _) = out.as_chunks_mut::<16>();
    for (k, (group, dst)) in groups.iter().zip(outs).enumerate() {
        let (i, (off, hi, good)) = (16 * k, decode16(group, stride, last));
        if good == 0 {
            fallback.extend([i, i + 8]);
            continue;
        }
        let mut bad = !good;
        while bad != 0 {
            fallback.push((i + bad.trailing_zeros() as usize) | ONE_PIXEL);
            bad &= bad - 1;
        }
        // Tap row r of every good lane, gathered: the four bytes from its first tap (plus `skip`).
        let fetch = |r: usize, skip: i32| -> __m512i {
            let at = _mm512_add_epi32(off, _mm512_mullo_epi32(_mm512_set1_epi32(r as i32), stride));
            // SAFETY: only the lanes of `good` are read, whose first taps `decode16` found in
            // 0..=`last`; r < N and skip + 4 <= read_bytes(N), so each read is inside the plane.
            unsafe { _mm512_mask_i32gather_epi32::<1>(zero, good, _mm512_add_epi32(at, _mm512_set1_epi32(skip)), base) }
        };
        let fx = _mm512_and_si512(hi, byte);
        let fy = _mm512_and_si512(_mm512_srli_epi32(hi, 8), byte);
        let res = apply16!(N, fetch, weights16!(N, fx, fy, table));
        // SAFETY: `dst` is sixteen bytes; the mask writes those of the good lanes.
        unsafe { _mm_mask_storeu_epi8(dst.as_mut_ptr() as *mut i8, good, _mm512_cvtepi32_epi8(res)) };
    }
    let done = groups.len() * 16;
    if done < entries.len() {
        let mark = fallback.len();
        super::avx2::row::<N>(&entries[done..], src, table, &mut out[done..], fallback);
        for f in &mut fallback[mark..] {
            *f += done;
        }
    }
}

/// Sixteen entries as (first-tap byte offsets `y · stride + x`, phase words `fx | fy << 8 |
/// kind << 16 | level << 24`, the mask of lanes interior at level 0 with offsets in
/// 0..=`last`).
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn decode16(group: &[Entry; 16], stride: __m512i, last: __m512i) -> (__m512i, __m512i, __mmask16) {
    let p = group.as_ptr() as *const __m512i;
    // SAFETY: sixteen entries of 8 bytes (`repr(C)`, plain integers) are two unaligned 64-byte
    // loads, both inside `group`.
    let (a, b) = unsafe { (_mm512_loadu_si512(p), _mm512_loadu_si512(p.add(1))) };
    // Entries are (lo, hi) u32 pairs: even lanes lo = x | y << 16, odd lanes hi = phases.
    let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let lo = _mm512_permutex2var_epi32(a, even, b);
    let hi = _mm512_permutex2var_epi32(a, odd, b);
    let x = _mm512_srai_epi32(_mm512_slli_epi32(lo, 16), 16);
    let y = _mm512_srai_epi32(lo, 16);
    let off = _mm512_add_epi32(_mm512_mullo_epi32(y, stride), x);
    let zero = _mm512_setzero_si512();
    let plain = _mm512_cmpeq_epi32_mask(_mm512_srli_epi32(hi, 16), zero);
    let inside = _mm512_cmple_epi32_mask(off, last) & _mm512_cmpge_epi32_mask(off, zero);
    (off, hi, plain & inside)
}
