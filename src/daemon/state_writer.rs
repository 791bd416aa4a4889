//! The state file's own thread: the pipeline thread hands it a snapshot and goes on, so the
//! two fsyncs of an atomic write ([`state::save_atomic`]) never sit between a CAN frame in and
//! the navigation frames out. One snapshot waits at most: a newer one replaces it (the file
//! is for a warm start, and only the latest state matters), and the replaced one is counted.

use super::state::{self, State, StateError};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;

/// What the writer did, for the run's summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StateWrites {
    /// Snapshots written.
    pub written: u64,
    /// Snapshots replaced by a newer one before the disk was free to take them.
    pub superseded: u64,
    /// Writes that failed (each logged).
    pub failed: u64,
}

#[derive(Default)]
struct Slot {
    pending: Option<State>,
    closed: bool,
    counts: StateWrites,
}

type Shared = Arc<(Mutex<Slot>, Condvar)>;

/// Hands snapshots to the writer thread; [`StateWriter::finish`] writes the last one and
/// joins it.
pub struct StateWriter {
    shared: Shared,
    thread: Option<JoinHandle<()>>,
}

impl StateWriter {
    /// A writer of `path` (atomic replace, as [`state::save_atomic`]).
    pub fn spawn(path: PathBuf) -> std::io::Result<Self> {
        Self::spawn_with(move |s| state::save_atomic(&path, s))
    }

    /// A writer that saves with `save` (tests give a slow or failing one).
    pub fn spawn_with(
        mut save: impl FnMut(&State) -> Result<(), StateError> + Send + 'static,
    ) -> std::io::Result<Self> {
        let shared: Shared = Arc::default();
        let theirs = shared.clone();
        let thread = std::thread::Builder::new()
            .name("rinsw-state".into())
            .spawn(move || {
                let (slot, ready) = &*theirs;
                loop {
                    let next = {
                        let mut s = slot.lock().unwrap_or_else(PoisonError::into_inner);
                        while s.pending.is_none() && !s.closed {
                            s = ready.wait(s).unwrap_or_else(PoisonError::into_inner);
                        }
                        match s.pending.take() {
                            Some(next) => next,
                            None => return, // closed, nothing left
                        }
                    };
                    // (The lock is not held while the disk works.)
                    let ok = match save(&next) {
                        Ok(()) => true,
                        Err(e) => {
                            tracing::warn!(error = %e, "state file not written");
                            false
                        }
                    };
                    let mut s = slot.lock().unwrap_or_else(PoisonError::into_inner);
                    if ok {
                        s.counts.written += 1;
                    } else {
                        s.counts.failed += 1;
                    }
                }
            })?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    /// Hand over a snapshot; never waits on the disk.
    pub fn offer(&self, state: State) {
        let (slot, ready) = &*self.shared;
        let mut s = slot.lock().unwrap_or_else(PoisonError::into_inner);
        if s.pending.replace(state).is_some() {
            s.counts.superseded += 1;
        }
        ready.notify_one();
    }

    /// Write `last` (if any) after whatever is pending, stop the thread, and say what was done.
    pub fn finish(mut self, last: Option<State>) -> StateWrites {
        if let Some(s) = last {
            self.offer(s);
        }
        self.close()
    }

    fn close(&mut self) -> StateWrites {
        {
            let (slot, ready) = &*self.shared;
            let mut s = slot.lock().unwrap_or_else(PoisonError::into_inner);
            s.closed = true;
            ready.notify_one();
        }
        if let Some(t) = self.thread.take() {
            // (A panic in the writer is already reported by the thread itself.)
            let _ = t.join();
        }
        let (slot, _) = &*self.shared;
        slot.lock().unwrap_or_else(PoisonError::into_inner).counts
    }
}

impl Drop for StateWriter {
    fn drop(&mut self) {
        self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    fn snapshot(t: f64) -> State {
        let x = crate::nav::iekf::NavState {
            chi: crate::nav::lie::Se23::identity(),
            gyro_bias: nalgebra::Vector3::zeros(),
            acc_bias: nalgebra::Vector3::zeros(),
            mount: nalgebra::Rotation3::identity(),
            slip: Default::default(),
        };
        State::new(&x, &crate::nav::iekf::Cov::identity(), t, 0)
    }

    #[test]
    fn a_stuck_disk_does_not_hold_the_caller_and_the_latest_snapshot_is_written_last() {
        // The first write blocks until the test lets it go: a disk stuck in fsync.
        let (release, gate) = mpsc::channel::<()>();
        let (started_tx, started) = mpsc::channel::<f64>();
        let written = Arc::new(Mutex::new(Vec::new()));
        let log = written.clone();
        let w = StateWriter::spawn_with(move |s| {
            let _ = started_tx.send(s.t);
            if s.t == 1.0 {
                let _ = gate.recv();
            }
            log.lock().expect("log").push(s.t);
            Ok(())
        })
        .expect("thread");
        w.offer(snapshot(1.0));
        assert_eq!(started.recv().ok(), Some(1.0), "the first write began");
        // While it hangs, the caller hands over more, and returns each time (were it to wait
        // on the disk, this test would hang here).
        for k in 2..=50 {
            w.offer(snapshot(k as f64));
        }
        let _ = release.send(());
        let counts = w.finish(Some(snapshot(51.0)));
        let written = written.lock().expect("log").clone();
        // 2–49 were replaced while the disk hung; 50 is written too if the writer took it
        // before 51 came.
        assert!(
            written == [1.0, 51.0] || written == [1.0, 50.0, 51.0],
            "{written:?}"
        );
        assert_eq!(counts.written, written.len() as u64);
        assert_eq!(counts.written + counts.superseded, 51, "{counts:?}");
        assert_eq!(counts.failed, 0);
    }

    #[test]
    fn a_failed_write_is_counted_and_the_next_one_still_happens() {
        let (tried_tx, tried) = mpsc::channel::<f64>();
        let w = StateWriter::spawn_with(move |s| {
            let _ = tried_tx.send(s.t);
            if s.t == 1.0 {
                return Err(StateError::Invalid {
                    path: "state.json".into(),
                    what: "disk full".into(),
                });
            }
            Ok(())
        })
        .expect("thread");
        w.offer(snapshot(1.0));
        assert_eq!(tried.recv().ok(), Some(1.0));
        let counts = w.finish(Some(snapshot(2.0)));
        assert_eq!(tried.recv().ok(), Some(2.0));
        assert_eq!(
            counts,
            StateWrites {
                written: 1,
                superseded: 0,
                failed: 1
            }
        );
    }

    #[test]
    fn it_writes_a_state_file_that_loads_back() {
        let dir = std::env::temp_dir().join(format!("rinsw-state-writer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("state.json");
        let w = StateWriter::spawn(path.clone()).expect("thread");
        w.offer(snapshot(3.0));
        let counts = w.finish(Some(snapshot(4.0)));
        assert!(counts.written >= 1 && counts.failed == 0, "{counts:?}");
        let back = state::load(&path).expect("loads").expect("present");
        assert_eq!(back.t, 4.0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
