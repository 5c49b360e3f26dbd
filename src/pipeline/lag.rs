//! How far a camera's views are behind its source: each frame's lag, from the moment the
//! frame was available to the moment its views were on their way to the writers, gathered
//! into a Prometheus histogram and a p99 over the last minute.
//!
//! A frame of a live stream is available when the camera delivered it. That moment is not
//! seen directly (packets wait in the socket while the decoder is busy), so it is taken from
//! the stream's own clock: a frame at presentation time `t` was available `t` after the
//! stream's start, the start being placed where the frame that came with the least delay
//! puts it (a running minimum of "decoded at − t"). A daemon that decodes slower than the
//! camera sends therefore shows a lag that grows without bound — it falls behind rather than
//! dropping frames; only when the remap or a writer is the slow stage does the decode thread
//! drop frames, and those are counted apart (`Stats::dropped`). A recording (not live) is
//! available as fast as it is read, so there a frame's lag starts when it is decoded.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Upper bounds of the histogram's buckets, in milliseconds (a last bucket, +Inf, holds the rest).
pub const BUCKETS_MS: [u64; 12] = [10, 25, 50, 100, 250, 500, 1000, 2000, 5000, 10_000, 30_000, 60_000];

/// The window of [`Lag::p99_ms`].
pub const P99_WINDOW: Duration = Duration::from_secs(60);

/// Samples kept for the p99 at most (a minute of a 120 fps camera).
const WINDOW_CAP: usize = 7200;

/// The lag of one camera's frames: last value, cumulative histogram and a minute's samples.
#[derive(Debug, Default)]
pub struct Lag {
    last_ms: AtomicU64,
    /// Per bucket of [`BUCKETS_MS`] and one for +Inf: frames whose lag fell in it (not cumulative).
    buckets: [AtomicU64; BUCKETS_MS.len() + 1],
    count: AtomicU64,
    sum_ms: AtomicU64,
    recent: Mutex<VecDeque<(Instant, u64)>>,
}

/// A snapshot of the histogram, in Prometheus's cumulative form.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    /// (upper bound in ms, frames with at most that lag); the last bound is `u64::MAX` (+Inf).
    pub cumulative: Vec<(u64, u64)>,
    /// Frames measured.
    pub count: u64,
    /// Sum of their lags, ms.
    pub sum_ms: u64,
}

impl Lag {
    /// Records one frame's lag, measured at `now`.
    pub fn record(&self, lag: Duration, now: Instant) {
        let ms = lag.as_millis().min(u64::MAX as u128) as u64;
        self.last_ms.store(ms, Ordering::Relaxed);
        let k = BUCKETS_MS.iter().position(|&b| ms <= b).unwrap_or(BUCKETS_MS.len());
        self.buckets[k].fetch_add(1, Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_ms.fetch_add(ms, Ordering::Relaxed);
        if let Ok(mut r) = self.recent.lock() {
            r.push_back((now, ms));
            while r.len() > WINDOW_CAP || r.front().is_some_and(|(t, _)| now.saturating_duration_since(*t) > P99_WINDOW)
            {
                r.pop_front();
            }
        }
    }

    /// The last frame's lag, ms.
    pub fn last_ms(&self) -> u64 {
        self.last_ms.load(Ordering::Relaxed)
    }

    /// The 99th percentile (nearest rank) of the lags of the frames measured in the minute
    /// before `now`; 0 when there were none.
    pub fn p99_ms(&self, now: Instant) -> u64 {
        let Ok(r) = self.recent.lock() else { return 0 };
        let mut v: Vec<u64> =
            r.iter().filter(|(t, _)| now.saturating_duration_since(*t) <= P99_WINDOW).map(|(_, ms)| *ms).collect();
        if v.is_empty() {
            return 0;
        }
        v.sort_unstable();
        let rank = (v.len() * 99).div_ceil(100).max(1);
        v[rank - 1]
    }

    /// The histogram so far.
    pub fn histogram(&self) -> Histogram {
        let mut acc = 0;
        let mut cumulative = Vec::with_capacity(self.buckets.len());
        for (k, b) in self.buckets.iter().enumerate() {
            acc += b.load(Ordering::Relaxed);
            cumulative.push((BUCKETS_MS.get(k).copied().unwrap_or(u64::MAX), acc));
        }
        Histogram { cumulative, count: acc, sum_ms: self.sum_ms.load(Ordering::Relaxed) }
    }
}

/// Where a live stream's frames were available, on this process's clock (see the module's
/// documentation): the stream's start, placed by the frame that came with the least delay.
#[derive(Debug, Clone, Copy)]
pub struct StreamClock {
    origin: Instant,
    /// Seconds from `origin` to the stream's time 0 (the running minimum of "decoded − t").
    start: Option<f64>,
}

impl StreamClock {
    /// A clock for one session, its times measured from `origin`.
    pub fn new(origin: Instant) -> StreamClock {
        StreamClock { origin, start: None }
    }

