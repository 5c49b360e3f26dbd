//! Interpolation kernels as fixed-point weight tables.
//!
//! A sample position's fraction is quantised to 1/256 pixel (8 bits); every kernel has a table
//! of integer tap weights per phase that sum exactly to [`WEIGHT_ONE`]. Sampling is integer
//! arithmetic only, so the output is the same on every machine and for every thread count.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Fractional bits of a sample position.
pub const PHASE_BITS: u32 = 8;
/// Number of sub-pixel phases.
pub const PHASES: usize = 1 << PHASE_BITS;
/// Fixed-point bits of a tap weight.
pub const WEIGHT_BITS: u32 = 11;
/// The weight that stands for 1.0.
pub const WEIGHT_ONE: i32 = 1 << WEIGHT_BITS;

/// The interpolation kernel used to read the source between pixel centres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Interp {
    /// The pixel that contains the sample position.
    Nearest,
    /// 2×2 taps, linear weights.
    Bilinear,
    /// 4×4 taps, Keys cubic convolution with a = −0.5.
    Bicubic,
    /// 6×6 taps, Lanczos windowed sinc with a = 3.
    Lanczos3,
}

impl Interp {
    /// Taps per axis.
    pub const fn taps(self) -> usize {
        match self {
            Interp::Nearest => 1,
            Interp::Bilinear => 2,
            Interp::Bicubic => 4,
            Interp::Lanczos3 => 6,
        }
    }

    /// All kernels, for tests and benchmarks.
    pub const ALL: [Interp; 4] = [Interp::Nearest, Interp::Bilinear, Interp::Bicubic, Interp::Lanczos3];

    /// The kernel's continuous weight at distance `x` from the sample position.
    fn weight(self, x: f64) -> f64 {
        let ax = x.abs();
        match self {
            Interp::Nearest => {
                if ax < 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
            Interp::Bilinear => (1.0 - ax).max(0.0),
            Interp::Bicubic => {
                let a = -0.5;
                if ax <= 1.0 {
                    ((a + 2.0) * ax - (a + 3.0)) * ax * ax + 1.0
                } else if ax < 2.0 {
                    ((a * ax - 5.0 * a) * ax + 8.0 * a) * ax - 4.0 * a
                } else {
                    0.0
                }
            }
            Interp::Lanczos3 => {
                if ax < 1e-12 {
                    1.0
                } else if ax < 3.0 {
                    let px = std::f64::consts::PI * ax;
                    3.0 * libm::sin(px) * libm::sin(px / 3.0) / (px * px)
                } else {
                    0.0
                }
            }
        }
    }

    /// Splits a continuous coordinate into the first tap's index and the 8-bit phase.
    ///
    /// Pixel centres sit at i + 0.5 (SPEC §2), so a position `u` lies between the centres of
    /// pixels `floor(u − 0.5)` and that plus one.
    pub fn split(self, u: f64) -> (i64, u8) {
        // Offsetting into positive numbers lets truncation stand for floor: the baseline x86-64
        // target has no rounding instruction, and `floor`/`round` would be library calls in
        // the table build's inner loop. Positions are within a few pixels of the source.
        const OFFSET: f64 = (1u64 << 40) as f64;
        let floor = |x: f64| (x + OFFSET) as i64 - (1i64 << 40);
        if self == Interp::Nearest {
            return (floor(u), 0);
        }
        // The position in 1/256 pixel, rounded half up: tap index and phase in one integer.
        let q = floor((u - 0.5) * PHASES as f64 + 0.5);
        ((q >> PHASE_BITS) - (self.taps() as i64 / 2 - 1), (q & (PHASES as i64 - 1)) as u8)
    }
}

impl fmt::Display for Interp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Interp::Nearest => "nearest",
            Interp::Bilinear => "bilinear",
            Interp::Bicubic => "bicubic",
            Interp::Lanczos3 => "lanczos3",
        })
    }
}

impl FromStr for Interp {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "nearest" => Ok(Interp::Nearest),
            "bilinear" | "linear" => Ok(Interp::Bilinear),
            "bicubic" | "cubic" => Ok(Interp::Bicubic),
            "lanczos3" | "lanczos" => Ok(Interp::Lanczos3),
            _ => Err("expected nearest, bilinear, bicubic or lanczos3".into()),
        }
    }
}

/// Integer tap weights for every phase of one kernel: `weights[phase * taps + k]`.
#[derive(Debug, Clone)]
pub struct WeightTable {
    /// Taps per axis.
    pub taps: usize,
    /// `PHASES × taps` weights, each row summing to [`WEIGHT_ONE`].
    pub weights: Vec<i32>,
}

