//! Video input and output through the system's FFmpeg (`ffmpeg-next`): decoding files and
//! network streams (RTSP over TCP, HTTP/HTTPS, MPEG-TS, MJPEG over HTTP) into planar YUV 4:2:0
//! frames that keep their index, presentation time and time base; frame-exact positioning;
//! and encoding views as H.264 in MP4 or FFV1 in Matroska with the input's frame timing.
//!
//! Inputs are opened read-only. FFmpeg's own log is silenced unless `FLAT360_LOG` asks for
//! debug output, so a damaged file gives flat360's one-line errors, not decoder chatter; the
//! errors it would have printed are counted as damage instead ([`super::ffmpeg_log`]).

use super::selection::{h264_disposable, hevc_disposable, hevc_packet, hevc_top_sub_layer, intra_only, Selection};
use crate::error::{Error, Result};
use crate::remap::{Plane, Samples, SharedSamples};
use ff::format::Pixel;
use ff::software::scaling;
use ffmpeg_next as ff;
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Once};
use std::time::{Duration, Instant};

static INIT: Once = Once::new();

/// Decoding threads per opened video; 0 = as many as the machine has cores.
static DECODER_THREADS: AtomicUsize = AtomicUsize::new(0);

/// Bounds the decoding threads of every video opened from now on (`--threads`,
/// `daemon.threads`); 0 = as many as the machine has cores. The decoded frames are the same
/// whatever the count.
pub fn set_decoder_threads(n: usize) {
    DECODER_THREADS.store(n, Ordering::Relaxed);
}

/// The decoding threads set by [`set_decoder_threads`] (0 = every core).
pub fn decoder_threads() -> usize {
    DECODER_THREADS.load(Ordering::Relaxed)
}

/// Initialises FFmpeg once per process.
pub fn init() {
    INIT.call_once(|| {
        let _ = ff::init();
        let debug = std::env::var("FLAT360_LOG").map(|v| v.contains("debug") || v.contains("trace")).unwrap_or(false);
        super::ffmpeg_log::install(debug);
    });
}

/// A decoded frame in planar YUV 4:2:0.
#[derive(Debug, Clone)]
pub struct VideoFrame {
    /// 0-based index in presentation order.
    pub index: u64,
    /// Presentation timestamp in `time_base` units, as the container gave it.
    pub pts: Option<i64>,
    /// The stream's time base (numerator, denominator).
    pub time_base: (i32, i32),
    /// Seconds since the first frame's presentation time.
    pub time: f64,
    /// Y, U and V planes (U and V at half width and height, rounded up).
    pub planes: [Plane; 3],
    /// Full-range (JPEG) levels rather than limited (studio) range.
    pub full_range: bool,
    /// The container marks it a keyframe.
    pub key: bool,
}

/// A frame of the recording that was not decoded because no view wanted it and no wanted
/// frame depends on it: counted in its place, known by its compressed packet.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedFrame {
    /// 0-based index in presentation order (as a full decode numbers it).
    pub index: u64,
    /// Presentation timestamp, as the container gave it.
    pub pts: Option<i64>,
    /// Seconds since the first frame's presentation time.
    pub time: f64,
    /// The container marks it a keyframe.
    pub key: bool,
    /// SHA-256 of the packet's bytes (what `ffprobe -show_packets -show_data_hash sha256`
    /// prints as its `data_hash`), hex.
    pub packet_sha256: String,
}

/// What the decoder gives for each frame of the recording, in presentation order.
#[derive(Debug)]
pub enum Item {
    /// A decoded frame, with which views want it (`None`: no selection was set).
    Decoded(VideoFrame, Option<Vec<bool>>),
    /// A frame left undecoded.
    Skipped(SkippedFrame),
}

impl VideoFrame {
    /// Frame width.
    pub fn width(&self) -> u32 {
        self.planes[0].width
    }

    /// Frame height.
    pub fn height(&self) -> u32 {
        self.planes[0].height
    }

    /// SHA-256 of the decoded pixels: the Y, U and V planes, rows packed without padding.
    pub fn sha256(&self) -> String {
        let mut h = Sha256::new();
        for p in &self.planes {
            h.update(&p.data);
        }
        hex::encode(h.finalize())
    }

    /// The black of this frame's range, as (Y, U, V).
    pub fn black(&self) -> [u8; 3] {
        if self.full_range {
            [0, 128, 128]
        } else {
            [16, 128, 128]
        }
    }
}

/// One plane of a decoded frame, read in place: FFmpeg does not write to a buffer it has
/// returned, and the frame holds its reference until the last view has been rendered.
struct DecodedPlane {
    frame: std::sync::Arc<ff::frame::Video>,
    index: usize,
}

impl SharedSamples for DecodedPlane {
    fn samples(&self) -> &[u8] {
        self.frame.data(self.index)
    }
}

/// A source is a file path or a stream URL.
pub fn is_url(s: &str) -> bool {
    ["rtsp://", "rtsps://", "http://", "https://", "rtmp://", "udp://", "tcp://", "srt://"]
        .iter()
        .any(|p| s.starts_with(p))
}

/// True when `path`'s extension names a video container flat360 reads.
pub fn is_video_path(path: &Path) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    ["mp4", "mkv", "avi", "mjpeg", "mjpg", "mov", "ts", "m4v", "h264", "264", "h265", "265", "hevc", "webm"]
        .contains(&ext.as_str())
}

/// Options for opening a source.
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    /// Socket/read timeout for network sources, seconds (default 10).
    pub timeout_s: Option<u32>,
    /// The file to open, by its real name, when the source text names a file: a name that
    /// is not UTF-8 has no exact text, so the source text is then only how it is shown.
    pub file: Option<std::path::PathBuf>,
}

/// A decoding error that keeps FFmpeg's own error as its source.
fn ff_err(src: &str, what: &str, e: ff::Error) -> Error {
    Error::decode_from(redacted(src), what, e)
}

fn derr(src: &str, reason: impl std::fmt::Display) -> Error {
    Error::decode(redacted(src), reason.to_string().replace(src, &redacted(src)))
}

/// A source as it may be shown: see [`crate::config::redacted_url`].
pub fn redacted(src: &str) -> String {
    crate::config::redacted_url(src)
}

/// A damaged stretch found while decoding.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// The index the next good frame gets (damage lies just before it).
    pub at_frame: u64,
    /// What the demuxer or decoder said.
    pub reason: String,
}

/// The stall deadline of a network source: FFmpeg's interrupt callback gives up on a read
/// when no frame has come for `limit` — a server that drips one byte a second defeats
/// socket timeouts, not this.
#[derive(Debug)]
struct Deadline {
    started: Instant,
    /// Milliseconds after `started` of the last frame (or of opening).
    last_ms: AtomicU64,
    limit_ms: u64,
    expired: AtomicBool,
}

impl Deadline {
    fn new(limit: Duration) -> Deadline {
        Deadline {
            started: Instant::now(),
            last_ms: AtomicU64::new(0),
            limit_ms: limit.as_millis() as u64,
            expired: AtomicBool::new(false),
        }
    }

    fn touch(&self) {
        self.last_ms.store(self.started.elapsed().as_millis() as u64, Ordering::Relaxed);
    }

    /// Whether the wait for the next frame has lasted longer than the limit (sticky).
    fn check(&self) -> bool {
        let waited = (self.started.elapsed().as_millis() as u64).saturating_sub(self.last_ms.load(Ordering::Relaxed));
        if waited > self.limit_ms {
            self.expired.store(true, Ordering::Relaxed);
        }
        self.expired.load(Ordering::Relaxed)
    }
}

