//! A bounded job queue in front of a few worker threads.
//!
//! [`JobQueue::submit`] never blocks: a full queue is refused at once (the route answers 503)
//! and the caller awaits its [`Finished`] on a one-shot channel, with its own deadline. A
//! worker skips a job whose caller has stopped waiting (past its deadline, disconnected),
//! runs the others under `catch_unwind` (a panic becomes a 500 answer and the worker goes
//! on), and sends the result back. Dropping the sender side ([`JobQueue::shut_down`]) lets
//! the workers finish what is queued and stop.

use super::answer::ApiError;
use serde_json::Value;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Instant;
use tokio::sync::oneshot;

/// What a job gives back: its JSON answer or an error answer.
pub type Outcome = std::result::Result<Value, ApiError>;

/// A job's result with where its time went.
#[derive(Debug)]
pub struct Finished {
    pub outcome: Outcome,
    /// From [`JobQueue::submit`] until a worker took the job (ms).
    pub queue_ms: f64,
    /// The job itself (ms).
    pub compute_ms: f64,
}

/// Why [`JobQueue::submit`] refused a job.
#[derive(Debug, PartialEq, Eq)]
pub enum Refused {
    /// Every slot is taken.
    Full,
    /// The queue is shutting down.
    Closed,
}

/// Counters the metrics and health answers read.
#[derive(Debug, Default)]
pub struct QueueStats {
    /// Jobs queued and not yet taken by a worker.
    pub waiting: AtomicUsize,
    /// Jobs a worker is running.
    pub running: AtomicUsize,
    /// Jobs run to the end (answered or not).
    pub completed: AtomicU64,
    /// Jobs skipped because nobody waited for them any more.
    pub abandoned: AtomicU64,
    /// Jobs that panicked.
    pub panicked: AtomicU64,
}

struct Envelope<J> {
    job: J,
    queued: Instant,
    reply: oneshot::Sender<Finished>,
}

/// A bounded queue of jobs of type `J` and the threads that run them.
pub struct JobQueue<J> {
    sender: Mutex<Option<SyncSender<Envelope<J>>>>,
    workers: Mutex<Vec<JoinHandle<()>>>,
    capacity: usize,
    worker_count: usize,
    stats: Arc<QueueStats>,
}

impl<J: Send + 'static> JobQueue<J> {
    /// Starts `workers` threads (at least one) that run jobs with `run`; at most `capacity`
    /// jobs (at least one) wait for a free worker.
    pub fn start<F>(workers: usize, capacity: usize, run: F) -> std::io::Result<Self>
    where
        F: Fn(J) -> Outcome + Send + Sync + 'static,
    {
        let (workers, capacity) = (workers.max(1), capacity.max(1));
        let (sender, receiver) = sync_channel::<Envelope<J>>(capacity);
        let receiver = Arc::new(Mutex::new(receiver));
        let (run, stats) = (Arc::new(run), Arc::new(QueueStats::default()));
        let mut handles = Vec::with_capacity(workers);
        for i in 0..workers {
            let (receiver, run, stats) = (receiver.clone(), run.clone(), stats.clone());
            let handle = std::thread::Builder::new()
                .name(format!("clothsort-worker-{i}"))
                .spawn(move || work(&receiver, &*run, &stats))?;
            handles.push(handle);
        }
        Ok(JobQueue {
            sender: Mutex::new(Some(sender)),
            workers: Mutex::new(handles),
            capacity,
            worker_count: workers,
            stats,
        })
    }

    /// Queues `job` if a slot is free; the receiver gets its [`Finished`] (or an error if
    /// the worker could not answer, which only a shut-down queue does).
    pub fn submit(&self, job: J) -> Result<oneshot::Receiver<Finished>, Refused> {
        let guard = self.sender.lock().unwrap_or_else(PoisonError::into_inner);
        let Some(sender) = guard.as_ref() else { return Err(Refused::Closed) };
        let (reply, answer) = oneshot::channel();
        // Counted before the send so that a worker's decrement never comes first.
        self.stats.waiting.fetch_add(1, Ordering::SeqCst);
        match sender.try_send(Envelope { job, queued: Instant::now(), reply }) {
            Ok(()) => Ok(answer),
            Err(e) => {
                self.stats.waiting.fetch_sub(1, Ordering::SeqCst);
                Err(match e {
                    TrySendError::Full(_) => Refused::Full,
                    TrySendError::Disconnected(_) => Refused::Closed,
                })
            }
        }
    }

    /// Takes no new job, lets the workers finish the queued ones and waits for them.
    pub fn shut_down(&self) {
        drop(self.sender.lock().unwrap_or_else(PoisonError::into_inner).take());
        let handles =
            std::mem::take(&mut *self.workers.lock().unwrap_or_else(PoisonError::into_inner));
        for h in handles {
            // A worker never panics outside catch_unwind; if one did, there is nothing
            // left to stop.
            let _ = h.join();
        }
    }

    /// Slots of the queue (`--queue`).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Worker threads.
    pub fn workers(&self) -> usize {
        self.worker_count
    }

    /// The live counters.
    pub fn stats(&self) -> &QueueStats {
        &self.stats
    }
}

