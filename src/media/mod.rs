//! Media input and output: still images now (JPEG, PNG, TIFF); video decoding and encoding
//! through FFmpeg build on the same [`Plane`](crate::remap::Plane) type.
//!
//! This module never writes over an input: outputs go to a temporary name in the destination
//! folder and are renamed into place once complete.

pub mod ffmpeg_log;
pub mod still;
pub mod video;