/// Decodes one video stream into [`VideoFrame`]s in presentation order.
pub struct Decoder {
    /// The open file FFmpeg reads (through `/proc/self/fd`), kept open while it does.
    _file: Option<std::fs::File>,
    /// A network source's stall deadline.
    deadline: Option<Arc<Deadline>>,
    src: String,
    ictx: ff::format::context::Input,
    stream: usize,
    decoder: ff::decoder::Video,
    time_base: ff::Rational,
    scaler: Option<(Pixel, u32, u32, scaling::Context)>,
    next_index: u64,
    first_pts: Option<i64>,
    eof_sent: bool,
    finished: bool,
    /// Damage found so far.
    pub damage: Vec<Damage>,
    /// Errors the demuxer and decoder log; declared after them so it outlives their threads.
    errors: super::ffmpeg_log::Watch,
    /// Frames the container says the stream has (0 when unknown).
    pub declared_frames: u64,
    /// Average frame rate, when known.
    pub frame_rate: Option<(i32, i32)>,
    /// The rotation (degrees counter-clockwise, −180…180, as `ffprobe` prints it) the
    /// container's display matrix asks players to show the picture with, when not 0. flat360 flattens the picture
    /// as coded and records this beside its outputs.
    pub display_rotation: Option<f64>,
    /// Which frames the views want ([`Decoder::select`]).
    selection: Option<Selection>,
    /// Leaving frames undecoded, when the selection allows it.
    skipper: Option<Skipper>,
    /// Keyframe flags of the packets sent, by pts, until their frames come out.
    keys: BTreeMap<i64, bool>,
    /// H.264 pictures that are no reference and show before this pts are not decoded
    /// ([`Recording::decode_run`]: a seek needs the reference pictures before its frame only).
    unreferenced_before: Option<i64>,
    /// The index of the last frame [`Recording::decode_run`] consumed (the next one it
    /// decodes follows it), while that is known.
    run_at: Option<u64>,
    /// An HEVC stream's highest temporal sub-layer, from the parameter sets of its codec
    /// configuration (in-band ones update it as they come).
    hevc_top: Option<u8>,
}

/// Packets read ahead of those sent to the decoder before a packet's place in presentation
/// order is taken as known: H.264 and HEVC reorder at most 16 pictures.
const REORDER_DEPTH: u64 = 16;

/// What becomes of one frame of the recording when frames may be left undecoded.
enum SlotState {
    /// Its packet is not yet sent or skipped.
    Ungated,
    /// Left undecoded.
    Skipped,
    /// Sent to the decoder; its picture has not come out yet.
    Sent,
    /// Its picture.
    Decoded(ff::frame::Video),
    /// Sent, but the decoder gave no picture for it.
    Lost,
}

/// One frame, numbered and chosen in presentation order.
struct Slot {
    /// The presentation order key (the pts, or a count where the container has none).
    order: i64,
    pts: Option<i64>,
    index: u64,
    time: f64,
    key: bool,
    wanted: Vec<bool>,
    packet_sha256: String,
    state: SlotState,
    /// Pictures of later frames that came out while this one was waiting for its own.
    passed: u64,
}

/// The state of a decoder that leaves undecoded what no view wants: packets are read
/// [`REORDER_DEPTH`] ahead, numbered in presentation order (as a full decode numbers the
/// frames), chosen by the [`Selection`] in that order, and only then sent to the decoder or
/// skipped, in decoding order.
struct Skipper {
    intra: bool,
    keyframes_only: bool,
    h264: bool,
    /// HEVC: sub-layer non-reference pictures of the top sub-layer are told from their packets.
    hevc: bool,
    /// The stream's highest temporal sub-layer, when its parameter sets have said.
    hevc_top: Option<u8>,
    depth: u64,
    /// Video packets read.
    read: u64,
    /// Packets sent to the decoder.
    sent: u64,
    /// Read, not yet sent or skipped, in decoding order: (order, packet).
    ahead: VecDeque<(i64, ff::Packet)>,
    /// Read, not yet numbered: order → (read position, keyframe, has a pts).
    unchosen: BTreeMap<i64, (u64, bool, Option<i64>)>,
    /// Numbered, not yet given out, by index from `chosen_from`.
    chosen: VecDeque<Slot>,
    chosen_from: u64,
    /// Order key → index, for the frames in `chosen`.
    by_order: HashMap<i64, u64>,
    /// The next index to give.
    next_chosen: u64,
    last_chosen_order: Option<i64>,
    max_order: Option<i64>,
    eof_read: bool,
    drained: bool,
}

impl Skipper {
    fn slot(&mut self, index: u64) -> Option<&mut Slot> {
        let k = index.checked_sub(self.chosen_from)?;
        self.chosen.get_mut(k as usize)
    }
}

/// A copy of the codec parameters' extradata (the parameter sets of H.264's avcC or HEVC's
/// hvcC record, or Annex B ones); empty when there is none. ffmpeg-next has no safe accessor.
#[allow(unsafe_code)]
fn extradata(p: &ff::codec::Parameters) -> Vec<u8> {
    // SAFETY: `p` holds a valid AVCodecParameters for the duration of the borrow, and FFmpeg
    // keeps its `extradata` either null or pointing at `extradata_size` readable bytes; the
    // bytes are copied before the borrow ends.
    unsafe {
        let raw = p.as_ptr();
        let (data, size) = ((*raw).extradata, (*raw).extradata_size);
        if data.is_null() || size <= 0 {
            return Vec::new();
        }
        std::slice::from_raw_parts(data, size as usize).to_vec()
    }
}

/// The counter-clockwise rotation in degrees of a display matrix (nine 16.16 fixed-point
/// `i32`s, rows first, as FFmpeg's `av_display_rotation_get`), or None when it is not one.
pub fn display_rotation(matrix: &[u8]) -> Option<f64> {
    let m: Vec<f64> =
        matrix.chunks_exact(4).take(9).map(|b| i32::from_ne_bytes([b[0], b[1], b[2], b[3]]) as f64 / 65536.0).collect();
    if m.len() < 9 {
        return None;
    }
    let (s0, s1) = (m[0].hypot(m[3]), m[1].hypot(m[4]));
    if s0 == 0.0 || s1 == 0.0 {
        return None;
    }
    let r = -(m[1] / s1).atan2(m[0] / s0).to_degrees();
    // Round away the fixed point's noise; -0 is 0.
    Some((r * 1000.0).round() / 1000.0 + 0.0)
}

impl Decoder {
    /// Opens a file or URL and its best video stream.
    pub fn open(src: &str, opts: &OpenOptions) -> Result<Decoder> {
        init();
        let mut dict = ff::Dictionary::new();
        let deadline = is_url(src)
            .then(|| Arc::new(Deadline::new(Duration::from_secs(opts.timeout_s.unwrap_or(10).max(1) as u64))));
        if is_url(src) {
            let t = opts.timeout_s.unwrap_or(10).max(1) as u64 * 1_000_000;
            if src.starts_with("rtsp") {
                dict.set("rtsp_transport", "tcp");
                dict.set("timeout", &t.to_string());
            } else {
                dict.set("rw_timeout", &t.to_string());
            }
        }
        // A file is opened here, by its real name, and FFmpeg reads it through the open
        // descriptor: any name works (FFmpeg's path API takes only UTF-8 text), and what is
        // read is the file that was checked.
        let mut file = None;
        if !is_url(src) {
            let p = opts.file.as_deref().unwrap_or(Path::new(src));
            let meta = std::fs::metadata(p).map_err(|e| Error::io(p, e))?;
            if !meta.is_file() {
                return Err(derr(src, "not a regular file (a folder, a device or a pipe is never read)"));
            }
            if meta.len() == 0 {
                return Err(derr(src, "empty file"));
            }
            file = Some(std::fs::File::open(p).map_err(|e| Error::io(p, e))?);
        }
        let by_fd = file.as_ref().map(|f| format!("/proc/self/fd/{}", std::os::fd::AsRawFd::as_raw_fd(f)));
        let opened = match (&deadline, &by_fd) {
            (_, Some(fd)) => ff::format::input_with_dictionary(fd, dict),
            (Some(d), None) => {
                let d = d.clone();
                ff::format::input_with_interrupt_and_dictionary(&src, move || d.check(), dict)
            }
            (None, None) => ff::format::input_with_dictionary(&src, dict),
        };
        let stalled = || deadline.as_ref().is_some_and(|d| d.expired.load(Ordering::Relaxed));
        let mut ictx = opened.map_err(|e| match stalled() {
            true => derr(
                src,
                format!("stalled: nothing decodable within {} s of connecting", opts.timeout_s.unwrap_or(10).max(1)),
            ),
            false => ff_err(src, "cannot open", e),
        })?;
        let errors = super::ffmpeg_log::Watch::new();
        errors.tag_input(&mut ictx);
        let st = ictx.streams().best(ff::media::Type::Video).ok_or_else(|| derr(src, "no video stream"))?;
        let stream = st.index();
        let time_base = st.time_base();
        let declared_frames = st.frames().max(0) as u64;
        let display_rotation = st
            .side_data()
            .filter(|d| d.kind() == ff::codec::packet::side_data::Type::DisplayMatrix)
            .find_map(|d| display_rotation(d.data()))
            .filter(|r| *r != 0.0);
        let rate = st.avg_frame_rate();
        let frame_rate =
            (rate.numerator() > 0 && rate.denominator() > 0).then(|| (rate.numerator(), rate.denominator()));
        let hevc_top = (st.parameters().id() == ff::codec::Id::HEVC)
            .then(|| hevc_top_sub_layer(&extradata(&st.parameters())))
            .flatten();
        let mut ctx = ff::codec::context::Context::from_parameters(st.parameters())
            .map_err(|e| ff_err(src, "codec parameters", e))?;
        // FFmpeg's decoders are bit-exact whatever the thread count, so decode on every core
        // unless bounded (`--threads`).
        ctx.set_threading(ff::codec::threading::Config {
            kind: ff::codec::threading::Type::Frame,
            count: decoder_threads(),
            safe: false,
        });
        errors.tag_codec(&mut ctx);
        let decoder = ctx.decoder().video().map_err(|e| ff_err(src, "no decoder", e))?;
        Ok(Decoder {
            _file: file,
            deadline,
            src: src.to_string(),
            ictx,
            stream,
            decoder,
            time_base,
            scaler: None,
            next_index: 0,
            first_pts: None,
            eof_sent: false,
            finished: false,
            damage: Vec::new(),
            errors,
            declared_frames,
            frame_rate,
            display_rotation,
            selection: None,
            skipper: None,
            keys: BTreeMap::new(),
            unreferenced_before: None,
            run_at: None,
            hevc_top,
        })
    }

