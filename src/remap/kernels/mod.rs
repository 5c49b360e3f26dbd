//! The sampling kernels: what turns table entries and a source plane into output bytes, one
//! file per instruction set in the manner of fast_image_resize — [`scalar`] (the reference,
//! any number of channels), [`avx2`], [`avx512`] and [`vbmi`] (single-channel planes: the Y,
//! U and V planes of video). The SIMD kernels compute exactly the scalar reference's integer
//! arithmetic — the same products and sums, one rounding at the end — so their output is
//! byte-identical to it; what needs bounds handling (edge taps, background, blends, pyramid
//! levels, windows outside the plane) they leave to the scalar code, as a list of fallbacks.
//!
//! Layering: above the table format (`entry.rs`), its packed form (`packed.rs`, which the
//! VBMI kernel reads), the weight tables (`kernel.rs`) and planes (`plane.rs`); below the
//! sampler (`sampler.rs`), which decides which kernel runs for which [`CpuLevel`]. No kernel
//! imports the sampler or the table build, none detects the CPU, none holds state between
//! calls. A SIMD kernel is a `#[target_feature]` function that reads and writes only inside
//! the slices it is given, whatever they hold (the VBMI kernel also relies on the invariant
//! of a packed table, which only packing makes): the one thing its caller must ensure is that
//! the CPU has the instruction set (`CpuLevel::clamped`).
//!
//! [`CpuLevel`]: super::cpu::CpuLevel

use super::kernel::{Interp, WeightTable};
use super::packed::read_bytes;
use super::plane::Plane;

pub(crate) mod scalar;

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;
#[cfg(target_arch = "x86_64")]
pub(crate) mod vbmi;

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
    /// The bytes of plane `p`.
    pub(crate) fn of(p: &'a Plane) -> Self {
        Self { data: &p.data, width: p.width, height: p.height, channels: p.channels }
    }

    /// Bytes per row.
    pub(crate) fn stride(&self) -> usize {
        self.width as usize * self.channels as usize
    }

    /// For the gathering SIMD kernels of a single-channel level: the largest byte offset of
    /// a first tap from which `taps` rows of [`read_bytes`]`(taps)` bytes each, `width` bytes
    /// apart, all lie inside `data`; `None` when no offset does, or when offsets do not fit
    /// in 32 bits.
    pub(crate) fn last_first_tap(&self, taps: usize) -> Option<i32> {
        let (len, stride, read) = (self.data.len() as i64, self.width as i64, read_bytes(taps) as i64);
        if len < taps as i64 * stride + read || len > i32::MAX as i64 {
            return None;
        }
        i32::try_from(len - read - (taps as i64 - 1) * stride).ok()
    }
}

/// A fallback entry with this bit is one pixel (the low bits its index), not a span of eight.
pub(crate) const ONE_PIXEL: usize = 1 << (usize::BITS - 1);

/// Integer weights of one kernel as packed 16-bit pairs per phase: `pairs[phase * P + k]` holds
/// taps 2k (low half) and 2k + 1 (high half).
pub(crate) struct PairTable {
    pairs: Vec<i32>,
    per_phase: usize,
}

impl PairTable {
    /// The table for `interp`, made once per process.
    pub(crate) fn of(interp: Interp) -> &'static PairTable {
        static TABLES: [std::sync::OnceLock<PairTable>; 4] = [const { std::sync::OnceLock::new() }; 4];
        TABLES[interp as usize].get_or_init(|| PairTable::new(WeightTable::of(interp)))
    }

    fn new(w: &WeightTable) -> Self {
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