impl WeightTable {
    /// The table for `interp`, made once per process (every remap call needs one).
    pub fn of(interp: Interp) -> &'static WeightTable {
        static TABLES: [std::sync::OnceLock<WeightTable>; 4] = [const { std::sync::OnceLock::new() }; 4];
        TABLES[interp as usize].get_or_init(|| WeightTable::new(interp))
    }

    /// The table for `interp`.
    pub fn new(interp: Interp) -> Self {
        let n = interp.taps();
        let mut weights = vec![0i32; PHASES * n];
        for q in 0..PHASES {
            let row = &mut weights[q * n..(q + 1) * n];
            if n == 1 {
                row[0] = WEIGHT_ONE;
                continue;
            }
            let t = q as f64 / PHASES as f64;
            let centre = (n / 2 - 1) as f64;
            let w: Vec<f64> = (0..n).map(|k| interp.weight(k as f64 - centre - t)).collect();
            let sum: f64 = w.iter().sum();
            for (dst, wk) in row.iter_mut().zip(&w) {
                *dst = (wk / sum * WEIGHT_ONE as f64).round() as i32;
            }
            // Make the row sum exact by adjusting its largest tap.
            let err = WEIGHT_ONE - row.iter().sum::<i32>();
            let (imax, _) = row.iter().enumerate().max_by_key(|(_, v)| **v).unwrap_or((0, &0));
            row[imax] += err;
        }
        Self { taps: n, weights }
    }

    /// The weights of one phase.
    #[inline]
    pub fn phase(&self, q: u8) -> &[i32] {
        let n = self.taps;
        &self.weights[q as usize * n..(q as usize + 1) * n]
    }

    /// The largest sum of absolute weights over all phases (bounds the integer accumulators).
    pub fn max_abs_sum(&self) -> i32 {
        (0..PHASES).map(|q| self.phase(q as u8).iter().map(|w| w.abs()).sum::<i32>()).max().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_sum_to_one_and_accumulators_fit_i32() {
        for interp in Interp::ALL {
            let t = WeightTable::new(interp);
            for q in 0..PHASES {
                assert_eq!(t.phase(q as u8).iter().sum::<i32>(), WEIGHT_ONE);
            }
            // The two integer passes must not overflow: for 8-bit pixels the horizontal sum h
            // lies in [255·Σneg(wx), 255·Σpos(wx)]; the vertical sum's extreme pairs each
            // vertical weight with the extreme h of its sign. Checked for every phase pair.
            let mut worst = 0i64;
            for qx in 0..PHASES {
                let wx = t.phase(qx as u8);
                let hmax = 255 * wx.iter().filter(|w| **w > 0).map(|w| *w as i64).sum::<i64>();
                let hmin = 255 * wx.iter().filter(|w| **w < 0).map(|w| *w as i64).sum::<i64>();
                for qy in 0..PHASES {
                    let wy = t.phase(qy as u8);
                    let hi: i64 = wy.iter().map(|w| (*w as i64 * hmax).max(*w as i64 * hmin)).sum();
                    let lo: i64 = wy.iter().map(|w| (*w as i64 * hmax).min(*w as i64 * hmin)).sum();
                    worst = worst.max(hi).max(-lo);
                }
            }
            assert!(worst + (1 << 21) < i32::MAX as i64, "{interp}: {worst}");
        }
    }

    #[test]
    fn bilinear_weights_are_exactly_linear() {
        let t = WeightTable::new(Interp::Bilinear);
        for q in 0..PHASES {
            assert_eq!(t.phase(q as u8), &[8 * (256 - q as i32), 8 * q as i32]);
        }
    }

    #[test]
    fn split_follows_pixel_centres() {
        // u = 10.5 is the centre of pixel 10: bilinear starts at 10 with phase 0.
        assert_eq!(Interp::Bilinear.split(10.5), (10, 0));
        assert_eq!(Interp::Bilinear.split(11.0), (10, 128));
        assert_eq!(Interp::Bicubic.split(10.5), (9, 0));
        assert_eq!(Interp::Lanczos3.split(10.5), (8, 0));
        assert_eq!(Interp::Nearest.split(10.99), (10, 0));
        // A fraction that rounds up to a whole pixel moves to the next pixel.
        assert_eq!(Interp::Bilinear.split(10.5 + 0.9999), (11, 0));
    }

    #[test]
    fn keys_cubic_interpolates_pixel_centres() {
        let t = WeightTable::new(Interp::Bicubic);
        assert_eq!(t.phase(0), &[0, WEIGHT_ONE, 0, 0]);
        let l = WeightTable::new(Interp::Lanczos3);
        assert_eq!(l.phase(0), &[0, 0, WEIGHT_ONE, 0, 0, 0]);
    }
}