    /// Sets which frames the views want, before the first frame is asked for: frames are then
    /// given out by [`Decoder::next_item`] with the views that want them, and — where the
    /// container's timestamps fix each packet's place in presentation order, or the codec codes
    /// every picture on its own — a frame no view wants is left undecoded when nothing wanted
    /// depends on it: with only keyframes wanted the decoder skips the others
    /// (`AVDISCARD_NONKEY`, and their packets are not sent), an intra-only codec (MJPEG)
    /// decodes only wanted pictures, and an H.264 picture that is no reference (every slice
    /// with `nal_ref_idc` 0) or an HEVC sub-layer non-reference picture of the stream's top
    /// sub-layer is not decoded unless wanted. A frame decoded only as a reference
    /// is given out as skipped too (its pixels are not hashed). Numbering, times and
    /// keyframe flags are those of a full decode.
    pub fn select(&mut self, selection: Selection) {
        let id = self.decoder.id();
        let intra = intra_only(id);
        let name = self.ictx.format().name().to_string();
        let timed = ["mp4", "mov", "matroska", "avi", "mpegts", "rtsp", "rtp", "sdp", "flv", "nut"]
            .iter()
            .any(|n| name.split(',').any(|p| p == *n));
        if !selection.wants_all() && (intra || timed) && self.next_index == 0 {
            let keyframes_only = selection.keyframes_only();
            if keyframes_only && !intra {
                self.decoder.skip_frame(ff::Discard::NonKey);
            }
            self.skipper = Some(Skipper {
                intra,
                keyframes_only,
                h264: id == ff::codec::Id::H264,
                hevc: id == ff::codec::Id::HEVC,
                hevc_top: self.hevc_top,
                depth: if intra { 0 } else { REORDER_DEPTH },
                read: 0,
                sent: 0,
                ahead: VecDeque::new(),
                unchosen: BTreeMap::new(),
                chosen: VecDeque::new(),
                chosen_from: 0,
                by_order: HashMap::new(),
                next_chosen: 0,
                last_chosen_order: None,
                max_order: None,
                eof_read: false,
                drained: false,
            });
        }
        self.selection = Some(selection);
    }

    /// True when frames may be left undecoded ([`Decoder::select`]).
    pub fn skips(&self) -> bool {
        self.skipper.is_some()
    }

    /// With frames left undecoded: how many packets were sent to the decoder so far (the
    /// wanted pictures and those they depend on).
    pub fn packets_sent(&self) -> Option<u64> {
        self.skipper.as_ref().map(|sk| sk.sent)
    }

    /// The next frame of the recording, decoded or left undecoded, or `None` at the end.
    pub fn next_item(&mut self) -> Result<Option<Item>> {
        if self.skipper.is_some() {
            return self.next_selected();
        }
        let Some(f) = self.next_frame()? else { return Ok(None) };
        let wanted = self.selection.as_mut().map(|s| s.choose(f.index, f.time, f.key));
        Ok(Some(Item::Decoded(f, wanted)))
    }

