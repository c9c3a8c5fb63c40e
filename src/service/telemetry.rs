//! Service side. The telemetry fan-out: the loop's one queue of [`Sample`]s is drained in one place and
//! every sample goes to every consumer (the recorder, each socket subscriber at its decimation), none
//! taking samples from another. A slow subscriber loses its own samples (its bounded queue is full), never
//! the recorder's or another subscriber's. New consumers (network bridges) subscribe here, not to the loop.
//!
//! The recorder writes on its own thread (`sead-recorder`) behind a bounded queue of `RECORDER_QUEUE`
//! samples: the fan-out only ever `try_send`s to it, so a stalled disk drops recording rows (counted,
//! logged, reported when the recording stops) and never blocks the fan-out, the socket or the loop.

use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};
use crossbeam::queue::ArrayQueue;

use crate::rt::channels::Sample;
use crate::service::recorder::Recorder;

/// Samples buffered per subscriber before its samples are dropped.
pub const SUBSCRIBER_QUEUE: usize = 1024;
/// Samples buffered for the recorder's thread (4 s at 1 kHz) before recording rows are dropped.
pub const RECORDER_QUEUE: usize = 4096;
/// How long stopping a recording waits for its thread to write what is queued and flush.
pub const RECORDER_FINISH_TIMEOUT: Duration = Duration::from_secs(2);

struct Subscriber {
    tx: Sender<Sample>,
    decimation: u32,
    count: u32,
}

/// A recording in progress: its thread, the queue into it, the rows it could not take.
pub struct Recording {
    path: PathBuf,
    tx: Option<Sender<Sample>>,
    /// The thread's outcome: rows written, or why it stopped.
    done: Receiver<Result<u64, String>>,
    thread: Option<JoinHandle<()>>,
    dropped: u64,
}

/// How a recording ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordingSummary {
    pub path: PathBuf,
    /// Rows on storage.
    pub rows: u64,
    /// Rows dropped because the recorder's queue was full (storage slower than the loop).
    pub dropped: u64,
}

