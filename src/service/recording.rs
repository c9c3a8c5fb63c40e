//! Service side. A recording in progress: the `sead-recorder` thread that writes a [`Sink`] (CSV or
//! MCAP, `service::record_sink`), the bounded queue the telemetry fan-out (`service::telemetry`) offers
//! it samples, notes and frames through (never waiting: what does not fit is dropped and counted here),
//! and how it ends (`finish`, bounded).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};

use crate::rt::channels::Sample;
use crate::service::mcap_messages::{ConfigSource, Note};
use crate::service::mcap_recorder::Dropped;
use crate::service::record_sink::{Entry, Sink};

/// Samples buffered for the recorder's thread (4 s at 1 kHz) before recording rows are dropped.
pub const RECORDER_QUEUE: usize = 4096;
/// How long stopping a recording waits for its thread to write what is queued and flush.
pub const RECORDER_FINISH_TIMEOUT: Duration = Duration::from_secs(2);
/// After this long without anything to write the recorder puts what it has on storage (an MCAP chunk).
pub const RECORDER_IDLE_FLUSH: Duration = Duration::from_millis(500);

/// What a recording's queue had no room for, counted by the fan-out as it happens; the recorder thread
/// writes the totals (`Dropped`) into an MCAP's counts at the end.
#[derive(Debug, Default)]
pub(crate) struct DropCounts {
    samples: AtomicU64,
    notes: AtomicU64,
    pub(crate) frames: AtomicU64,
}

impl DropCounts {
    fn totals(&self) -> Dropped {
        Dropped {
            samples: self.samples.load(Relaxed),
            notes: self.notes.load(Relaxed),
            frames: self.frames.load(Relaxed),
        }
    }

    /// The counter an entry goes to when it is dropped, what it counts, and by how much.
    fn of(&self, e: &Entry) -> (&AtomicU64, &'static str, u64) {
        match e {
            Entry::Sample(_) => (&self.samples, "rows", 1),
            Entry::Note(_) => (&self.notes, "notes (status, commands)", 1),
            Entry::Frames { frames, .. } => (&self.frames, "frames", frames.len() as u64),
        }
    }
}

/// A recording in progress: its thread, the queue into it, the rows it could not take.
pub struct Recording {
    path: PathBuf,
    tx: Option<Sender<Entry>>,
    /// The thread's outcome: rows written, or why it stopped.
    done: Receiver<Result<u64, String>>,
    thread: Option<JoinHandle<()>>,
    /// Samples, notes and frames dropped (shared with the thread).
    pub(crate) dropped: Arc<DropCounts>,
    pub(crate) takes_notes: bool,
    /// The first cycle recorded: samples of older cycles still queued when the recording starts are not.
    pub(crate) from_cycle: u64,
    /// Waiting for the loop's state snapshot: nothing is recorded until it comes, then the cycles from
    /// its own on.
    pub(crate) awaiting_snapshot: bool,
    /// The frame tap's drop count when this recording started (the tap may have been on already for a
    /// frame subscriber).
    pub(crate) tap_dropped_at_start: u64,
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
    /// Start `sink`'s thread.
    pub fn start(sink: impl Into<Sink>) -> Result<Self, String> {
        let sink = sink.into();
        let path = sink.path().to_path_buf();
        let takes_notes = sink.takes_notes();
        let (tx, rx) = bounded::<Entry>(RECORDER_QUEUE);
        let (done_tx, done) = bounded(1);
        let dropped = Arc::new(DropCounts::default());
        let counts = dropped.clone();
        let thread = std::thread::Builder::new()
            .name("sead-recorder".into())
            .spawn(move || {
                let mut r = sink;
                let mut outcome = Ok(());
                loop {
                    let step = match rx.recv_timeout(RECORDER_IDLE_FLUSH) {
                        Ok(e) => r.write(&e),
                        Err(RecvTimeoutError::Timeout) => r.idle(),
                        Err(RecvTimeoutError::Disconnected) => break,
                    };
                    if let Err(e) = step {
                        outcome = Err(e);
                        break;
                    }
                }
                let rows = r.rows();
                let result = outcome.and_then(|()| r.finish(counts.totals()));
                let _ = done_tx.send(result.map(|_| rows));
            })
            .map_err(|e| format!("cannot start the recorder thread: {e}"))?;
        Ok(Self {
            path,
            tx: Some(tx),
            done,
            thread: Some(thread),
            dropped,
            takes_notes,
            from_cycle: 0,
            awaiting_snapshot: false,
            tap_dropped_at_start: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows dropped so far because the recorder's queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.samples.load(Relaxed)
    }

    /// Queue one sample; `false` once the recorder's thread has stopped (a write failed).
    pub(crate) fn offer(&mut self, s: &Sample) -> bool {
        self.queue(Entry::Sample(*s))
    }

    /// Queue a note if the format keeps notes (dropped and counted like rows when the queue is full).
    pub(crate) fn note(&mut self, n: Note) {
        if self.takes_notes {
            self.queue(Entry::Note(n));
        }
    }

    pub(crate) fn queue(&mut self, e: Entry) -> bool {
        let Some(tx) = &self.tx else { return false };
        let (counter, what, count) = self.dropped.of(&e);
        match tx.try_send(e) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                let before = counter.fetch_add(count, Relaxed);
                let n = before + count;
                // The first, then each time the count passes a power of two.
                if before == 0 || before.ilog2() != n.ilog2() {
                    tracing::warn!(
                        "recording to {}: storage is not keeping up, {n} {what} dropped so far",
                        self.path.display(),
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
        let dropped = self.dropped();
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

/// Open a recording file in the format its extension names (storage IO: call it outside the lock that
/// guards the `Fanout`).
pub fn open_recorder(path: &Path, config: Option<&ConfigSource>) -> Result<Sink, String> {
    Sink::open(path, config)
}

/// Finish a recording taken out of a `Fanout` (bounded by `RECORDER_FINISH_TIMEOUT`); rows written.
pub fn finish_recording(r: Option<Recording>) -> Result<u64, String> {
    match r {
        Some(r) => r.finish(RECORDER_FINISH_TIMEOUT).map(|s| s.rows),
        None => Err("not recording".into()),
    }
}
