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
use crate::provenance::LedgerClient;
use serde_json::json;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The sidecar's format is provenance's (it checks sidecars); this module writes it.
pub use crate::provenance::frames::{parse_sidecar, SIDECAR_HEADER, SIDECAR_HEADER_V2};

/// Frames per sidecar when a recording is longer (one hour at 30 fps).
pub const DEFAULT_SEGMENT_FRAMES: u64 = 108_000;

/// A decoded frame as its commitment needs it.
#[derive(Debug, Clone)]
pub struct Hashed {
    /// 0-based index in presentation order.
    pub index: u64,
    /// Presentation timestamp.
    pub pts: Option<i64>,
    /// SHA-256 of the packed planes, hex.
    pub sha256: String,
    /// Size, pixel format and time base, as recorded (null for a frame not decoded).
    pub format: serde_json::Value,
    /// The hash is of the frame's compressed packet: it was not decoded (or only as a
    /// reference for others) and its pixels were not hashed.
    pub packet: bool,
}

impl Hashed {
    /// Hashes a decoded frame.
    pub fn of(f: &VideoFrame) -> Hashed {
        Hashed {
            index: f.index,
            pts: f.pts,
            sha256: f.sha256(),
            format: json!({ "width": f.width(), "height": f.height(),
                            "pixel_format": if f.full_range { "yuvj420p" } else { "yuv420p" },
                            "time_base": format!("{}/{}", f.time_base.0, f.time_base.1) }),
            packet: false,
        }
    }

    /// A frame left undecoded, by its packet.
    pub fn packet(f: &SkippedFrame) -> Hashed {
        Hashed {
            index: f.index,
            pts: f.pts,
            sha256: f.packet_sha256.clone(),
            format: serde_json::Value::Null,
            packet: true,
        }
    }
}

/// Frame hashes gathered for one recording, committed in segments.
pub struct FrameLog {
    /// Sidecar files are `{prefix}.{first frame:09}.frames`.
    prefix: PathBuf,
    /// The recording, as recorded.
    input: String,
    segment_frames: u64,
    text: String,
    frontier: Frontier,
    first: Option<u64>,
    last: u64,
    format: Option<serde_json::Value>,
    /// Frames of the segment committed by their packet.
    packets: u64,
}

impl FrameLog {
    /// A log for `input` whose sidecars start with `prefix`.
    pub fn new(prefix: PathBuf, input: &str, segment_frames: u64) -> FrameLog {
        FrameLog {
            prefix,
            input: input.to_string(),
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
        if !f.format.is_null() {
            self.format.get_or_insert_with(|| f.format.clone());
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
        let mut record = json!({
            "view": "frame hashes",
            "frames": {
                "input": self.input, "first": first, "last": self.last, "count": frontier.size(),
                "merkle_root": hex::encode(frontier.root()), "tree": "rfc6962-sha256",
                "leaf": "sha256 of the frame's packed Y, U, V planes (32 raw bytes)",
            },
        });
        if packets > 0 {
            if let Some(o) = record.get_mut("frames").and_then(|f| f.as_object_mut()) {
                o.insert("decoded".into(), json!(frontier.size() - packets));
                o.insert("not_decoded".into(), json!(packets));
                o.insert(
                    "leaf".into(),
                    json!(
                        "decoded: sha256 of the frame's packed Y, U, V planes (32 raw bytes); not decoded: \
                           \"packet\" then the sha256 of its compressed packet (6 + 32 bytes)"
                    ),
                );
            }
        }
        if let (Some(frames), Some(format)) = (record.get_mut("frames"), self.format.take()) {
            crate::provenance::merge(frames, format);
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        ledger.publish(&path, body.as_bytes(), record)?;
        Ok(())
    }
}