impl Recording {
    /// Start `recorder`'s thread.
    pub fn start(recorder: Recorder) -> Result<Self, String> {
        let path = recorder.path().to_path_buf();
        let (tx, rx) = bounded::<Sample>(RECORDER_QUEUE);
        let (done_tx, done) = bounded(1);
        let thread = std::thread::Builder::new()
            .name("sead-recorder".into())
            .spawn(move || {
                let mut r = recorder;
                let mut outcome = Ok(());
                for s in rx {
                    if let Err(e) = r.write(&s) {
                        outcome = Err(e.to_string());
                        break;
                    }
                }
                let rows = r.rows();
                let result = outcome.and_then(|()| r.finish().map_err(|e| e.to_string()));
                let _ = done_tx.send(result.map(|_| rows));
            })
            .map_err(|e| format!("cannot start the recorder thread: {e}"))?;
        Ok(Self {
            path,
            tx: Some(tx),
            done,
            thread: Some(thread),
            dropped: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows dropped so far because the recorder's queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Queue one sample; `false` once the recorder's thread has stopped (a write failed).
    fn offer(&mut self, s: &Sample) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(*s) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.dropped += 1;
                if self.dropped == 1 || self.dropped.is_power_of_two() {
                    tracing::warn!(
                        "recording to {}: storage is not keeping up, {} rows dropped so far",
                        self.path.display(),
                        self.dropped
                    );
                }
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    }

    /// Close the queue and wait (at most `timeout`) for the thread to write what is queued and flush.
    pub fn finish(mut self, timeout: Duration) -> Result<RecordingSummary, String> {
        self.tx = None;
        let path = self.path.clone();
        let dropped = self.dropped;
        match self.done.recv_timeout(timeout) {
            Ok(Ok(rows)) => {
                if let Some(t) = self.thread.take() {
                    let _ = t.join();
                }
                if dropped > 0 {
                    tracing::warn!(
                        "recording {}: {rows} rows written, {dropped} dropped (storage too slow)",
                        path.display()
                    );
                }
                Ok(RecordingSummary {
                    path,
                    rows,
                    dropped,
                })
            }
            Ok(Err(e)) => Err(format!("recording {}: {e}", path.display())),
            Err(RecvTimeoutError::Timeout) => Err(format!(
                "recording {}: storage stalled, not finished within {} ms ({dropped} rows dropped \
                 before; what was queued may be lost)",
                path.display(),
                timeout.as_millis()
            )),
            Err(RecvTimeoutError::Disconnected) => Err(format!(
                "recording {}: the recorder thread died",
                path.display()
            )),
        }
    }
}

/// Every consumer of the loop's telemetry.
#[derive(Default)]
pub struct Fanout {
    recording: Option<Recording>,
    subscribers: Vec<Subscriber>,
}

impl Fanout {
    /// A new consumer of every `decimation`-th sample from now on; it leaves when the receiver is dropped.
    pub fn subscribe(&mut self, decimation: u32) -> Receiver<Sample> {
        let (tx, rx) = bounded(SUBSCRIBER_QUEUE);
        self.subscribers.push(Subscriber {
            tx,
            decimation: decimation.max(1),
            count: 0,
        });
        rx
    }

    pub fn subscribers(&self) -> usize {
        self.subscribers.len()
    }

    pub fn start_recording(&mut self, path: &Path) -> Result<(), String> {
        self.not_recording()?;
        self.start_recorder(open_recorder(path)?)
    }

    /// `Err` naming the recording in progress, if there is one.
    pub fn not_recording(&self) -> Result<(), String> {
        match self.recording.as_ref() {
            Some(old) => Err(format!("already recording to {}", old.path().display())),
            None => Ok(()),
        }
    }

    /// Record into an already open recorder (any writer).
    pub fn start_recorder(&mut self, r: Recorder) -> Result<(), String> {
        self.not_recording()?;
        self.recording = Some(Recording::start(r)?);
        Ok(())
    }

    /// Take the recording out (quick; finish it outside any lock with `Recording::finish`).
    pub fn take_recording(&mut self) -> Option<Recording> {
        self.recording.take()
    }

    /// Stop and flush the recording (waits up to `RECORDER_FINISH_TIMEOUT`); the number of rows written.
    pub fn stop_recording(&mut self) -> Result<u64, String> {
        finish_recording(self.take_recording())
    }

    pub fn recording(&self) -> Option<&Path> {
        self.recording.as_ref().map(Recording::path)
    }

    /// Recording rows dropped so far in the current recording.
    pub fn recording_dropped(&self) -> u64 {
        self.recording.as_ref().map_or(0, Recording::dropped)
    }

    /// Give one sample to every consumer. Never blocks.
    pub fn deliver(&mut self, s: &Sample) {
        if let Some(r) = self.recording.as_mut()
            && !r.offer(s)
            && let Some(r) = self.recording.take()
        {
            let why = r.finish(Duration::ZERO).err().unwrap_or_default();
            tracing::error!("{why}; recording stopped");
        }
        self.subscribers.retain_mut(|sub| {
            sub.count += 1;
            if sub.count < sub.decimation {
                return true;
            }
            sub.count = 0;
            !matches!(sub.tx.try_send(*s), Err(TrySendError::Disconnected(_)))
        });
    }

    /// Move everything the loop queued to every consumer; returns samples moved.
    pub fn drain(&mut self, queue: &ArrayQueue<Sample>) -> usize {
        let mut n = 0;
        while let Some(s) = queue.pop() {
            n += 1;
            self.deliver(&s);
        }
        n
    }
}

/// Open a recording file (storage IO: call it outside the lock that guards the `Fanout`).
pub fn open_recorder(path: &Path) -> Result<Recorder, String> {
    Recorder::create(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// Finish a recording taken out of a `Fanout` (bounded by `RECORDER_FINISH_TIMEOUT`); rows written.
pub fn finish_recording(r: Option<Recording>) -> Result<u64, String> {
    match r {
        Some(r) => r.finish(RECORDER_FINISH_TIMEOUT).map(|s| s.rows),
        None => Err("not recording".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ModeKind;
    use crate::rt::supervisor::State;

    fn sample(cycle: u64) -> Sample {
        Sample {
            cycle,
            t_s: cycle as f64 * 1e-3,
            ref_n: 0.0,
            force_n: 0.0,
            cmd_nm: 0.0,
            d_hat: 0.0,
            alpha_hat: 0.0,
            state: State::Enabled,
            mode: ModeKind::Tracking,
            wake_latency_ns: 0,
            compute_ns: 0,
            sensor_fresh: true,
            at_limit: false,
            voltage_enabled: true,
            axis: crate::io::actuator::Axis::FIRST,
        }
    }

    #[test]
    fn every_consumer_gets_every_sample_it_asked_for() {
        let dir = std::env::temp_dir().join(format!("sead-fanout-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("all.csv");
        let _ = std::fs::remove_file(&path);
        let mut f = Fanout::default();
        let all = f.subscribe(1);
        let every_third = f.subscribe(3);
        let also_all = f.subscribe(1);
        f.start_recording(&path).expect("record");
        let q = ArrayQueue::new(64);
        for k in 0..30 {
            q.push(sample(k)).expect("queue");
        }
        assert_eq!(f.drain(&q), 30);
        let cycles = |rx: &Receiver<Sample>| rx.try_iter().map(|s| s.cycle).collect::<Vec<_>>();
        assert_eq!(cycles(&all), (0..30).collect::<Vec<_>>());
        assert_eq!(cycles(&also_all), (0..30).collect::<Vec<_>>());
        assert_eq!(
            cycles(&every_third),
            (0..10).map(|i| i * 3 + 2).collect::<Vec<_>>()
        );
        assert_eq!(f.stop_recording(), Ok(30));
        drop(all);
        f.deliver(&sample(30));
        assert_eq!(f.subscribers(), 2);
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    /// A writer that blocks while its gate is closed: storage that stalls.
    #[derive(Clone, Default)]
    struct Gate(std::sync::Arc<(std::sync::Mutex<bool>, std::sync::Condvar)>);

    impl Gate {
        fn open(&self) {
            *self.0.0.lock().expect("gate") = true;
            self.0.1.notify_all();
        }
    }

    impl std::io::Write for Gate {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let mut open = self.0.0.lock().expect("gate");
            while !*open {
                open = self.0.1.wait(open).expect("gate");
            }
            Ok(buf.len())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            self.write(&[]).map(|_| ())
        }
    }

    #[test]
    fn a_stalled_recorder_drops_its_own_rows_counted_and_nobody_waits() {
        const N: u64 = RECORDER_QUEUE as u64 + 2000;
        for release_before_stop in [false, true] {
            let gate = Gate::default();
            let mut f = Fanout::default();
            let sub = f.subscribe(10);
            let r = Recorder::to_writer(Path::new("stalled.csv"), Box::new(gate.clone()))
                .expect("recorder");
            f.start_recorder(r).expect("record");
            let t = std::time::Instant::now();
            for k in 0..N {
                f.deliver(&sample(k));
            }
            assert!(
                t.elapsed() < Duration::from_secs(1),
                "the fan-out never waits for storage: {:?}",
                t.elapsed()
            );
            let got: Vec<u64> = sub.try_iter().map(|s| s.cycle).collect();
            assert_eq!(got, (0..N / 10).map(|i| i * 10 + 9).collect::<Vec<_>>());
            let dropped = f.recording_dropped();
            assert!(
                dropped > 0 && dropped <= N - RECORDER_QUEUE as u64,
                "{dropped}"
            );
            let rec = f.take_recording().expect("recording");
            if release_before_stop {
                gate.open();
                let sum = rec.finish(RECORDER_FINISH_TIMEOUT).expect("finished");
                assert_eq!(sum.dropped, dropped);
                assert_eq!(sum.rows + sum.dropped, N, "every row written or counted");
            } else {
                let t = std::time::Instant::now();
                let err = rec
                    .finish(Duration::from_millis(100))
                    .expect_err("storage stalled");
                assert!(t.elapsed() < Duration::from_secs(1));
                assert!(
                    err.contains("storage stalled")
                        && err.contains(&format!("{dropped} rows dropped")),
                    "{err}"
                );
                gate.open();
            }
        }
    }
}
