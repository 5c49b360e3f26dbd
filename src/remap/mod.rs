//! Remapping: lookup tables from output pixels to source samples, their cache, the sampling
//! kernels and the per-frame application of a table to a plane.
//!
//! A table is built once per (input camera, view, interpolation, antialiasing) — see
//! [`Lut::build`] — and applied to every frame with [`remap`]. Sampling is integer-only, so
//! the output bytes are the same for any thread count, on any machine and at every
//! [`CpuLevel`] (the instruction sets the code may use, passed in: [`remap_at`]).
//!
//! The files import in one direction only, each from those below it (`tests/layers.rs`
//! checks it):
//!
//! - `kernel.rs` (interpolation weights), `plane.rs` (images), `cpu.rs` (instruction sets),
//!   `entry.rs` (the table format: [`Entry`], [`Kind`], [`BlendEntry`]) — the bottom;
//! - `packed.rs` — the in-memory packed form of a table's entries (and its AVX2 packing);
//! - `lut.rs` — building a table, its byte format and hash (and the build's AVX2 code);
//! - `kernels/` — the sampling kernels, `scalar.rs` and one file per instruction set;
//! - `sampler.rs` — chooses the kernels for a [`CpuLevel`] and renders rows;
//! - `cache.rs` — tables kept in memory and on disk.

mod cache;
mod cpu;
mod entry;
mod kernel;
mod kernels;
mod lut;
mod packed;
mod plane;
mod sampler;

pub use cache::{CacheCounts, LutCache, LutKey, Origin};
pub use cpu::CpuLevel;
pub use entry::{BlendEntry, Entry, Kind};
pub use kernel::{Interp, WeightTable, PHASES, PHASE_BITS, WEIGHT_BITS, WEIGHT_ONE};
pub use lut::{Antialias, Lut, FORMAT_VERSION, GRIDS, GRID_TOLERANCE, MAX_LEVELS, MAX_SOURCE_SIDE, PREVIEW_TOLERANCE};
pub use plane::{Plane, Samples, SharedSamples};
pub use sampler::{remap, remap_at, remap_planes, remap_planes_at, remap_together, remap_together_at, Pyramid};
