//! Live stream cameras: one loop per camera that connects, runs the video pipeline until the
//! stream ends or stalls, records the gap, waits with exponential backoff and jitter, and
//! connects again. Opening a stream is behind the [`Opener`] seam and time behind
//! [`Clock`], so reconnection and backoff are tested on simulated time with a fake camera.
//!
//! This module never records a credential: only the redacted URL reaches logs and the ledger.

use super::camera::{camera_job, camera_views, CameraRun, Naming, Shared};
use super::clock::Clock;
use crate::media::video;
use crate::pipeline::video::{run as run_video, Sink, VideoView};
use crate::pipeline::Stop;
use crate::provenance::body::{Connect, Disconnect, Gap, Session};
use crate::provenance::LedgerClient;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// How one connection to a stream ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionEnd {
    /// Frames decoded in the session.
    pub frames: u64,
    /// Frames dropped behind the live source.
    pub dropped: u64,
    /// Why it ended, in words (never with credentials).
    pub reason: String,
}

/// Connects to a camera's stream and runs one session until the stream ends, fails or the
/// camera's stop is asked for.
pub trait Opener: Send + Sync {
    /// Runs session number `session` (1-based).
    fn session(&self, session: u64) -> SessionEnd;
}

/// A session is long enough to count as a recovery (the backoff starts again from its
/// minimum) when it lasted this long and delivered frames.
const HEALTHY_SESSION: Duration = Duration::from_secs(10);

/// Exponential backoff between reconnections, with ±20 % jitter so that many cameras that
/// dropped together do not reconnect in step.
#[derive(Debug, Clone)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
    rng: u64,
}

impl Backoff {
    /// Waits from `min` doubling up to `max`; `seed` varies the jitter between processes.
    pub fn new(min: Duration, max: Duration, seed: u64) -> Backoff {
        Backoff { min, max, next: min, rng: seed | 1 }
    }

    /// The wait before reconnecting after a session that lasted `lasted` and decoded `frames`.
    pub fn after(&mut self, lasted: Duration, frames: u64) -> Duration {
        if lasted > HEALTHY_SESSION && frames > 0 {
            self.next = self.min;
        }
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        let jitter = 0.8 + 0.4 * ((self.rng % 1000) as f64 / 1000.0);
        let wait = self.next.mul_f64(jitter);
        self.next = (self.next * 2).min(self.max);
        wait
    }
}

/// What the reconnect loop of one camera records to and obeys.
pub struct StreamLoop<'a> {
    /// Where connect, gap and disconnect records go.
    pub ledger: &'a LedgerClient,
    /// The camera's name.
    pub camera: &'a str,
    /// The stream's URL with credentials redacted.
    pub shown_url: &'a str,
    /// The camera's stop request.
    pub stop: &'a Stop,
    /// Counts gaps (for metrics).
    pub errors: &'a AtomicU64,
}

impl StreamLoop<'_> {
    /// Connects, runs and reconnects until the stop is asked for.
    pub fn run(&self, opener: &dyn Opener, clock: &dyn Clock, backoff: &mut Backoff) {
        let mut session = 0u64;
        while !self.stop.is_stopped() {
            session += 1;
            let started = clock.now();
            let _ = self.ledger.append(Connect(Session {
                camera: self.camera.to_string(),
                url: Some(self.shown_url.to_string()),
                session,
                ..Session::default()
            }));
            let end = opener.session(session);
            if self.stop.is_stopped() {
                let _ = self.ledger.append(Disconnect(Session {
                    camera: self.camera.to_string(),
                    url: None,
                    session,
                    frames: Some(end.frames),
                    dropped: Some(end.dropped),
                    reason: Some("stopped".into()),
                    retry_in_s: None,
                }));
                break;
            }
            self.errors.fetch_add(1, Ordering::Relaxed);
            let wait = backoff.after(clock.now().saturating_duration_since(started), end.frames);
            tracing::warn!(camera = %self.camera, url = %self.shown_url, reason = %end.reason, frames = end.frames,
                dropped = end.dropped, wait_s = wait.as_secs_f64(), "stream gap; reconnecting");
            let _ = self.ledger.append(Gap(Session {
                camera: self.camera.to_string(),
                url: Some(self.shown_url.to_string()),
                session,
                frames: Some(end.frames),
                dropped: Some(end.dropped),
                reason: Some(end.reason.clone()),
                retry_in_s: Some(wait.as_secs_f64()),
            }));
            if clock.sleep(wait, self.stop) {
                break;
            }
        }
    }
}

/// The real opener: the video pipeline on the stream's URL, views written in segments.
pub(super) struct PipelineOpener<'a> {
    pub(super) shared: &'a Shared,
    pub(super) cam: &'a CameraRun,
    /// The URL with credentials, given to FFmpeg only.
    pub(super) url: String,
    pub(super) timeout_s: u32,
    pub(super) segment_seconds: f64,
}

