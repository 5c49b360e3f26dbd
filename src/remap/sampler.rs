//! Applies a remap table to a plane: the per-frame work. Integer arithmetic only, each output
//! pixel computed independently of the others, so the bytes do not depend on the thread count.

use super::entry::{Entry, Kind};
use super::kernel::{Interp, WeightTable, WEIGHT_BITS};
use super::lut::Lut;
use super::plane::Plane;
use crate::error::{Error, Result};
use rayon::prelude::*;

/// A source and its antialiasing pyramid: `levels[0]` is the source itself.
pub struct Pyramid<'a> {
    levels: Vec<std::borrow::Cow<'a, Plane>>,
}

impl<'a> Pyramid<'a> {
    /// The source with `extra` halved levels above it (as many as a table asks for).
    pub fn new(source: &'a Plane, extra: u8) -> Self {
        let mut levels = vec![std::borrow::Cow::Borrowed(source)];
        for _ in 0..extra {
            let next = levels.last().map(|p| p.half());
            if let Some(p) = next {
                levels.push(std::borrow::Cow::Owned(p));
            }
        }
        Self { levels }
    }

    /// Level `l` (0 = the source).
    pub fn level(&self, l: u8) -> &Plane {
        &self.levels[l as usize]
    }

    /// Number of levels above the source.
    pub fn extra(&self) -> u8 {
        (self.levels.len() - 1) as u8
    }
}

/// A pyramid level's bytes, reached once per remap rather than once per pixel (a plane's
/// bytes may be shared with the decoder, and reaching them is a call).
#[derive(Clone, Copy)]
pub(crate) struct Level<'a> {
    pub(crate) data: &'a [u8],
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) channels: u8,
}

impl<'a> Level<'a> {
    fn of(p: &'a Plane) -> Self {
        Self { data: &p.data, width: p.width, height: p.height, channels: p.channels }
    }

    fn stride(&self) -> usize {
        self.width as usize * self.channels as usize
    }
}

/// Checks that `pyramid` is what `lut` was built for and `background` has its channels.
fn check(lut: &Lut, pyramid: &Pyramid<'_>, background: &[u8]) -> Result<()> {
    let src = pyramid.level(0);
    if src.width != lut.src_width || src.height != lut.src_height {
        return Err(Error::Unsupported(format!(
            "frame is {}x{} but the remap table was built for {}x{}",
            src.width, src.height, lut.src_width, lut.src_height
        )));
    }
    if pyramid.extra() < lut.levels {
        return Err(Error::Unsupported(format!(
            "remap table needs {} pyramid levels, {} given",
            lut.levels,
            pyramid.extra()
        )));
    }
    if background.len() != src.channels as usize {
        return Err(Error::Unsupported(format!(
            "background has {} channels, the frame {}",
            background.len(),
            src.channels
        )));
    }
    Ok(())
}

/// Renders `lut`'s view of `pyramid` into a new plane; `background` has one value per channel.
pub fn remap(lut: &Lut, pyramid: &Pyramid<'_>, background: &[u8]) -> Result<Plane> {
    check(lut, pyramid, background)?;
    let src = pyramid.level(0);
    // Every pixel is written below (background pixels too): no fill first.
    let mut out = Plane::for_overwrite(lut.width, lut.height, src.channels);
    let weights = WeightTable::of(lut.interp);
    macro_rules! go {
        ($c:literal, $n:literal) => {
            run::<$c, $n>(lut, pyramid, weights, background, &mut out)
        };
    }
    macro_rules! by_taps {
        ($c:literal) => {
            match lut.interp {
                Interp::Nearest => go!($c, 1),
                Interp::Bilinear => go!($c, 2),
                Interp::Bicubic => go!($c, 4),
                Interp::Lanczos3 => go!($c, 6),
            }
        };
    }
    match src.channels {
        1 => by_taps!(1),
        2 => by_taps!(2),
        3 => by_taps!(3),
        4 => by_taps!(4),
        c => return Err(Error::Unsupported(format!("{c} channels per pixel"))),
    }
    Ok(out)
}