/// A worker's loop: take a job, run it unless abandoned, answer; until the queue closes.
fn work<J>(
    receiver: &Mutex<Receiver<Envelope<J>>>,
    run: &dyn Fn(J) -> Outcome,
    stats: &QueueStats,
) {
    loop {
        // The lock is held while waiting, so idle workers queue on the mutex instead.
        let next = receiver.lock().unwrap_or_else(PoisonError::into_inner).recv();
        let Ok(Envelope { job, queued, reply }) = next else { return };
        stats.waiting.fetch_sub(1, Ordering::SeqCst);
        if reply.is_closed() {
            stats.abandoned.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        let started = Instant::now();
        stats.running.fetch_add(1, Ordering::SeqCst);
        let outcome = catch_unwind(AssertUnwindSafe(|| run(job))).unwrap_or_else(|payload| {
            stats.panicked.fetch_add(1, Ordering::Relaxed);
            Err(ApiError::panic(&*payload))
        });
        stats.running.fetch_sub(1, Ordering::SeqCst);
        stats.completed.fetch_add(1, Ordering::Relaxed);
        let finished =
            Finished { outcome, queue_ms: ms(started - queued), compute_ms: ms(started.elapsed()) };
        // The caller may have given up meanwhile (deadline): then nobody reads this.
        let _ = reply.send(finished);
    }
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::channel;
    use std::time::Duration;

    /// Jobs that wait for a go signal, so the tests decide when workers are busy.
    fn gated() -> (JobQueue<u32>, SyncSender<()>) {
        let (go, gate) = sync_channel::<()>(0);
        let gate = Mutex::new(gate);
        let q = JobQueue::start(1, 2, move |n: u32| {
            gate.lock().unwrap().recv().unwrap();
            Ok(Value::from(n))
        })
        .unwrap();
        (q, go)
    }

    fn wait_for(what: impl Fn() -> bool) {
        for _ in 0..2000 {
            if what() {
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        panic!("condition never held");
    }

    #[test]
    fn a_full_queue_refuses_at_once_and_every_job_is_answered_once() {
        let (q, go) = gated();
        let first = q.submit(1).unwrap();
        wait_for(|| q.stats().running.load(Ordering::SeqCst) == 1);
        let (second, third) = (q.submit(2).unwrap(), q.submit(3).unwrap());
        assert_eq!(q.stats().waiting.load(Ordering::SeqCst), 2);
        assert_eq!(q.submit(4).unwrap_err(), Refused::Full);
        for _ in 0..3 {
            go.send(()).unwrap();
        }
        let got: Vec<Value> = [first, second, third]
            .into_iter()
            .map(|r| r.blocking_recv().unwrap().outcome.unwrap())
            .collect();
        assert_eq!(got, [1, 2, 3].map(Value::from));
        q.shut_down();
        assert_eq!(q.submit(5).unwrap_err(), Refused::Closed);
        assert_eq!(q.stats().completed.load(Ordering::SeqCst), 3);
    }

    #[test]
    fn abandoned_jobs_are_skipped() {
        let (q, go) = gated();
        let first = q.submit(1).unwrap();
        wait_for(|| q.stats().running.load(Ordering::SeqCst) == 1);
        drop(q.submit(2).unwrap()); // the caller gave up before a worker took it
        let third = q.submit(3).unwrap();
        go.send(()).unwrap();
        go.send(()).unwrap();
        assert_eq!(first.blocking_recv().unwrap().outcome.unwrap(), 1);
        assert_eq!(third.blocking_recv().unwrap().outcome.unwrap(), 3);
        assert_eq!(q.stats().abandoned.load(Ordering::SeqCst), 1);
        q.shut_down();
    }

    #[test]
    fn a_panicking_job_answers_500_and_the_worker_goes_on() {
        let q = JobQueue::start(1, 4, |n: u32| {
            if n == 13 {
                panic!("unlucky {n}");
            }
            Ok(Value::from(n))
        })
        .unwrap();
        let bad = q.submit(13).unwrap().blocking_recv().unwrap().outcome.unwrap_err();
        assert_eq!(bad.kind, "panic");
        assert!(bad.message.contains("unlucky 13"), "{}", bad.message);
        let good = q.submit(7).unwrap().blocking_recv().unwrap();
        assert_eq!(good.outcome.unwrap(), 7);
        assert!(good.queue_ms >= 0.0 && good.compute_ms >= 0.0);
        assert_eq!(q.stats().panicked.load(Ordering::SeqCst), 1);
        q.shut_down();
    }

    #[test]
    fn a_pool_runs_jobs_side_by_side() {
        let (started, seen) = channel::<u32>();
        let started = Mutex::new(started);
        let (go, gate) = sync_channel::<()>(0);
        let gate = Mutex::new(gate);
        let q = JobQueue::start(3, 3, move |n: u32| {
            started.lock().unwrap().send(n).unwrap();
            gate.lock().unwrap().recv().unwrap();
            Ok(Value::from(n))
        })
        .unwrap();
        let answers: Vec<_> = (0..3).map(|n| q.submit(n).unwrap()).collect();
        let mut running: Vec<u32> = (0..3).map(|_| seen.recv().unwrap()).collect();
        running.sort();
        assert_eq!(running, [0, 1, 2], "three jobs started before any finished");
        for _ in 0..3 {
            go.send(()).unwrap();
        }
        for (n, a) in answers.into_iter().enumerate() {
            assert_eq!(a.blocking_recv().unwrap().outcome.unwrap(), n as u32);
        }
        q.shut_down();
    }
}
