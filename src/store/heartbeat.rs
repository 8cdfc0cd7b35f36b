//! The heartbeat thread of a worker's running trial (Optuna's `heartbeat_interval`).

use std::cell::RefCell;
use std::sync::mpsc;
use std::time::Duration;

use super::db::{Db, Location};
use super::storage::Storage;

/// A worker's heartbeat thread: while a trial is tracked it refreshes that trial's heartbeat
/// every interval, on its own connection (kept for the worker's life, so a trial costs no new
/// connection).
pub struct Heartbeat {
    /// `Some(trial)` starts tracking a trial, `None` stops; dropping the sender ends the thread
    /// at once.
    track: Option<mpsc::Sender<Option<i64>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Heartbeat {
    pub fn start(at: &Location, interval_s: u64) -> Self {
        let (track, tracked) = mpsc::channel::<Option<i64>>();
        let at = at.clone();
        let handle = std::thread::spawn(move || {
            let interval = Duration::from_secs(interval_s.max(1));
            let mut current: Option<i64> = None;
            let mut storage: Option<Storage> = None;
            loop {
                match tracked.recv_timeout(interval) {
                    Ok(t) => current = t,
                    Err(mpsc::RecvTimeoutError::Disconnected) => return,
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        let Some(trial) = current else { continue };
                        // The study was checked when the worker opened it: a bare connection.
                        if storage.is_none() {
                            storage = Db::connect(&at).ok().map(|db| Storage {
                                db: RefCell::new(db),
                                at: at.clone(),
                            });
                        }
                        if let Some(s) = &storage {
                            if s.heartbeat(trial).is_err() {
                                storage = None; // reconnect at the next beat
                            }
                        }
                    }
                }
            }
        });
        Heartbeat {
            track: Some(track),
            handle: Some(handle),
        }
    }

    /// Beats for `trial` from now on (its first heartbeat was written when it was claimed),
    /// or for none.
    pub fn track(&self, trial: Option<i64>) {
        if let Some(t) = &self.track {
            let _ = t.send(trial);
        }
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        drop(self.track.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