    fn next_selected(&mut self) -> Result<Option<Item>> {
        if let Some(d) = &self.deadline {
            d.touch();
        }
        let mut frame = ff::frame::Video::empty();
        loop {
            if let Some(item) = self.give_out()? {
                return Ok(Some(item));
            }
            let Some(sk) = self.skipper.as_mut() else { return Ok(None) };
            if sk.drained {
                if sk.chosen.is_empty() {
                    return Ok(None);
                }
                // Whatever is still waiting was never sent: nothing more can come.
                for slot in sk.chosen.iter_mut() {
                    if matches!(slot.state, SlotState::Sent | SlotState::Ungated) {
                        slot.state = SlotState::Lost;
                    }
                }
                continue;
            }
            match self.decoder.receive_frame(&mut frame) {
                Ok(()) => {
                    if let Some(d) = &self.deadline {
                        d.touch();
                    }
                    let flagged = frame.is_corrupt() || frame.has_decode_errors();
                    self.note_logged_errors(flagged);
                    self.place(std::mem::replace(&mut frame, ff::frame::Video::empty()));
                    continue;
                }
                Err(ff::Error::Eof) => {
                    self.note_logged_errors(false);
                    if let Some(sk) = self.skipper.as_mut() {
                        sk.drained = true;
                    }
                    continue;
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {}
                Err(e) => {
                    self.damage.push(Damage { at_frame: self.next_index, reason: format!("decoder: {e}") });
                }
            }
            self.feed_selected()?;
        }
    }

    /// A picture out of the decoder goes to the frame whose packet it came from (by pts; one
    /// without a pts to the first frame waiting). A decoder that was not given every picture
    /// may give them out of presentation order, so a frame still waiting is taken to have
    /// got none only once the pictures of [`REORDER_DEPTH`] later frames have come out.
    fn place(&mut self, frame: ff::frame::Video) {
        let Some(sk) = self.skipper.as_mut() else { return };
        let by_pts = frame.pts().and_then(|p| sk.by_order.get(&p).copied());
        let target = by_pts
            .filter(|&i| sk.slot(i).is_some_and(|s| matches!(s.state, SlotState::Sent)))
            .or_else(|| sk.chosen.iter().find(|s| matches!(s.state, SlotState::Sent)).map(|s| s.index));
        let Some(target) = target else { return };
        for slot in sk.chosen.iter_mut() {
            if slot.index >= target {
                break;
            }
            if matches!(slot.state, SlotState::Sent) && by_pts.is_some() {
                slot.passed += 1;
                if slot.passed > REORDER_DEPTH {
                    slot.state = SlotState::Lost;
                }
            }
        }
        if let Some(slot) = sk.slot(target) {
            slot.state = SlotState::Decoded(frame);
        }
    }

    /// Gives out the next frame in presentation order once its fate is known.
    fn give_out(&mut self) -> Result<Option<Item>> {
        let Some(sk) = self.skipper.as_mut() else { return Ok(None) };
        let ready = sk
            .chosen
            .front()
            .is_some_and(|s| matches!(s.state, SlotState::Skipped | SlotState::Decoded(_) | SlotState::Lost));
        if !ready {
            return Ok(None);
        }
        let Some(slot) = sk.chosen.pop_front() else { return Ok(None) };
        sk.chosen_from = slot.index + 1;
        sk.by_order.remove(&slot.order);
        let skipped = |slot: &Slot| SkippedFrame {
            index: slot.index,
            pts: slot.pts,
            time: slot.time,
            key: slot.key,
            packet_sha256: slot.packet_sha256.clone(),
        };
        let item = match slot.state {
            SlotState::Decoded(frame) if slot.wanted.iter().any(|w| *w) => {
                self.next_index = slot.index;
                let mut f = self.convert(frame)?;
                f.time = slot.time;
                f.key = slot.key;
                Item::Decoded(f, Some(slot.wanted))
            }
            SlotState::Lost => {
                self.damage.push(Damage {
                    at_frame: slot.index,
                    reason: format!("the decoder gave no picture for frame {}", slot.index),
                });
                Item::Skipped(skipped(&slot))
            }
            _ => Item::Skipped(skipped(&slot)),
        };
        self.next_index = slot.index + 1;
        Ok(Some(item))
    }

    /// Reads one packet of the video stream (or the end), numbers what is settled and sends
    /// or skips what is numbered.
    fn feed_selected(&mut self) -> Result<()> {
        // A decoder that takes no more until its pictures are taken out gets them taken first.
        if !self.gate() {
            return Ok(());
        }
        let Some(sk) = self.skipper.as_mut() else { return Ok(()) };
        if sk.eof_read {
            if !self.eof_sent {
                let _ = self.decoder.send_eof();
                self.eof_sent = true;
            } else if let Some(sk) = self.skipper.as_mut() {
                // The decoder says neither "again" nor "end" after its end: take it as drained.
                sk.drained = true;
            }
            return Ok(());
        }
        loop {
            let mut packet = ff::Packet::empty();
            match packet.read(&mut self.ictx) {
                Ok(()) => {
                    if packet.stream() != self.stream {
                        continue;
                    }
                    self.take_packet(packet);
                    break;
                }
                Err(e) => {
                    if !matches!(e, ff::Error::Eof) {
                        let reason = match &self.deadline {
                            Some(d) if d.expired.load(Ordering::Relaxed) => {
                                format!("stalled: no frame for {} s", d.limit_ms as f64 / 1000.0)
                            }
                            _ => format!("read error: {e}"),
                        };
                        self.damage.push(Damage { at_frame: self.next_index, reason });
                    }
                    if let Some(sk) = self.skipper.as_mut() {
                        sk.eof_read = true;
                    }
                    break;
                }
            }
        }
        self.choose();
        self.gate();
        Ok(())
    }

    fn take_packet(&mut self, packet: ff::Packet) {
        let Some(sk) = self.skipper.as_mut() else { return };
        let seq = sk.read;
        sk.read += 1;
        let next = sk.max_order.map_or(0, |m| m.saturating_add(1));
        let mut order = packet.pts().unwrap_or(next);
        if sk.unchosen.contains_key(&order)
            || sk.by_order.contains_key(&order)
            || sk.last_chosen_order.is_some_and(|l| order <= l)
        {
            self.damage.push(Damage {
                at_frame: sk.next_chosen,
                reason: format!(
                    "packet {seq}: presentation time {order} repeats or comes too late; counted after the others"
                ),
            });
            order = next.max(sk.last_chosen_order.map_or(0, |l| l.saturating_add(1)));
        }
        sk.max_order = Some(sk.max_order.map_or(order, |m| m.max(order)));
        sk.unchosen.insert(order, (seq, packet.is_key(), packet.pts()));
        sk.ahead.push_back((order, packet));
    }

    /// Numbers the frames whose place in presentation order is settled and asks the selection
    /// about each, in that order.
    fn choose(&mut self) {
        let (tb, rate) = (self.time_base, self.frame_rate);
        let Some(sk) = self.skipper.as_mut() else { return };
        while let Some((&order, &(seq, key, pts))) = sk.unchosen.first_key_value() {
            if !sk.eof_read && sk.read - 1 - seq < sk.depth {
                break;
            }
            sk.unchosen.remove(&order);
            let index = sk.next_chosen;
            sk.next_chosen += 1;
            sk.last_chosen_order = Some(order);
            if self.first_pts.is_none() {
                self.first_pts = pts;
            }
            let time = match (pts, self.first_pts) {
                (Some(p), Some(f)) => (p - f) as f64 * tb.numerator() as f64 / tb.denominator().max(1) as f64,
                _ => rate.map(|(n, d)| index as f64 * d as f64 / n as f64).unwrap_or(0.0),
            };
            let wanted = self.selection.as_mut().map(|s| s.choose(index, time, key)).unwrap_or_default();
            if sk.chosen.is_empty() {
                sk.chosen_from = index;
            }
            sk.by_order.insert(order, index);
            sk.chosen.push_back(Slot {
                order,
                pts,
                index,
                time,
                key,
                wanted,
                packet_sha256: String::new(),
                state: SlotState::Ungated,
                passed: 0,
            });
        }
    }

    /// Sends or skips, in decoding order, the packets whose frames are numbered; false when
    /// the decoder takes no more packets until its pictures are taken out.
    fn gate(&mut self) -> bool {
        loop {
            let Some(sk) = self.skipper.as_mut() else { return true };
            let Some(index) = sk.ahead.front().and_then(|(o, _)| sk.by_order.get(o).copied()) else { return true };
            let Some((order, packet)) = sk.ahead.pop_front() else { return true };
            let data = packet.data().unwrap_or(&[]);
            let (intra, keyframes_only, h264) = (sk.intra, sk.keyframes_only, sk.h264);
            // An HEVC packet's parameter sets (they may come in band) before its picture.
            let hevc = sk.hevc.then(|| hevc_packet(data));
            if let Some(top) = hevc.and_then(|p| p.top_sub_layer) {
                sk.hevc_top = Some(top);
            }
            let hevc_top = sk.hevc_top;
            let Some(slot) = sk.slot(index) else { continue };
            if slot.packet_sha256.is_empty() {
                slot.packet_sha256 = hex::encode(Sha256::digest(data));
            }
            let wanted = slot.wanted.iter().any(|w| *w);
            let skip = !wanted
                && (intra
                    || (keyframes_only && !packet.is_key())
                    || (h264 && h264_disposable(data))
                    || hevc.is_some_and(|p| hevc_disposable(&p, hevc_top)));
            if skip {
                slot.state = SlotState::Skipped;
                continue;
            }
            match self.decoder.send_packet(&packet) {
                Ok(()) => {
                    if let Some(sk) = self.skipper.as_mut() {
                        sk.sent += 1;
                    }
                    if let Some(slot) = self.skipper.as_mut().and_then(|sk| sk.slot(index)) {
                        slot.state = SlotState::Sent;
                    }
                    // One packet, then its pictures out: sent back to back, FFmpeg's H.264
                    // decoder was seen to lose the last picture of a stream with pictures left out.
                    return false;
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {
                    if let Some(sk) = self.skipper.as_mut() {
                        sk.ahead.push_front((order, packet));
                    }
                    return false;
                }
                Err(e) => {
                    self.damage.push(Damage { at_frame: index, reason: format!("packet rejected: {e}") });
                    if let Some(slot) = self.skipper.as_mut().and_then(|sk| sk.slot(index)) {
                        slot.state = SlotState::Lost;
                    }
                }
            }
        }
    }

    /// The frame size the stream declares (0 × 0 when it does not say); decoded frames say
    /// for sure.
    pub fn declared_size(&self) -> (u32, u32) {
        (self.decoder.width(), self.decoder.height())
    }

    /// The source as given.
    pub fn source(&self) -> &str {
        &self.src
    }

    /// The stream's time base.
    pub fn time_base(&self) -> (i32, i32) {
        (self.time_base.numerator(), self.time_base.denominator())
    }

    /// Starts again after a seek, as a decoder just opened would: nothing in flight, nothing
    /// remembered of the frames before (first presentation time `first_pts`).
    fn restart(&mut self, first_pts: Option<i64>) {
        self.decoder.flush();
        self.first_pts = first_pts;
        self.next_index = 0;
        self.eof_sent = false;
        self.finished = false;
        self.keys.clear();
        self.unreferenced_before = None;
        self.run_at = None;
        self.damage.clear();
        let _ = self.errors.take();
    }

    /// The next frame, or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<VideoFrame>> {
        // The stall deadline counts from when a frame is asked for: time the caller spends
        // elsewhere (a slow view writer) is not the source's.
        if let Some(d) = &self.deadline {
            d.touch();
        }
        let mut frame = ff::frame::Video::empty();
        loop {
            match self.decoder.receive_frame(&mut frame) {
                Ok(()) => {
                    if let Some(d) = &self.deadline {
                        d.touch();
                    }
                    let flagged = frame.is_corrupt() || frame.has_decode_errors();
                    self.note_logged_errors(flagged);
                    return self.convert(frame).map(Some);
                }
                Err(ff::Error::Eof) => {
                    self.note_logged_errors(false);
                    self.finished = true;
                    return Ok(None);
                }
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {}
                Err(e) => {
                    self.damage.push(Damage { at_frame: self.next_index, reason: format!("decoder: {e}") });
                }
            }
            if self.eof_sent {
                // Drained after EOF and nothing more comes.
                if self.finished {
                    return Ok(None);
                }
            }
            self.feed()?;
        }
    }

    /// Records the errors FFmpeg logged since the last frame (and a frame flagged corrupt) as
    /// damage from frame `next_index` on. A frame-threaded decoder logs while it works up to its
    /// depth of frames ahead of the one it returns, so the reason names that window.
    fn note_logged_errors(&mut self, flagged: bool) {
        match self.errors.take() {
            Some((n, first)) => {
                let more = if n > 1 { format!(" (+{} more)", n - 1) } else { String::new() };
                let last = self.next_index + super::ffmpeg_log::decoder_depth(&self.decoder);
                let reason = format!("{first}{more}, in frames {}–{last}", self.next_index);
                self.damage.push(Damage { at_frame: self.next_index, reason });
            }
            None if flagged => {
                self.damage.push(Damage { at_frame: self.next_index, reason: "frame decoded with errors".into() })
            }
            None => {}
        }
    }

    /// Reads packets until one of the video stream is sent to the decoder (or EOF is sent).
    fn feed(&mut self) -> Result<()> {
        if self.eof_sent {
            self.finished = true;
            return Ok(());
        }
        loop {
            let mut packet = ff::Packet::empty();
            match packet.read(&mut self.ictx) {
                Ok(()) => {
                    if packet.stream() != self.stream {
                        continue;
                    }
                    if let (Some(before), Some(p)) = (self.unreferenced_before, packet.pts()) {
                        if p < before && h264_disposable(packet.data().unwrap_or(&[])) {
                            continue;
                        }
                    }
                    if let Some(p) = packet.pts() {
                        self.keys.insert(p, packet.is_key());
                    }
                    if let Err(e) = self.decoder.send_packet(&packet) {
                        self.damage.push(Damage { at_frame: self.next_index, reason: format!("packet rejected: {e}") });
                    }
                    return Ok(());
                }
                Err(ff::Error::Eof) => {
                    let _ = self.decoder.send_eof();
                    self.eof_sent = true;
                    return Ok(());
                }
                Err(e) => {
                    // A read error: for a file, damage or truncation; for a stream, a drop.
                    let reason = match &self.deadline {
                        Some(d) if d.expired.load(Ordering::Relaxed) => {
                            format!("stalled: no frame for {} s", d.limit_ms as f64 / 1000.0)
                        }
                        _ => format!("read error: {e}"),
                    };
                    self.damage.push(Damage { at_frame: self.next_index, reason });
                    let _ = self.decoder.send_eof();
                    self.eof_sent = true;
                    return Ok(());
                }
            }
        }
    }

    fn convert(&mut self, frame: ff::frame::Video) -> Result<VideoFrame> {
        let (w, h) = (frame.width(), frame.height());
        let fmt = frame.format();
        let full_range = matches!(fmt, Pixel::YUVJ420P | Pixel::YUVJ422P | Pixel::YUVJ444P)
            || frame.color_range() == ff::util::color::Range::JPEG;
        let pts = frame.timestamp().or(frame.pts());
        let key = match frame.pts().and_then(|p| self.keys.remove(&p)) {
            Some(k) => {
                // Packets whose pictures came out before this one's got none: forget them.
                if let Some(p) = frame.pts() {
                    self.keys = self.keys.split_off(&p);
                }
                k
            }
            None => frame.is_key(),
        };
        let yuv = if matches!(fmt, Pixel::YUV420P | Pixel::YUVJ420P) {
            frame
        } else {
            let stale = !matches!(&self.scaler, Some((f, sw, sh, _)) if *f == fmt && *sw == w && *sh == h);
            if stale {
                let ctx = scaling::Context::get(
                    fmt,
                    w,
                    h,
                    Pixel::YUV420P,
                    w,
                    h,
                    scaling::Flags::BICUBIC | scaling::Flags::ACCURATE_RND | scaling::Flags::BITEXACT,
                )
                .map_err(|e| ff_err(&self.src, &format!("pixel format {fmt:?}"), e))?;
                self.scaler = Some((fmt, w, h, ctx));
            }
            let mut out = ff::frame::Video::empty();
            if let Some((_, _, _, ctx)) = self.scaler.as_mut() {
                ctx.run(&frame, &mut out).map_err(|e| ff_err(&self.src, "pixel conversion", e))?;
            }
            out
        };
        // The planes read FFmpeg's buffers where their rows are packed (the usual case: widths
        // that are multiples of 64), and are copied out where rows are padded.
        let yuv = std::sync::Arc::new(yuv);
        let plane = |i: usize, pw: u32, ph: u32| -> Plane {
            let stride = yuv.stride(i);
            let data = yuv.data(i);
            let samples = if stride == pw as usize && data.len() == (pw * ph) as usize {
                Samples::shared(std::sync::Arc::new(DecodedPlane { frame: yuv.clone(), index: i }))
            } else {
                let mut out = Vec::with_capacity((pw * ph) as usize);
                for row in 0..ph as usize {
                    out.extend_from_slice(&data[row * stride..row * stride + pw as usize]);
                }
                out.into()
            };
            Plane { width: pw, height: ph, channels: 1, data: samples }
        };
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let planes = [plane(0, w, h), plane(1, cw, ch), plane(2, cw, ch)];
        if self.first_pts.is_none() {
            self.first_pts = pts;
        }
        let tb = self.time_base;
        let time = match (pts, self.first_pts) {
            (Some(p), Some(f)) => (p - f) as f64 * tb.numerator() as f64 / tb.denominator().max(1) as f64,
            _ => self.frame_rate.map(|(n, d)| self.next_index as f64 * d as f64 / n as f64).unwrap_or(0.0),
        };
        let index = self.next_index;
        self.next_index += 1;
        Ok(VideoFrame { index, pts, time_base: (tb.numerator(), tb.denominator()), time, planes, full_range, key })
    }

    /// Frames given out so far (decoded or, with a selection, left undecoded).
    pub fn frames_decoded(&self) -> u64 {
        self.next_index
    }
}

/// Converts a YUV 4:2:0 frame to packed RGB with FFmpeg's scaler (bicubic chroma upsampling,
/// bit-exact, BT.601 matrix as FFmpeg's default), as `ffmpeg -i … frame.png` does.
pub fn to_rgb(frame_planes: &[Plane; 3], full_range: bool) -> Result<Plane> {
    init();
    let (w, h) = (frame_planes[0].width, frame_planes[0].height);
    let fmt = if full_range { Pixel::YUVJ420P } else { Pixel::YUV420P };
    let mut src = ff::frame::Video::new(fmt, w, h);
    for (i, p) in frame_planes.iter().enumerate() {
        let stride = src.stride(i);
        let dst = src.data_mut(i);
        for row in 0..p.height as usize {
            dst[row * stride..row * stride + p.width as usize]
                .copy_from_slice(&p.data[row * p.width as usize..(row + 1) * p.width as usize]);
        }
    }
    let mut ctx = scaling::Context::get(fmt, w, h, Pixel::RGB24, w, h, scaling::Flags::BICUBIC)
        .map_err(|e| Error::Internal(format!("YUV to RGB: {e}")))?;
    let mut out = ff::frame::Video::empty();
    ctx.run(&src, &mut out).map_err(|e| Error::Internal(format!("YUV to RGB: {e}")))?;
    let stride = out.stride(0);
    let data = out.data(0);
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for row in 0..h as usize {
        rgb.extend_from_slice(&data[row * stride..row * stride + 3 * w as usize]);
    }
    Ok(Plane { width: w, height: h, channels: 3, data: rgb.into() })
}

/// One packet's timing, from a demux-only scan.
#[derive(Debug, Clone, Copy)]
struct PacketInfo {
    pts: i64,
    key: bool,
}

/// What a demux-only pass over a recording's video stream says: every packet's pts and key
/// flag in file order, the distinct pts in presentation order, and whether every packet had
/// one of its own (else frames are numbered by decoding order).
struct Scan {
    packets: Vec<PacketInfo>,
    sorted: Vec<i64>,
    timed: bool,
}

/// Reads every packet of `dec`'s stream to the end without decoding.
fn scan(dec: &mut Decoder) -> Scan {
    let mut packets = Vec::new();
    let mut untimed = false;
    loop {
        let mut p = ff::Packet::empty();
        match p.read(&mut dec.ictx) {
            Ok(()) if p.stream() == dec.stream => match p.pts() {
                Some(pts) => packets.push(PacketInfo { pts, key: p.is_key() }),
                None => untimed = true,
            },
            Ok(()) => {}
            Err(_) => break,
        }
    }
    let mut sorted: Vec<i64> = packets.iter().map(|p| p.pts).collect();
    sorted.sort_unstable();
    sorted.dedup();
    let timed = !untimed && sorted.len() == packets.len() && !sorted.is_empty();
    Scan { packets, sorted, timed }
}

/// Positions a decoder on exactly frame `index` (presentation order) or the frame whose
/// presentation interval contains `seconds` after the first frame, seeking to the preceding
/// keyframe and decoding forward; falls back to decoding from the start when the container's
/// timestamps cannot be trusted. The frame is the one a full decode from the start gives.
pub fn frame_at(src: &str, target: FrameTarget) -> Result<VideoFrame> {
    frame_at_with(src, &OpenOptions::default(), target)
}

/// [`frame_at`] of the file `path` (any name, text or not).
pub fn frame_of_file(path: &Path, target: FrameTarget) -> Result<VideoFrame> {
    let opts = OpenOptions { file: Some(path.to_path_buf()), ..OpenOptions::default() };
    frame_at_with(&path.to_string_lossy(), &opts, target)
}

fn frame_at_with(src: &str, opts: &OpenOptions, target: FrameTarget) -> Result<VideoFrame> {
    // A demux-only scan gives every frame's presentation timestamp.
    let mut dec = Decoder::open(src, opts)?;
    let Scan { packets, sorted, timed } = scan(&mut dec);
    let tb = dec.time_base;
    let timeline = Timeline::new(if timed { &sorted } else { &[] }, tb, dec.frame_rate, dec.declared_frames);
    let wanted_index = timeline.index_of(target, src)?;
    if timed {
        let Some(&target_pts) = sorted.get(wanted_index as usize) else {
            return Err(timeline.past_end(target));
        };
        // The last keyframe at or before the target in presentation time.
        let key_pts = packets.iter().filter(|p| p.key && p.pts <= target_pts).map(|p| p.pts).max();
        if let Some(kp) = key_pts {
            let mut d = Decoder::open(src, opts)?;
            // Seek in stream time base: avformat_seek_file with the video stream's units needs
            // the stream index; ffmpeg-next seeks in AV_TIME_BASE units, so rescale.
            let ts = rescale(kp, tb, ff::Rational(1, 1_000_000));
            if d.ictx.seek(ts, ..ts.saturating_add(1)).is_ok() {
                d.decoder.flush();
                d.first_pts = sorted.first().copied();
                while let Some(mut f) = d.next_frame()? {
                    match f.pts {
                        Some(p) if p == target_pts => {
                            f.index = wanted_index;
                            return Ok(f);
                        }
                        Some(p) if p > target_pts => break,
                        _ => {}
                    }
                }
            }
        }
    }
    // Fallback: decode from the start and count.
    let mut d = Decoder::open(src, opts)?;
    while let Some(f) = d.next_frame()? {
        if f.index == wanted_index {
            return Ok(f);
        }
    }
    Err(Timeline { frames: d.frames_decoded(), ..timeline }.past_end(target))
}

/// A recording's frames in time, from a demux-only scan: what `--at` is resolved against.
#[derive(Debug, Clone)]
struct Timeline {
    /// Presentation timestamps in order, distinct (empty when the container has none).
    pts: Vec<i64>,
    time_base: (i32, i32),
    /// The nominal frame rate.
    rate: Option<(i32, i32)>,
    /// Frames: counted, or declared when untimed (0 = unknown).
    frames: u64,
}

impl Timeline {
    fn new(pts: &[i64], tb: ff::Rational, rate: Option<(i32, i32)>, declared: u64) -> Timeline {
        let frames = if pts.is_empty() { declared } else { pts.len() as u64 };
        Timeline { pts: pts.to_vec(), time_base: (tb.numerator(), tb.denominator().max(1)), rate, frames }
    }

