//! Service side. The telemetry fan-out: the loop's one queue of [`Sample`]s is drained in one place and
//! every sample goes to every consumer (the recorder, each socket subscriber at its decimation), none
//! taking samples from another. A slow subscriber loses its own samples (its bounded queue is full), never
//! the recorder's or another subscriber's. New consumers (network bridges) subscribe here, not to the loop.

use std::path::Path;

use crossbeam::channel::{Receiver, Sender, TrySendError, bounded};
use crossbeam::queue::ArrayQueue;

use crate::rt::channels::Sample;
use crate::service::recorder::Recorder;

/// Samples buffered per subscriber before its samples are dropped.
pub const SUBSCRIBER_QUEUE: usize = 1024;

struct Subscriber {
    tx: Sender<Sample>,
    decimation: u32,
    count: u32,
}

/// Every consumer of the loop's telemetry.
#[derive(Default)]
pub struct Fanout {
    recorder: Option<Recorder>,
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
        if let Some(old) = self.recorder.as_ref() {
            return Err(format!("already recording to {}", old.path().display()));
        }
        self.recorder =
            Some(Recorder::create(path).map_err(|e| format!("{}: {e}", path.display()))?);
        Ok(())
    }

    /// Stop and flush the recording; the number of rows written.
    pub fn stop_recording(&mut self) -> Result<u64, String> {
        match self.recorder.take() {
            Some(r) => r.finish().map_err(|e| e.to_string()),
            None => Err("not recording".into()),
        }
    }

    pub fn recording(&self) -> Option<&Path> {
        self.recorder.as_ref().map(Recorder::path)
    }

    /// Give one sample to every consumer.
    pub fn deliver(&mut self, s: &Sample) {
        if let Some(r) = self.recorder.as_mut()
            && let Err(e) = r.write(s)
        {
            tracing::error!(
                "recording to {} failed: {e}; recording stopped",
                r.path().display()
            );
            self.recorder = None;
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
}
