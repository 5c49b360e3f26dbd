//! flat360: flattens 360° surveillance imagery (ceiling fisheye, dual fisheye, equirectangular)
//! into ordinary perspective views, fast and deterministically, for forensic use.
//!
//! The library is organised by domain, each module importing only those below it:
//!
//! - [`geometry`]: pure camera math — directions, rotations, lens models, projections;
//! - [`remap`]: lookup tables from output pixels to source samples, their cache and the
//!   sampling kernels (scalar and SIMD, the instruction set passed explicitly);
//! - [`media`]: still images and video (FFmpeg) in and out, with atomic writes;
//! - [`config`]: the schema shared by the configuration file and the command line;
//! - [`provenance`]: the tamper-evident ledger, its Merkle checkpoints, signatures and verifier;
//! - [`pipeline`]: the stages from a decoded frame to its written and recorded views;
//! - [`measure`]: heights from clicks, with their uncertainty, and the annotated picture;
//! - [`calibrate`]: image circles, lens field of view and model, tilt — from the footage;
//! - [`synth`]: a ray-casting scene renderer that makes test fixtures;
//! - [`report`]: the ledger as a PDF or HTML report for a court, with a CSV of every file;
//! - [`cluster`]: many instances sharing cameras and archives through NATS JetStream;
//! - [`serve`]: `flat360 serve` — the examiner's workstation in the browser (SPEC §9);
//! - [`daemon`]: `flat360 run` — watched folders, streams, supervision, metrics;
//! - [`cmds`]: one module per command-line verb, thin wiring over the above;
//! - [`error`]: the error kinds every module returns.
//!
//! `ARCHITECTURE.md` has the map: how a frame flows, who owns what, the invariants.

#![warn(missing_docs)]
#![deny(unreachable_pub)]
#![deny(unsafe_code)]

pub mod calibrate;
pub mod cluster;
pub mod cmds;
pub mod config;
pub mod daemon;
pub mod error;
pub mod geometry;
pub mod measure;
pub mod media;
pub mod pipeline;
pub mod provenance;
pub mod remap;
pub mod report;
pub mod serve;
pub mod synth;

pub use error::{Error, Result};
