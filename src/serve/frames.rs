//! Decoded frames around the playhead. A frame that is not in memory is decoded from the
//! keyframe before it; every frame of that run from [`BEHIND`] before the asked one to
//! [`AHEAD`] after it is kept, so stepping ±1 frame, playing forward and looking around in
//! one frame decode nothing again. H.264 pictures that are no reference and come before the
//! kept ones are not decoded at all. The asked frame is handed over as soon as it is decoded;
//! the run goes on with the frames after it once the request that asked has been answered
//! (so they do not take the cores from its views), and stops early when another frame,
//! outside what it will still give, is asked for (a scrub or a seek elsewhere does not wait
//! for it); a request for a frame the run is about to give waits for it instead of decoding
//! again. The cache holds at most [`BUDGET`] bytes of pixels and forgets the least recently
//! used frames first. Decoding runs one at a time, on one thread that keeps the last
//! recording's decoder open (two cores).

use crate::error::Result;
use crate::media::video::{Recording, VideoFrame};
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// Frames kept after the asked one.
pub(super) const AHEAD: u64 = 4;
/// Frames kept before the asked one (from the same decoded run).
pub(super) const BEHIND: u64 = 6;
/// Bytes of decoded pixels kept.
pub(super) const BUDGET: usize = 640 << 20;
/// How long a run waits for the request that asked to be answered before it goes on.
const ANSWER_WAIT: Duration = Duration::from_secs(2);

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

/// The run now decoding: its recording, the frames it will still give, and its stop flag.
struct Run {
    id: String,
    next: u64,
    last: u64,
    stop: Arc<AtomicBool>,
}

/// The cache of decoded frames.
#[derive(Default)]
pub(super) struct Frames {
    lru: Arc<Mutex<Lru>>,
    /// Signalled whenever a frame is kept or a run ends (with `lru`).
    arrived: Arc<Condvar>,
    /// The decoding thread's queue, started with the first frame not in memory.
    jobs: Mutex<Option<std::sync::mpsc::Sender<Job>>>,
    run: Arc<Mutex<Option<Run>>>,
    /// Runs started so far.
    runs: Arc<std::sync::atomic::AtomicU64>,
}

/// A frame and whether it came from memory.
pub(super) struct Got {
    /// The frame.
    pub(super) frame: Arc<VideoFrame>,
    /// True when it was already decoded.
    pub(super) cached: bool,
    /// Held while the request is answered: the run that decoded the frame waits for it to go
    /// (it is dropped with the request) before decoding the frames after it.
    pub(super) answering: Option<SyncSender<()>>,
}

fn cached(lru: &Mutex<Lru>, key: &Key) -> Option<Arc<VideoFrame>> {
    let mut l = lru.lock().ok()?;
    let f = l.frames.get(key).cloned()?;
    l.touch(key);
    Some(f)
}

/// A frame to decode, and where to send it.
struct Job {
    key: Key,
    rec: Arc<Recording>,
    tx: SyncSender<Result<Got>>,
}

impl Frames {
    /// Frame `index` of recording `id` (scanned as `rec`). A frame not in memory is decoded
    /// on the decoding thread, which hands it over as soon as it is out; see the module.
    pub(super) fn get(&self, id: &str, rec: &Arc<Recording>, index: u64) -> Result<Got> {
        let key = (id.to_string(), index);
        if let Some(frame) = cached(&self.lru, &key) {
            return Ok(Got { frame, cached: true, answering: None });
        }
        if let Some(frame) = self.coming_from_the_run(&key) {
            return Ok(Got { frame, cached: false, answering: None });
        }
        // Whatever runs now is of no use to this request: stop it at its next frame.
        if let Ok(run) = self.run.lock() {
            if let Some(r) = run.as_ref() {
                r.stop.store(true, Ordering::SeqCst);
            }
        }
        let (tx, rx) = sync_channel::<Result<Got>>(1);
        let gone = || crate::Error::Internal("the decoding thread has stopped".into());
        {
            let mut jobs = self.jobs.lock().map_err(|_| gone())?;
            let mut job = Job { key, rec: rec.clone(), tx };
            // A decoding thread that has gone (it cannot, but a server must not stop decoding
            // for good if it does) is started again.
            for _ in 0..2 {
                let queue = match jobs.as_ref() {
                    Some(q) => q,
                    None => jobs.insert(self.start_decoding()?),
                };
                match queue.send(job) {
                    Ok(()) => break,
                    Err(std::sync::mpsc::SendError(back)) => {
                        tracing::warn!("the decoding thread had stopped; starting it again");
                        *jobs = None;
                        job = back;
                    }
                }
            }
        }
        rx.recv().map_err(|_| crate::Error::Internal("the decoding thread ended without a frame".into()))?
    }

