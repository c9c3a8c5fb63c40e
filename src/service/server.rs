//! Service side. The non-real-time side of the daemon: the control socket (newline-delimited JSON), telemetry
//! fan-out to the recorder and subscribers, and the command path into the loop (validated here, applied
//! there).

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crossbeam::channel::Receiver;

use crate::control::Gains;
use crate::rt::channels::{Channels, Envelope, Sample};
use crate::rt::command::Command;
use crate::service::config::{Limits, apply_gains};
use crate::service::protocol::{self, Action, Reply, Status, TelemetryLine};
use crate::service::telemetry::Fanout;

/// Longest request line accepted (bytes).
pub const MAX_LINE: u64 = 4096;
/// How long a client waits for the loop to acknowledge a command.
const ACK_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("control socket {path}: {source}")]
    Socket {
        path: String,
        source: std::io::Error,
    },
    #[error("group {0:?} does not exist")]
    NoGroup(String),
    #[error("setting the socket's group: {0}")]
    Chown(nix::Error),
}

/// What the socket threads share.
pub struct Shared {
    pub ch: Arc<Channels>,
    limits: Limits,
    gains: Mutex<Gains>,
    next_id: Mutex<u64>,
    /// The recorder and the subscribers.
    telemetry: Mutex<Fanout>,
    realtime: bool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicked holder left plain data behind; carry on with it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// What handling a line produced.
pub enum Outcome {
    Reply(Box<Reply>),
    Subscribed(Receiver<Sample>),
}

impl Shared {
    pub fn new(ch: Arc<Channels>, limits: Limits, gains: Gains, realtime: bool) -> Self {
        Self {
            ch,
            limits,
            gains: Mutex::new(gains),
            next_id: Mutex::new(0),
            telemetry: Mutex::new(Fanout::default()),
            realtime,
        }
    }

    pub fn status(&self) -> Status {
        let st = &self.ch.status;
        let snap = st.snapshot();
        Status {
            state: snap.state.to_string(),
            fault: snap.fault.map(|f| f.name().to_string()),
            mode: snap.mode.name().to_string(),
            time_s: snap.time_s,
            cycles: snap.cycles,
            overruns: snap.overruns,
            missed_periods: snap.missed_periods,
            telemetry_dropped: snap.telemetry_dropped,
            force_n: snap.force_n,
            reference_n: snap.reference_n,
            command_nm: snap.command_nm,
            wake_latency_us: st.wake_latency.percentiles(),
            compute_us: st.compute.percentiles(),
            frame_to_command_us: st.frame_to_command.percentiles(),
            recording: lock(&self.telemetry)
                .recording()
                .map(|p| p.display().to_string()),
            realtime: self.realtime,
        }
    }

