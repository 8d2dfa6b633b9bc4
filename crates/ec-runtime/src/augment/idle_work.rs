//! Per-frame work (labelling, measuring, PNG encoding) that fills the cores the renderer leaves
//! idle instead of slowing it down.
//!
//! Beside the software renderer a normal-priority worker costs each frame more than its own
//! work: llvmpipe splits a frame between its threads and waits for the slowest, so a worker that
//! takes a core from one of them stalls the other (`ec bench vision`: 0.69 of the raw render rate
//! with a normal worker, 0.78 with an idle one, same run). So the work runs on a thread of the
//! `SCHED_IDLE` class, which gets a core only when nothing else wants it. An idle-class thread
//! may get no core at all on a machine busy with other work, and an unprivileged one cannot
//! leave the class again, so the submitting thread does the oldest waiting item itself whenever
//! the queue is full: exactly when it would otherwise wait. Results reach the consumer in
//! submission order.

use std::collections::BTreeMap;
use std::thread::{Scope, ScopedJoinHandle};

use crossbeam_channel::{Receiver, Sender, TrySendError};

/// The worker stopped taking items: its consumer is gone (it failed; its error says why).
#[derive(Debug, thiserror::Error)]
#[error("the frames' worker stopped")]
pub(crate) struct Stopped;

/// Items handed to a background idle-class thread, done by the submitter under backpressure.
pub(crate) struct IdleWork<'scope, 'work, I, O, F> {
    queue: Sender<(usize, I)>,
    /// The same queue's far end: the submitter takes the oldest item from it when it is full.
    oldest: Receiver<(usize, I)>,
    done: Sender<(usize, O)>,
    work: &'work F,
    next: usize,
    worker: ScopedJoinHandle<'scope, ()>,
}

impl<'scope, 'work: 'scope, I: Send + 'scope, O: Send + 'scope, F: Fn(I) -> O + Sync> IdleWork<'scope, 'work, I, O, F> {
    /// Starts the idle-class thread `name` on `scope`; at most `capacity` items wait. The results
    /// come out of the returned receiver, in order through [`in_order`].
    pub(crate) fn spawn<'env>(
        scope: &'scope Scope<'scope, 'env>,
        name: &str,
        capacity: usize,
        work: &'work F,
    ) -> std::io::Result<(Self, Receiver<(usize, O)>)> {
        let (queue, waiting) = crossbeam_channel::bounded::<(usize, I)>(capacity.max(1));
        // Unbounded: the submitter must never wait on a consumer that waits for a starved worker.
        let (done, results) = crossbeam_channel::unbounded();
        let (worker_waiting, worker_done) = (waiting.clone(), done.clone());
        let worker = std::thread::Builder::new().name(name.into()).spawn_scoped(scope, move || {
            lower_to_idle_class();
            for (index, item) in worker_waiting {
                if worker_done.send((index, work(item))).is_err() {
                    return;
                }
            }
        })?;
        Ok((Self { queue, oldest: waiting, done, work, next: 0, worker }, results))
    }

    pub(crate) fn submit(&mut self, item: I) -> Result<(), Stopped> {
        let mut item = (self.next, item);
        self.next += 1;
        loop {
            match self.queue.try_send(item) {
                Ok(()) => return Ok(()),
                Err(TrySendError::Full(back)) => {
                    item = back;
                    self.do_oldest()?;
                }
                Err(TrySendError::Disconnected(_)) => return Err(Stopped),
            }
        }
    }

    /// Does what is still waiting here, then waits for the worker's last item.
    pub(crate) fn finish(self) -> Result<(), Stopped> {
        while self.do_oldest()? {}
        let Self { queue, worker, .. } = self;
        drop(queue);
        worker.join().map_err(|_| Stopped)
    }

    /// Does the oldest waiting item on this thread; false when none waited.
    fn do_oldest(&self) -> Result<bool, Stopped> {
        match self.oldest.try_recv() {
            Ok((index, item)) => {
                self.done.send((index, (self.work)(item))).map_err(|_| Stopped)?;
                Ok(true)
            }
            Err(_) => Ok(false),
        }
    }
}

/// The results of an [`IdleWork`] in submission order (they may arrive out of it).
pub(crate) fn in_order<O>(results: Receiver<(usize, O)>) -> impl Iterator<Item = O> {
    let mut early = BTreeMap::new();
    let mut next = 0usize;
    std::iter::from_fn(move || loop {
        if let Some(out) = early.remove(&next) {
            next += 1;
            return Some(out);
        }
        let (index, out) = results.recv().ok()?;
        early.insert(index, out);
    })
}

/// Puts the calling thread in the `SCHED_IDLE` class; where that is refused it stays as it is.
fn lower_to_idle_class() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; `param` outlives the call.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        tracing::debug!(error = %std::io::Error::last_os_error(), "the frames' worker keeps its scheduling class");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_result_comes_out_once_in_submission_order_whoever_did_it() {
        let work = |x: u64| {
            // Uneven costs let the submitter overtake the worker.
            std::thread::sleep(std::time::Duration::from_micros(if x.is_multiple_of(3) { 300 } else { 10 }));
            x * x
        };
        let out: Vec<u64> = std::thread::scope(|scope| {
            let (mut pool, results) = IdleWork::spawn(scope, "test-idle", 2, &work).unwrap();
            let consumer = scope.spawn(move || in_order(results).collect::<Vec<_>>());
            for x in 0..200 {
                pool.submit(x).unwrap();
            }
            pool.finish().unwrap();
            consumer.join().unwrap()
        });
        assert_eq!(out, (0..200u64).map(|x| x * x).collect::<Vec<_>>());
    }

    #[test]
    fn a_consumer_that_left_stops_the_submitter_with_an_error() {
        let work = |x: u32| x;
        std::thread::scope(|scope| {
            let (mut pool, results) = IdleWork::spawn(scope, "test-idle", 1, &work).unwrap();
            drop(results);
            let stopped = (0..10).map(|x| pool.submit(x)).any(|r| r.is_err());
            assert!(stopped || pool.finish().is_err(), "submitting into a pool whose consumer left never failed");
        });
    }
}
