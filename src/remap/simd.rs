//! SIMD kernels for single-channel planes (the Y, U and V planes of video): AVX2, eight output
//! pixels at a time with gathers; AVX-512, sixteen with gathers; and AVX-512 VBMI, sixteen
//! from a packed table's windows ([`super::packed`]) with row loads and byte permutes. They
//! compute exactly the integer arithmetic of the scalar reference in `sampler.rs` — the same
//! products and sums, one rounding at the end — so their output is byte-identical to it
//! (tested on random tables and on real views). Groups that need bounds handling (edge taps,
//! background, blends; pyramid levels outside a window) fall back to the scalar code.

#![allow(unsafe_code)]

use super::entry::Entry;
use super::kernel::WeightTable;
use super::packed::{read_bytes, GroupKind, Packed, GROUP};
use super::sampler::Level;

/// Integer weights of one kernel as packed 16-bit pairs per phase: `pairs[phase * P + k]` holds
/// taps 2k (low half) and 2k + 1 (high half).
pub(crate) struct PairTable {
    pairs: Vec<i32>,
    per_phase: usize,
}

impl PairTable {
    /// The table for `interp`, made once per process.
    pub(crate) fn of(interp: super::kernel::Interp) -> &'static PairTable {
        static TABLES: [std::sync::OnceLock<PairTable>; 4] = [const { std::sync::OnceLock::new() }; 4];
        TABLES[interp as usize].get_or_init(|| PairTable::new(WeightTable::of(interp)))
    }

    pub(crate) fn new(w: &WeightTable) -> Self {
        let per_phase = w.taps.div_ceil(2);
        let mut pairs = Vec::with_capacity(256 * per_phase);
        for q in 0..256 {
            let ph = w.phase(q as u8);
            for k in 0..per_phase {
                let lo = ph[2 * k] as i16 as u16 as u32;
                let hi = ph.get(2 * k + 1).copied().unwrap_or(0) as i16 as u16 as u32;
                pairs.push((lo | (hi << 16)) as i32);
            }
        }
        Self { pairs, per_phase }
    }
}