    /// The thread that decodes, one run at a time, keeping the last recording's decoder open
    /// for the next run of that recording (a seek then spares opening the file and starting
    /// the decoder's threads; FFmpeg's decoders stay on the thread that opened them).
    fn start_decoding(&self) -> Result<std::sync::mpsc::Sender<Job>> {
        let (jobs, queue) = std::sync::mpsc::channel::<Job>();
        let (lru, arrived, run_slot, runs) =
            (self.lru.clone(), self.arrived.clone(), self.run.clone(), self.runs.clone());
        let work = move || {
            let mut kept: Option<(Arc<Recording>, crate::media::video::Decoder)> = None;
            for Job { key, rec, tx } in queue {
                if let Some(frame) = cached(&lru, &key) {
                    let _ = tx.send(Ok(Got { frame, cached: true, answering: None }));
                    continue;
                }
                runs.fetch_add(1, Ordering::SeqCst);
                let index = key.1;
                let stop = Arc::new(AtomicBool::new(false));
                let set_run = |r: Option<Run>| {
                    if let Ok(mut slot) = run_slot.lock() {
                        *slot = r;
                    }
                    arrived.notify_all();
                };
                let first = index.saturating_sub(BEHIND);
                set_run(Some(Run { id: key.0.clone(), next: first, last: index + AHEAD, stop: stop.clone() }));
                let mut decoder = kept.take().filter(|(r, _)| Arc::ptr_eq(r, &rec)).map(|(_, d)| d);
                let mut tx = Some(tx);
                let done = rec.decode_run(&mut decoder, index, BEHIND, AHEAD, &mut |f| {
                    if stop.load(Ordering::SeqCst) {
                        return false;
                    }
                    if f.index < first {
                        return true;
                    }
                    let f = Arc::new(f);
                    if let Ok(mut l) = lru.lock() {
                        l.insert((key.0.clone(), f.index), f.clone());
                    }
                    if let Ok(mut slot) = run_slot.lock() {
                        if let Some(r) = slot.as_mut() {
                            r.next = f.index + 1;
                        }
                    }
                    arrived.notify_all();
                    if f.index == index {
                        if let Some(tx) = tx.take() {
                            let (answering, answered) = sync_channel(0);
                            let _ = tx.send(Ok(Got { frame: f, cached: false, answering: Some(answering) }));
                            wait_for_answer(&answered, &stop);
                        }
                    }
                    true
                });
                kept = decoder.map(|d| (rec.clone(), d));
                set_run(None);
                if let Some(tx) = tx.take() {
                    let _ = tx.send(done.and_then(|()| {
                        Err(crate::Error::param("at", format!("frame:{index}"), "past the end of the recording"))
                    }));
                }
            }
        };
        std::thread::Builder::new()
            .name("flat360-decode".into())
            .spawn(work)
            .map_err(|e| crate::Error::Internal(format!("cannot start the decoding thread: {e}")))?;
        Ok(jobs)
    }

    /// The frame `key` from the run now decoding, when the run will still give it: waits for
    /// it (`None` when no run will).
    fn coming_from_the_run(&self, key: &Key) -> Option<Arc<VideoFrame>> {
        let coming = |run: &Mutex<Option<Run>>| {
            run.lock().ok().is_some_and(|r| {
                r.as_ref().is_some_and(|r| {
                    r.id == key.0 && (r.next..=r.last).contains(&key.1) && !r.stop.load(Ordering::SeqCst)
                })
            })
        };
        let mut l = self.lru.lock().ok()?;
        loop {
            if let Some(f) = l.frames.get(key).cloned() {
                l.touch(key);
                return Some(f);
            }
            if !coming(&self.run) {
                return None;
            }
            l = self.arrived.wait_timeout(l, Duration::from_millis(50)).ok()?.0;
        }
    }
}

