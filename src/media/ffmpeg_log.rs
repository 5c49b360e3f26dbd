//! FFmpeg's log, turned from terminal chatter into evidence of damage.
//!
//! A decoder that meets a damaged stretch conceals it and says so only in its log ("error while
//! decoding MB …", "concealing … errors"). The frame's own corrupt flags are not a dependable
//! witness: with frame-threaded decoding they are copied to the output frame before the worker
//! that found the damage has finished, so whether they are set depends on thread timing. The log
//! message is emitted on every run. So flat360 installs its own log callback: every message at
//! error level or worse that comes from a codec or demuxer context tagged by a [`Watch`] is
//! counted against that watch, and its first message is kept as the reason. Messages from
//! untagged contexts are dropped, and nothing is printed unless `FLAT360_LOG` asks for FFmpeg's
//! own output, in which case messages are passed to FFmpeg's default printer instead (and only
//! counted, since a `va_list` can be read once).
//!
//! A context is tagged by setting its `opaque` field to the watch's id; FFmpeg copies `opaque`
//! into the per-thread copies of a frame-threaded decoder, so their messages are attributed too.
//! This module holds flat360's only FFI calls outside the SIMD kernels.
#![allow(unsafe_code)]

use ffmpeg_next::ffi;
use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// Ids start far from small integers and pointers someone else might leave in `opaque`.
static NEXT_ID: AtomicUsize = AtomicUsize::new(0x464c_3336_0000);
static FORWARD: AtomicBool = AtomicBool::new(false);

#[derive(Default)]
struct Tally {
    errors: u64,
    first: Option<String>,
}

fn registry() -> &'static Mutex<HashMap<usize, Tally>> {
    static R: OnceLock<Mutex<HashMap<usize, Tally>>> = OnceLock::new();
    R.get_or_init(|| Mutex::new(HashMap::new()))
}

/// Installs the callback; `forward` passes every message on to FFmpeg's default printer.
pub(crate) fn install(forward: bool) {
    FORWARD.store(forward, Ordering::Relaxed);
    // SAFETY: plain FFI setters; `callback` has the signature FFmpeg expects and never unwinds.
    unsafe {
        ffi::av_log_set_level(if forward { ffi::AV_LOG_INFO } else { ffi::AV_LOG_ERROR });
        ffi::av_log_set_callback(Some(callback));
    }
}

/// Errors reported by the contexts tagged with one id, since the last [`Watch::take`].
pub struct Watch {
    id: usize,
}

impl Watch {
    /// A new, empty watch.
    pub fn new() -> Watch {
        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut r) = registry().lock() {
            r.insert(id, Tally::default());
        }
        Watch { id }
    }

    /// Attributes the errors a demuxer logs to this watch.
    pub fn tag_input(&self, input: &mut ffmpeg_next::format::context::Input) {
        // SAFETY: the context is live; `opaque` is a user field FFmpeg never dereferences.
        unsafe { (*input.as_mut_ptr()).opaque = self.id as *mut c_void };
    }

    /// Attributes the errors a codec logs to this watch; call it before the codec is opened, so
    /// every frame thread's copy of the context carries the tag.
    pub fn tag_codec(&self, codec: &mut ffmpeg_next::codec::context::Context) {
        // SAFETY: as for `tag_input`.
        unsafe { (*codec.as_mut_ptr()).opaque = self.id as *mut c_void };
    }

    /// The number of error messages since the last call and the first of them, if any came.
    pub fn take(&self) -> Option<(u64, String)> {
        let mut r = registry().lock().ok()?;
        let t = r.get_mut(&self.id)?;
        if t.errors == 0 {
            return None;
        }
        let out = (t.errors, t.first.take().unwrap_or_else(|| "decoder reported an error".into()));
        t.errors = 0;
        Some(out)
    }
}

impl Default for Watch {
    fn default() -> Self {
        Watch::new()
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        if let Ok(mut r) = registry().lock() {
            r.remove(&self.id);
        }
    }
}

/// How many frames past the one it returns next an opened decoder may be working on: its frame
/// threads plus its reordering delay. A logged error belongs to a frame in that window.
pub fn decoder_depth(decoder: &ffmpeg_next::decoder::Video) -> u64 {
    // SAFETY: reads two plain integer fields of a live, opened codec context.
    let (threads, reorder) = unsafe {
        let c = decoder.as_ptr();
        let threads = if (*c).active_thread_type & ffi::FF_THREAD_FRAME != 0 { (*c).thread_count } else { 1 };
        (threads, (*c).has_b_frames)
    };
    threads.max(1) as u64 + reorder.max(0) as u64
}

/// The watch id a log context carries, when it is a codec or format context with one.
///
/// # Safety
/// `avcl` is null or points to a struct whose first member is an `AVClass` pointer, as FFmpeg
/// guarantees for every context it logs with.
unsafe fn tag_of(avcl: *mut c_void) -> Option<usize> {
    if avcl.is_null() {
        return None;
    }
    // SAFETY: non-null, and by the contract above its first member is an `AVClass` pointer.
    let class = unsafe { *(avcl as *const *const ffi::AVClass) };
    if class.is_null() {
        return None;
    }
    // SAFETY: the class identifies the struct: FFmpeg logs with a codec context only under
    // the codec class and with a format context only under the format class, so the casts
    // read the `opaque` field of the struct that is really there.
    let opaque = if class == unsafe { ffi::avcodec_get_class() } {
        unsafe { (*(avcl as *const ffi::AVCodecContext)).opaque }
    } else if class == unsafe { ffi::avformat_get_class() } {
        unsafe { (*(avcl as *const ffi::AVFormatContext)).opaque }
    } else {
        return None;
    };
    Some(opaque as usize)
}

extern "C" {
    fn vsnprintf(buf: *mut c_char, size: usize, fmt: *const c_char, ap: *mut ffi::__va_list_tag) -> c_int;
}

/// FFmpeg's log callback.
///
/// # Safety
/// Called by FFmpeg only, with its own context pointer (or null), a format string and the
/// matching argument list.
unsafe extern "C" fn callback(avcl: *mut c_void, level: c_int, fmt: *const c_char, vl: *mut ffi::__va_list_tag) {
    let forward = FORWARD.load(Ordering::Relaxed);
    let counted = level <= ffi::AV_LOG_ERROR;
    // SAFETY: `avcl` comes from FFmpeg's logger, which passes its context or null.
    let id = if counted { unsafe { tag_of(avcl) } } else { None };
    let message = match id {
        Some(_) if !forward && !fmt.is_null() => {
            let mut buf = [0 as c_char; 256];
            // SAFETY: `fmt` and `vl` are FFmpeg's matching format and arguments; vsnprintf
            // writes at most `buf.len()` bytes and always terminates the string, which
            // `CStr::from_ptr` then reads within the buffer.
            let text = unsafe {
                vsnprintf(buf.as_mut_ptr(), buf.len(), fmt, vl);
                CStr::from_ptr(buf.as_ptr())
            };
            Some(text.to_string_lossy().trim().to_string())
        }
        _ => None,
    };
    if let Some(id) = id {
        if let Ok(mut r) = registry().lock() {
            if let Some(t) = r.get_mut(&id) {
                t.errors += 1;
                if t.first.is_none() {
                    t.first = message.filter(|m| !m.is_empty());
                }
            }
        }
    }
    if forward {
        // SAFETY: FFmpeg's own arguments, handed to its default logger unchanged.
        unsafe { ffi::av_log_default_callback(avcl, level, fmt, vl) };
    }
}