    fn seconds(&self, ticks: i64) -> f64 {
        ticks as f64 * self.time_base.0 as f64 / self.time_base.1 as f64
    }

    /// Seconds from the first frame's presentation time to the end of the last frame.
    fn duration(&self) -> Option<f64> {
        let frame = self.rate.filter(|r| r.0 > 0).map(|(n, d)| d as f64 / n as f64);
        match (self.pts.first(), self.pts.last()) {
            (Some(&a), Some(&b)) => {
                let last = match self.pts.len() {
                    n if n >= 2 => self.seconds(b - self.pts[n - 2]),
                    _ => frame.unwrap_or(0.0),
                };
                Some(self.seconds(b - a) + frame.unwrap_or(last))
            }
            _ => frame.filter(|_| self.frames > 0).map(|f| f * self.frames as f64),
        }
    }

    fn extent(&self) -> String {
        let frames = if self.frames > 0 { format!("{} frames", self.frames) } else { "frames unknown".into() };
        match self.duration() {
            Some(d) => format!("the recording lasts {} ({d:.3} s, {frames})", FrameTarget::Seconds(d)),
            None => format!("the recording's duration is unknown ({frames})"),
        }
    }

    fn past_end(&self, target: FrameTarget) -> Error {
        Error::param("--at", target, format!("past the end: {}", self.extent()))
    }