/// True when the AVX2 kernels can run on this machine.
pub(crate) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Renders the interior, level-0 pixels of one row, eight at a time; returns a mask per
/// group of eight of the pixels it did not write (to be done by the scalar code), as a list
/// of starting indices.
///
/// # Safety
/// The caller must have checked [`available`]. `out.len() == entries.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn row<const N: usize>(
    entries: &[Entry],
    src: &Level<'_>,
    table: &PairTable,
    out: &mut [u8],
    fallback: &mut Vec<usize>,
) {
    use std::arch::x86_64::*;
    debug_assert_eq!(src.channels, 1);
    debug_assert_eq!(out.len(), entries.len());
    let data = src.data.as_ptr();
    let len = src.data.len() as i64;
    let stride = src.width as i32;
    // Bytes each row read touches beyond the first tap.
    let read = if N <= 4 { 4 } else { 8 };
    if len < (N as i64) * stride as i64 + read as i64 || len > i32::MAX as i64 {
        fallback.extend((0..entries.len()).step_by(8));
        return;
    }
    let last_ok = _mm256_set1_epi32((len - read as i64 - (N as i64 - 1) * stride as i64) as i32);
    let stride_v = _mm256_set1_epi32(stride);
    let idx = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
    let zero = _mm256_setzero_si256();
    let byte = _mm256_set1_epi32(0xFF);
    let mut i = 0;
    while i + 8 <= entries.len() {
        // SAFETY: i + 8 <= entries.len(); Entry is 8 plain bytes (repr(C)), so 64 bytes are readable.
        let p = entries.as_ptr().add(i) as *const __m256i;
        let a = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(p), idx);
        let b = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(p.add(1)), idx);
        let lo = _mm256_permute2x128_si256(a, b, 0x20);
        let hi = _mm256_permute2x128_si256(a, b, 0x31);
        let x = _mm256_srai_epi32(_mm256_slli_epi32(lo, 16), 16);
        let y = _mm256_srai_epi32(lo, 16);
        let off = _mm256_add_epi32(_mm256_mullo_epi32(y, stride_v), x);
        // Interior at level 0 (kind and level bytes zero) and every read inside the plane.
        let plain = _mm256_cmpeq_epi32(_mm256_srli_epi32(hi, 16), zero);
        let inside =
            _mm256_andnot_si256(_mm256_cmpgt_epi32(off, last_ok), _mm256_cmpgt_epi32(off, _mm256_set1_epi32(-1)));
        if _mm256_movemask_epi8(_mm256_and_si256(plain, inside)) != -1 {
            fallback.push(i);
            i += 8;
            continue;
        }
        let fx = _mm256_and_si256(hi, byte);
        let fy = _mm256_and_si256(_mm256_srli_epi32(hi, 8), byte);
        let base = data as *const i32;
        let res = if N == 1 {
            _mm256_and_si256(_mm256_i32gather_epi32::<1>(base, off), byte)
        } else if N == 2 {
            // Bilinear with the scalar code's weights 8(256 − f), 8f: identical to
            // ((p00(256−fx) + p01 fx)(256−fy) + (p10(256−fx) + p11 fx) fy + 2¹⁵) >> 16.
            let top = _mm256_i32gather_epi32::<1>(base, off);
            let bot = _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(off, stride_v));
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
        } else {
            // 4 or 6 taps: pixel pairs times weight pairs with madd, then the vertical sum.
            let pairs = table.pairs.as_ptr();
            let pp = _mm256_set1_epi32(table.per_phase as i32);
            let wxi = _mm256_mullo_epi32(fx, pp);
            let wyi = _mm256_mullo_epi32(fy, pp);
            // bytes b0 b1 b2 b3 of each lane -> 16-bit pairs (b0, b1) and (b2, b3), by shuffles.
            let lo_pair = _mm256_setr_epi8(
                0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13, -1, 0, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12,
                -1, 13, -1,
            );
            let hi_pair = _mm256_setr_epi8(
                2, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1, 14, -1, 15, -1, 2, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1,
                14, -1, 15, -1,
            );
            let spread = |g: __m256i| (_mm256_shuffle_epi8(g, lo_pair), _mm256_shuffle_epi8(g, hi_pair));
            let mut wxp = [zero; 3];
            let mut wyp = [zero; 3];
            for k in 0..table.per_phase {
                let kk = _mm256_set1_epi32(k as i32);
                wxp[k] = _mm256_i32gather_epi32::<4>(pairs, _mm256_add_epi32(wxi, kk));
                wyp[k] = _mm256_i32gather_epi32::<4>(pairs, _mm256_add_epi32(wyi, kk));
            }
            let mut acc = zero;
            for r in 0..N {
                let roff = _mm256_add_epi32(off, _mm256_mullo_epi32(_mm256_set1_epi32(r as i32), stride_v));
                let g0 = _mm256_i32gather_epi32::<1>(base, roff);
                let (p01, p23) = spread(g0);
                let mut h = _mm256_add_epi32(_mm256_madd_epi16(p01, wxp[0]), _mm256_madd_epi16(p23, wxp[1]));
                if N == 6 {
                    let g1 = _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(roff, _mm256_set1_epi32(4)));
                    let (p45, _) = spread(g1);
                    h = _mm256_add_epi32(h, _mm256_madd_epi16(p45, wxp[2]));
                }
                // The row's vertical weight: the low or high half of its pair, sign-extended.
                let pair = wyp[r / 2];
                let wy = if r % 2 == 0 {
                    _mm256_srai_epi32(_mm256_slli_epi32(pair, 16), 16)
                } else {
                    _mm256_srai_epi32(pair, 16)
                };
                acc = _mm256_add_epi32(acc, _mm256_mullo_epi32(h, wy));
            }
            let rounded = _mm256_srai_epi32(_mm256_add_epi32(acc, _mm256_set1_epi32(1 << 21)), 22);
            _mm256_min_epi32(_mm256_max_epi32(rounded, zero), byte)
        };
        // Eight u32 lanes (each 0..=255) to eight bytes.
        let w16 = _mm256_packus_epi32(res, res);
        let w8 = _mm256_packus_epi16(w16, w16);
        let lo4 = _mm256_extract_epi32::<0>(w8) as u32;
        let hi4 = _mm256_extract_epi32::<4>(w8) as u32;
        let bytes = (lo4 as u64) | ((hi4 as u64) << 32);
        out[i..i + 8].copy_from_slice(&bytes.to_le_bytes());
        i += 8;
    }
    if i < entries.len() {
        fallback.push(i);
    }
}

