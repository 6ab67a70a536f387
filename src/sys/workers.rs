//! A fixed team of worker threads that run one borrowed job on every member and wait for
//! it, without allocating: like `std::thread::scope`, but the threads persist between
//! calls.
//!
//! Why not rayon: `ThreadPool::install` from a thread outside the pool pushes the job onto
//! a crossbeam `Injector`, which allocates a new 1.5 KB block every 63 calls, so a
//! localizer driven from the caller's thread would allocate on every 63rd query. Here a
//! call only locks a mutex and signals a condition variable (futexes on Linux).
//!
//! The job is a borrowed `&dyn Fn(usize) + Sync`; the worker threads see it through a
//! pointer whose lifetime is erased. The module's three `unsafe` items all serve that one
//! pointer: `Send` for the pointer type, the lifetime erasure in [`Workers::run`], and the
//! dereference in a worker thread. They are sound because `run` does not return (nor
//! unwind) before every worker has finished calling the job, and because `run` takes
//! `&mut self`, so two jobs can never be published at once.

use std::io;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a member that finished a job, and the caller waiting for the members, poll
/// before sleeping on the condition variable. A sleeping thread on a virtual machine
/// takes 100-200 us to wake (measured: a 100 us job on two members took 260 us a round),
/// while the final stage's refinements publish jobs back to back and the next query's
/// first job follows the final stage within a few hundred microseconds. Polling costs at
/// most this much of an otherwise idle core per job.
const SPIN: Duration = Duration::from_micros(200);

/// Polls `done` until it holds or [`SPIN`] has passed; whether it held.
fn spin_until(done: impl Fn() -> bool) -> bool {
    let until = Instant::now() + SPIN;
    loop {
        for _ in 0..64 {
            if done() {
                return true;
            }
            std::hint::spin_loop();
        }
        if Instant::now() >= until {
            return done();
        }
    }
}

/// The job every member runs, with its lifetime erased (see the module docs).
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) + Sync + 'static));

// SAFETY: the pointee is `Sync` (callable from any thread through a shared reference), and
// `Workers::run` keeps it alive until every thread that received the pointer is done.
unsafe impl Send for Job {}

struct State {
    /// Bumped for every job; a worker runs each generation once.
    generation: u64,
    job: Option<Job>,
    /// Worker threads still running the current job.
    running: usize,
    /// A worker's call of the current job panicked.
    panicked: bool,
    shutdown: bool,
    /// Workers asleep on `start`, and whether the caller sleeps on `finished`: a notify is
    /// a system call, skipped when nobody sleeps (the threads polled instead).
    sleeping_workers: usize,
    caller_sleeping: bool,
}

struct Shared {
    state: Mutex<State>,
    start: Condvar,
    finished: Condvar,
    /// Copies of `State::generation` and `State::running`, written under the lock, read
    /// by the polling threads (which then take the lock: the state stays authoritative).
    published: AtomicU64,
    pending: AtomicUsize,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // No code panics while holding the lock, but a poisoned lock must not wedge the team.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// `count` members: the thread that calls [`Workers::run`] (member 0) and `count - 1`
/// threads started once, in [`Workers::new`].
pub struct Workers {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl Workers {
    /// Starts `count - 1` threads named `{name}-1`, `{name}-2`, ... (`count` at least 1).
    pub fn new(count: usize, name: &str) -> io::Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                running: 0,
                panicked: false,
                shutdown: false,
                sleeping_workers: 0,
                caller_sleeping: false,
            }),
            start: Condvar::new(),
            finished: Condvar::new(),
            published: AtomicU64::new(0),
            pending: AtomicUsize::new(0),
        });
        let mut threads = Vec::with_capacity(count.saturating_sub(1));
        for index in 1..count.max(1) {
            let shared = Arc::clone(&shared);
            threads.push(
                std::thread::Builder::new().name(format!("{name}-{index}")).spawn(move || member(&shared, index))?,
            );
        }
        Ok(Self { shared, threads })
    }

    /// Calls `job(i)` once for every member `i` in `0..count()`, member 0 on this thread,
    /// and returns when all calls have returned. A panic in any call is raised here after
    /// all have returned. Does not allocate. `&mut self`: one job at a time, by type.
    pub fn run(&mut self, job: &(dyn Fn(usize) + Sync)) {
        // SAFETY: only the lifetime changes. The erased reference is reachable through
        // `State::job` by the worker threads; `WaitForMembers` below blocks (on return and
        // on unwinding alike) until `running` is 0, i.e. until every worker has finished
        // calling it, and then clears `State::job`, so no use outlives `job`.
        let erased: &'static (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(job) };
        {
            let mut state = self.shared.lock();
            state.job = Some(Job(erased as *const _));
            state.running = self.threads.len();
            state.panicked = false;
            state.generation = state.generation.wrapping_add(1);
            self.shared.pending.store(state.running, Ordering::Release);
            self.shared.published.store(state.generation, Ordering::Release);
            if state.sleeping_workers > 0 {
                self.shared.start.notify_all();
            }
        }
        let wait = WaitForMembers(&self.shared);
        job(0);
        drop(wait);
        if std::mem::take(&mut self.shared.lock().panicked) {
            panic!("a localizer worker thread panicked");
        }
    }
}

