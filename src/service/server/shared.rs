//! Service side. What the socket threads share: the loop's channels, the axes' names and limits, command
//! ids and the acknowledgements routed back to the client that asked (the map is held only to insert,
//! remove and route, never across a wait), the telemetry fan-out and the lease bookkeeping of each
//! session. A request line in, an `Outcome` out: no socket here.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::Ordering::{Acquire, Relaxed};
use std::sync::atomic::{AtomicU64, AtomicUsize};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, Sender, bounded};

use crate::control::Gains;
use crate::io::actuator::Axis;
use crate::io::frame_tap::TappedFrame;
use crate::rt::channels::{Ack, Applied, Channels, LeaseSnapshot, Sample};
use crate::rt::command::Command;
use crate::rt::lease::{ClientId, LOCAL, LeaseState};
use crate::service::config::SINGLE_AXIS_NAME;
use crate::service::config::{Limits, SocketSettings, keys_of};
use crate::service::protocol::{self, Action, AxisTarget, AxisView, LeaseView, Reply, Status};
use crate::service::telemetry::Fanout;

/// How long a client waits for the loop to acknowledge a command.
const ACK_TIMEOUT: Duration = Duration::from_secs(2);

/// One connection as the loop knows it: a number (never 0, which is the daemon itself) and its process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Peer {
    pub client: ClientId,
    pub pid: u32,
}

impl Peer {
    /// The daemon itself (SIGHUP): never refused by a lease.
    pub const LOCAL: Peer = Peer {
        client: LOCAL,
        pid: 0,
    };
}

/// One client connection's state on the service side.
#[derive(Debug)]
pub struct Session {
    pub peer: Peer,
    /// A lease request of this connection was acknowledged: on disconnect the loop is told.
    leased: bool,
}

/// What the socket threads share.
pub struct Shared {
    pub ch: Arc<Channels>,
    /// Every axis' name and limits, in the loop's order.
    axes: Vec<AxisTarget>,
    pub(super) socket: SocketSettings,
    next_id: AtomicU64,
    next_client: AtomicU64,
    /// Who waits for which acknowledgement (held only to insert, remove and route, never across a wait).
    pending: Mutex<HashMap<u64, Sender<Ack>>>,
    /// The recorder and the subscribers.
    telemetry: Mutex<Fanout>,
    /// The recording's path for `status`, kept apart so that status never waits for the recorder.
    recording: Mutex<Option<String>>,
    /// Client slots taken.
    pub(super) clients: AtomicUsize,
    realtime: bool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicked holder left plain data behind; carry on with it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// What handling a line produced.
pub enum Outcome {
    Reply(Box<Reply>),
    /// Telemetry follows; of the samples on `rx`, those of every `cycles`-th cycle.
    Subscribed {
        rx: Receiver<Sample>,
        cycles: u32,
    },
    /// Raw frames follow (`subscribe-frames`), one line each.
    FramesSubscribed {
        rx: Receiver<TappedFrame>,
    },
}

impl Shared {
    /// One axis (`SINGLE_AXIS_NAME`) with `limits`.
    pub fn new(ch: Arc<Channels>, limits: Limits, socket: SocketSettings, realtime: bool) -> Self {
        let one = vec![AxisTarget {
            name: SINGLE_AXIS_NAME.into(),
            limits,
        }];
        Self::for_axes(ch, one, socket, realtime)
    }

    /// Every configured axis.
    pub fn for_axes(
        ch: Arc<Channels>,
        axes: Vec<AxisTarget>,
        socket: SocketSettings,
        realtime: bool,
    ) -> Self {
        let mut fanout = Fanout::default();
        fanout.set_frame_tap(ch.frames.clone());
        if let Err(e) = fanout.start_journal(axes.iter().map(|a| a.name.clone()).collect()) {
            tracing::warn!("cannot start the journal thread ({e}): state changes are not logged");
        }
        Self {
            ch,
            axes,
            socket,
            next_id: AtomicU64::new(0),
            next_client: AtomicU64::new(0),
            pending: Mutex::new(HashMap::new()),
            telemetry: Mutex::new(fanout),
            recording: Mutex::new(None),
            clients: AtomicUsize::new(0),
            realtime,
        }
    }

