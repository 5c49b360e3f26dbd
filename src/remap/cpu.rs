//! The instruction sets the remap code may use, as a value — [`CpuLevel`] — that the caller
//! holds and passes down: the sampler picks its kernels by it, the table build and packing use
//! AVX2 by it. Nothing is switched for the whole process, so a test renders with the scalar
//! reference and with every SIMD level side by side, in one process, in parallel.
//!
//! This file only asks the CPU what it has (once per process); it never runs a kernel and
//! imports nothing of the crate.

use std::fmt;

/// An instruction set level, each including the ones below it. Levels above what the CPU
/// has ([`CpuLevel::detect`]) are never executed: every function that takes a level lowers
/// it to the detected one first ([`CpuLevel::clamped`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CpuLevel {
    /// Portable integer code only: the reference every other level is tested against.
    Scalar,
    /// AVX2: eight output pixels at a time, with gathers.
    Avx2,
    /// AVX-512 F and BW: sixteen output pixels at a time, with gathers.
    Avx512,
    /// AVX-512 with VBMI: sixteen output pixels at a time read from a packed table's
    /// windows with row loads and byte permutes.
    Vbmi,
}

impl CpuLevel {
    /// Every level, lowest first.
    pub const ALL: [CpuLevel; 4] = [CpuLevel::Scalar, CpuLevel::Avx2, CpuLevel::Avx512, CpuLevel::Vbmi];

    /// The best level this CPU has (asked once per process; not a switch: it never changes).
    pub fn detect() -> CpuLevel {
        static DETECTED: std::sync::OnceLock<CpuLevel> = std::sync::OnceLock::new();
        *DETECTED.get_or_init(probe)
    }

    /// The levels this CPU supports, [`CpuLevel::Scalar`] first and [`CpuLevel::detect`] last.
    pub fn supported() -> &'static [CpuLevel] {
        &Self::ALL[..=Self::detect() as usize]
    }

    /// This level, or the detected one when this CPU does not have this one.
    pub fn clamped(self) -> CpuLevel {
        self.min(Self::detect())
    }

    /// The level's name: `scalar`, `avx2`, `avx512` or `vbmi`.
    pub fn name(self) -> &'static str {
        match self {
            CpuLevel::Scalar => "scalar",
            CpuLevel::Avx2 => "avx2",
            CpuLevel::Avx512 => "avx512",
            CpuLevel::Vbmi => "vbmi",
        }
    }
}

impl fmt::Display for CpuLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Asks the CPU. Each level needs the ones below it too.
fn probe() -> CpuLevel {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::is_x86_feature_detected!("avx2");
        let avx512 = avx2 && std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw");
        let vbmi = avx512 && std::is_x86_feature_detected!("avx512vbmi");
        match (avx2, avx512, vbmi) {
            (_, _, true) => CpuLevel::Vbmi,
            (_, true, _) => CpuLevel::Avx512,
            (true, _, _) => CpuLevel::Avx2,
            _ => CpuLevel::Scalar,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        CpuLevel::Scalar
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_and_clamped_to_the_cpu() {
        assert!(CpuLevel::Scalar < CpuLevel::Avx2 && CpuLevel::Avx2 < CpuLevel::Avx512);
        assert!(CpuLevel::Avx512 < CpuLevel::Vbmi);
        let best = CpuLevel::detect();
        assert_eq!(CpuLevel::supported().first(), Some(&CpuLevel::Scalar));
        assert_eq!(CpuLevel::supported().last(), Some(&best));
        for l in CpuLevel::ALL {
            assert_eq!(l.clamped(), l.min(best));
            assert!(l.clamped() <= best);
            assert_eq!(CpuLevel::supported().contains(&l), l <= best);
        }
        assert_eq!(CpuLevel::Vbmi.to_string(), "vbmi");
    }
}
