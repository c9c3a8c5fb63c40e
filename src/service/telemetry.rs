//! Service side. The telemetry fan-out: the loop's one queue of [`Sample`]s is drained in one place and
//! every sample goes to every consumer (the recorder, each socket subscriber at its decimation), none
//! taking samples from another. A slow subscriber loses its own samples (its bounded queue is full), never
//! the recorder's or another subscriber's. New consumers (network bridges) subscribe here, not to the loop.
//!
//! The recorder writes on its own thread (`service::recording`) behind a bounded queue of `RECORDER_QUEUE`
//! samples: the fan-out only ever `try_send`s to it, so a stalled disk drops recording rows (counted,
//! logged, reported when the recording stops) and never blocks the fan-out, the socket or the loop.
//! The file's extension picks the format (`service::record_sink`); an MCAP recording also gets the
//! daemon's status every `STATUS_PERIOD_S` and the socket's commands (notes, dropped and counted the same
//! way), and the configuration text given by `set_config`. An MCAP recording started with
//! `start_recorder_at_snapshot` starts at the loop's state snapshot (`rt::snapshot`): its samples from the
//! snapshot's cycle on, the snapshot itself and every command the loop applied (for exact replay).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, Sender, TrySendError, bounded};
use crossbeam::queue::ArrayQueue;

use crate::io::frame_tap::{FrameTap, TappedFrame};
use crate::rt::channels::{Ack, Sample};
use crate::rt::snapshot::SnapshotSlot;
use crate::service::journal::{Journal, Line};
use crate::service::mcap_messages::{AppliedMessage, CommandNote, ConfigSource, Note};
use crate::service::mcap_recorder::STATUS_PERIOD_S;
use crate::service::record_sink::{Entry, Sink};
use sead_wire::Status;

// The recording lives in `service::recording`; these names stay here for the code that uses them by
// this path.
pub use crate::service::recording::{
    RECORDER_FINISH_TIMEOUT, RECORDER_IDLE_FLUSH, RECORDER_QUEUE, Recording, RecordingSummary,
    finish_recording, open_recorder,
};
use crate::service::state_log::StateLog;

/// Samples buffered per subscriber before its samples are dropped.
pub const SUBSCRIBER_QUEUE: usize = 1024;
/// Frames buffered per frame subscriber before its frames are dropped (about 3 s of one axis on CAN).
pub const FRAME_SUBSCRIBER_QUEUE: usize = 16 * 1024;

struct Subscriber {
    tx: Sender<Sample>,
    decimation: u32,
    count: u32,
}

/// Every consumer of the loop's telemetry.
#[derive(Default)]
pub struct Fanout {
    recording: Option<Recording>,
    subscribers: Vec<Subscriber>,
    /// The configuration MCAP recordings carry.
    config: Option<Arc<ConfigSource>>,
    /// When the recording was last given a status.
    last_status: Option<Instant>,
    /// The transports' frames, kept while an MCAP recording runs or a frame subscriber is there.
    frames: Option<Arc<FrameTap>>,
    frame_subscribers: Vec<Sender<TappedFrame>>,
    /// Each axis' state and mode changes, to the journal's thread (`None`: not started, as in tests).
    state_log: StateLog,
    journal: Option<Journal>,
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

    /// Where the loop's transports put their frames: an MCAP recording or a frame subscriber turns it on.
    pub fn set_frame_tap(&mut self, tap: Arc<FrameTap>) {
        self.frames = Some(tap);
    }

    /// A new consumer of every raw frame from now on (the tap is on while it is there); it leaves when the
    /// receiver is dropped. A subscriber that does not keep up loses its own frames.
    pub fn subscribe_frames(&mut self) -> Receiver<TappedFrame> {
        let (tx, rx) = bounded(FRAME_SUBSCRIBER_QUEUE);
        self.frame_subscribers.push(tx);
        self.update_tap();
        rx
    }

    pub fn frame_subscribers(&self) -> usize {
        self.frame_subscribers.len()
    }

    /// The tap on while someone wants frames (an MCAP recording, a frame subscriber), off otherwise; turned
    /// on empty.
    fn update_tap(&mut self) {
        let Some(tap) = &self.frames else { return };
        let recording = self.recording.as_ref().is_some_and(|r| r.takes_notes);
        let wanted = recording || !self.frame_subscribers.is_empty();
        if wanted && !tap.is_on() {
            tap.clear();
            tap.start();
        } else if !wanted && tap.is_on() {
            tap.stop();
            tap.clear();
        }
    }