    /// A new connection's session: the next client number and the peer's process.
    pub fn session(&self, pid: u32) -> Session {
        Session {
            peer: Peer {
                client: self.next_client.fetch_add(1, Relaxed) + 1,
                pid,
            },
            leased: false,
        }
    }

    pub fn clients(&self) -> usize {
        self.clients.load(Relaxed)
    }

    fn lease_view(&self, snap: LeaseSnapshot, time_s: f64) -> LeaseView {
        let now_ns = (time_s * 1e9) as u64;
        let fallback = self.socket.on_lease_expired.name().to_string();
        match snap.state {
            LeaseState::Free => LeaseView {
                state: "none".into(),
                fallback,
                ..LeaseView::default()
            },
            LeaseState::Held {
                holder,
                pid,
                deadline_ns,
                ..
            } => LeaseView {
                state: "held".into(),
                holder: Some(holder),
                holder_pid: Some(pid),
                expires_in_ms: Some(deadline_ns.saturating_sub(now_ns) as f64 / 1e6),
                expired: false,
                reason: None,
                fallback,
            },
            LeaseState::Expired { holder, pid, why } => LeaseView {
                state: "expired".into(),
                holder: Some(holder),
                holder_pid: Some(pid),
                expires_in_ms: None,
                expired: true,
                reason: Some(why.name().into()),
                fallback,
            },
        }
    }

    pub fn status(&self) -> Status {
        // The lease, states and modes of one boundary, never half of one (`boundary_consistent`).
        let (lease, snap, axes) = self.ch.boundary_consistent(|| {
            (
                self.ch.lease.snapshot(),
                self.ch.status.snapshot(),
                self.axis_views(),
            )
        });
        let st = &self.ch.status;
        let (force_zero_n, spring_zero_lsb) = self.ch.force_zero.get();
        // The top level is axis 0's: its continuously changing figures from the same read as `axes[0]`, so
        // one reply never shows two values of one quantity.
        let (force_n, reference_n, command_nm, cmd_tv_nm_per_s, at_limit_pct) = match axes.first() {
            Some(a) => (
                a.force_n,
                a.reference_n,
                a.command_nm,
                a.cmd_tv_nm_per_s,
                a.at_limit_pct,
            ),
            None => (
                snap.force_n,
                snap.reference_n,
                snap.command_nm,
                snap.smoothness.cmd_tv_nm_per_s,
                snap.smoothness.at_limit_pct,
            ),
        };
        Status {
            force_zero_n,
            spring_zero_lsb,
            state: snap.state.to_string(),
            fault: snap.fault.map(|f| f.name().to_string()),
            mode: snap.mode.name().to_string(),
            time_s: snap.time_s,
            cycles: snap.cycles,
            overruns: snap.overruns,
            missed_periods: snap.missed_periods,
            telemetry_dropped: snap.telemetry_dropped,
            force_n,
            reference_n,
            command_nm,
            wake_latency_us: st.wake_latency.percentiles(),
            compute_us: st.compute.percentiles(),
            frame_to_command_us: st.frame_to_command.percentiles(),
            cmd_tv_nm_per_s,
            at_limit_pct,
            drive_voltage_enabled: snap.voltage_enabled,
            recording: lock(&self.recording).clone(),
            realtime: self.realtime,
            lease: self.lease_view(lease, snap.time_s),
            clients: self.clients(),
            max_clients: self.socket.max_clients,
            law: axes.first().and_then(|a| a.law.clone()),
            gains: axes.first().and_then(|a| a.gains),
            axes,
        }
    }

