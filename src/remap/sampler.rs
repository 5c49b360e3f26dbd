//! Applies a remap table to a plane: the per-frame work. Integer arithmetic only, each output
//! pixel computed independently of the others, so the bytes do not depend on the thread count
//! nor on the instruction set.
//!
//! This is where a kernel is chosen: by the [`CpuLevel`] the caller passes ([`remap_at`],
//! [`remap_planes_at`], [`remap_together_at`]; [`remap`], [`remap_planes`] and
//! [`remap_together`] pass [`CpuLevel::detect`]), lowered first to what the CPU has, so a
//! level above it never executes an instruction the CPU lacks. The sampler splits the work
//! into rows and hands what the SIMD kernels leave (edges, background, blends) to the scalar
//! ones. It never builds or packs a table, and holds no state: no switch, no cache.
//!
//! Layering: the top of `remap/` with the cache; imports the kernels, the table (`lut.rs`),
//! the table format and planes, and is imported by none of them.

use super::cpu::CpuLevel;
use super::entry::Entry;
use super::kernel::{Interp, WeightTable};
use super::kernels::{self, scalar, Level, PairTable, ONE_PIXEL};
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

/// Checks that `pyramid` is what `lut` was built for and `background` has its channels.
fn check(lut: &Lut, pyramid: &Pyramid<'_>, background: &[u8]) -> Result<()> {
    let src = pyramid.level(0);
    if src.width != lut.src_width || src.height != lut.src_height {
        return Err(Error::Internal(format!(
            "frame is {}x{} but the remap table was built for {}x{}",
            src.width, src.height, lut.src_width, lut.src_height
        )));
    }
    if pyramid.extra() < lut.levels {
        return Err(Error::Internal(format!(
            "remap table needs {} pyramid levels, {} given",
            lut.levels,
            pyramid.extra()
        )));
    }
    if background.len() != src.channels as usize {
        return Err(Error::Internal(format!(
            "background has {} channels, the frame {}",
            background.len(),
            src.channels
        )));
    }
    Ok(())
}

/// Renders `lut`'s view of `pyramid` into a new plane; `background` has one value per channel.
/// Uses the best instruction set this CPU has ([`remap_at`]).
pub fn remap(lut: &Lut, pyramid: &Pyramid<'_>, background: &[u8]) -> Result<Plane> {
    remap_at(lut, pyramid, background, CpuLevel::detect())
}