/// Waits until the request that was handed a frame has been answered (its [`Got::answering`]
/// dropped), the run is stopped, or [`ANSWER_WAIT`] has passed.
fn wait_for_answer(answered: &Receiver<()>, stop: &AtomicBool) {
    let until = Instant::now() + ANSWER_WAIT;
    while Instant::now() < until && !stop.load(Ordering::SeqCst) {
        match answered.recv_timeout(Duration::from_millis(5)) {
            Err(RecvTimeoutError::Timeout) => continue,
            _ => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 30-frame H.264 recording with a keyframe every 10 and B-frames.
    fn recording(dir: &std::path::Path) -> Arc<Recording> {
        let clip = dir.join("clip.mp4");
        let st = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-f", "lavfi", "-i", "testsrc2=s=320x160:r=10", "-frames:v", "30"])
            .args(["-c:v", "libx264", "-g", "10", "-bf", "3", "-pix_fmt", "yuv420p"])
            .arg(&clip)
            .status()
            .expect("ffmpeg (make test installs it)");
        assert!(st.success());
        Arc::new(Recording::open(&clip).unwrap())
    }

    fn kept(f: &Frames, index: u64) -> bool {
        cached(&f.lru, &("r".to_string(), index)).is_some()
    }

    /// The frame after a seek comes from the run that decoded the seek (no second run), once
    /// the seek's request has been answered.
    #[test]
    fn the_next_frame_comes_from_the_same_run() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, frames) = (recording(dir.path()), Frames::default());
        let got = frames.get("r", &rec, 13).unwrap();
        assert!(!got.cached && got.frame.index == 13);
        drop(got);
        let next = frames.get("r", &rec, 14).unwrap();
        assert_eq!(next.frame.index, 14);
        assert_eq!(frames.runs.load(Ordering::SeqCst), 1, "frame 14 was decoded again");
        drop(next);
        let until = Instant::now() + Duration::from_secs(10);
        while frames.run.lock().unwrap().is_some() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        for k in [10, 12, 15, 17] {
            let again = frames.get("r", &rec, k).unwrap();
            assert!(again.cached && again.frame.index == k, "frame {k} kept around the playhead");
        }
        assert_eq!(frames.runs.load(Ordering::SeqCst), 1);
    }

    /// While a seek is answered the run waits; a seek elsewhere stops it instead of waiting
    /// for the frames it would have decoded after the first.
    #[test]
    fn a_seek_elsewhere_stops_the_run_ahead() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, frames) = (recording(dir.path()), Frames::default());
        let first = frames.get("r", &rec, 13).unwrap();
        std::thread::sleep(Duration::from_millis(300));
        assert!(!kept(&frames, 15), "the run went on before the request was answered");
        let t = Instant::now();
        let other = frames.get("r", &rec, 25).unwrap();
        assert!(t.elapsed() < ANSWER_WAIT, "the seek waited for the first request");
        assert_eq!(other.frame.index, 25);
        drop((first, other));
        std::thread::sleep(Duration::from_millis(300));
        assert!(!kept(&frames, 16) && !kept(&frames, 17), "the stopped run decoded on");
        assert!(kept(&frames, 27), "the second run decodes ahead once answered");
        assert_eq!(frames.runs.load(Ordering::SeqCst), 2);
    }

    /// A run on the decoder an earlier run left (seeking back and forth) gives the frames a
    /// decoder just opened gives.
    #[test]
    fn a_kept_decoder_decodes_what_a_new_one_does() {
        let dir = tempfile::tempdir().unwrap();
        let rec = recording(dir.path());
        let fresh = |k: u64| Frames::default().get("r", &rec, k).unwrap().frame.sha256();
        let frames = Frames::default();
        for k in [13, 3, 25, 14, 29, 0] {
            let got = frames.get("r", &rec, k).unwrap();
            assert_eq!(got.frame.index, k);
            assert_eq!(got.frame.sha256(), fresh(k), "frame {k} from the kept decoder");
        }
    }

    /// Asked for the frames after those it gave, a kept decoder goes on without a seek (its
    /// first frame is the one after them, not the keyframe), and decodes the same frames.
    #[test]
    fn a_kept_decoder_goes_on_when_the_frames_follow() {
        let dir = tempfile::tempdir().unwrap();
        let rec = recording(dir.path());
        let mut kept = None;
        let mut given = Vec::new();
        rec.decode_run(&mut kept, 3, 0, 4, &mut |f| {
            given.push(f.index);
            true
        })
        .unwrap();
        assert_eq!(given.last(), Some(&7));
        let mut on = Vec::new();
        rec.decode_run(&mut kept, 9, 0, 0, &mut |f| {
            on.push((f.index, f.sha256()));
            true
        })
        .unwrap();
        assert_eq!(on.iter().map(|o| o.0).collect::<Vec<_>>(), [8, 9], "went on from frame 8");
        let fresh = Frames::default().get("r", &rec, 9).unwrap().frame.sha256();
        assert_eq!(on[1].1, fresh, "the same frame 9");
        // Past the next keyframe (10), a seek is cheaper: the run starts at that keyframe.
        let mut after = Vec::new();
        rec.decode_run(&mut kept, 15, 0, 0, &mut |f| {
            after.push(f.index);
            true
        })
        .unwrap();
        assert_eq!(after.first(), Some(&10));
    }
}