/// A fallback entry with this bit is one pixel (the low bits its index), not a span of eight.
pub(crate) const ONE_PIXEL: usize = 1 << (usize::BITS - 1);

/// True when the AVX-512 kernels can run (AVX-512 F and BW).
pub(crate) fn available_512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// True when the AVX-512 VBMI byte permutes are there too.
pub(crate) fn available_vbmi() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        available_512() && std::is_x86_feature_detected!("avx512vbmi")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The weights of sixteen lanes for an `$n`-tap kernel from their phases `$fx`, `$fy`: the
/// phases themselves for one and two taps, gathered 16-bit pairs (x, y) for more.
#[cfg(target_arch = "x86_64")]
macro_rules! weights16 {
    ($n:expr, $fx:expr, $fy:expr, $table:expr) => {{
        let (fx, fy, table) = ($fx, $fy, $table);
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
                let lo = _mm512_i32gather_epi64::<4>(_mm512_castsi512_si256(idx), pairs as *const i64);
                let hi = _mm512_i32gather_epi64::<4>(_mm512_extracti64x4_epi64::<1>(idx), pairs as *const i64);
                (_mm512_permutex2var_epi32(lo, even, hi), _mm512_permutex2var_epi32(lo, odd, hi))
            };
            (wxp[0], wxp[1]) = both(wxi);
            (wyp[0], wyp[1]) = both(wyi);
            if $n > 4 {
                let two = _mm512_set1_epi32(2);
                wxp[2] = _mm512_i32gather_epi32::<4>(_mm512_add_epi32(wxi, two), pairs);
                wyp[2] = _mm512_i32gather_epi32::<4>(_mm512_add_epi32(wyi, two), pairs);
            }
        }
        (fx, fy, wxp, wyp)
    }};
}