/// Blocks in `drop` until no worker runs the current job, then retires it.
struct WaitForMembers<'a>(&'a Shared);

impl Drop for WaitForMembers<'_> {
    fn drop(&mut self) {
        spin_until(|| self.0.pending.load(Ordering::Acquire) == 0);
        let mut state = self.0.lock();
        while state.running > 0 {
            state.caller_sleeping = true;
            state = self.0.finished.wait(state).unwrap_or_else(PoisonError::into_inner);
            state.caller_sleeping = false;
        }
        state.job = None;
    }
}

/// A worker thread: runs every new generation's job once, until shutdown.
fn member(shared: &Shared, index: usize) {
    let mut seen = 0u64;
    loop {
        let job = {
            let mut state = shared.lock();
            loop {
                if state.shutdown {
                    return;
                }
                if state.generation != seen {
                    seen = state.generation;
                    break state.job;
                }
                state.sleeping_workers += 1;
                state = shared.start.wait(state).unwrap_or_else(PoisonError::into_inner);
                state.sleeping_workers -= 1;
            }
        };
        let Some(Job(pointer)) = job else { continue };
        // SAFETY: `Workers::run` published this pointer for this generation and waits
        // until `running` (which counts this thread) drops to 0 below, so the job is
        // alive for the whole call.
        let job = unsafe { &*pointer };
        let ok = catch_unwind(AssertUnwindSafe(|| job(index))).is_ok();
        {
            let mut state = shared.lock();
            state.panicked |= !ok;
            state.running -= 1;
            shared.pending.store(state.running, Ordering::Release);
            if state.running == 0 && state.caller_sleeping {
                shared.finished.notify_all();
            }
        }
        // The next job usually follows soon: poll for it before sleeping (see `SPIN`).
        spin_until(|| shared.published.load(Ordering::Acquire) != seen);
    }
}

/// `[f(0), f(1)]`: on two members of `workers` at once when given (a team of two or more),
/// else one after the other on this thread; the same values either way. Does not
/// allocate.
pub(crate) fn both_halves<T: Send>(workers: Option<&mut Workers>, f: impl Fn(usize) -> T + Sync) -> [T; 2] {
    let mut results: [Mutex<Option<T>>; 2] = [Mutex::new(None), Mutex::new(None)];
    if let Some(workers) = workers {
        workers.run(&|member| {
            if let Some(slot) = results.get(member) {
                let value = f(member);
                if let Ok(mut slot) = slot.lock() {
                    *slot = Some(value);
                }
            }
        });
    }
    // A half no member ran (no team, or a team of one) runs here.
    let [first, second] = &mut results;
    let take =
        |slot: &mut Mutex<Option<T>>, half| slot.get_mut().ok().and_then(Option::take).unwrap_or_else(|| f(half));
    [take(first, 0), take(second, 1)]
}

impl Drop for Workers {
    fn drop(&mut self) {
        self.shared.lock().shutdown = true;
        self.shared.start.notify_all();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_member_runs_each_job_once_and_borrows_work() {
        for count in [1, 2, 3, 5] {
            let mut workers = Workers::new(count, "test").unwrap();
            assert_eq!(workers.threads.len() + 1, count);
            for round in 0..200 {
                // A borrowed, non-'static job: per-member slots on this stack frame.
                let hits: Vec<AtomicUsize> = (0..count).map(|_| AtomicUsize::new(0)).collect();
                workers.run(&|i| {
                    hits[i].fetch_add(round + 1, Ordering::Relaxed);
                });
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == round + 1), "count {count}, round {round}");
            }
        }
    }

    #[test]
    fn a_panicking_member_is_reported_after_all_finished_and_the_team_survives() {
        let mut workers = Workers::new(2, "test").unwrap();
        let finished = AtomicUsize::new(0);
        let result = catch_unwind(AssertUnwindSafe(|| {
            workers.run(&|i| {
                if i == 1 {
                    panic!("member 1 fails");
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
                finished.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(result.is_err());
        assert_eq!(finished.load(Ordering::Relaxed), 1, "member 0 finished before run returned");
        let ran = AtomicUsize::new(0);
        workers.run(&|_| {
            ran.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(ran.load(Ordering::Relaxed), 2);
        // The caller's own panic also waits for the other member first.
        let other_done = AtomicUsize::new(0);
        let result = catch_unwind(AssertUnwindSafe(|| {
            workers.run(&|i| {
                if i == 0 {
                    panic!("member 0 fails");
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
                other_done.fetch_add(1, Ordering::Relaxed);
            })
        }));
        assert!(result.is_err());
        assert_eq!(other_done.load(Ordering::Relaxed), 1);
    }
}