    /// The 0-based index of the frame `target` names, or an error naming the recording's
    /// extent when there is none.
    fn index_of(&self, target: FrameTarget, src: &str) -> Result<u64> {
        let index = match target {
            FrameTarget::Index(n) => n,
            FrameTarget::Pts(p) => match self.pts.binary_search(&p) {
                Ok(k) => k as u64,
                Err(_) if self.pts.is_empty() => {
                    return Err(Error::param("--at", target, "the recording has no timestamps: use frame:N"))
                }
                Err(k) => {
                    let near: Vec<String> = [k.checked_sub(1), Some(k)]
                        .iter()
                        .flatten()
                        .filter_map(|&i| self.pts.get(i))
                        .map(|p| format!("pts:{p}"))
                        .collect();
                    return Err(Error::param(
                        "--at",
                        target,
                        format!("no frame has this timestamp (nearest: {}); {}", near.join(", "), self.extent()),
                    ));
                }
            },
            FrameTarget::Seconds(t) => {
                if !(t.is_finite() && t >= 0.0) {
                    return Err(Error::param("--at", target, "must be a time at or after the start"));
                }
                if self.duration().is_some_and(|d| t >= d - 1e-9) {
                    return Err(self.past_end(target));
                }
                match self.pts.first() {
                    Some(&first) => {
                        let k = self.pts.partition_point(|&p| self.seconds(p - first) <= t + 1e-9);
                        k.saturating_sub(1) as u64
                    }
                    None => {
                        // Without timestamps: by the nominal frame rate.
                        let (n, d) =
                            self.rate.ok_or_else(|| derr(src, "no timestamps and no frame rate: use --at frame:N"))?;
                        (t * n as f64 / d as f64 + 1e-9).floor() as u64
                    }
                }
            }
        };
        if self.frames > 0 && index >= self.frames {
            return Err(self.past_end(target));
        }
        Ok(index)
    }
}

fn rescale(v: i64, from: ff::Rational, to: ff::Rational) -> i64 {
    let num = v as i128 * from.numerator() as i128 * to.denominator() as i128;
    let den = from.denominator() as i128 * to.numerator() as i128;
    if den == 0 {
        return v;
    }
    num.div_euclid(den) as i64
}

/// Which frame to extract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameTarget {
    /// 0-based index in presentation order (`frame:N`).
    Index(u64),
    /// Seconds after the first frame's presentation time (`HH:MM:SS.mmm` or seconds).
    Seconds(f64),
    /// A presentation timestamp in the stream's own time base (`pts:N`).
    Pts(i64),
}

