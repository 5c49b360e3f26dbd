//! Time as the daemon's loops see it: a real clock in service, a simulated one in tests, so
//! settling, backoff and reconnection are tested in milliseconds and never flake
//! (moonfire-nvr's `Clocks`).

use crate::pipeline::Stop;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The daemon's source of time and of waiting.
pub trait Clock: Send + Sync {
    /// Now, on a monotonic clock.
    fn now(&self) -> Instant;
    /// Waits for `d`, or less when `stop` is asked for; true when stopped.
    fn sleep(&self, d: Duration, stop: &Stop) -> bool;
}

/// The machine's monotonic clock.
#[derive(Debug, Default, Clone, Copy)]
pub struct RealClock;

impl Clock for RealClock {
    fn now(&self) -> Instant {
        Instant::now()
    }

    fn sleep(&self, d: Duration, stop: &Stop) -> bool {
        stop.wait(d)
    }
}

/// A clock that moves only when someone sleeps on it (or [`SimClock::advance`] is called):
/// a sleep returns at once, having moved the time forward.
#[derive(Debug)]
pub struct SimClock {
    start: Instant,
    elapsed: Mutex<Duration>,
    slept: Mutex<Vec<Duration>>,
}

impl Default for SimClock {
    fn default() -> Self {
        SimClock { start: Instant::now(), elapsed: Mutex::new(Duration::ZERO), slept: Mutex::new(Vec::new()) }
    }
}

impl SimClock {
    /// A clock at an arbitrary start.
    pub fn new() -> SimClock {
        SimClock::default()
    }

    /// Moves the time forward by `d`.
    pub fn advance(&self, d: Duration) {
        if let Ok(mut e) = self.elapsed.lock() {
            *e += d;
        }
    }

    /// Every sleep asked for so far, in order.
    pub fn sleeps(&self) -> Vec<Duration> {
        self.slept.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

impl Clock for SimClock {
    fn now(&self) -> Instant {
        self.start + self.elapsed.lock().map(|e| *e).unwrap_or_default()
    }

    fn sleep(&self, d: Duration, stop: &Stop) -> bool {
        if let Ok(mut s) = self.slept.lock() {
            s.push(d);
        }
        self.advance(d);
        stop.is_stopped()
    }
}
