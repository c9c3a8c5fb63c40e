//! Not real-time (sead's loop never waits for the bridge: sead drops a slow subscriber's samples, its own).
//! The bridge's two connections to sead and what they feed: a telemetry subscription (this thread) at the
//! faces' common decimation, handed to each face at its own, with state changes as events; and a status
//! poll (its own thread) at `status_interval`. Both reconnect with backoff when sead goes away.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::Mutex;
use std::thread;

use crate::backoff::Backoff;
use crate::config::Settings;
use crate::events::{Event, Level, StateTracker};
use crate::face::{BridgeStatus, Face};
use crate::gaps::GapCounter;
use crate::sead_client::{ClientError, SeadClient};
use crate::wire::Request;

/// The faces' common decimation: every face's samples are a subset of the subscription.
pub fn common_decimation(faces: &[Arc<dyn Face>]) -> u32 {
    fn gcd(a: u32, b: u32) -> u32 {
        if b == 0 { a } else { gcd(b, a % b) }
    }
    faces.iter().map(|f| f.decimation()).fold(0, gcd).max(1)
}

/// Run the bridge until the process ends; `Err` only when its status thread cannot start.
pub fn run(settings: &Settings, faces: Vec<Arc<dyn Face>>) -> std::io::Result<Infallible> {
    let faces: Arc<[Arc<dyn Face>]> = faces.into();
    let bridge = Arc::new(Mutex::new(BridgeStatus {
        subscribed_decimation: common_decimation(&faces),
        ..BridgeStatus::default()
    }));
    {
        let (faces, bridge, settings) = (faces.clone(), bridge.clone(), settings.clone());
        thread::Builder::new()
            .name("bridge-status".into())
            .spawn(move || poll_status(&settings, &faces, &bridge))?;
    }
    stream_telemetry(settings, &faces, &bridge)
}

fn emit(faces: &[Arc<dyn Face>], event: &Event) {
    event.trace();
    for f in faces {
        f.event(event);
    }
}

fn lock(b: &Mutex<BridgeStatus>) -> std::sync::MutexGuard<'_, BridgeStatus> {
    b.lock().unwrap_or_else(|p| p.into_inner())
}

fn stream_telemetry(
    settings: &Settings,
    faces: &[Arc<dyn Face>],
    bridge: &Mutex<BridgeStatus>,
) -> ! {
    let decimation = common_decimation(faces);
    let mut backoff = Backoff::default();
    let mut gaps: Vec<GapCounter> = Vec::new();
    let mut trackers: Vec<StateTracker> = Vec::new();
    // Per axis, per face: samples since the face's last one.
    let mut counts: Vec<Vec<u32>> = Vec::new();
    let mut sessions = 0u64;
    let mut last_error = String::new();
    loop {
        let mut stream =
            match SeadClient::connect(&settings.socket).and_then(|c| c.subscribe(decimation)) {
                Ok(s) => s,
                Err(e) => {
                    let msg = e.to_string();
                    if msg != last_error {
                        emit(
                            faces,
                            &Event::bridge(Level::Warning, format!("telemetry: {msg}; retrying")),
                        );
                        last_error = msg;
                    }
                    thread::sleep(backoff.next_delay());
                    continue;
                }
            };
        sessions += 1;
        last_error.clear();
        {
            let mut b = lock(bridge);
            b.connected = true;
            b.reconnects = sessions - 1;
        }
        emit(
            faces,
            &Event::bridge(
                Level::Info,
                format!(
                    "subscribed to {} at decimation {decimation}",
                    settings.socket.display()
                ),
            ),
        );
        gaps.iter_mut().for_each(GapCounter::restart);
        trackers
            .iter_mut()
            .for_each(|t| *t = StateTracker::default());
        let why: ClientError = loop {
            let (sample, json) = match stream.next_sample() {
                Ok(x) => x,
                Err(e) => break e,
            };
            backoff.reset();
            let axis = sample.axis;
            if axis >= gaps.len() {
                gaps.resize_with(axis + 1, GapCounter::default);
                trackers.resize_with(axis + 1, StateTracker::default);
                counts.resize_with(axis + 1, || vec![0; faces.len()]);
            }
            gaps[axis].observe(sample.t_s);
            for event in trackers[axis].observe(&sample) {
                emit(faces, &event);
            }
            for (face, count) in faces.iter().zip(counts[axis].iter_mut()) {
                let every = face.decimation() / decimation;
                if *count == 0 {
                    face.telemetry(&sample, json);
                }
                *count = (*count + 1) % every.max(1);
            }
            let mut b = lock(bridge);
            b.telemetry_received = gaps.iter().map(GapCounter::received).sum();
            b.telemetry_lost = gaps.iter().map(GapCounter::lost).sum();
        };
        lock(bridge).connected = false;
        emit(
            faces,
            &Event::bridge(
                Level::Error,
                format!("telemetry from sead lost: {why}; reconnecting"),
            ),
        );
        thread::sleep(backoff.next_delay());
    }
}

fn poll_status(settings: &Settings, faces: &[Arc<dyn Face>], bridge: &Mutex<BridgeStatus>) {
    let mut backoff = Backoff::default();
    let mut client: Option<SeadClient> = None;
    loop {
        let c = match client.as_mut() {
            Some(c) => c,
            None => match SeadClient::connect(&settings.socket) {
                Ok(c) => client.insert(c),
                Err(_) => {
                    // The telemetry thread reports the socket's absence; this one just retries.
                    thread::sleep(backoff.next_delay());
                    continue;
                }
            },
        };
        match c.request(&Request::Status {}) {
            Ok(reply) if reply.ok => {
                backoff.reset();
                if let Some(status) = reply.status {
                    let b = lock(bridge).clone();
                    for f in faces {
                        f.status(&status, &b);
                    }
                }
                thread::sleep(settings.status_interval);
            }
            Ok(reply) => {
                tracing::warn!("status refused: {}", reply.error.unwrap_or_default());
                thread::sleep(settings.status_interval);
            }
            Err(e) => {
                tracing::warn!("status: {e}");
                client = None;
                thread::sleep(backoff.next_delay());
            }
        }
    }
}
