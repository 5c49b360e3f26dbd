//! Decoded frames around the playhead. A frame that is not in memory is decoded from the
//! keyframe before it; every frame of that run from a few before the asked one to
//! [`AHEAD`] after it is kept, so stepping ±1 frame, playing forward and looking around in
//! one frame decode nothing again. The asked frame is handed over as soon as it is decoded;
//! the frames after it follow into the cache in the background, and H.264 pictures that
//! are no reference and come before the kept ones are not decoded at all. The cache holds at most [`BUDGET`] bytes of pixels and
//! forgets the least recently used frames first. Decoding runs one at a time (two cores).

use crate::error::Result;
use crate::media::video::{Recording, VideoFrame};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

/// Frames kept after the asked one.
pub(super) const AHEAD: u64 = 4;
/// Frames kept before the asked one (from the same decoded run).
pub(super) const BEHIND: u64 = 6;
/// Bytes of decoded pixels kept.
pub(super) const BUDGET: usize = 640 << 20;

type Key = (String, u64);

#[derive(Default)]
struct Lru {
    frames: HashMap<Key, Arc<VideoFrame>>,
    order: VecDeque<Key>,
    bytes: usize,
}

fn size_of(f: &VideoFrame) -> usize {
    f.planes.iter().map(|p| p.data.len()).sum()
}

impl Lru {
    fn touch(&mut self, k: &Key) {
        if let Some(i) = self.order.iter().position(|o| o == k) {
            self.order.remove(i);
        }
        self.order.push_back(k.clone());
    }

    fn insert(&mut self, k: Key, f: Arc<VideoFrame>) {
        if let Some(old) = self.frames.insert(k.clone(), f.clone()) {
            self.bytes -= size_of(&old);
        }
        self.bytes += size_of(&f);
        self.touch(&k);
        while self.bytes > BUDGET && self.order.len() > 1 {
            if let Some(o) = self.order.pop_front() {
                if let Some(f) = self.frames.remove(&o) {
                    self.bytes -= size_of(&f);
                }
            }
        }
    }
}

/// The cache of decoded frames.
#[derive(Default)]
pub(super) struct Frames {
    lru: Arc<Mutex<Lru>>,
    decoding: Arc<Mutex<()>>,
}

/// A frame and whether it came from memory.
pub(super) struct Got {
    /// The frame.
    pub(super) frame: Arc<VideoFrame>,
    /// True when it was already decoded.
    pub(super) cached: bool,
}

fn cached(lru: &Mutex<Lru>, key: &Key) -> Option<Arc<VideoFrame>> {
    let mut l = lru.lock().ok()?;
    let f = l.frames.get(key).cloned()?;
    l.touch(key);
    Some(f)
}

impl Frames {
    /// Frame `index` of recording `id` (scanned as `rec`). A frame not in memory is decoded
    /// on a thread of its own that hands it over as soon as it is out and goes on decoding
    /// the [`AHEAD`] frames after it into the cache, so the first view of a seek does not
    /// wait for them.
    pub(super) fn get(&self, id: &str, rec: &Arc<Recording>, index: u64) -> Result<Got> {
        let key = (id.to_string(), index);
        if let Some(frame) = cached(&self.lru, &key) {
            return Ok(Got { frame, cached: true });
        }
        let (lru, decoding, rec) = (self.lru.clone(), self.decoding.clone(), rec.clone());
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Got>>(1);
        let run = move || {
            let Ok(_one) = decoding.lock() else {
                let _ = tx.send(Err(crate::Error::Internal("frame cache poisoned".into())));
                return;
            };
            if let Some(frame) = cached(&lru, &key) {
                let _ = tx.send(Ok(Got { frame, cached: true }));
                return;
            }
            let mut tx = Some(tx);
            let done = rec.decode_run(index, BEHIND, AHEAD, &mut |f| {
                if f.index + BEHIND < index {
                    return;
                }
                let f = Arc::new(f);
                if let Ok(mut l) = lru.lock() {
                    l.insert((key.0.clone(), f.index), f.clone());
                }
                if f.index == index {
                    if let Some(tx) = tx.take() {
                        let _ = tx.send(Ok(Got { frame: f, cached: false }));
                    }
                }
            });
            if let Some(tx) = tx.take() {
                let _ = tx.send(done.and_then(|()| {
                    Err(crate::Error::param("at", format!("frame:{index}"), "past the end of the recording"))
                }));
            }
        };
        std::thread::Builder::new()
            .name("flat360-decode".into())
            .spawn(run)
            .map_err(|e| crate::Error::Internal(format!("cannot start a decoding thread: {e}")))?;
        rx.recv().map_err(|_| crate::Error::Internal("the decoding thread ended without a frame".into()))?
    }
}