impl std::fmt::Display for FrameTarget {
    /// The form `--at` takes back: `frame:N`, `pts:N` or `HH:MM:SS.mmm`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            FrameTarget::Index(n) => write!(f, "frame:{n}"),
            FrameTarget::Pts(p) => write!(f, "pts:{p}"),
            FrameTarget::Seconds(s) if s.is_finite() && s >= 0.0 => {
                let ms = (s * 1000.0).round() as u64;
                write!(f, "{:02}:{:02}:{:02}.{:03}", ms / 3_600_000, ms / 60_000 % 60, ms / 1000 % 60, ms % 1000)
            }
            FrameTarget::Seconds(s) => write!(f, "{s}"),
        }
    }
}

impl serde::Serialize for FrameTarget {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl std::str::FromStr for FrameTarget {
    type Err = String;
    /// `frame:N`, `pts:N`, `HH:MM:SS.mmm` or seconds. `MM:SS` is refused: `4:00` could be four
    /// minutes or four hours, and an examiner must not get the wrong frame without a word.
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if let Some(n) = s.strip_prefix("frame:") {
            return n
                .trim()
                .parse::<u64>()
                .map(FrameTarget::Index)
                .map_err(|_| format!("\"{s}\": frame:N needs a whole number"));
        }
        if let Some(n) = s.strip_prefix("pts:") {
            return n
                .trim()
                .parse::<i64>()
                .map(FrameTarget::Pts)
                .map_err(|_| format!("\"{s}\": pts:N needs a whole number in the stream's time base"));
        }
        let parts: Vec<&str> = s.split(':').collect();
        let num = |p: &str| p.parse::<f64>().ok().filter(|v| v.is_finite() && *v >= 0.0);
        let whole = |p: &str, max: f64| p.parse::<u32>().ok().map(f64::from).filter(|v| *v < max);
        let secs = match parts.as_slice() {
            [sec] => num(sec),
            [_, _] => {
                return Err(format!(
                    "\"{s}\" is ambiguous (minutes or hours?): write HH:MM:SS.mmm (e.g. 00:{s}) or seconds"
                ))
            }
            [h, m, sec] => whole(h, f64::INFINITY)
                .zip(whole(m, 60.0))
                .zip(num(sec).filter(|v| *v < 60.0))
                .map(|((h, m), s)| h * 3600.0 + m * 60.0 + s),
            _ => None,
        };
        secs.map(FrameTarget::Seconds)
            .ok_or_else(|| format!("\"{s}\": expected HH:MM:SS.mmm, seconds, frame:N or pts:N"))
    }
}

/// Video codecs for view outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// H.264 (libx264) in MP4.
    H264,
    /// FFV1 (lossless) in Matroska.
    Ffv1,
}

/// Writes YUV 4:2:0 frames of one view to a video file, keeping the input's frame timing.
pub struct VideoWriter {
    octx: ff::format::context::Output,
    encoder: ff::encoder::Video,
    in_tb: ff::Rational,
    ost_tb: ff::Rational,
    width: u32,
    height: u32,
    full_range: bool,
    path: PathBuf,
    last_pts: Option<i64>,
}

impl VideoWriter {
    /// Creates `path` (its container from the extension) for frames of `width`×`height` whose
    /// timestamps are in `time_base`.
    pub fn create(
        path: &Path,
        codec: VideoCodec,
        width: u32,
        height: u32,
        time_base: (i32, i32),
        frame_rate: Option<(i32, i32)>,
        full_range: bool,
    ) -> Result<VideoWriter> {
        init();
        let werr = |e: ff::Error| Error::encode_from(path, "FFmpeg", e);
        let mut octx = ff::format::output(&path).map_err(werr)?;
        let global = octx.format().flags().contains(ff::format::Flags::GLOBAL_HEADER);
        let (codec_id, name) = match codec {
            VideoCodec::H264 => (ff::codec::Id::H264, "libx264"),
            VideoCodec::Ffv1 => (ff::codec::Id::FFV1, "ffv1"),
        };
        let enc_codec = ff::encoder::find_by_name(name)
            .or_else(|| ff::encoder::find(codec_id))
            .ok_or_else(|| Error::Unsupported(format!("this FFmpeg has no {name} encoder")))?;
        let mut ost = octx.add_stream(enc_codec).map_err(werr)?;
        let mut enc = ff::codec::context::Context::new_with_codec(enc_codec).encoder().video().map_err(werr)?;
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(Pixel::YUV420P);
        if full_range {
            enc.set_color_range(ff::util::color::Range::JPEG);
        }
        let in_tb = ff::Rational(time_base.0, time_base.1.max(1));
        enc.set_time_base(in_tb);
        if let Some((n, d)) = frame_rate {
            enc.set_frame_rate(Some(ff::Rational(n, d)));
        }
        if global {
            enc.set_flags(ff::codec::Flags::GLOBAL_HEADER);
        }
        let mut opts = ff::Dictionary::new();
        match codec {
            VideoCodec::H264 => {
                opts.set("preset", "veryfast");
                opts.set("crf", "18");
                opts.set("threads", "1");
            }
            VideoCodec::Ffv1 => {
                opts.set("level", "3");
                opts.set("slicecrc", "1");
                opts.set("threads", "1");
            }
        }
        let encoder = enc.open_with(opts).map_err(werr)?;
        ost.set_parameters(&encoder);
        ost.set_time_base(in_tb);
        octx.write_header().map_err(werr)?;
        let ost_tb = octx.stream(0).map(|s| s.time_base()).unwrap_or(in_tb);
        Ok(VideoWriter {
            octx,
            encoder,
            in_tb,
            ost_tb,
            width,
            height,
            full_range,
            path: path.to_path_buf(),
            last_pts: None,
        })
    }

    fn drain(&mut self) -> Result<()> {
        let mut pkt = ff::Packet::empty();
        while self.encoder.receive_packet(&mut pkt).is_ok() {
            pkt.set_stream(0);
            pkt.rescale_ts(self.in_tb, self.ost_tb);
            pkt.write_interleaved(&mut self.octx).map_err(|e| Error::encode_from(&self.path, "FFmpeg", e))?;
        }
        Ok(())
    }

    /// Encodes one frame (Y, U, V planes) with presentation timestamp `pts` (input time base).
    pub fn write(&mut self, planes: &[Plane; 3], pts: i64) -> Result<()> {
        let mut f = ff::frame::Video::new(Pixel::YUV420P, self.width, self.height);
        if self.full_range {
            f.set_color_range(ff::util::color::Range::JPEG);
        }
        for (i, p) in planes.iter().enumerate() {
            let stride = f.stride(i);
            let dst = f.data_mut(i);
            for row in 0..p.height as usize {
                dst[row * stride..row * stride + p.width as usize]
                    .copy_from_slice(&p.data[row * p.width as usize..(row + 1) * p.width as usize]);
            }
        }
        // Timestamps must increase; a repeated or missing one continues from the last.
        let pts = match self.last_pts {
            Some(l) if pts <= l => l + 1,
            _ => pts,
        };
        self.last_pts = Some(pts);
        f.set_pts(Some(pts));
        self.encoder.send_frame(&f).map_err(|e| Error::encode_from(&self.path, "FFmpeg", e))?;
        self.drain()
    }

