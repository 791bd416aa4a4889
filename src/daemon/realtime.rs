//! Optional real-time settings of the hot path (`[daemon.realtime]`), all off by default:
//!
//! - `priority`: SCHED_FIFO at this priority (1–99) for the thread between a frame in and its
//!   answer out (socket to socket; with a log at one end, its reader and writer threads too).
//!   The state writer and the signal thread keep the normal scheduler: the disk and the signals never compete with the hot path. A runaway
//!   SCHED_FIFO thread can starve a small gateway, which is why it is off by default; the
//!   kernel's RT throttling (95 % of each second) still applies.
//! - `lock_memory`: `mlockall(MCL_CURRENT | MCL_FUTURE)` at start, so that no page of the daemon is
//!   ever paged out and faulted back in on the hot path.
//! - `cpus`: pin the hot path to these CPUs (e.g. an isolated core).
//!
//! Each needs a privilege (CAP_SYS_NICE or an `RLIMIT_RTPRIO`; CAP_IPC_LOCK or an infinite
//! `RLIMIT_MEMLOCK`; affinity needs none), and a system-call filter that lets
//! `sched_setscheduler` / `sched_setaffinity` through (systemd's `@resources` group holds them):
//! `systemd/rinsw.service` shows what to grant. A setting the system refuses is logged with the reason and what grants it, and the
//! daemon goes on without it: a gateway that stops navigating because it could not get a
//! priority would be worse than one that navigates a little later.

use serde::{Deserialize, Serialize};

/// `[daemon.realtime]`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority of the hot-path threads, 1–99; 0: the normal scheduler.
    pub priority: u8,
    /// Lock all of the daemon's memory (mlockall).
    pub lock_memory: bool,
    /// CPUs the hot-path threads may run on; empty: any.
    pub cpus: Vec<usize>,
}

/// Highest SCHED_FIFO priority Linux has.
pub const MAX_PRIORITY: u8 = 99;

/// A real-time setting the system refused.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    #[error(
        "SCHED_FIFO priority {priority} refused ({source}): grant CAP_SYS_NICE or LimitRTPRIO={priority}, \
         RestrictRealtime=no and SystemCallFilter=sched_setscheduler (systemd/rinsw.service)"
    )]
    Priority {
        priority: u8,
        source: std::io::Error,
    },
    #[error(
        "mlockall refused ({0}): grant CAP_IPC_LOCK or LimitMEMLOCK=infinity (systemd/rinsw.service)"
    )]
    LockMemory(std::io::Error),
    #[error("CPU affinity {cpus:?} refused ({source}): {hint}")]
    Affinity {
        cpus: Vec<usize>,
        source: std::io::Error,
        hint: &'static str,
    },
    #[error("CPU {0} is beyond the {max} CPUs an affinity mask holds", max = libc::CPU_SETSIZE)]
    CpuOutOfRange(usize),
}

impl RealtimeConfig {
    /// Whether anything is asked for.
    pub fn any(&self) -> bool {
        self.priority > 0 || self.lock_memory || !self.cpus.is_empty()
    }

    /// The process-wide part: lock the memory, if asked. Call once, before the threads start.
    pub fn apply_to_process(&self) -> Result<(), RealtimeError> {
        if !self.lock_memory {
            return Ok(());
        }
        // With MCL_FUTURE every later allocation must fit under RLIMIT_MEMLOCK too: under a
        // finite limit (and without CAP_IPC_LOCK, which lifts it) the daemon would die on
        // an allocation later instead of being refused now.
        if !memlock_unbounded() {
            return Err(RealtimeError::LockMemory(std::io::Error::other(
                "RLIMIT_MEMLOCK is finite and CAP_IPC_LOCK is not held: a later allocation beyond the limit would fail",
            )));
        }
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc != 0 {
            return Err(RealtimeError::LockMemory(std::io::Error::last_os_error()));
        }
        Ok(())
    }

    /// The per-thread part, for the calling thread: affinity, then the priority. Every refusal
    /// is returned; what could be applied is kept.
    pub fn apply_to_this_thread(&self) -> Vec<RealtimeError> {
        let mut refused = Vec::new();
        if !self.cpus.is_empty() {
            if let Err(e) = set_affinity(&self.cpus) {
                refused.push(e);
            }
        }
        if self.priority > 0 {
            if let Err(e) = set_fifo(self.priority.min(MAX_PRIORITY)) {
                refused.push(e);
            }
        }
        refused
    }

    /// [`apply_to_this_thread`](Self::apply_to_this_thread), with what happened in the log
    /// under the thread's name. Returns how the thread was before, for a thread that goes on
    /// with other work afterwards ([`ThreadState::restore`]); `None` when nothing was asked.
    pub fn apply_and_log(&self, thread: &str) -> Option<ThreadState> {
        if !self.any() {
            return None;
        }
        let saved = this_thread();
        let refused = self.apply_to_this_thread();
        for e in &refused {
            tracing::warn!(thread, "real-time: {e}; going on without it");
        }
        if refused.is_empty() {
            tracing::info!(
                thread,
                priority = self.priority,
                cpus = ?self.cpus,
                "real-time settings applied"
            );
        }
        Some(saved)
    }
}

/// A thread's scheduling policy, priority and CPUs, as [`this_thread`] reads them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ThreadState {
    pub policy: i32,
    pub priority: i32,
    pub cpus: Vec<usize>,
}