    pub fn start_recording(&mut self, path: &Path) -> Result<(), String> {
        self.not_recording()?;
        self.start_recorder(open_recorder(path, self.config().as_deref())?)
    }

    /// The configuration the daemon runs, for MCAP recordings started from now on.
    pub fn set_config(&mut self, c: ConfigSource) {
        self.config = Some(Arc::new(c));
    }

    pub fn config(&self) -> Option<Arc<ConfigSource>> {
        self.config.clone()
    }

    /// A socket command and its outcome, for a recording that keeps them.
    pub fn note_command(&mut self, c: CommandNote) {
        if let Some(r) = self.recording.as_mut() {
            r.note(Note::Command(Box::new(c)));
        }
    }

    /// A command the loop applied (its ack), for a recording that keeps them (exact replay).
    pub fn note_applied(&mut self, a: &Ack) {
        if let Some(r) = self.recording.as_mut() {
            r.note(Note::Applied(Box::new(AppliedMessage {
                at: a.at,
                envelope: a.envelope,
                ok: a.result.is_ok(),
            })));
        }
    }

    /// Whether a recording that keeps notes (status, commands) is running.
    pub fn wants_notes(&self) -> bool {
        self.recording.as_ref().is_some_and(|r| r.takes_notes)
    }

    /// Whether the recording wants a status now (an MCAP one, every `STATUS_PERIOD_S`).
    pub fn status_due(&self) -> bool {
        self.wants_notes()
            && self
                .last_status
                .is_none_or(|t| t.elapsed().as_secs_f64() >= STATUS_PERIOD_S)
    }

    pub fn note_status(&mut self, s: Status) {
        self.last_status = Some(Instant::now());
        if let Some(r) = self.recording.as_mut() {
            r.note(Note::Status(Box::new(s)));
        }
    }

    /// `Err` naming the recording in progress, if there is one.
    pub fn not_recording(&self) -> Result<(), String> {
        match self.recording.as_ref() {
            Some(old) => Err(format!("already recording to {}", old.path().display())),
            None => Ok(()),
        }
    }

    /// Record into an already open recorder (any writer, either format).
    pub fn start_recorder(&mut self, r: impl Into<Sink>) -> Result<(), String> {
        self.start_recorder_from(r, 0)
    }

    /// Record the samples of cycle `from_cycle` on (the loop's cycle count when `record` is answered):
    /// samples of earlier cycles still queued between the loop and the fan-out are left out, so a
    /// recording holds exactly the cycles from its start.
    pub fn start_recorder_from(
        &mut self,
        r: impl Into<Sink>,
        from_cycle: u64,
    ) -> Result<(), String> {
        self.not_recording()?;
        let mut rec = Recording::start(r)?;
        rec.from_cycle = from_cycle;
        self.recording = Some(rec);
        self.last_status = None;
        Ok(())
    }

    /// Record from the loop's state snapshot on (asked of the loop here, through `slot`; `drain_from`
    /// picks it up): an MCAP recording that can be replayed exactly. Asked under the same `&mut self` as
    /// `drain_from` takes it, so a snapshot left over from a recording stopped before it came is never
    /// taken for this one. A format without notes (CSV) starts at `from_cycle` as `start_recorder_from`.
    pub fn start_recorder_at_snapshot(
        &mut self,
        r: impl Into<Sink>,
        from_cycle: u64,
        slot: &SnapshotSlot,
    ) -> Result<(), String> {
        self.start_recorder_from(r, from_cycle)?;
        if let Some(rec) = self.recording.as_mut()
            && rec.takes_notes
        {
            slot.request();
            rec.awaiting_snapshot = true;
            rec.tap_dropped_at_start = self
                .frames
                .as_ref()
                .filter(|t| t.is_on())
                .map_or(0, |t| t.dropped());
        }
        self.update_tap();
        Ok(())
    }

    /// Whether the recording still waits for the loop's snapshot.
    pub fn awaiting_snapshot(&self) -> bool {
        self.recording.as_ref().is_some_and(|r| r.awaiting_snapshot)
    }