impl Opener for PipelineOpener<'_> {
    fn session(&self, _session: u64) -> SessionEnd {
        let stamp = crate::provenance::time::now().replace([':', '-'], "").replace('.', "");
        let out_root = self.shared.output_dir.join(&self.cam.name);
        // Live video is written in segments; stills get the session's time stamp.
        let naming = Naming::Live { stamp: &stamp, segment_frames: (self.segment_seconds * 30.0).max(1.0) as u64 };
        let make_views = |camera: &crate::geometry::Camera| {
            let views = camera_views(self.cam, &out_root, camera, &naming)?;
            Ok(match self.shared.discard {
                true => views.into_iter().map(|v| VideoView { sink: Sink::Discard, ..v }).collect(),
                false => views,
            })
        };
        let spec = self.cam.spec.clone();
        let camera_fn = |w: u32, h: u32| spec.build(w, h);
        let open = video::OpenOptions { timeout_s: Some(self.timeout_s), file: None };
        let job = camera_job(self.shared, self.cam, self.url.clone(), &camera_fn, &make_views, open, &naming);
        match run_video(job) {
            Ok(s) => SessionEnd {
                frames: s.frames,
                dropped: s.dropped,
                reason: s.damage.first().map(|d| d.1.clone()).unwrap_or_else(|| "stream ended".into()),
            },
            Err(e) => SessionEnd { frames: 0, dropped: 0, reason: e.to_string() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::clock::SimClock;
    use crate::provenance::{read_records, Ledger, LedgerWriter};
    use std::sync::Mutex;

    /// A camera that fails or runs as scripted, each session taking simulated time.
    struct Script<'a> {
        clock: &'a SimClock,
        sessions: Mutex<Vec<(Duration, SessionEnd)>>,
        stop: Stop,
    }

    impl Opener for Script<'_> {
        fn session(&self, _n: u64) -> SessionEnd {
            let next = self.sessions.lock().unwrap().pop();
            match next {
                Some((lasted, end)) => {
                    self.clock.advance(lasted);
                    end
                }
                None => {
                    self.stop.stop();
                    SessionEnd { frames: 0, dropped: 0, reason: "test over".into() }
                }
            }
        }
    }

    fn failed() -> (Duration, SessionEnd) {
        (Duration::from_millis(50), SessionEnd { frames: 0, dropped: 0, reason: "connection refused".into() })
    }

    #[test]
    fn backoff_doubles_to_its_maximum_and_restarts_after_a_healthy_session() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ledger.jsonl");
        let (ledger, _) = Ledger::open(&path, None).unwrap();
        let writer = LedgerWriter::spawn(ledger);
        let client = writer.client();
        let clock = SimClock::new();
        let stop = Stop::new();
        let healthy = (Duration::from_secs(60), SessionEnd { frames: 1800, dropped: 2, reason: "stream ended".into() });
        // Popped from the end: five failures, a healthy hour-long session, two failures.
        let mut script = vec![failed(), failed(), failed(), failed(), failed(), healthy, failed(), failed()];
        script.reverse();
        let opener = Script { clock: &clock, sessions: Mutex::new(script), stop: stop.clone() };
        let errors = AtomicU64::new(0);
        let l =
            StreamLoop { ledger: &client, camera: "cam", shown_url: "rtsp://u:***@h/x", stop: &stop, errors: &errors };
        let started = std::time::Instant::now();
        l.run(&opener, &clock, &mut Backoff::new(Duration::from_secs(1), Duration::from_secs(8), 42));
        assert!(started.elapsed() < Duration::from_secs(5), "simulated time, not real time");
        let waits: Vec<f64> = clock.sleeps().iter().map(|d| d.as_secs_f64()).collect();
        let nominal = [1.0, 2.0, 4.0, 8.0, 8.0, 1.0, 2.0, 4.0];
        assert_eq!(waits.len(), nominal.len(), "{waits:?}");
        for (w, n) in waits.iter().zip(nominal) {
            assert!((0.8 * n..=1.2 * n).contains(w), "wait {w} s, expected {n} s ± 20 % ({waits:?})");
        }
        assert!(waits.windows(2).any(|p| p[0] != p[1] * 2.0 && p[0] * 2.0 != p[1]), "jittered");
        assert_eq!(errors.load(Ordering::Relaxed), 8);
        drop(client);
        writer.close().unwrap();
        let records = read_records(&path).unwrap();
        let count = |k: &str| records.iter().filter(|r| r.kind == k).count();
        assert_eq!((count("connect"), count("gap"), count("disconnect")), (9, 8, 1));
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.contains("u:p"), "no credential in the ledger");
    }

    #[test]
    fn a_stop_during_the_wait_ends_the_loop_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let (ledger, _) = Ledger::open(&dir.path().join("l.jsonl"), None).unwrap();
        let writer = LedgerWriter::spawn(ledger);
        let client = writer.client();
        let stop = Stop::new();
        struct Refused;
        impl Opener for Refused {
            fn session(&self, _n: u64) -> SessionEnd {
                SessionEnd { frames: 0, dropped: 0, reason: "refused".into() }
            }
        }
        struct StoppingClock(SimClock);
        impl Clock for StoppingClock {
            fn now(&self) -> std::time::Instant {
                self.0.now()
            }
            fn sleep(&self, d: Duration, stop: &Stop) -> bool {
                stop.stop();
                self.0.sleep(d, stop)
            }
        }
        let errors = AtomicU64::new(0);
        let l = StreamLoop { ledger: &client, camera: "cam", shown_url: "rtsp://h/x", stop: &stop, errors: &errors };
        let clock = StoppingClock(SimClock::new());
        l.run(&Refused, &clock, &mut Backoff::new(Duration::from_secs(30), Duration::from_secs(60), 1));
        assert_eq!(clock.0.sleeps().len(), 1);
        drop(client);
        writer.close().unwrap();
    }
}
