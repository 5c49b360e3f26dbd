//! A request to stop, shared between the thread that asks (a signal, a reload) and the loops
//! and pipelines that obey it: a frame loop checks it per frame ([`Stop::is_stopped`]), a loop
//! that waits sleeps on it ([`Stop::wait`]) and wakes at once when it is set, and a loop that
//! also waits for other events registers a channel to be woken on ([`Stop::wake_on_stop`]).
//!
//! It is set once and never cleared: a camera that is restarted gets a new one.

use crossbeam_channel::Sender;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// A shared, one-way stop request. Clones share the same request.
#[derive(Clone, Default)]
pub struct Stop(Arc<Inner>);

#[derive(Default)]
struct Inner {
    flag: AtomicBool,
    lock: Mutex<()>,
    cv: Condvar,
    wakers: Mutex<Vec<Sender<()>>>,
}

impl std::fmt::Debug for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Stop").field(&self.is_stopped()).finish()
    }
}

impl Stop {
    /// A request not yet made.
    pub fn new() -> Stop {
        Stop::default()
    }

    /// Asks everything holding this request to stop; wakes every waiter.
    pub fn stop(&self) {
        self.0.flag.store(true, Ordering::SeqCst);
        // Taking the lock orders the store before any waiter's check-then-sleep.
        drop(self.0.lock.lock());
        self.0.cv.notify_all();
        if let Ok(w) = self.0.wakers.lock() {
            for tx in w.iter() {
                let _ = tx.try_send(());
            }
        }
    }

    /// Whether the stop was asked for.
    pub fn is_stopped(&self) -> bool {
        self.0.flag.load(Ordering::Relaxed)
    }

    /// Sleeps for `d`, or less when the stop is asked for meanwhile; true when stopped.
    pub fn wait(&self, d: Duration) -> bool {
        let deadline = Instant::now() + d;
        let Ok(mut guard) = self.0.lock.lock() else { return self.is_stopped() };
        while !self.0.flag.load(Ordering::SeqCst) {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            match self.0.cv.wait_timeout(guard, deadline - now) {
                Ok((g, _)) => guard = g,
                Err(_) => return self.is_stopped(),
            }
        }
        true
    }

    /// Sends `()` on `tx` (without blocking) when the stop is asked for, and now if it was.
    pub fn wake_on_stop(&self, tx: Sender<()>) {
        if let Ok(mut w) = self.0.wakers.lock() {
            w.push(tx.clone());
        }
        if self.is_stopped() {
            let _ = tx.try_send(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_waiter_wakes_when_stopped() {
        let stop = Stop::new();
        let s = stop.clone();
        let t = std::thread::spawn(move || {
            let started = Instant::now();
            (s.wait(Duration::from_secs(30)), started.elapsed())
        });
        std::thread::sleep(Duration::from_millis(20));
        stop.stop();
        let (stopped, took) = t.join().unwrap();
        assert!(stopped && took < Duration::from_secs(5));
        assert!(stop.wait(Duration::from_secs(30)), "a stopped request does not sleep");
    }

    #[test]
    fn a_wait_without_stop_times_out() {
        let stop = Stop::new();
        assert!(!stop.wait(Duration::from_millis(5)));
        assert!(!stop.is_stopped());
    }

    #[test]
    fn registered_channels_are_woken() {
        let stop = Stop::new();
        let (tx, rx) = crossbeam_channel::bounded(1);
        stop.wake_on_stop(tx);
        assert!(rx.try_recv().is_err());
        stop.stop();
        assert!(rx.try_recv().is_ok());
    }
}