    /// Take the recording out (quick; finish it outside any lock with `Recording::finish`): the frames
    /// the tap could not keep go into its counts.
    pub fn take_recording(&mut self) -> Option<Recording> {
        let r = self.recording.take();
        if let (Some(r), Some(tap)) = (&r, &self.frames)
            && r.takes_notes
        {
            let lost = tap.dropped().saturating_sub(r.tap_dropped_at_start);
            r.dropped.frames.fetch_add(lost, Relaxed);
        }
        self.update_tap();
        r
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

    /// Start the journal's thread, which names the axes by `names` (`axis<N>` beyond them).
    pub fn start_journal(&mut self, names: Vec<String>) -> std::io::Result<()> {
        self.journal = Some(Journal::start(names)?);
        Ok(())
    }

    /// Write what the journal's thread was given, at shut-down (bounded wait).
    pub fn finish_journal(&mut self) {
        if let Some(j) = self.journal.as_mut() {
            j.finish();
        }
    }

    /// The loop's telemetry drop count now (`status.telemetry_dropped`), for the journal.
    pub fn telemetry_dropped(&mut self, total: u64) {
        if let Some(j) = self.journal.as_mut() {
            j.telemetry_dropped(total);
        }
    }

    /// Give one sample to every consumer, and each change of an axis' state or mode to the journal's
    /// queue. Never blocks.
    pub fn deliver(&mut self, s: &Sample) {
        if let Some(t) = self.state_log.observe(s)
            && let Some(j) = &self.journal
        {
            j.send(Line::Change(t));
        }
        if let Some(r) = self.recording.as_mut()
            && !r.awaiting_snapshot
            && s.cycle >= r.from_cycle
            && !r.offer(s)
            && let Some(r) = self.take_recording()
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

    /// `drain`, and a recording waiting for the loop's snapshot takes it from `slot` as soon as it is
    /// there: the loop wrote it before the first sample of its cycle, so no sample of the recording is
    /// missed.
    pub fn drain_from(&mut self, queue: &ArrayQueue<Sample>, slot: &SnapshotSlot) -> usize {
        let mut n = 0;
        loop {
            self.take_snapshot(slot);
            let Some(s) = queue.pop() else { break };
            n += 1;
            self.deliver(&s);
        }
        self.drain_frames(slot);
        n
    }

    /// A recording waiting for the loop's snapshot takes it if it is there.
    fn take_snapshot(&mut self, slot: &SnapshotSlot) {
        if self.awaiting_snapshot()
            && let Some(snap) = slot.take()
            && let Some(r) = self.recording.as_mut()
        {
            r.from_cycle = snap.cycle;
            r.awaiting_snapshot = false;
            r.note(Note::Snapshot(Box::new(snap)));
        }
    }

    /// The frames the transports tapped, to every frame subscriber and to the recording: those of its
    /// cycles, in one entry. The loop offers a cycle's snapshot before that cycle's first frame, so a frame
    /// is judged only after the slot was looked at again.
    fn drain_frames(&mut self, slot: &SnapshotSlot) {
        let Some(tap) = self.frames.clone() else {
            return;
        };
        let mut kept = Vec::new();
        let mut left = false;
        loop {
            self.take_snapshot(slot);
            let Some(f) = tap.pop() else { break };
            self.frame_subscribers.retain(|s| {
                let gone = matches!(s.try_send(f), Err(TrySendError::Disconnected(_)));
                left |= gone;
                !gone
            });
            if let Some(r) = &self.recording
                && !r.awaiting_snapshot
                && f.cycle >= r.from_cycle
            {
                kept.push(f);
            }
        }
        if !kept.is_empty()
            && let Some(r) = self.recording.as_mut()
        {
            r.queue(Entry::Frames {
                origin_ns: tap.origin_ns(),
                frames: kept,
            });
        }
        if left {
            self.update_tap();
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::recorder::Recorder;

    fn sample(cycle: u64) -> Sample {
        Sample::enabled_at(cycle)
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

    #[test]
    fn an_mcap_recording_starts_at_the_loops_snapshot() {
        let dir = std::env::temp_dir().join(format!("sead-fanout-snap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("snap.mcap");
        let _ = std::fs::remove_file(&path);
        let mut f = Fanout::default();
        let slot = SnapshotSlot::default();
        let q = ArrayQueue::new(64);
        for k in 0..5 {
            q.push(sample(k)).expect("queue");
        }
        let r = open_recorder(&path, None).expect("open");
        f.start_recorder_at_snapshot(r, 3, &slot).expect("record");
        assert!(slot.asked(), "the loop is asked for its state");
        // Nothing is recorded before the snapshot comes.
        assert_eq!(f.drain_from(&q, &slot), 5);
        slot.offer(|s| s.cycle = 7);
        for k in 5..20 {
            q.push(sample(k)).expect("queue");
        }
        f.drain_from(&q, &slot);
        assert!(!slot.asked() && slot.take().is_none(), "taken");
        assert_eq!(f.stop_recording(), Ok(13), "cycles 7..20");
        let bytes = std::fs::read(&path).expect("read");
        let read =
            crate::service::mcap_read::read_telemetry(&bytes, crate::io::actuator::Axis::FIRST)
                .expect("telemetry");
        assert_eq!(read.points.first().map(|p| p.cycle), Some(7));
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    /// A fan-out with a frame tap, and the loop's side of it: cycle `k`'s SYNC onto the tap.
    fn tapped_fanout() -> (Arc<FrameTap>, Fanout, impl Fn(u64)) {
        use crate::io::can::CanFrame;
        use crate::io::frame_tap::{Direction, Wire};
        let tap = Arc::new(FrameTap::new(1024));
        let mut f = Fanout::default();
        f.set_frame_tap(tap.clone());
        let sync = Wire::Can(CanFrame::new(0x80, &[]).expect("sync"));
        let loop_side = tap.clone();
        let put = move |k: u64| {
            loop_side.set_cycle(k);
            loop_side.put(k, None, 0, Direction::Tx, sync);
        };
        (tap, f, put)
    }

    #[test]
    fn an_mcap_recording_keeps_the_frames_of_its_cycles_and_turns_the_tap_off_when_it_ends() {
        use crate::service::mcap_frames::{CanFrameMessage, can_frames_topic};
        let dir = std::env::temp_dir().join(format!("sead-fanout-frames-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("frames.mcap");
        let _ = std::fs::remove_file(&path);
        let (tap, mut f, put) = tapped_fanout();
        let slot = SnapshotSlot::default();
        let q = ArrayQueue::new(64);
        // The loop: cycle k's frames, then its sample.
        let cycle = |k: u64| {
            put(k);
            q.push(sample(k)).expect("queue");
        };
        cycle(0);
        assert!(!tap.is_on(), "no recording, no frames");
        f.drain_from(&q, &slot);
        let r = open_recorder(&path, None).expect("open");
        f.start_recorder_at_snapshot(r, 1, &slot).expect("record");
        assert!(tap.is_on(), "an MCAP recording asks for frames");
        // Frames before the snapshot's cycle are not the recording's.
        for k in 1..4 {
            cycle(k);
        }
        f.drain_from(&q, &slot);
        slot.offer(|s| s.cycle = 4);
        for k in 4..10 {
            cycle(k);
        }
        f.drain_from(&q, &slot);
        let r = f.take_recording().expect("recording");
        assert!(!tap.is_on(), "the tap stops with the recording");
        cycle(10);
        assert_eq!(tap.pop(), None);
        r.finish(RECORDER_FINISH_TIMEOUT).expect("finish");
        let bytes = std::fs::read(&path).expect("read");
        let frames: Vec<CanFrameMessage> =
            crate::service::mcap_read::read_topic(&bytes, &can_frames_topic(0)).expect("frames");
        let cycles: Vec<u64> = frames.iter().map(|m| m.cycle).collect();
        assert_eq!(cycles, (4..10).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn a_frame_subscriber_turns_the_tap_on_gets_every_frame_and_turns_it_off_by_leaving() {
        let (tap, mut f, put) = tapped_fanout();
        let slot = SnapshotSlot::default();
        let q = ArrayQueue::new(64);
        put(0);
        assert!(!tap.is_on());
        let a = f.subscribe_frames();
        let b = f.subscribe_frames();
        assert!(tap.is_on(), "a frame subscriber turns the tap on");
        for k in 1..6 {
            put(k);
        }
        f.drain_from(&q, &slot);
        let cycles =
            |rx: &Receiver<TappedFrame>| rx.try_iter().map(|x| x.cycle).collect::<Vec<_>>();
        assert_eq!(
            cycles(&a),
            (1..6).collect::<Vec<_>>(),
            "every frame, to each"
        );
        assert_eq!(cycles(&b), (1..6).collect::<Vec<_>>());
        drop(a);
        put(6);
        f.drain_from(&q, &slot);
        assert_eq!((f.frame_subscribers(), tap.is_on()), (1, true));
        drop(b);
        put(7);
        f.drain_from(&q, &slot);
        assert_eq!(f.frame_subscribers(), 0);
        assert!(!tap.is_on(), "the last one leaving turns it off");
        put(8);
        assert_eq!(tap.pop(), None);
    }

    #[test]
    fn a_recording_holds_the_cycles_from_its_start_not_older_queued_ones() {
        let dir = std::env::temp_dir().join(format!("sead-fanout-from-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("from.csv");
        let _ = std::fs::remove_file(&path);
        let mut f = Fanout::default();
        let all = f.subscribe(1);
        let r = open_recorder(&path, None).expect("open");
        // The loop had counted 10 cycles when `record` was answered; cycles 4..10 were still queued.
        f.start_recorder_from(r, 10).expect("record");
        for k in 4..30 {
            f.deliver(&sample(k));
        }
        assert_eq!(f.stop_recording(), Ok(20));
        assert_eq!(all.try_iter().count(), 26, "subscribers get every sample");
        let text = std::fs::read_to_string(&path).expect("read");
        // The first column is t_s, 1 ms per cycle in `sample`.
        let cycles: Vec<u64> = text
            .lines()
            .skip(1)
            .map(|l| {
                let t: f64 = l
                    .split(',')
                    .next()
                    .and_then(|c| c.parse().ok())
                    .expect("t_s");
                (t * 1e3).round() as u64
            })
            .collect();
        assert_eq!(cycles, (10..30).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn an_mcap_recording_gets_samples_status_commands_and_the_config() {
        use crate::service::mcap_messages::{COMMAND_TOPIC, CONFIG_METADATA, STATUS_TOPIC};
        let dir = std::env::temp_dir().join(format!("sead-fanout-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("all.mcap");
        let _ = std::fs::remove_file(&path);
        let mut f = Fanout::default();
        f.set_config(ConfigSource::new(
            Path::new("/x/sim.toml"),
            "a = 1\n".into(),
        ));
        f.note_command(CommandNote {
            client: 1,
            pid: 1,
            request: serde_json::json!({"cmd": "enable"}),
            ok: true,
            error: None,
            queued_cycle: 0,
            reply_cycle: 1,
            reply_t_s: 0.001,
            applied_cycle: None,
        });
        assert!(!f.status_due(), "nothing to give a status to");
        f.start_recording(&path).expect("record");
        assert!(f.status_due());
        f.note_status(Status::default());
        assert!(!f.status_due(), "not again within STATUS_PERIOD_S");
        for k in 0..30 {
            f.deliver(&sample(k));
        }
        f.note_command(CommandNote {
            client: 2,
            pid: 7,
            request: serde_json::json!({"cmd": "disable"}),
            ok: true,
            error: None,
            queued_cycle: 30,
            reply_cycle: 31,
            reply_t_s: 0.031,
            applied_cycle: None,
        });
        assert_eq!(f.stop_recording(), Ok(30));
        let bytes = std::fs::read(&path).expect("read");
        let summary = mcap::Summary::read(&bytes)
            .expect("summary")
            .expect("finished");
        let stats = summary.stats.expect("stats");
        let count = |topic: &str| {
            summary
                .channels
                .values()
                .find(|c| c.topic == topic)
                .map_or(0, |c| {
                    stats
                        .channel_message_counts
                        .get(&c.id)
                        .copied()
                        .unwrap_or(0)
                })
        };
        assert_eq!(count("/sead/axis0/telemetry"), 30);
        assert_eq!(count(STATUS_TOPIC), 1);
        assert_eq!(count(COMMAND_TOPIC), 1, "the one given while recording");
        assert!(
            summary
                .metadata_indexes
                .iter()
                .any(|m| m.name == CONFIG_METADATA)
        );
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
