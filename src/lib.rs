//! flat360: flattens 360° surveillance imagery (ceiling fisheye, dual fisheye, equirectangular)
//! into ordinary perspective views, fast and deterministically, for forensic use.
//!
//! The library is organised by domain: [`geometry`] (pure camera math), [`remap`] (lookup
//! tables and sampling), [`media`] (image files), [`config`] (the schema shared by the
//! configuration file and the command line), [`synth`] (a ray-casting scene renderer that
//! makes test fixtures) and [`cmds`] (one module per command-line verb).

#![warn(missing_docs)]
#![deny(unreachable_pub)]
#![deny(unsafe_code)]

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
pub mod synth;

pub use error::{Error, Result};