    fn axis_views(&self) -> Vec<AxisView> {
        let st = &self.ch.status;
        self.axes
            .iter()
            .enumerate()
            .take(st.axis_count())
            .filter_map(|(i, a)| {
                let axis = Axis::new(i)?;
                let snap = st.axis_snapshot(axis);
                let (force_zero_n, spring_zero_lsb) = self.ch.force_zero.get_axis(axis);
                Some(AxisView {
                    name: a.name.clone(),
                    state: snap.state.to_string(),
                    fault: snap.fault.map(|f| f.name().to_string()),
                    mode: snap.mode.name().to_string(),
                    force_n: snap.force_n,
                    reference_n: snap.reference_n,
                    command_nm: snap.command_nm,
                    drive_voltage_enabled: snap.voltage_enabled,
                    force_zero_n,
                    spring_zero_lsb,
                    cmd_tv_nm_per_s: snap.smoothness.cmd_tv_nm_per_s,
                    at_limit_pct: snap.smoothness.at_limit_pct,
                    law: snap.gains.map(|(law, _)| law.name().to_string()),
                    gains: snap.gains.map(|(_, keys)| keys),
                })
            })
            .collect()
    }

    /// The name of the axis a sample is of.
    pub fn axis_name(&self, axis: Axis) -> &str {
        self.axes.get(axis.index()).map_or("", |a| a.name.as_str())
    }

    /// Hand every acknowledgement the loop has given to the client waiting for it (late ones are dropped).
    pub fn route_acks(&self) {
        while let Some(a) = self.ch.acks.pop() {
            // Every command the loop applied, answered in time or not, for a replayable recording.
            {
                let mut t = lock(&self.telemetry);
                if t.wants_notes() {
                    t.note_applied(&a);
                }
            }
            if let Some(tx) = lock(&self.pending).remove(&a.id) {
                let _ = tx.try_send(a);
            }
        }
    }

    /// Queue a command for the loop and wait for its acknowledgement; no lock is held while waiting.
    pub fn submit(&self, peer: Peer, command: Command) -> Result<Applied, String> {
        self.submit_to(peer, Axis::FIRST, command)
    }

    /// `submit`, a per-axis command addressing `axis`.
    pub fn submit_to(&self, peer: Peer, axis: Axis, command: Command) -> Result<Applied, String> {
        self.submit_acked(peer, axis, command)
            .and_then(|a| a.result.map_err(|e| e.to_string()))
    }

    /// `submit_to`, answering with the loop's whole ack (the cycle it applied the command in); `Err`
    /// only when the command did not reach the loop or no ack came.
    fn submit_acked(&self, peer: Peer, axis: Axis, command: Command) -> Result<Ack, String> {
        if self.ch.status.finished.load(Relaxed) {
            return Err("the control loop has stopped".into());
        }
        let id = self.next_id.fetch_add(1, Relaxed) + 1;
        let (tx, rx) = bounded(1);
        lock(&self.pending).insert(id, tx);
        if self
            .ch
            .queue_to(id, peer.client, peer.pid, axis, command)
            .is_err()
        {
            lock(&self.pending).remove(&id);
            return Err("the command queue is full; try again".into());
        }
        let deadline = Instant::now() + ACK_TIMEOUT;
        loop {
            self.route_acks();
            match rx.recv_timeout(Duration::from_millis(1)) {
                Ok(a) => return Ok(a),
                Err(_) if Instant::now() >= deadline => break,
                Err(_) => {}
            }
        }
        lock(&self.pending).remove(&id);
        Err("no answer from the control loop".into())
    }

    /// Disable through the disable line: no queue, no lock; in effect at the loop's next cycle boundary,
    /// answered once the loop has applied it.
    pub fn disable(&self) -> Result<(), String> {
        if self.ch.status.finished.load(Relaxed) {
            return Err(
                "the control loop has stopped (the drive was disabled when it stopped)".into(),
            );
        }
        let seq = self.ch.disable.request();
        let deadline = Instant::now() + ACK_TIMEOUT;
        let wait = |done: &dyn Fn() -> bool| {
            while !done() {
                if Instant::now() >= deadline {
                    return Err("no answer from the control loop".to_string());
                }
                std::thread::sleep(Duration::from_micros(100));
            }
            Ok(())
        };
        wait(&|| self.ch.disable.applied.load(Acquire) >= seq)?;
        // Answer once the cycle that applied it has published its state (status then shows it).
        let cycles = self.ch.status.cycles.load(Acquire);
        wait(&|| {
            self.ch.status.cycles.load(Acquire) > cycles || self.ch.status.finished.load(Relaxed)
        })
    }