    /// Flushes the encoder and writes the trailer.
    pub fn finish(mut self) -> Result<()> {
        self.encoder.send_eof().map_err(|e| Error::encode_from(&self.path, "FFmpeg", e))?;
        self.drain()?;
        self.octx.write_trailer().map_err(|e| Error::encode_from(&self.path, "FFmpeg", e))
    }
}

/// A recording opened for random access, for a player that moves around in it (`serve`): its
/// frames' timestamps and keyframes are scanned once, then any run of frames is decoded from
/// the keyframe before it. Frames are the ones [`frame_at`] gives (same index, same pixels).
#[derive(Debug, Clone)]
pub struct Recording {
    path: PathBuf,
    /// Distinct presentation timestamps in order (empty: untimed, decoded from the start).
    pts: Vec<i64>,
    /// Keyframes' presentation timestamps, in order.
    keys: Vec<i64>,
    timeline: Timeline,
    /// Frame size.
    pub size: (u32, u32),
    /// The container's `creation_time` (the recorder's wall clock of the first frame), when
    /// it has one, as written there.
    pub start_time: Option<String>,
}

impl Recording {
    /// Scans the recording at `path` (any name) without decoding it.
    pub fn open(path: &Path) -> Result<Recording> {
        let src = path.to_string_lossy().into_owned();
        let opts = OpenOptions { file: Some(path.to_path_buf()), ..OpenOptions::default() };
        let mut dec = Decoder::open(&src, &opts)?;
        let start_time = dec.ictx.metadata().get("creation_time").map(str::to_string);
        let Scan { packets, mut sorted, timed } = scan(&mut dec);
        if !timed {
            sorted.clear();
        }
        let mut keys: Vec<i64> = packets.iter().filter(|p| p.key).map(|p| p.pts).collect();
        keys.sort_unstable();
        let timeline = Timeline::new(&sorted, dec.time_base, dec.frame_rate, dec.declared_frames);
        Ok(Recording { path: path.to_path_buf(), pts: sorted, keys, timeline, size: dec.declared_size(), start_time })
    }

    /// Frames (0 = unknown).
    pub fn frames(&self) -> u64 {
        self.timeline.frames
    }

    /// Seconds from the first frame to the end of the last.
    pub fn duration(&self) -> Option<f64> {
        self.timeline.duration()
    }

    /// The stream's time base.
    pub fn time_base(&self) -> (i32, i32) {
        self.timeline.time_base
    }

    /// The nominal frame rate.
    pub fn frame_rate(&self) -> Option<(i32, i32)> {
        self.timeline.rate
    }

    /// The frame `target` names, as `extract --at` resolves it.
    pub fn index_of(&self, target: FrameTarget) -> Result<u64> {
        self.timeline.index_of(target, &self.path.to_string_lossy())
    }

    /// The presentation timestamp of frame `index`.
    pub fn pts_of(&self, index: u64) -> Option<i64> {
        self.pts.get(index as usize).copied()
    }

    /// Seconds of frame `index` after the first frame.
    pub fn time_of(&self, index: u64) -> Option<f64> {
        let first = *self.pts.first()?;
        Some(self.timeline.seconds(self.pts_of(index)? - first))
    }

    /// The index of the keyframe at or before frame `index` (0 when untimed).
    pub fn keyframe_before(&self, index: u64) -> u64 {
        let Some(target) = self.pts_of(index) else { return 0 };
        let k = self.keys.partition_point(|&p| p <= target);
        match k.checked_sub(1).and_then(|i| self.keys.get(i)) {
            Some(kp) => self.pts.binary_search(kp).map(|i| i as u64).unwrap_or(0),
            None => 0,
        }
    }

    /// Decodes frames `index ..= index + ahead` (fewer at the end), starting from the
    /// keyframe before `index`; `each` gets every frame decoded on the way, from that
    /// keyframe on, so a caller may keep the run — except H.264 pictures that are no
    /// reference and come before `index - behind`, which are not decoded at all (a seek
    /// decodes about half the pictures of a GOP with B-frames). Frames carry their index in
    /// presentation order. `each` returns false to stop the run there.
    ///
    /// `kept` is a decoder an earlier run of this recording left, used again (seeking spares
    /// opening the file and starting the decoder's threads; when the frames asked for follow
    /// the ones it gave, with no keyframe after them before `index`, it goes on without a
    /// seek, as playing forward does), and where this run leaves its decoder; the caller
    /// keeps it for this recording only.
    pub fn decode_run(
        &self,
        kept: &mut Option<Decoder>,
        index: u64,
        behind: u64,
        ahead: u64,
        each: &mut dyn FnMut(VideoFrame) -> bool,
    ) -> Result<()> {
        let src = self.path.to_string_lossy().into_owned();
        let opts = OpenOptions { file: Some(self.path.clone()), ..OpenOptions::default() };
        let last = index.saturating_add(ahead);
        let (mut d, reused) = match kept.take() {
            Some(d) => (d, true),
            None => (Decoder::open(&src, &opts)?, false),
        };
        let goes_on = d.run_at.filter(|&k| reused && k < index && self.keyframe_before(index) <= k + 1);
        if let Some(given) = goes_on {
            tracing::debug!(given, index, "decoding goes on from the frames given before, without a seek");
        }
        if goes_on.is_some() || self.seek_before(&mut d, index, behind) {
            let run = self.give(&mut d, last, each);
            if run.is_ok() && d.damage.is_empty() {
                *kept = Some(d);
            }
            return run;
        }
        let mut d = if reused { Decoder::open(&src, &opts)? } else { d };
        // Untimed, or the seek failed: from the start, counting.
        while let Some(f) = d.next_frame()? {
            if f.index > last {
                break;
            }
            if f.index + ahead.max(8) >= index && !each(f) {
                break;
            }
        }
        Ok(())
    }

    /// Seeks `d` to the keyframe before `index` and starts it again there (H.264 pictures
    /// that are no reference and show before `index - behind` left undecoded); false when the
    /// recording is untimed or the seek fails.
    fn seek_before(&self, d: &mut Decoder, index: u64, behind: u64) -> bool {
        let (Some(target), Some(&first)) = (self.pts_of(index), self.pts.first()) else { return false };
        let Some(kp) = self.keys.iter().copied().filter(|&p| p <= target).max() else { return false };
        let ts = rescale(kp, d.time_base, ff::Rational(1, 1_000_000));
        if d.ictx.seek(ts, ..ts.saturating_add(1)).is_err() {
            return false;
        }
        d.restart(Some(first));
        // Nothing refers to a picture that is no reference: those shown before the first
        // frame given out need not be decoded (the others decode to the same pixels).
        if d.decoder.id() == ff::codec::Id::H264 {
            d.unreferenced_before = self.pts_of(index.saturating_sub(behind));
        }
        true
    }

    /// Gives the frames `d` decodes, indexed by their presentation time, up to `last` (or
    /// until `each` says stop), noting in `d` the last one it consumed.
    fn give(&self, d: &mut Decoder, last: u64, each: &mut dyn FnMut(VideoFrame) -> bool) -> Result<()> {
        while let Some(mut f) = d.next_frame()? {
            let Some(k) = f.pts.and_then(|p| self.pts.binary_search(&p).ok()) else { continue };
            f.index = k as u64;
            d.run_at = Some(f.index);
            if f.index > last {
                // Consumed but not given: the next run starts with a seek.
                d.run_at = None;
                return Ok(());
            }
            let done = f.index == last;
            if !each(f) || done {
                return Ok(());
            }
        }
        d.run_at = None;
        Ok(())
    }
}
