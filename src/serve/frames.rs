//! Decoded frames around the playhead. A frame that is not in memory is decoded from the
//! keyframe before it; every frame of that run from a few before the asked one to
//! [`AHEAD`] after it is kept, so stepping ±1 frame, playing forward and looking around in
//! one frame decode nothing again. The cache holds at most [`BUDGET`] bytes of pixels and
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
    lru: Mutex<Lru>,
    decoding: Mutex<()>,
}

/// A frame and whether it came from memory.
pub(super) struct Got {
    /// The frame.
    pub(super) frame: Arc<VideoFrame>,
    /// True when it was already decoded.
    pub(super) cached: bool,
}

impl Frames {
    fn cached(&self, key: &Key) -> Option<Arc<VideoFrame>> {
        let mut l = self.lru.lock().ok()?;
        let f = l.frames.get(key).cloned()?;
        l.touch(key);
        Some(f)
    }

    /// Frame `index` of recording `id` (scanned as `rec`).
    pub(super) fn get(&self, id: &str, rec: &Recording, index: u64) -> Result<Got> {
        let key = (id.to_string(), index);
        if let Some(frame) = self.cached(&key) {
            return Ok(Got { frame, cached: true });
        }
        let _one = self.decoding.lock().map_err(|_| crate::Error::Internal("frame cache poisoned".into()))?;
        if let Some(frame) = self.cached(&key) {
            return Ok(Got { frame, cached: true });
        }
        let mut wanted = None;
        let mut kept = Vec::new();
        rec.decode_run(index, AHEAD, &mut |f| {
            if f.index + BEHIND >= index {
                let f = Arc::new(f);
                if f.index == index {
                    wanted = Some(f.clone());
                }
                kept.push(f);
            }
        })?;
        if let Ok(mut l) = self.lru.lock() {
            for f in kept {
                l.insert((id.to_string(), f.index), f);
            }
            if let Some(w) = &wanted {
                l.touch(&key);
                let _ = w;
            }
        }
        match wanted {
            Some(frame) => Ok(Got { frame, cached: false }),
            None => Err(crate::Error::param("at", format!("frame:{index}"), "past the end of the recording")),
        }
    }
}