    /// Hand a complete, validated parameter set to the loop (SIGHUP reload); the loop checks it against
    /// the gain ranges too.
    pub fn replace_gains(&self, g: Gains) -> Result<(), String> {
        self.replace_gains_of(Axis::FIRST, g)
    }

    /// `replace_gains` for one axis.
    pub fn replace_gains_of(&self, axis: Axis, g: Gains) -> Result<(), String> {
        let queued_cycle = self.ch.status.cycles.load(Acquire);
        let acked = self.submit_acked(Peer::LOCAL, axis, Command::Gains(g));
        let applied = acked.as_ref().ok().map(|a| a.at.cycle);
        let r = acked.and_then(|a| a.result.map(|_| ()).map_err(|e| e.to_string()));
        let line = r#"{"cmd":"sighup-reload"}"#;
        self.note_command(Peer::LOCAL, line, queued_cycle, applied, r.clone().err());
        r
    }

    pub fn start_recording(&self, path: &Path) -> Result<(), String> {
        // The file is opened outside the lock: storage that stalls holds up this client only.
        let config = {
            let t = lock(&self.telemetry);
            t.not_recording()?;
            t.config()
        };
        let r = crate::service::telemetry::open_recorder(path, config.as_deref())?;
        let from_cycle = self.ch.status.cycles.load(Acquire);
        // An MCAP recording asks the loop for its state: the fan-out starts it at that cycle.
        lock(&self.telemetry).start_recorder_at_snapshot(r, from_cycle, &self.ch.snapshot)?;
        *lock(&self.recording) = Some(path.display().to_string());
        Ok(())
    }

    /// The configuration text MCAP recordings carry (read once at start-up).
    pub fn set_config(&self, c: crate::service::mcap_messages::ConfigSource) {
        lock(&self.telemetry).set_config(c);
    }

    /// Stop and flush the recording; the number of rows written.
    pub fn stop_recording(&self) -> Result<u64, String> {
        // Waiting for the recorder's thread happens outside the lock: the fan-out goes on meanwhile.
        let r = lock(&self.telemetry).take_recording();
        self.ch.snapshot.cancel();
        *lock(&self.recording) = None;
        crate::service::telemetry::finish_recording(r)
    }

    /// One request line of `session`.
    pub fn handle_line(&self, session: &mut Session, line: &str) -> Outcome {
        let peer = session.peer;
        // Any request of the lease holder renews its lease (the loop applies it at its next boundary).
        let holds = self.ch.lease.holder() == Some(peer.client);
        if holds {
            self.ch.lease.renew.store(peer.client, Relaxed);
        }
        let (axis, action) = match protocol::parse_for(line, &self.axes) {
            Ok(a) => (a.axis, a.action),
            Err(e) => return Outcome::Reply(Box::new(Reply::error(e))),
        };
        let done = |r: Result<(), String>| {
            Outcome::Reply(Box::new(r.map_or_else(Reply::error, |()| Reply::ok())))
        };
        let noted = matches!(action, Action::Loop(_) | Action::Gains(_));
        let mut applied = None;
        let queued_cycle = self.ch.status.cycles.load(Acquire);
        let outcome = match action {
            Action::Status => Outcome::Reply(Box::new(Reply::status(self.status()))),
            Action::Loop(Command::Disable) => done(self.disable()),
            Action::Loop(c @ Command::Lease { ms }) => {
                let r = self.submit(peer, c);
                if r.is_ok() {
                    session.leased = ms != Some(0);
                }
                done(r.map(|_| ()))
            }
            Action::Loop(c) => done(self.submit_acked(peer, axis, c).and_then(|a| {
                applied = Some(a.at.cycle);
                a.result.map(|_| ()).map_err(|e| e.to_string())
            })),
            Action::Gains(keys) => match self
                .submit_acked(peer, axis, Command::Retune(keys))
                .and_then(|a| {
                    applied = Some(a.at.cycle);
                    a.result.map_err(|e| e.to_string())
                }) {
                Ok(Applied::Gains(g)) => Outcome::Reply(Box::new(Reply::gains(keys_of(&g)))),
                Ok(Applied::Done) => Outcome::Reply(Box::new(Reply::ok())),
                Err(e) => Outcome::Reply(Box::new(Reply::error(e))),
            },
            Action::Renew if holds => done(Ok(())),
            Action::Renew => done(Err(
                "refused: this connection does not hold the command lease".into(),
            )),
            Action::Record(path) => done(self.start_recording(Path::new(&path))),
            Action::RecordStop => done(self.stop_recording().map(|_| ())),
            // Several axes: every sample reaches the connection, which keeps whole cycles
            // (`decimation` counts cycles, every axis of a kept cycle goes out).
            Action::Subscribe { decimation } if self.axes.len() > 1 => Outcome::Subscribed {
                rx: lock(&self.telemetry).subscribe(1),
                cycles: decimation,
            },
            Action::Subscribe { decimation } => Outcome::Subscribed {
                rx: lock(&self.telemetry).subscribe(decimation),
                cycles: 1,
            },
            Action::SubscribeFrames => Outcome::FramesSubscribed {
                rx: lock(&self.telemetry).subscribe_frames(),
            },
        };
        if noted && let Outcome::Reply(r) = &outcome {
            self.note_command(peer, line, queued_cycle, applied, r.error.clone());
        }
        outcome
    }