    /// Takes in a frame at presentation time `time` (seconds) decoded at `decoded`, and
    /// returns when it was available.
    pub fn available(&mut self, decoded: Instant, time: f64) -> Instant {
        let at = decoded.saturating_duration_since(self.origin).as_secs_f64();
        let start = self.start.map_or(at - time, |s| s.min(at - time));
        self.start = Some(start);
        let offset = start + time;
        if offset.is_finite() && offset >= 0.0 {
            self.origin + Duration::from_secs_f64(offset)
        } else {
            self.origin
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn p99_and_histogram_count_every_frame_once() {
        let lag = Lag::default();
        let t0 = Instant::now();
        // 1000 frames: 986 at 20 ms and 14 at 1500 ms, so the 990th is 1500 ms.
        for k in 0..1000u64 {
            let ms = if k % 67 == 66 { 1500 } else { 20 };
            lag.record(Duration::from_millis(ms), t0 + Duration::from_millis(k * 10));
        }
        let now = t0 + Duration::from_secs(10);
        assert_eq!(lag.p99_ms(now), 1500);
        let h = lag.histogram();
        assert_eq!(h.count, 1000);
        assert_eq!(h.cumulative.last(), Some(&(u64::MAX, 1000)));
        let at = |bound: u64| h.cumulative.iter().find(|(b, _)| *b == bound).map(|(_, c)| *c);
        assert_eq!(at(10), Some(0));
        assert_eq!(at(25), Some(1000 - 14));
        assert_eq!(at(1000), Some(1000 - 14));
        assert_eq!(at(2000), Some(1000));
        assert!(h.cumulative.windows(2).all(|w| w[0].1 <= w[1].1 && w[0].0 < w[1].0));
        assert_eq!(lag.last_ms(), 20);
        // A minute later the old frames are out of the p99's window, not out of the histogram.
        let later = now + P99_WINDOW + Duration::from_secs(1);
        assert_eq!(lag.p99_ms(later), 0);
        lag.record(Duration::from_millis(7), later);
        assert_eq!(lag.p99_ms(later), 7);
        assert_eq!(lag.histogram().count, 1001);
    }

    #[test]
    fn a_stream_decoded_slower_than_it_comes_shows_a_growing_lag() {
        let t0 = Instant::now();
        let mut clock = StreamClock::new(t0);
        // 15 fps; the first 10 frames decoded on time 30 ms after they came, then each
        // frame takes 100 ms to decode (slower than the 66.7 ms the camera gives it).
        let mut lags = Vec::new();
        let mut decoded = t0;
        for k in 0..100u64 {
            let time = k as f64 / 15.0;
            decoded =
                if k < 10 { t0 + Duration::from_secs_f64(0.03 + time) } else { decoded + Duration::from_millis(100) };
            let available = clock.available(decoded, time);
            lags.push(decoded.saturating_duration_since(available).as_secs_f64());
        }
        assert!(lags[..10].iter().all(|l| l.abs() < 1e-6), "on time: {:?}", &lags[..10]);
        // After 90 frames decoded 33.3 ms late each, 3 s behind.
        assert!((lags[99] - 90.0 * (0.1 - 1.0 / 15.0)).abs() < 0.01, "{}", lags[99]);
        assert!(lags.windows(2).skip(10).all(|w| w[1] > w[0]));
        // A frame that comes early (with less delay than any before) moves the start back.
        let mut clock = StreamClock::new(t0);
        clock.available(t0 + Duration::from_millis(500), 0.0);
        let a = clock.available(t0 + Duration::from_millis(600), 1.0);
        assert_eq!(a, t0 + Duration::from_millis(600));
    }
}
