//! Media input and output: still images (JPEG, PNG, TIFF, in `still`), and video through
//! FFmpeg (`video`: files, RTSP and HTTP streams, frame-exact positioning, YUV→RGB, H.264 and
//! FFV1 writing; `selection`: which frames the views want, so the decoder leaves the others
//! undecoded), on the same [`Plane`](crate::remap::Plane) type; `ffmpeg_log` turns
//! FFmpeg's log into damage reports.
//!
//! This module never writes over an input: outputs go to a temporary name in the destination
//! folder and are renamed into place once complete.

pub mod ffmpeg_log;
pub mod selection;
pub mod still;
pub mod video;
