//! Frame commitments: the SHA-256 of every decoded frame's pixels, committed per recording
//! (or per segment of a live stream) instead of one ledger record per frame. The hashes go to
//! a sidecar file, published through the ledger like an output (so its SHA-256 is recorded
//! and checked by `verify`); the record also carries an RFC 6962 Merkle root over the frames,
//! so any single frame's hash can be proven from the sidecar without trusting it whole.
//!
//! Sidecar format (text, one frame per line after a header line):
//! `# flat360 frames 1: index pts sha256` then `{index} {pts or -} {sha256 hex}`.
//! A frame's hash is the SHA-256 of its Y, U and V planes, each packed row after row without
//! padding — what `ffmpeg -i … -f framehash -hash sha256 -pix_fmt yuv420p` prints for it.
//! Merkle leaves are the 32 raw bytes of each frame hash, in frame order.

use crate::error::{Error, Result};
use crate::media::video::{SkippedFrame, VideoFrame};
use crate::provenance::frames::frame_leaf;
use crate::provenance::merkle::Frontier;
use crate::provenance::{body, LedgerClient, RecordedPath, Sha256};
use std::fmt::Write as _;
use std::path::PathBuf;

/// The sidecar's format is provenance's (it checks sidecars); this module writes it.
pub use crate::provenance::frames::{parse_sidecar, SIDECAR_HEADER, SIDECAR_HEADER_V2};

/// Frames per sidecar when a recording is longer (one hour at 30 fps).
pub const DEFAULT_SEGMENT_FRAMES: u64 = 108_000;

/// A decoded frame's size, pixel format and time base, as its records give them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameFormat {
    /// Width in pixels.
    pub width: Option<u64>,
    /// Height in pixels.
    pub height: Option<u64>,
    /// `yuv420p` or `yuvj420p` (full range).
    pub pixel_format: Option<String>,
    /// The stream's time base, "num/den" seconds.
    pub time_base: Option<String>,
}

impl FrameFormat {
    /// Of a decoded frame.
    pub fn of(f: &VideoFrame) -> FrameFormat {
        FrameFormat {
            width: Some(u64::from(f.width())),
            height: Some(u64::from(f.height())),
            pixel_format: Some(pixel_format(f).into()),
            time_base: Some(time_base(f)),
        }
    }
}

/// The pixel format a decoded frame's hash is of: `yuvj420p` for full range, else `yuv420p`.
pub fn pixel_format(f: &VideoFrame) -> &'static str {
    if f.full_range {
        "yuvj420p"
    } else {
        "yuv420p"
    }
}

fn time_base(f: &VideoFrame) -> String {
    format!("{}/{}", f.time_base.0, f.time_base.1)
}

/// A decoded video frame's `frame` record (`extract`, the workstation's exports): its index,
/// timestamps, size, pixel format and the SHA-256 of its pixels.
pub fn frame_record(f: &VideoFrame) -> body::Frame {
    body::Frame {
        index: f.index,
        width: u64::from(f.width()),
        height: u64::from(f.height()),
        pixel_format: pixel_format(f).into(),
        sha256: f.sha256().into(),
        pts: Some(f.pts),
        time_base: Some(time_base(f)),
        time: Some(f.time),
    }
}

/// A decoded frame as its commitment needs it.
#[derive(Debug, Clone)]
pub struct Hashed {
    /// 0-based index in presentation order.
    pub index: u64,
    /// Presentation timestamp.
    pub pts: Option<i64>,
    /// SHA-256 of the packed planes, hex.
    pub sha256: String,
    /// Size, pixel format and time base, as recorded (None for a frame not decoded).
    pub format: Option<FrameFormat>,
    /// The hash is of the frame's compressed packet: it was not decoded (or only as a
    /// reference for others) and its pixels were not hashed.
    pub packet: bool,
}

impl Hashed {
    /// Hashes a decoded frame.
    pub fn of(f: &VideoFrame) -> Hashed {
        Hashed { index: f.index, pts: f.pts, sha256: f.sha256(), format: Some(FrameFormat::of(f)), packet: false }
    }

    /// A frame left undecoded, by its packet.
    pub fn packet(f: &SkippedFrame) -> Hashed {
        Hashed { index: f.index, pts: f.pts, sha256: f.packet_sha256.clone(), format: None, packet: true }
    }
}