/// [`remap`] with kernels up to `cpu` (lowered to what this CPU has, [`CpuLevel::clamped`]).
/// The output is the same at every level.
pub fn remap_at(lut: &Lut, pyramid: &Pyramid<'_>, background: &[u8], cpu: CpuLevel) -> Result<Plane> {
    let cpu = cpu.clamped();
    check(lut, pyramid, background)?;
    let src = pyramid.level(0);
    // Every pixel is written below (background pixels too): no fill first.
    let mut out = Plane::for_overwrite(lut.width, lut.height, src.channels);
    let weights = WeightTable::of(lut.interp);
    macro_rules! go {
        ($c:literal, $n:literal) => {
            run::<$c, $n>(lut, pyramid, weights, background, &mut out, cpu)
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
/// for each. Uses the best instruction set this CPU has ([`remap_planes_at`]).
pub fn remap_planes(lut: &Lut, pyramids: &[&Pyramid<'_>], backgrounds: &[u8]) -> Result<Vec<Plane>> {
    remap_planes_at(lut, pyramids, backgrounds, CpuLevel::detect())
}

/// [`remap_planes`] with kernels up to `cpu` (lowered to what this CPU has).
pub fn remap_planes_at(lut: &Lut, pyramids: &[&Pyramid<'_>], backgrounds: &[u8], cpu: CpuLevel) -> Result<Vec<Plane>> {
    remap_together_at(&[lut], pyramids, &[backgrounds], cpu)?
        .pop()
        .ok_or_else(|| Error::Internal("no planes rendered".into()))
}

/// Renders the view of every table of `luts` of the same single-channel sources (`pyramids`:
/// one plane, or the U and V planes), `backgrounds[t][p]` for table `t` and source `p`; the
/// result holds, per table, one plane per source — what [`remap`] gives for each. Where the
/// VBMI kernel runs and the tables have one size and kernel, they render row by row together:
/// tables sharing their window data ([`Lut::share_lanes`]: the views of one equirect camera
/// at other azimuths) then read each row of it from memory once for all of them, and each row
/// of the table once for all sources. Uses the best instruction set this CPU has
/// ([`remap_together_at`]).
pub fn remap_together(luts: &[&Lut], pyramids: &[&Pyramid<'_>], backgrounds: &[&[u8]]) -> Result<Vec<Vec<Plane>>> {
    remap_together_at(luts, pyramids, backgrounds, CpuLevel::detect())
}

/// [`remap_together`] with kernels up to `cpu` (lowered to what this CPU has); the tables
/// render together only at [`CpuLevel::Vbmi`].
pub fn remap_together_at(
    luts: &[&Lut],
    pyramids: &[&Pyramid<'_>],
    backgrounds: &[&[u8]],
    cpu: CpuLevel,
) -> Result<Vec<Vec<Plane>>> {
    let cpu = cpu.clamped();
    if luts.len() != backgrounds.len() || backgrounds.iter().any(|b| b.len() != pyramids.len()) {
        return Err(Error::Internal(format!(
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
    let together = cpu == CpuLevel::Vbmi
        && luts.iter().all(alike)
        && luts.iter().all(|l| levels.iter().all(|lv| shaped(l, lv)))
        && (1..=2).contains(&pyramids.len());
    if !together {
        return luts
            .par_iter()
            .zip(backgrounds)
            .map(|(l, bgs)| {
                pyramids.iter().zip(bgs.iter()).map(|(p, b)| remap_at(l, p, std::slice::from_ref(b), cpu)).collect()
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

/// A pyramid's levels, each reached once.
fn levels_of<'a>(pyramid: &'a Pyramid<'_>) -> Vec<Level<'a>> {
    (0..=pyramid.extra()).map(|l| Level::of(pyramid.level(l))).collect()
}

/// True when the levels have exactly the shape of the table's source, as the VBMI kernel's
/// windows need (the kernel checks it too, and leaves rows of other shapes to the scalar code;
/// checking here picks the AVX-512 kernel for them instead).
fn shaped(lut: &Lut, levels: &[Level<'_>]) -> bool {
    levels.iter().enumerate().all(|(l, p)| {
        p.channels == 1
            && p.width == lut.src_width >> l
            && p.height == lut.src_height >> l
            && p.data.len() == p.width as usize * p.height as usize
    })
}

/// What one output row of a remap reads besides the kernels' own: the table, the source's
/// levels, the weights and the background.
struct Rows<'a, 'l> {
    lut: &'a Lut,
    levels: &'a [Level<'l>],
    weights: &'a WeightTable,
    background: &'a [u8],
}

impl Rows<'_, '_> {
    /// What the SIMD kernels left of row `j` (spans of eight from each of `fallback`, or
    /// single pixels; `entries` when the row was unpacked) and its blends, in the scalar code.
    fn finish<const C: usize, const N: usize>(
        &self,
        j: usize,
        fallback: &[usize],
        entries: Option<&[Entry]>,
        row: &mut [u8],
    ) {
        let (lut, w) = (self.lut, self.lut.width as usize);
        for &f in fallback {
            // A span of eight pixels, or one (`ONE_PIXEL`).
            let (start, len) = if f & ONE_PIXEL != 0 { (f & !ONE_PIXEL, 1) } else { (f, 8) };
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
            let out = &mut row[start * C..end * C];
            scalar::span::<C, N>(self.levels, span, self.weights, self.background, lut.wrap, out);
        }
        for b in lut.row_blends(j) {
            let i = b.index as usize - j * w;
            let a = scalar::sample_any::<C, N>(self.levels, &lut.entry(b.index as usize), self.weights, lut.wrap);
            let z = scalar::sample_any::<C, N>(self.levels, &b.second, self.weights, lut.wrap);
            let wa = b.weight as u32;
            for (k, dst) in row[i * C..(i + 1) * C].iter_mut().enumerate() {
                *dst = ((a[k] as u32 * wa + z[k] as u32 * (256 - wa) + 128) >> 8) as u8;
            }
        }
    }

    /// Renders row `j` (`entries` is scratch space of the table's width) with `kernel`, and
    /// what it leaves with the scalar code. A SIMD `kernel` renders single-channel planes
    /// only (`C == 1`).
    ///
    /// # Safety
    /// The CPU has `kernel`'s instruction set.
    #[allow(unsafe_code)]
    unsafe fn render<const C: usize, const N: usize>(
        &self,
        kernel: CpuLevel,
        pairs: &PairTable,
        j: usize,
        entries: &mut [Entry],
        row: &mut [u8],
    ) {
        let mut fallback = Vec::new();
        #[cfg(not(target_arch = "x86_64"))]
        let _ = pairs;
        #[cfg(target_arch = "x86_64")]
        if kernel == CpuLevel::Vbmi {
            let outs = &mut [&mut *row];
            let fallbacks = std::array::from_mut(&mut fallback);
            // SAFETY: the caller's: the CPU has VBMI.
            unsafe { kernels::vbmi::row::<N, 1>(self.lut.packed(), j, [self.levels], pairs, outs, fallbacks) };
            return self.finish::<C, N>(j, &fallback, None, row);
        }
        self.lut.row_entries(j, entries);
        match kernel {
            // SAFETY: the caller's: the CPU has AVX2.
            #[cfg(target_arch = "x86_64")]
            CpuLevel::Avx2 => unsafe { kernels::avx2::row::<N>(entries, &self.levels[0], pairs, row, &mut fallback) },
            // SAFETY: the caller's: the CPU has AVX-512 F and BW.
            #[cfg(target_arch = "x86_64")]
            CpuLevel::Avx512 => unsafe {
                kernels::avx512::row::<N>(entries, &self.levels[0], pairs, row, &mut fallback)
            },
            // The scalar kernel (on other CPUs the only one: `clamped` never gives more).
            _ => scalar::span::<C, N>(self.levels, entries, self.weights, self.background, self.lut.wrap, row),
        }
        self.finish::<C, N>(j, &fallback, Some(entries), row);
    }
}

/// The kernel for a remap at `cpu` (what the CPU has) of `C` channels: the SIMD kernels take
/// single-channel planes, and the VBMI one levels of the table's shape ([`shaped`]).
fn kernel_for<const C: usize>(cpu: CpuLevel, lut: &Lut, levels: &[Level<'_>]) -> CpuLevel {
    match cpu.clamped() {
        _ if C != 1 => CpuLevel::Scalar,
        CpuLevel::Vbmi if !shaped(lut, levels) => CpuLevel::Avx512,
        level => level,
    }
}

fn run<const C: usize, const N: usize>(
    lut: &Lut,
    pyramid: &Pyramid<'_>,
    weights: &WeightTable,
    background: &[u8],
    out: &mut Plane,
    cpu: CpuLevel,
) {
    let w = lut.width as usize;
    let levels = levels_of(pyramid);
    let kernel = kernel_for::<C>(cpu, lut, &levels);
    let pairs = PairTable::of(lut.interp);
    let rows = Rows { lut, levels: &levels, weights, background };
    out.data.par_chunks_mut(w * C).enumerate().for_each_init(
        || vec![Entry::default(); w],
        |entries, (j, row)| {
            // SAFETY: `kernel_for` gives at most the clamped level, which the CPU has (and a
            // SIMD kernel only for one channel).
            #[allow(unsafe_code)]
            unsafe {
                rows.render::<C, N>(kernel, pairs, j, entries, row)
            };
        },
    );
}

/// [`remap_together`]'s rows: each task renders one output row of every table for every
/// source, with the VBMI kernel (the caller checked that the CPU has it, that the tables have
/// one size and kernel, and the sources' shape); `outs[t][p]` is table `t`'s plane for source `p`.
fn run_together<const N: usize, const P: usize>(
    luts: &[&Lut],
    levels: [&[Level<'_>]; P],
    backgrounds: &[&[u8]],
    outs: &mut [Vec<Plane>],
) {
    let w = luts[0].width as usize;
    let weights = WeightTable::of(luts[0].interp);
    let pairs = PairTable::of(luts[0].interp);
    // Row j of every output plane, table by table and source by source, rows one after the
    // other in one list (one allocation per call, not one per row).
    let mut planes: Vec<_> = outs.iter_mut().flatten().map(|p| p.data.chunks_mut(w)).collect();
    let per_row = planes.len();
    let mut rows: Vec<&mut [u8]> = Vec::with_capacity(per_row * luts[0].height as usize);
    for _ in 0..luts[0].height {
        rows.extend(planes.iter_mut().filter_map(|p| p.next()));
    }
    let vbmi = CpuLevel::Vbmi.clamped() == CpuLevel::Vbmi;
    #[cfg(not(target_arch = "x86_64"))]
    let _ = pairs;
    rows.par_chunks_mut(per_row.max(1)).enumerate().for_each(|(j, row)| {
        for ((lut, bgs), planes) in luts.iter().zip(backgrounds).zip(row.chunks_exact_mut(P)) {
            let Ok(planes) = <&mut [&mut [u8]; P]>::try_from(planes) else { continue };
            let mut fallbacks: [Vec<usize>; P] = std::array::from_fn(|_| Vec::new());
            #[cfg(target_arch = "x86_64")]
            if vbmi {
                // SAFETY: the CPU has VBMI (`vbmi`).
                #[allow(unsafe_code)]
                unsafe {
                    kernels::vbmi::row::<N, P>(lut.packed(), j, levels, pairs, planes, &mut fallbacks)
                };
            }
            for (p, out) in planes.iter_mut().enumerate() {
                // Without VBMI (never so: the caller checked), all of the row.
                if !vbmi {
                    fallbacks[p].extend((0..w).step_by(8));
                }
                let rows = Rows { lut, levels: levels[p], weights, background: std::slice::from_ref(&bgs[p]) };
                rows.finish::<1, N>(j, &fallbacks[p], None, out);
            }
        }
    });
}