impl ThreadState {
    /// Put the calling thread back in this state (the threads it starts later inherit its
    /// scheduling). Best effort: what the system refuses is logged.
    pub fn restore(&self) {
        let param = libc::sched_param {
            sched_priority: self.priority,
        };
        // SAFETY: pthread_self is the calling thread; param is a valid sched_param.
        let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), self.policy, &param) };
        if rc != 0 {
            tracing::warn!(
                "real-time: the scheduler could not be restored ({})",
                std::io::Error::from_raw_os_error(rc)
            );
        }
        if let Err(e) = set_affinity(&self.cpus) {
            tracing::warn!("real-time: the affinity could not be restored ({e})");
        }
    }
}

/// RLIMIT_MEMLOCK is infinite, or the process holds CAP_IPC_LOCK (bit 14 of CapEff), which
/// lifts it, in the initial user namespace (inside another, the kernel may still apply the
/// limit: only an infinite one is trusted there).
fn memlock_unbounded() -> bool {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: a valid out-pointer.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) };
    if rc == 0 && lim.rlim_cur == libc::RLIM_INFINITY {
        return true;
    }
    let initial_namespace = std::fs::read_to_string("/proc/self/uid_map")
        .is_ok_and(|m| m.split_whitespace().collect::<Vec<_>>() == ["0", "0", "4294967295"]);
    if !initial_namespace {
        return false;
    }
    const CAP_IPC_LOCK: u32 = 14;
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        })
        .is_some_and(|caps| caps & (1 << CAP_IPC_LOCK) != 0)
}

fn set_affinity(cpus: &[usize]) -> Result<(), RealtimeError> {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it for an index
    // below CPU_SETSIZE, checked first.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        if c >= libc::CPU_SETSIZE as usize {
            return Err(RealtimeError::CpuOutOfRange(c));
        }
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: pid 0 is the calling thread; the set is a valid cpu_set_t of that size.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc != 0 {
        let source = std::io::Error::last_os_error();
        let hint = if source.raw_os_error() == Some(libc::EPERM) {
            "a system-call filter forbids it: grant SystemCallFilter=sched_setaffinity (systemd/rinsw.service)"
        } else {
            "is each CPU online, and allowed to this process (cpuset, taskset)?"
        };
        return Err(RealtimeError::Affinity {
            cpus: cpus.to_vec(),
            source,
            hint,
        });
    }
    Ok(())
}

fn set_fifo(priority: u8) -> Result<(), RealtimeError> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pthread_self is the calling thread; param is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(RealtimeError::Priority {
            priority,
            source: std::io::Error::from_raw_os_error(rc),
        });
    }
    Ok(())
}

/// The calling thread's scheduling policy and priority, and the CPUs it may run on.
pub fn this_thread() -> ThreadState {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid out-pointers for the calling thread.
    unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; the set is a valid cpu_set_t of that size.
    unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    let cpus = (0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect();
    ThreadState {
        policy,
        priority: param.sched_priority,
        cpus,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `c` applied on a thread of its own (the test harness's threads are left as they were):
    /// the thread's state before, the refusals, its state after.
    fn apply_on_a_thread(c: RealtimeConfig) -> (ThreadState, Vec<String>, ThreadState) {
        std::thread::spawn(move || {
            let before = this_thread();
            let refused = c
                .apply_to_this_thread()
                .iter()
                .map(|e| e.to_string())
                .collect();
            (before, refused, this_thread())
        })
        .join()
        .expect("test thread")
    }

    #[test]
    fn nothing_is_asked_by_default() {
        let c = RealtimeConfig::default();
        assert!(!c.any());
        let (before, refused, after) = apply_on_a_thread(c);
        assert!(refused.is_empty(), "{refused:?}");
        assert_eq!(after, before);
        assert!(RealtimeConfig::default().apply_to_process().is_ok());
    }

    #[test]
    fn a_thread_is_pinned_to_the_cpus_asked_and_restored() {
        // The last CPU this process may use (a cpuset or taskset may leave out CPU 0).
        let last = *this_thread().cpus.last().expect("a CPU to run on");
        let c = RealtimeConfig {
            cpus: vec![last],
            ..Default::default()
        };
        let (before, refused, after) = apply_on_a_thread(c.clone());
        assert!(refused.is_empty(), "{refused:?}");
        assert_eq!(after.cpus, [last]);
        let restored = std::thread::spawn(move || {
            let saved = c.apply_and_log("test").expect("asked for something");
            saved.restore();
            this_thread()
        })
        .join()
        .expect("test thread");
        assert_eq!(restored, before);
    }

    #[test]
    fn a_cpu_beyond_the_mask_is_refused_by_name() {
        let c = RealtimeConfig {
            cpus: vec![1 << 20],
            ..Default::default()
        };
        let (before, refused, after) = apply_on_a_thread(c);
        assert_eq!(refused.len(), 1);
        assert!(refused[0].contains("CPU 1048576"), "{}", refused[0]);
        assert_eq!(after.cpus, before.cpus, "the affinity is left as it was");
    }

    #[test]
    fn the_priority_is_applied_or_refused_with_what_grants_it() {
        let c = RealtimeConfig {
            priority: 5,
            ..Default::default()
        };
        let (_, refused, after) = apply_on_a_thread(c);
        let (policy, prio) = (after.policy, after.priority);
        // Root with CAP_SYS_NICE gets it; a container or a user without it gets the reason.
        match refused.as_slice() {
            [] => assert_eq!((policy, prio), (libc::SCHED_FIFO, 5)),
            [e] => {
                assert!(
                    e.contains("CAP_SYS_NICE") && e.contains("LimitRTPRIO=5"),
                    "{e}"
                );
                assert_ne!(policy, libc::SCHED_FIFO, "refused, so not applied");
            }
            more => panic!("one setting, several refusals: {more:?}"),
        }
    }
}