/// Frame hashes gathered for one recording, committed in segments.
pub struct FrameLog {
    /// Sidecar files are `{prefix}.{first frame:09}.frames`.
    prefix: PathBuf,
    /// The recording, as recorded.
    input: String,
    /// Its SHA-256, when it is a file.
    input_sha256: Option<String>,
    segment_frames: u64,
    text: String,
    frontier: Frontier,
    first: Option<u64>,
    last: u64,
    format: Option<FrameFormat>,
    /// Frames of the segment committed by their packet.
    packets: u64,
}

impl FrameLog {
    /// A log for `input` whose sidecars start with `prefix`.
    pub fn new(prefix: PathBuf, input: &str, input_sha256: Option<&str>, segment_frames: u64) -> FrameLog {
        FrameLog {
            prefix,
            input: input.to_string(),
            input_sha256: input_sha256.map(String::from),
            segment_frames: segment_frames.max(1),
            text: String::new(),
            frontier: Frontier::default(),
            first: None,
            last: 0,
            format: None,
            packets: 0,
        }
    }

    /// Adds a decoded frame; commits a full segment.
    pub fn push(&mut self, f: &VideoFrame, ledger: &LedgerClient) -> Result<()> {
        self.push_hash(&Hashed::of(f), ledger)
    }

    /// Adds a frame known by its hash (a frame a live source dropped before its views were
    /// rendered: it was decoded, so it is committed too); commits a full segment.
    pub fn push_hash(&mut self, f: &Hashed, ledger: &LedgerClient) -> Result<()> {
        let hex = &f.sha256;
        let leaf = frame_leaf(hex, f.packet).ok_or_else(|| Error::Internal(format!("frame hash {hex:?}")))?;
        self.frontier.push(leaf);
        let pts = f.pts.map_or("-".to_string(), |p| p.to_string());
        let kind = if f.packet { " packet" } else { "" };
        let _ = writeln!(self.text, "{} {pts} {hex}{kind}", f.index);
        self.packets += u64::from(f.packet);
        self.first.get_or_insert(f.index);
        self.last = f.index;
        if let Some(format) = &f.format {
            self.format.get_or_insert_with(|| format.clone());
        }
        if self.frontier.size() >= self.segment_frames {
            self.commit(ledger)?;
        }
        Ok(())
    }

    /// Writes the sidecar of the frames gathered so far and records it with their root.
    pub fn commit(&mut self, ledger: &LedgerClient) -> Result<()> {
        let Some(first) = self.first.take() else { return Ok(()) };
        // A recording flattened again (another view, a retry) gets a sidecar of its own.
        let named = |k: u32| {
            let mut p = self.prefix.as_os_str().to_os_string();
            p.push(if k == 1 { format!(".{first:09}.frames") } else { format!(".{first:09}_{k}.frames") });
            PathBuf::from(p)
        };
        let path = (1..).map(named).find(|p| !p.exists()).unwrap_or_else(|| named(1));
        // Version 1 when every frame was decoded and hashed (as before frames could be left
        // undecoded), version 2 when some are committed by their packet.
        let packets = std::mem::take(&mut self.packets);
        let header = if packets > 0 { SIDECAR_HEADER_V2 } else { SIDECAR_HEADER };
        let body = format!("{header}\n{}", std::mem::take(&mut self.text));
        let frontier = std::mem::take(&mut self.frontier);
        let format = self.format.take().unwrap_or_default();
        let mut frames = body::Frames {
            input: RecordedPath(self.input.clone()),
            input_sha256: self.input_sha256.as_deref().map(Sha256::from),
            first,
            last: self.last,
            count: frontier.size(),
            merkle_root: hex::encode(frontier.root()),
            tree: "rfc6962-sha256".into(),
            leaf: "sha256 of the frame's packed Y, U, V planes (32 raw bytes)".into(),
            width: format.width,
            height: format.height,
            pixel_format: format.pixel_format,
            time_base: format.time_base,
            ..body::Frames::default()
        };
        if packets > 0 {
            frames.decoded = Some(frontier.size() - packets);
            frames.not_decoded = Some(packets);
            frames.leaf = "decoded: sha256 of the frame's packed Y, U, V planes (32 raw bytes); not decoded: \
                           \"packet\" then the sha256 of its compressed packet (6 + 32 bytes)"
                .into();
        }
        let record = body::Output { frames: Some(frames), ..body::Output::of_view("frame hashes") };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        ledger.publish(&path, body.as_bytes(), record)?;
        Ok(())
    }
}