    /// Give a recording that keeps commands this one (with the cycles it was queued and answered in).
    fn note_command(
        &self,
        peer: Peer,
        line: &str,
        queued_cycle: u64,
        applied_cycle: Option<u64>,
        error: Option<String>,
    ) {
        if !lock(&self.telemetry).wants_notes() {
            return;
        }
        let st = &self.ch.status;
        let note = crate::service::mcap_messages::CommandNote {
            client: peer.client,
            pid: peer.pid,
            request: serde_json::from_str(line).unwrap_or(serde_json::Value::Null),
            ok: error.is_none(),
            error,
            queued_cycle,
            reply_cycle: st.cycles.load(Acquire),
            reply_t_s: st.snapshot().time_s,
            applied_cycle,
        };
        lock(&self.telemetry).note_command(note);
    }

    /// The connection of `session` closed: a lease it holds expires now (the loop applies the fallback).
    pub fn hang_up(&self, session: &Session) {
        if session.leased || self.ch.lease.holder() == Some(session.peer.client) {
            self.ch.lease.gone.store(session.peer.client, Relaxed);
        }
    }

    /// Move telemetry from the loop's queue to the recorder and every subscriber, and route late
    /// acknowledgements; returns samples moved.
    pub fn fan_out(&self) -> usize {
        self.route_acks();
        if lock(&self.telemetry).status_due() {
            let s = self.status();
            lock(&self.telemetry).note_status(s);
        }
        let mut fanout = lock(&self.telemetry);
        fanout.telemetry_dropped(self.ch.status.telemetry_dropped.load(Relaxed));
        fanout.drain_from(&self.ch.telemetry, &self.ch.snapshot)
    }

    /// At shut-down, after the last `fan_out`: the journal's thread writes what it was given.
    pub fn finish_journal(&self) {
        lock(&self.telemetry).finish_journal();
    }

    /// Served on a connection beyond the slots: `status` and `disable`, anything else is "busy".
    pub(super) fn overflow_reply(&self, line: &str) -> Reply {
        match protocol::parse_for(line, &self.axes).map(|a| a.action) {
            Ok(Action::Status) => Reply::status(self.status()),
            Ok(Action::Loop(Command::Disable)) => {
                self.disable().map_or_else(Reply::error, |()| Reply::ok())
            }
            Ok(_) | Err(_) => Reply::error(self.busy()),
        }
    }

    pub(super) fn busy(&self) -> String {
        format!(
            "busy: all {} client slots are taken; a further connection may send one status or disable",
            self.socket.max_clients
        )
    }
}

#[cfg(test)]
mod tests;
