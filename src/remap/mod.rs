//! Remapping: lookup tables from output pixels to source samples, their cache, the sampling
//! kernels and the per-frame application of a table to a plane.
//!
//! A table is built once per (input camera, view, interpolation, antialiasing) — see
//! [`Lut::build`] — and applied to every frame with [`remap`]. Sampling is integer-only, so
//! the output bytes are the same for any thread count and on any machine.

mod cache;
mod cpu;
mod entry;
mod kernel;
mod lut;
mod packed;
mod plane;
mod sampler;
mod simd;

pub use cache::{CacheCounts, LutCache, LutKey, Origin};
pub use cpu::CpuLevel;
pub use entry::{BlendEntry, Entry, Kind};
pub use kernel::{Interp, WeightTable, PHASES, PHASE_BITS, WEIGHT_BITS, WEIGHT_ONE};
pub use lut::{Antialias, Lut, FORMAT_VERSION, GRIDS, GRID_TOLERANCE, MAX_LEVELS, MAX_SOURCE_SIDE};
pub use plane::{Plane, Samples, SharedSamples};
pub use sampler::{remap, remap_planes, remap_together, set_simd, set_simd_level, Pyramid};