/// Sixteen output values (u32 lanes, 0..=255) of an `$n`-tap kernel, from `$fetch(r, skip)`
/// — the four bytes from each lane's first tap in tap row `r`, `skip` bytes further — and the
/// lanes' weights from [`weights16`]. The scalar reference's arithmetic: the same products and
/// sums, one rounding at the end. Expanded inside the AVX-512 kernels (so compiled for them).
#[cfg(target_arch = "x86_64")]
macro_rules! apply16 {
    ($n:expr, $fetch:expr, $w:expr) => {{
        let (fx, fy, wxp, wyp) = $w;
        let zero = _mm512_setzero_si512();
        let byte = _mm512_set1_epi32(0xFF);
        let lo_pair_128 = [0i8, -1, 1, -1, 4, -1, 5, -1, 8, -1, 9, -1, 12, -1, 13, -1];
        let hi_pair_128 = [2i8, -1, 3, -1, 6, -1, 7, -1, 10, -1, 11, -1, 14, -1, 15, -1];
        let lo_pair = _mm512_broadcast_i32x4(_mm_loadu_si128(lo_pair_128.as_ptr() as *const __m128i));
        let hi_pair = _mm512_broadcast_i32x4(_mm_loadu_si128(hi_pair_128.as_ptr() as *const __m128i));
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

/// The AVX-512 version of [`row`]: sixteen output pixels per step with gathers, the same
/// arithmetic. A group with some pixels that need bounds handling renders the others and
/// leaves those one by one (`ONE_PIXEL` entries in `fallback`).
///
/// # Safety
/// The caller must have checked [`available_512`]. `out.len() == entries.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
pub(crate) unsafe fn row512<const N: usize>(
    entries: &[Entry],
    src: &Level<'_>,
    table: &PairTable,
    out: &mut [u8],
    fallback: &mut Vec<usize>,
) {
    use std::arch::x86_64::*;
    debug_assert_eq!(src.channels, 1);
    let data = src.data.as_ptr();
    let len = src.data.len() as i64;
    let stride = src.width as i32;
    let read = read_bytes(N) as i64;
    if len < (N as i64) * stride as i64 + read || len > i32::MAX as i64 {
        fallback.extend((0..entries.len()).step_by(8));
        return;
    }
    let last_ok = _mm512_set1_epi32((len - read - (N as i64 - 1) * stride as i64) as i32);
    let stride_v = _mm512_set1_epi32(stride);
    // Entries are (lo, hi) u32 pairs: even lanes lo, odd lanes hi.
    let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let zero = _mm512_setzero_si512();
    let byte = _mm512_set1_epi32(0xFF);
    let base = data as *const i32;
    let mut i = 0;
    while i + 16 <= entries.len() {
        // SAFETY: i + 16 <= entries.len(); 16 entries are 128 readable bytes.
        let p = entries.as_ptr().add(i) as *const __m512i;
        let a = _mm512_loadu_si512(p);
        let b = _mm512_loadu_si512(p.add(1));
        let lo = _mm512_permutex2var_epi32(a, even, b);
        let hi = _mm512_permutex2var_epi32(a, odd, b);
        let x = _mm512_srai_epi32(_mm512_slli_epi32(lo, 16), 16);
        let y = _mm512_srai_epi32(lo, 16);
        let off = _mm512_add_epi32(_mm512_mullo_epi32(y, stride_v), x);
        let plain = _mm512_cmpeq_epi32_mask(_mm512_srli_epi32(hi, 16), zero);
        let inside = _mm512_cmple_epi32_mask(off, last_ok) & _mm512_cmpge_epi32_mask(off, zero);
        // Lanes that need bounds handling (an edge, the background, a blend, a pyramid level)
        // go to the scalar code one by one; the others are gathered (only they: the mask keeps
        // every read inside the plane) and stored.
        let good = plain & inside;
        if good == 0 {
            fallback.push(i);
            fallback.push(i + 8);
            i += 16;
            continue;
        }
        let mut bad = !good;
        while bad != 0 {
            fallback.push((i + bad.trailing_zeros() as usize) | ONE_PIXEL);
            bad &= bad - 1;
        }
        // Tap row r of every lane, gathered: the four bytes from its first tap (plus `skip`).
        let fetch = |r: usize, skip: i32| -> __m512i {
            let roff = _mm512_add_epi32(off, _mm512_mullo_epi32(_mm512_set1_epi32(r as i32), stride_v));
            _mm512_mask_i32gather_epi32::<1>(zero, good, _mm512_add_epi32(roff, _mm512_set1_epi32(skip)), base)
        };
        let fx = _mm512_and_si512(hi, byte);
        let fy = _mm512_and_si512(_mm512_srli_epi32(hi, 8), byte);
        let res = apply16!(N, fetch, weights16!(N, fx, fy, table));
        // Sixteen lanes (each 0..=255) to sixteen bytes.
        let bytes = _mm512_cvtepi32_epi8(res);
        _mm_mask_storeu_epi8(out.as_mut_ptr().add(i) as *mut i8, good, bytes);
        i += 16;
    }
    if i < entries.len() {
        // The remainder: eight at a time with AVX2, then the scalar code.
        let mark = fallback.len();
        row::<N>(&entries[i..], src, table, &mut out[i..], fallback);
        for f in &mut fallback[mark..] {
            *f += i;
        }
    }
}

/// Renders output row `j` of a packed table with AVX-512 VBMI into one or more planes of the
/// same size (the U and V planes share a table): a window group ([`super::packed`]) loads the
/// rows of its window once and picks each pixel's bytes with a byte permute — no gathers —
/// its lanes and weights read once for all the planes; an explicit group goes through
/// [`row512`]. The bytes read are the same as the gathers', so the output is too. Returns in
/// `fallbacks[p]` what of plane `p` the scalar code must do (see [`row512`]).
///
/// # Safety
/// The caller must have checked [`available_vbmi`], that each `levels[p]` is a pyramid of the
/// table's source (level `l` is `(src_width >> l) × (src_height >> l)`, one channel, rows
/// packed) and that each `outs[p]` is row `j` (its length is the table's width); `levels`,
/// `outs` and `fallbacks` have the same length.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
pub(crate) unsafe fn row_packed<const N: usize, const P: usize>(
    packed: &Packed,
    j: usize,
    levels: [&[Level<'_>]; P],
    table: &PairTable,
    outs: &mut [&mut [u8]; P],
    fallbacks: &mut [Vec<usize>; P],
) {
    use std::arch::x86_64::*;
    let w = outs.first().map_or(0, |o| o.len());
    debug_assert!(outs.iter().all(|o| o.len() == w));
    // Byte 0 of each lane (the column in the window) to all four bytes, plus 0, 1, 2, 3.
    let spread_128 = [0i8, 0, 0, 0, 4, 4, 4, 4, 8, 8, 8, 8, 12, 12, 12, 12];
    let spread = _mm512_broadcast_i32x4(_mm_loadu_si128(spread_128.as_ptr() as *const __m128i));
    let bytes4 = _mm512_set1_epi32(0x0302_0100);
    let plus4 = _mm512_set1_epi32(0x0404_0404);
    let byte = _mm512_set1_epi32(0xFF);
    for k in 0..packed.per_row() {
        let at = k * GROUP;
        let n = (w - at).min(GROUP);
        match packed.group(j, k) {
            GroupKind::Explicit(e) => {
                for p in 0..P {
                    let fallback = &mut fallbacks[p];
                    let mark = fallback.len();
                    row512::<N>(&e[..n], &levels[p][0], table, &mut outs[p][at..at + n], fallback);
                    for f in &mut fallback[mark..] {
                        *f += at;
                    }
                }
            }
            GroupKind::Window { x, y, level, span, lanes } => {
                let v = _mm512_loadu_si512(lanes.as_ptr() as *const __m512i);
                let idx = _mm512_add_epi32(_mm512_shuffle_epi8(v, spread), bytes4);
                let idx4 = _mm512_add_epi32(idx, plus4);
                let dy = _mm512_srli_epi32(v, 24);
                let one_down = _mm512_cmpeq_epi32_mask(dy, _mm512_set1_epi32(1));
                let two_down = _mm512_cmpeq_epi32_mask(dy, _mm512_set1_epi32(2));
                let three_down = _mm512_cmpeq_epi32_mask(dy, _mm512_set1_epi32(3));
                let fx = _mm512_and_si512(_mm512_srli_epi32(v, 8), byte);
                let fy = _mm512_and_si512(_mm512_srli_epi32(v, 16), byte);
                let weights = weights16!(N, fx, fy, table);
                for p in 0..P {
                    let lv = &levels[p][level as usize];
                    let out = &mut outs[p];
                    let lw = lv.width as usize;
                    // SAFETY: packing checked that rows y .. y + N + span of 64 bytes from
                    // column x lie inside this level's plane.
                    let corner = lv.data.as_ptr().add(y as usize * lw + x as usize);
                    let row = |r: usize| _mm512_loadu_si512(corner.add(r * lw) as *const __m512i);
                    let fetch = |r: usize, skip: i32| -> __m512i {
                        let id = if skip == 0 { idx } else { idx4 };
                        let mut v = _mm512_permutexvar_epi8(id, row(r));
                        if span >= 1 {
                            v = _mm512_mask_blend_epi32(one_down, v, _mm512_permutexvar_epi8(id, row(r + 1)));
                        }
                        if span >= 2 {
                            v = _mm512_mask_blend_epi32(two_down, v, _mm512_permutexvar_epi8(id, row(r + 2)));
                        }
                        if span >= 3 {
                            v = _mm512_mask_blend_epi32(three_down, v, _mm512_permutexvar_epi8(id, row(r + 3)));
                        }
                        v
                    };
                    let res = apply16!(N, fetch, weights);
                    let bytes = _mm512_cvtepi32_epi8(res);
                    if n == GROUP {
                        _mm_storeu_si128(out.as_mut_ptr().add(at) as *mut __m128i, bytes);
                    } else {
                        _mm_mask_storeu_epi8(out.as_mut_ptr().add(at) as *mut i8, ((1u32 << n) - 1) as u16, bytes);
                    }
                }
            }
        }
    }
}
