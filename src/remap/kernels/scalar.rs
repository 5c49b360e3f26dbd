//! The scalar reference kernels: one output pixel at a time, any number of channels, every
//! kind of entry (interior taps read directly; edge taps wrapped or clamped; background). The
//! SIMD kernels are tested byte for byte against these.
//!
//! Portable, safe Rust with integer arithmetic only; never reads outside the level it is
//! given (interior entries' taps are checked when a table is made or read, and slicing is
//! bounds-checked anyway) and knows nothing of tables, packing or instruction sets.

use super::Level;
use crate::remap::entry::{Entry, Kind};
use crate::remap::kernel::{WeightTable, WEIGHT_BITS};

/// Renders `entries` into `row` (`C` bytes per entry) with `N`-tap kernels. Blend entries are
/// left as they are: their second sample lives in the table's blend list.
pub(crate) fn span<const C: usize, const N: usize>(
    levels: &[Level<'_>],
    entries: &[Entry],
    weights: &WeightTable,
    background: &[u8],
    wrap: bool,
    row: &mut [u8],
) {
    for (px, e) in row.chunks_exact_mut(C).zip(entries) {
        match e.kind() {
            Kind::Interior => px.copy_from_slice(&sample_interior::<C, N>(&levels[e.level as usize], e, weights)),
            Kind::Edge => px.copy_from_slice(&sample_edge::<C, N>(&levels[e.level as usize], e, weights, wrap)),
            Kind::Background => px.copy_from_slice(background),
            Kind::Blend => {}
        }
    }
}

/// One sample of entry `e`, whatever its kind says: the interior path when all taps are
/// inside its level, else the edge path (for the two samples of a blend).
#[inline]
pub(crate) fn sample_any<const C: usize, const N: usize>(
    levels: &[Level<'_>],
    e: &Entry,
    weights: &WeightTable,
    wrap: bool,
) -> [u8; C] {
    let p = &levels[e.level as usize];
    let (x, y) = (e.x as i64, e.y as i64);
    if x >= 0 && y >= 0 && x + N as i64 <= p.width as i64 && y + N as i64 <= p.height as i64 {
        sample_interior::<C, N>(p, e, weights)
    } else {
        sample_edge::<C, N>(p, e, weights, wrap)
    }
}

#[inline]
fn finish<const C: usize>(acc: [i32; C]) -> [u8; C] {
    let round = 1i32 << (2 * WEIGHT_BITS - 1);
    acc.map(|a| ((a + round) >> (2 * WEIGHT_BITS)).clamp(0, 255) as u8)
}

/// All taps inside the plane.
#[inline]
fn sample_interior<const C: usize, const N: usize>(p: &Level<'_>, e: &Entry, weights: &WeightTable) -> [u8; C] {
    let stride = p.stride();
    let wx = weights.phase(e.fx);
    let wy = weights.phase(e.fy);
    let base = e.y as usize * stride + e.x as usize * C;
    let mut acc = [0i32; C];
    for (ty, &wyv) in wy.iter().enumerate().take(N) {
        let row = &p.data[base + ty * stride..base + ty * stride + N * C];
        let mut h = [0i32; C];
        for (tx, &wxv) in wx.iter().enumerate().take(N) {
            for c in 0..C {
                h[c] += wxv * row[tx * C + c] as i32;
            }
        }
        for c in 0..C {
            acc[c] += wyv * h[c];
        }
    }
    finish(acc)
}

/// Taps beyond the plane wrap horizontally (`wrap`) or clamp, and always clamp vertically.
#[inline]
fn sample_edge<const C: usize, const N: usize>(p: &Level<'_>, e: &Entry, weights: &WeightTable, wrap: bool) -> [u8; C] {
    let (pw, ph) = (p.width as i64, p.height as i64);
    let stride = p.stride();
    let wx = weights.phase(e.fx);
    let wy = weights.phase(e.fy);
    let xs: [usize; N] = std::array::from_fn(|k| {
        let x = e.x as i64 + k as i64;
        (if wrap { x.rem_euclid(pw) } else { x.clamp(0, pw - 1) }) as usize
    });
    let mut acc = [0i32; C];
    for (ty, &wyv) in wy.iter().enumerate().take(N) {
        let y = (e.y as i64 + ty as i64).clamp(0, ph - 1) as usize;
        let row = &p.data[y * stride..(y + 1) * stride];
        let mut h = [0i32; C];
        for (tx, &wxv) in wx.iter().enumerate().take(N) {
            for c in 0..C {
                h[c] += wxv * row[xs[tx] * C + c] as i32;
            }
        }
        for c in 0..C {
            acc[c] += wyv * h[c];
        }
    }
    finish(acc)
}