    /// Queue a command for the loop and wait for its acknowledgement.
    pub fn submit(&self, command: Command) -> Result<(), String> {
        let mut next = lock(&self.next_id);
        *next += 1;
        let id = *next;
        if self.ch.status.finished.load(Relaxed) {
            return Err("the control loop has stopped".into());
        }
        self.ch
            .commands
            .push(Envelope { id, command })
            .map_err(|_| "the command queue is full; try again".to_string())?;
        let deadline = Instant::now() + ACK_TIMEOUT;
        while Instant::now() < deadline {
            match self.ch.acks.pop() {
                Some(a) if a.id == id => return a.result.map_err(|e| e.to_string()),
                Some(_) => {} // a late answer to a request that timed out
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        Err("no answer from the control loop".into())
    }

    /// Apply gain keys over the running gains (validated before the loop sees them).
    pub fn set_gains(&self, keys: &crate::service::config::GainKeys) -> Result<(), String> {
        let current = *lock(&self.gains);
        let g = apply_gains(current, keys, self.limits.torque_nm).map_err(|e| e.to_string())?;
        self.replace_gains(g)
    }

    /// Hand a complete, validated parameter set to the loop (SIGHUP reload).
    pub fn replace_gains(&self, g: Gains) -> Result<(), String> {
        self.submit(Command::Gains(g))?;
        *lock(&self.gains) = g;
        Ok(())
    }

    pub fn start_recording(&self, path: &Path) -> Result<(), String> {
        // The file is opened outside the lock: storage that stalls holds up this client only.
        lock(&self.telemetry).not_recording()?;
        let r = crate::service::telemetry::open_recorder(path)?;
        lock(&self.telemetry).start_recorder(r)
    }

    /// Stop and flush the recording; the number of rows written.
    pub fn stop_recording(&self) -> Result<u64, String> {
        // Waiting for the recorder's thread happens outside the lock: the fan-out goes on meanwhile.
        let r = lock(&self.telemetry).take_recording();
        crate::service::telemetry::finish_recording(r)
    }

    pub fn handle_line(&self, line: &str) -> Outcome {
        let action = match protocol::parse(line, &self.limits) {
            Ok(a) => a,
            Err(e) => return Outcome::Reply(Box::new(Reply::error(e))),
        };
        let done = |r: Result<(), String>| {
            Outcome::Reply(Box::new(r.map_or_else(Reply::error, |()| Reply::ok())))
        };
        match action {
            Action::Status => Outcome::Reply(Box::new(Reply::status(self.status()))),
            Action::Loop(c) => done(self.submit(c)),
            Action::Gains(keys) => done(self.set_gains(&keys)),
            Action::Record(path) => done(self.start_recording(Path::new(&path))),
            Action::RecordStop => done(self.stop_recording().map(|_| ())),
            Action::Subscribe { decimation } => {
                Outcome::Subscribed(lock(&self.telemetry).subscribe(decimation))
            }
        }
    }

    /// Move telemetry from the loop's queue to the recorder and every subscriber; returns samples moved.
    pub fn fan_out(&self) -> usize {
        lock(&self.telemetry).drain(&self.ch.telemetry)
    }
}

pub fn telemetry_line(s: &Sample) -> TelemetryLine {
    TelemetryLine {
        t_s: s.t_s,
        ref_n: s.ref_n,
        force_n: s.force_n,
        cmd_nm: s.cmd_nm,
        d_hat: s.d_hat,
        alpha_hat: s.alpha_hat,
        state: s.state.name().to_string(),
        fault: s.state.fault().map(|f| f.name().to_string()),
        mode: s.mode.name().to_string(),
        wake_latency_us: s.wake_latency_ns as f64 / 1e3,
        compute_us: s.compute_ns as f64 / 1e3,
    }
}

/// Bind the control socket: a stale socket file is replaced, mode 0660, group as configured.
pub fn bind(path: &Path, group: Option<&str>) -> Result<UnixListener, ServerError> {
    let err = |source| ServerError::Socket {
        path: path.display().to_string(),
        source,
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        use std::os::unix::fs::FileTypeExt;
        if meta.file_type().is_socket() {
            std::fs::remove_file(path).map_err(err)?;
        }
    }
    let listener = UnixListener::bind(path).map_err(err)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660)).map_err(err)?;
    if let Some(name) = group {
        let g = nix::unistd::Group::from_name(name)
            .ok()
            .flatten()
            .ok_or_else(|| ServerError::NoGroup(name.to_string()))?;
        nix::unistd::chown(path, None, Some(g.gid)).map_err(ServerError::Chown)?;
    }
    Ok(listener)
}

/// Accept clients until the listener fails; one thread per client.
pub fn serve(listener: UnixListener, shared: Arc<Shared>) {
    for stream in listener.incoming() {
        match stream {
            Ok(s) => {
                let shared = shared.clone();
                let spawned = std::thread::Builder::new()
                    .name("sead-client".into())
                    .spawn(move || client(s, &shared));
                if let Err(e) = spawned {
                    tracing::warn!("cannot serve a client: {e}");
                }
            }
            Err(e) => tracing::warn!("control socket accept failed: {e}"),
        }
    }
}

fn write_json(w: &mut impl Write, v: &impl serde::Serialize) -> std::io::Result<()> {
    serde_json::to_writer(&mut *w, v)?;
    w.write_all(b"\n")?;
    w.flush()
}

/// One client: request lines in, reply lines out; after `subscribe`, telemetry lines until it goes away.
pub fn client(stream: UnixStream, shared: &Shared) {
    let Ok(mut out) = stream.try_clone() else {
        return;
    };
    let mut reader = BufReader::new(stream);
    loop {
        let mut line = String::new();
        match (&mut reader).take(MAX_LINE).read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if !line.ends_with('\n') && line.len() as u64 >= MAX_LINE => {
                let _ = write_json(&mut out, &Reply::error("request line too long"));
                return;
            }
            Ok(_) => {}
            Err(e) => {
                // Not UTF-8 or a broken connection: say so if we can, then hang up.
                let _ = write_json(&mut out, &Reply::error(format!("unreadable request: {e}")));
                return;
            }
        }
        match shared.handle_line(line.trim_end()) {
            Outcome::Reply(r) => {
                if write_json(&mut out, &*r).is_err() {
                    return;
                }
            }
            Outcome::Subscribed(rx) => {
                if write_json(&mut out, &Reply::ok()).is_err() {
                    return;
                }
                for s in rx {
                    if write_json(&mut out, &telemetry_line(&s)).is_err() {
                        return;
                    }
                }
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests;