/// Renders `lut`'s view of several single-channel sources of the same size — the U and V
/// planes of a frame share a table — with `backgrounds[p]` for source `p`. Where the VBMI
/// kernel runs, two planes read the table once for both; the output is what [`remap`] gives
/// for each.
pub fn remap_planes(lut: &Lut, pyramids: &[&Pyramid<'_>], backgrounds: &[u8]) -> Result<Vec<Plane>> {
    remap_together(&[lut], pyramids, &[backgrounds])?
        .pop()
        .ok_or_else(|| Error::Unsupported("no planes rendered".into()))
}

/// Renders the view of every table of `luts` of the same single-channel sources (`pyramids`:
/// one plane, or the U and V planes), `backgrounds[t][p]` for table `t` and source `p`; the
/// result holds, per table, one plane per source — what [`remap`] gives for each. Where the
/// VBMI kernel runs and the tables have one size and kernel, they render row by row together:
/// tables sharing their window data ([`Lut::share_lanes`]: the views of one equirect camera
/// at other azimuths) then read each row of it from memory once for all of them, and each row
/// of the table once for all sources.
pub fn remap_together(luts: &[&Lut], pyramids: &[&Pyramid<'_>], backgrounds: &[&[u8]]) -> Result<Vec<Vec<Plane>>> {
    if luts.len() != backgrounds.len() || backgrounds.iter().any(|b| b.len() != pyramids.len()) {
        return Err(Error::Unsupported(format!(
            "{} tables and {} sources, but background values for {} tables",
            luts.len(),
            pyramids.len(),
            backgrounds.len()
        )));
    }
    for (lut, bgs) in luts.iter().zip(backgrounds) {
        for (p, b) in pyramids.iter().zip(bgs.iter()) {
            check(lut, p, std::slice::from_ref(b))?;
        }
    }
    if luts.is_empty() {
        return Ok(Vec::new());
    }
    let levels: Vec<Vec<Level<'_>>> = pyramids.iter().map(|p| levels_of(p)).collect();
    let alike = |l: &&Lut| (l.width, l.height, l.interp) == (luts[0].width, luts[0].height, luts[0].interp);
    let together = vbmi_enabled()
        && luts.iter().all(alike)
        && luts.iter().all(|l| levels.iter().all(|lv| shaped(l, lv)))
        && (1..=2).contains(&pyramids.len());
    if !together {
        return luts
            .par_iter()
            .zip(backgrounds)
            .map(|(l, bgs)| {
                pyramids.iter().zip(bgs.iter()).map(|(p, b)| remap(l, p, std::slice::from_ref(b))).collect()
            })
            .collect();
    }
    let (w, h) = (luts[0].width, luts[0].height);
    let mut outs: Vec<Vec<Plane>> =
        luts.iter().map(|_| pyramids.iter().map(|_| Plane::for_overwrite(w, h, 1)).collect()).collect();
    macro_rules! go {
        ($n:literal) => {
            match levels.as_slice() {
                [a] => run_together::<$n, 1>(luts, [a], backgrounds, &mut outs),
                [a, b] => run_together::<$n, 2>(luts, [a, b], backgrounds, &mut outs),
                _ => {}
            }
        };
    }
    match luts[0].interp {
        Interp::Nearest => go!(1),
        Interp::Bilinear => go!(2),
        Interp::Bicubic => go!(4),
        Interp::Lanczos3 => go!(6),
    }
    Ok(outs)
}

/// The widest SIMD kernels [`remap`] may use: 0 scalar, 1 AVX2, 2 AVX-512, 3 AVX-512 with
/// VBMI (tests lower it to compare the paths).
static SIMD_LEVEL: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(3);

/// Turns the SIMD kernels on or off for this process (they are on where the CPU has them).
pub fn set_simd(enabled: bool) {
    set_simd_level(if enabled { 3 } else { 0 });
}

/// Limits the SIMD kernels: 0 scalar only, 1 up to AVX2, 2 up to AVX-512, 3 up to AVX-512
/// with VBMI.
pub fn set_simd_level(level: u8) {
    SIMD_LEVEL.store(level, std::sync::atomic::Ordering::Relaxed);
}

fn scalar_span<const C: usize, const N: usize>(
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

/// A pyramid's levels, each reached once.
fn levels_of<'a>(pyramid: &'a Pyramid<'_>) -> Vec<Level<'a>> {
    (0..=pyramid.extra()).map(|l| Level::of(pyramid.level(l))).collect()
}

/// The VBMI kernel reads the planes through raw pointers within the windows the packing
/// checked against the table's source size: the levels must have exactly that shape.
fn shaped(lut: &Lut, levels: &[Level<'_>]) -> bool {
    levels.iter().enumerate().all(|(l, p)| {
        p.channels == 1
            && p.width == lut.src_width >> l
            && p.height == lut.src_height >> l
            && p.data.len() == p.width as usize * p.height as usize
    })
}

/// True when the VBMI kernel may run (the CPU has it and tests have not lowered the level).
fn vbmi_enabled() -> bool {
    SIMD_LEVEL.load(std::sync::atomic::Ordering::Relaxed) >= 3
        && super::simd::available()
        && super::simd::available_vbmi()
}

/// What the SIMD kernels left of row `j` (spans of eight from each of `fallback`, or single
/// pixels; `entries` when the row was unpacked) and its blends, in the scalar code.
#[allow(clippy::too_many_arguments)]
fn finish_row<const C: usize, const N: usize>(
    lut: &Lut,
    j: usize,
    levels: &[Level<'_>],
    weights: &WeightTable,
    background: &[u8],
    fallback: &[usize],
    entries: Option<&[Entry]>,
    row: &mut [u8],
) {
    let w = lut.width as usize;
    for &f in fallback {
        // A span of eight pixels, or one (`ONE_PIXEL`).
        let (start, len) = if f & super::simd::ONE_PIXEL != 0 { (f & !super::simd::ONE_PIXEL, 1) } else { (f, 8) };
        let end = (start + len).min(w);
        let mut span = [Entry::default(); 8];
        let span = match entries {
            Some(e) => &e[start..end],
            None => {
                for (i, e) in span[..end - start].iter_mut().enumerate() {
                    *e = lut.entry(j * w + start + i);
                }
                &span[..end - start]
            }
        };
        scalar_span::<C, N>(levels, span, weights, background, lut.wrap, &mut row[start * C..end * C]);
    }
    for b in lut.row_blends(j) {
        let i = b.index as usize - j * w;
        let a = sample_any::<C, N>(levels, &lut.entry(b.index as usize), weights, lut.wrap);
        let z = sample_any::<C, N>(levels, &b.second, weights, lut.wrap);
        let wa = b.weight as u32;
        for (k, dst) in row[i * C..(i + 1) * C].iter_mut().enumerate() {
            *dst = ((a[k] as u32 * wa + z[k] as u32 * (256 - wa) + 128) >> 8) as u8;
        }
    }
}

fn run<const C: usize, const N: usize>(
    lut: &Lut,
    pyramid: &Pyramid<'_>,
    weights: &WeightTable,
    background: &[u8],
    out: &mut Plane,
) {
    let w = lut.width as usize;
    let level = SIMD_LEVEL.load(std::sync::atomic::Ordering::Relaxed);
    let simd = C == 1 && level >= 1 && super::simd::available();
    let wide = simd && level >= 2 && super::simd::available_512();
    let pairs = simd.then(|| super::simd::PairTable::of(lut.interp));
    let levels = levels_of(pyramid);
    let vbmi = simd && vbmi_enabled() && shaped(lut, &levels);
    out.data.par_chunks_mut(w * C).enumerate().for_each_init(
        || vec![Entry::default(); w],
        |entries, (j, row)| {
            let Some(pairs) = &pairs else {
                lut.row_entries(j, entries);
                scalar_span::<C, N>(&levels, entries, weights, background, lut.wrap, row);
                finish_row::<C, N>(lut, j, &levels, weights, background, &[], Some(entries), row);
                return;
            };
            let mut fallback = [Vec::new()];
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            // SAFETY: `simd` (`wide`, `vbmi`) is true only when the CPU has AVX2 (AVX-512 F
            // and BW, and VBMI), by runtime detection; the planes have one channel, `row` one
            // byte per entry, and for `vbmi` the levels have the shape checked by `shaped`.
            unsafe {
                if vbmi {
                    super::simd::row_packed::<N, 1>(lut.packed(), j, [&levels], pairs, &mut [&mut *row], &mut fallback);
                    finish_row::<C, N>(lut, j, &levels, weights, background, &fallback[0], None, row);
                    return;
                }
                lut.row_entries(j, entries);
                if wide {
                    super::simd::row512::<N>(entries, &levels[0], pairs, row, &mut fallback[0])
                } else {
                    super::simd::row::<N>(entries, &levels[0], pairs, row, &mut fallback[0])
                }
            };
            #[cfg(not(target_arch = "x86_64"))]
            lut.row_entries(j, entries);
            finish_row::<C, N>(lut, j, &levels, weights, background, &fallback[0], Some(entries), row);
        },
    );
}

/// [`remap_together`]'s rows: each task renders one output row of every table for every
/// source, with the VBMI kernel (the caller checked it may run, that the tables have one size
/// and kernel, and the sources' shape); `outs[t][p]` is table `t`'s plane for source `p`.
fn run_together<const N: usize, const P: usize>(
    luts: &[&Lut],
    levels: [&[Level<'_>]; P],
    backgrounds: &[&[u8]],
    outs: &mut [Vec<Plane>],
) {
    let w = luts[0].width as usize;
    let weights = WeightTable::of(luts[0].interp);
    let pairs = super::simd::PairTable::of(luts[0].interp);
    // Row j of every output plane, table by table and source by source, rows one after the
    // other in one list (one allocation per call, not one per row).
    let mut planes: Vec<_> = outs.iter_mut().flatten().map(|p| p.data.chunks_mut(w)).collect();
    let per_row = planes.len();
    let mut rows: Vec<&mut [u8]> = Vec::with_capacity(per_row * luts[0].height as usize);
    for _ in 0..luts[0].height {
        rows.extend(planes.iter_mut().filter_map(|p| p.next()));
    }
    rows.par_chunks_mut(per_row.max(1)).enumerate().for_each(|(j, row)| {
        for ((lut, bgs), planes) in luts.iter().zip(backgrounds).zip(row.chunks_exact_mut(P)) {
            let Ok(planes) = <&mut [&mut [u8]; P]>::try_from(planes) else { continue };
            let mut fallbacks: [Vec<usize>; P] = std::array::from_fn(|_| Vec::new());
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            // SAFETY: the caller checked that the CPU has VBMI and that every source's levels
            // have the tables' source shape; each row has one byte per entry.
            unsafe {
                super::simd::row_packed::<N, P>(lut.packed(), j, levels, pairs, planes, &mut fallbacks)
            };
            for (p, out) in planes.iter_mut().enumerate() {
                let bg = std::slice::from_ref(&bgs[p]);
                finish_row::<1, N>(lut, j, levels[p], weights, bg, &fallbacks[p], None, out);
            }
        }
    });
}

#[inline]
fn sample_any<const C: usize, const N: usize>(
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

/// The scalar reference kernel: all taps inside the plane.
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
