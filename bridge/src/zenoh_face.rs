//! Not real-time (feature `zenoh`). The zenoh face: sead on the robot's network as ROS 2 messages in CDR
//! (`ros_msgs`) under `sead/<instance>/...` (docs/ros2.md): per axis telemetry, the axes' joint states,
//! status (published and as a queryable), events, and a liveliness token for the bridge. With
//! `accept_setpoints` / `accept_enable` it takes commands, which one thread ("zenoh-commands") relays
//! through the control socket under sead's lease, for one commander at a time (`commander`). zenoh's own
//! threads only decode and queue: they never wait on sead.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::Queryable;
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

use crate::commander::Commanders;
use crate::config::{ZenohMode, ZenohSettings};
use crate::events::{Event, Level};
use crate::face::{BridgeStatus, Face, Status};
use crate::relay::Relay;
use crate::ros_msgs::{self, AxisTelemetry, Float64, JointState, Log, Mode, RosMessage, RosString};
use crate::wire::{self, Addressed, Request, Telemetry};

/// How often the command thread checks the commander's silence.
const TICK: Duration = Duration::from_millis(5);

#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    #[error("zenoh.{key}: {error}")]
    Config { key: &'static str, error: String },
    #[error("opening the zenoh session: {0}")]
    Open(String),
    #[error("declaring {what} on zenoh: {error}")]
    Declare { what: String, error: String },
    #[error("starting the zenoh command thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// The keys, all under `sead/<instance>`.
#[derive(Clone, Debug)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    pub fn new(instance: &str) -> Self {
        Self {
            prefix: format!("sead/{instance}"),
        }
    }
    pub fn telemetry(&self, axis: &str) -> String {
        format!("{}/{axis}/telemetry", self.prefix)
    }
    pub fn joint_states(&self) -> String {
        format!("{}/joint_states", self.prefix)
    }
    pub fn status(&self) -> String {
        format!("{}/status", self.prefix)
    }
    pub fn events(&self) -> String {
        format!("{}/events", self.prefix)
    }
    pub fn bridge_token(&self) -> String {
        format!("{}/bridge", self.prefix)
    }
    pub fn commanders(&self) -> String {
        format!("{}/commander/*", self.prefix)
    }
    pub fn setpoint(&self) -> String {
        format!("{}/*/setpoint", self.prefix)
    }
    pub fn setpoints(&self) -> String {
        format!("{}/setpoints", self.prefix)
    }
    pub fn mode(&self) -> String {
        format!("{}/*/mode", self.prefix)
    }
    pub fn command(&self) -> String {
        format!("{}/command", self.prefix)
    }
}

/// A command from the network, decoded.
#[derive(Clone, Debug, PartialEq)]
enum NetCommand {
    Setpoint {
        axis: String,
        force_n: f64,
    },
    Setpoints(BTreeMap<String, f64>),
    Mode {
        axis: String,
        mode: wire::Mode,
        /// Impedance only; `None`: sead's default.
        stiffness_nm_per_deg: Option<f64>,
    },
    Enable,
    Disable,
    Reset,
}

impl NetCommand {
    fn request(&self) -> Addressed {
        match self {
            Self::Setpoint { axis, force_n } => {
                Addressed::to(axis, Request::Setpoint { force_n: *force_n })
            }
            Self::Setpoints(axes) => Request::Setpoints { axes: axes.clone() }.into(),
            Self::Mode {
                axis,
                mode,
                stiffness_nm_per_deg,
            } => Addressed::to(
                axis,
                Request::Mode {
                    mode: *mode,
                    stiffness_nm_per_deg: *stiffness_nm_per_deg,
                },
            ),
            Self::Enable => Request::Enable {}.into(),
            Self::Disable => Request::Disable {}.into(),
            Self::Reset => Request::Reset {}.into(),
        }
    }
}

enum Input {
    Token {
        name: String,
        up: bool,
    },
    Command {
        command: NetCommand,
        from: Option<String>,
    },
    /// A sample that is no command (undecodable, unknown): refused where it arrived.
    Bad(String),
}

#[derive(Default)]
struct Counters {
    commanders: AtomicU32,
    relayed: AtomicU64,
    refused: AtomicU64,
}

/// One cycle's axes, gathered for `joint_states`.
#[derive(Default)]
struct JointAssembly {
    cycle: Option<u64>,
    top_axis: usize,
    names: Vec<String>,
    effort: Vec<f64>,
}

pub struct ZenohFace {
    decimation: u32,
    keys: Keys,
    session: Session,
    telemetry: Mutex<Vec<Option<Publisher<'static>>>>,
    joint_states: Publisher<'static>,
    status_pub: Publisher<'static>,
    events: Arc<Publisher<'static>>,
    latest_status: Arc<Mutex<Option<Vec<u8>>>>,
    joints: Mutex<JointAssembly>,
    counters: Arc<Counters>,
    _token: LivelinessToken,
    _queryable: Queryable<()>,
    _subscribers: Vec<Subscriber<()>>,
}

fn declare_err(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> ZenohError {
    let what = what.into();
    move |e| ZenohError::Declare {
        what,
        error: e.to_string(),
    }
}

/// zenoh's configuration from `[zenoh]`: mode, endpoints, no multicast scouting.
pub fn zenoh_config(s: &ZenohSettings) -> Result<zenoh::Config, ZenohError> {
    let mut config = zenoh::Config::default();
    let json = |v: &Vec<String>| serde_json::to_string(v).unwrap_or_default();
    let set = |config: &mut zenoh::Config, key: &'static str, path: &str, value: String| {
        config
            .insert_json5(path, &value)
            .map_err(|e| ZenohError::Config {
                key,
                error: format!("{value}: {e}"),
            })
    };
    set(
        &mut config,
        "mode",
        "mode",
        format!("\"{}\"", s.mode.name()),
    )?;
    if s.mode == ZenohMode::Peer {
        set(&mut config, "listen", "listen/endpoints", json(&s.listen))?;
    }
    set(
        &mut config,
        "connect",
        "connect/endpoints",
        json(&s.connect),
    )?;
    set(
        &mut config,
        "mode",
        "scouting/multicast/enabled",
        "false".into(),
    )?;
    Ok(config)
}

impl ZenohFace {
    /// Open the session and declare everything; `relay` is `Some` when commands are accepted.
    pub fn start(s: &ZenohSettings, relay: Option<Arc<Relay>>) -> Result<Self, ZenohError> {
        let session = zenoh::open(zenoh_config(s)?)
            .wait()
            .map_err(|e| ZenohError::Open(e.to_string()))?;
        let keys = Keys::new(&s.instance);
        let publisher = |key: String| {
            session
                .declare_publisher(key.clone())
                .encoding(Encoding::APPLICATION_CDR)
                .wait()
                .map_err(declare_err(format!("publisher {key}")))
        };
        let joint_states = publisher(keys.joint_states())?;
        let status_pub = publisher(keys.status())?;
        let events = Arc::new(publisher(keys.events())?);
        let token = session
            .liveliness()
            .declare_token(keys.bridge_token())
            .wait()
            .map_err(declare_err(format!(
                "liveliness token {}",
                keys.bridge_token()
            )))?;
        let latest_status: Arc<Mutex<Option<Vec<u8>>>> = Arc::default();
        let queryable = {
            let latest = latest_status.clone();
            session
                .declare_queryable(keys.status())
                .callback(move |query| {
                    let latest = lock(&latest).clone();
                    let done = match latest {
                        Some(bytes) => query
                            .reply(query.key_expr().clone(), bytes)
                            .encoding(Encoding::APPLICATION_CDR)
                            .wait(),
                        None => query.reply_err("no status from sead yet").wait(),
                    };
                    if let Err(e) = done {
                        tracing::warn!("zenoh: answering a status query: {e}");
                    }
                })
                .wait()
                .map_err(declare_err(format!("queryable {}", keys.status())))?
        };
        let counters = Arc::new(Counters::default());
        let mut subscribers = Vec::new();
        if let Some(relay) = relay {
            let (tx, rx) = mpsc::channel::<Input>();
            let sub = |key: String, decode: fn(&Sample) -> Result<NetCommand, String>| {
                let tx = tx.clone();
                session
                    .declare_subscriber(key.clone())
                    .callback(move |sample| {
                        let from = sample
                            .attachment()
                            .and_then(|a| a.try_to_string().ok())
                            .map(|a| a.into_owned());
                        let input = match decode(&sample) {
                            Ok(command) => Input::Command { command, from },
                            Err(e) => Input::Bad(format!("{}: {e}", sample.key_expr())),
                        };
                        let _ = tx.send(input);
                    })
                    .wait()
                    .map_err(declare_err(format!("subscriber {key}")))
            };
            if s.accept_setpoints {
                subscribers.push(sub(keys.setpoint(), decode_setpoint)?);
                subscribers.push(sub(keys.setpoints(), decode_setpoints)?);
                subscribers.push(sub(keys.mode(), decode_mode)?);
            }
            if s.accept_enable {
                subscribers.push(sub(keys.command(), decode_command)?);
            }
            let tokens = {
                let tx = tx.clone();
                session
                    .liveliness()
                    .declare_subscriber(keys.commanders())
                    .history(true)
                    .callback(move |sample| {
                        let key = sample.key_expr().as_str();
                        let name = key.rsplit('/').next().unwrap_or(key).to_string();
                        let up = sample.kind() == SampleKind::Put;
                        let _ = tx.send(Input::Token { name, up });
                    })
                    .wait()
                    .map_err(declare_err(format!("liveliness {}", keys.commanders())))?
            };
            subscribers.push(tokens);
            let worker = CommandWorker {
                commanders: Commanders::new(s.max_silence),
                relay,
                lease_ms: s.max_silence.as_millis() as u64,
                counters: counters.clone(),
                events: events.clone(),
                reported: BTreeSet::new(),
            };
            thread::Builder::new()
                .name("zenoh-commands".into())
                .spawn(move || worker.run(&rx))?;
        }
        Ok(Self {
            decimation: s.decimation,
            keys,
            session,
            telemetry: Mutex::new(Vec::new()),
            joint_states,
            status_pub,
            events,
            latest_status,
            joints: Mutex::default(),
            counters,
            _token: token,
            _queryable: queryable,
            _subscribers: subscribers,
        })
    }

    fn publish_joint_states(&self, sample: &Telemetry) {
        let mut j = lock(&self.joints);
        let cycle = sample.cycle();
        if j.cycle != Some(cycle) {
            j.cycle = Some(cycle);
            j.names.clear();
            j.effort.clear();
        }
        j.top_axis = j.top_axis.max(sample.axis);
        j.names.push(sample.axis_name());
        j.effort.push(sample.values.force_n);
        if sample.axis < j.top_axis {
            return;
        }
        let msg = JointState {
            header: ros_msgs::Header {
                stamp: ros_msgs::Time::now(),
                frame_id: String::new(),
            },
            name: std::mem::take(&mut j.names),
            position: Vec::new(),
            velocity: Vec::new(),
            effort: std::mem::take(&mut j.effort),
        };
        put(&self.joint_states, &msg);
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn put<T: RosMessage>(publisher: &Publisher<'_>, msg: &T) {
    if let Err(e) = publisher.put(ros_msgs::encode(msg)).wait() {
        tracing::warn!("zenoh: publishing on {}: {e}", publisher.key_expr());
    }
}

fn log_msg(event: &Event) -> Log {
    Log {
        stamp: ros_msgs::Time::now(),
        level: match event.level {
            Level::Info => Log::INFO,
            Level::Warning => Log::WARN,
            Level::Error => Log::ERROR,
        },
        name: match event.axis {
            Some(a) => format!("sead/axis{a}"),
            None => "sead-bridge".into(),
        },
        msg: event.message.clone(),
        ..Log::default()
    }
}

/// The axis segment of `sead/<instance>/<axis>/<leaf>`.
fn axis_of(sample: &Sample) -> String {
    let parts: Vec<&str> = sample.key_expr().as_str().split('/').collect();
    parts
        .len()
        .checked_sub(2)
        .and_then(|i| parts.get(i))
        .map_or_else(String::new, |s| s.to_string())
}

fn payload<T: RosMessage>(sample: &Sample) -> Result<T, String> {
    ros_msgs::decode::<T>(&sample.payload().to_bytes()).map_err(|e| e.to_string())
}

fn decode_setpoint(sample: &Sample) -> Result<NetCommand, String> {
    let force_n = payload::<Float64>(sample)?.data;
    Ok(NetCommand::Setpoint {
        axis: axis_of(sample),
        force_n,
    })
}

fn decode_setpoints(sample: &Sample) -> Result<NetCommand, String> {
    let js = payload::<JointState>(sample)?;
    if js.name.len() != js.effort.len() || js.name.is_empty() {
        return Err(format!(
            "setpoints need one effort (N) per name: {} names, {} efforts",
            js.name.len(),
            js.effort.len()
        ));
    }
    Ok(NetCommand::Setpoints(
        js.name.into_iter().zip(js.effort).collect(),
    ))
}

fn decode_mode(sample: &Sample) -> Result<NetCommand, String> {
    let m = payload::<Mode>(sample)?;
    let Some(mode) = wire::Mode::from_name(&m.mode) else {
        return Err(format!(
            "mode {:?} is none of {}",
            m.mode,
            wire::MODES.join(", ")
        ));
    };
    Ok(NetCommand::Mode {
        axis: axis_of(sample),
        mode,
        stiffness_nm_per_deg: (m.stiffness_nm_per_deg != 0.0).then_some(m.stiffness_nm_per_deg),
    })
}

fn decode_command(sample: &Sample) -> Result<NetCommand, String> {
    match payload::<RosString>(sample)?.data.as_str() {
        "enable" => Ok(NetCommand::Enable),
        "disable" => Ok(NetCommand::Disable),
        "reset" => Ok(NetCommand::Reset),
        other => Err(format!(
            "command {other:?} is none of enable, disable, reset"
        )),
    }
}

/// The command thread: the only one that talks to sead for the network.
struct CommandWorker {
    commanders: Commanders,
    relay: Arc<Relay>,
    lease_ms: u64,
    counters: Arc<Counters>,
    events: Arc<Publisher<'static>>,
    /// Refusals reported since the last relayed command (a commander streaming refused setpoints is
    /// reported once per cause).
    reported: BTreeSet<String>,
}

impl CommandWorker {
    fn run(mut self, rx: &mpsc::Receiver<Input>) {
        let start = Instant::now();
        loop {
            match rx.recv_timeout(TICK) {
                Ok(input) => self.handle(input, start.elapsed()),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return,
            }
            if let Some(lapse) = self.commanders.tick(start.elapsed()) {
                self.report(Level::Warning, lapse.to_string());
            }
            self.counters
                .commanders
                .store(self.commanders.live() as u32, Ordering::Relaxed);
        }
    }

    fn report(&self, level: Level, message: String) {
        match level {
            Level::Error => tracing::error!("zenoh: {message}"),
            Level::Warning => tracing::warn!("zenoh: {message}"),
            Level::Info => tracing::info!("zenoh: {message}"),
        }
        put(&self.events, &log_msg(&Event::bridge(level, message)));
    }

    fn refuse(&mut self, why: String) {
        self.counters.refused.fetch_add(1, Ordering::Relaxed);
        if !self.reported.contains(&why) {
            self.report(Level::Warning, format!("command refused: {why}"));
            self.reported.insert(why);
        }
    }

    fn handle(&mut self, input: Input, now: Duration) {
        match input {
            Input::Token { name, up } => {
                let lapse = if up {
                    self.commanders.token_up(&name)
                } else {
                    self.commanders.token_down(&name)
                };
                let what = if up { "declared" } else { "gone" };
                self.report(Level::Info, format!("commander {name:?} {what}"));
                if let Some(lapse) = lapse {
                    self.report(Level::Warning, lapse.to_string());
                }
            }
            Input::Bad(why) => self.refuse(why),
            Input::Command { command, from } => self.command(command, from.as_deref(), now),
        }
    }

    fn command(&mut self, command: NetCommand, from: Option<&str>, now: Duration) {
        // Disabling never needs the lease (sead serves it to every client); all else goes through it.
        if command != NetCommand::Disable {
            match self.commanders.command(from, now) {
                Ok(r) if r.take_lease => {
                    let ms = Some(u32::try_from(self.lease_ms).unwrap_or(u32::MAX));
                    if let Err(why) = self.send(&Request::Lease { ms }) {
                        self.commanders.lease_refused();
                        return self.refuse(format!("sead refused the lease: {why}"));
                    }
                    self.report(
                        Level::Info,
                        format!(
                            "commander {:?} holds sead's lease ({} ms, renewed by each command)",
                            from.unwrap_or_default(),
                            self.lease_ms
                        ),
                    );
                }
                Ok(_) => {}
                Err(refusal) => return self.refuse(refusal.to_string()),
            }
        }
        match self.send(&command.request()) {
            Ok(()) => {
                self.counters.relayed.fetch_add(1, Ordering::Relaxed);
                self.reported.clear();
            }
            Err(why) => {
                if why.contains("lease") {
                    self.commanders.lease_lost();
                }
                self.refuse(format!("sead refused {:?}: {why}", command.request()));
            }
        }
    }

    fn send(&self, req: &impl crate::sead_client::Outgoing) -> Result<(), String> {
        match self.relay.request(req) {
            Ok(reply) if reply.ok => Ok(()),
            Ok(reply) => Err(reply.error.unwrap_or_default()),
            Err(e) => Err(e.to_string()),
        }
    }
}

impl Face for ZenohFace {
    fn name(&self) -> &'static str {
        "zenoh"
    }

    fn decimation(&self) -> u32 {
        self.decimation
    }

    fn telemetry(&self, sample: &Telemetry, _json: &str) {
        let msg = AxisTelemetry::of(sample, ros_msgs::Time::now());
        {
            let mut pubs = lock(&self.telemetry);
            if pubs.len() <= sample.axis {
                pubs.resize_with(sample.axis + 1, || None);
            }
            if pubs[sample.axis].is_none() {
                let key = self.keys.telemetry(&msg.axis);
                match self
                    .session
                    .declare_publisher(key.clone())
                    .encoding(Encoding::APPLICATION_CDR)
                    .wait()
                {
                    Ok(p) => pubs[sample.axis] = Some(p),
                    Err(e) => tracing::warn!("zenoh: declaring the publisher {key}: {e}"),
                }
            }
            if let Some(p) = &pubs[sample.axis] {
                put(p, &msg);
            }
        }
        self.publish_joint_states(sample);
    }

    fn status(&self, status: &Status, bridge: &BridgeStatus) {
        let msg = status_msg(status, bridge, &self.counters);
        let bytes = ros_msgs::encode(&msg);
        if let Err(e) = self.status_pub.put(bytes.clone()).wait() {
            tracing::warn!("zenoh: publishing the status: {e}");
        }
        *lock(&self.latest_status) = Some(bytes);
    }

    fn event(&self, event: &Event) {
        put(&self.events, &log_msg(event));
    }
}

fn status_msg(status: &Status, bridge: &BridgeStatus, counters: &Counters) -> ros_msgs::Status {
    let text = |v: Option<&serde_json::Value>| {
        v.and_then(|v| v.as_str())
            .map(str::to_string)
            .unwrap_or_default()
    };
    let num = |v: Option<&serde_json::Value>| v.and_then(|v| v.as_f64()).unwrap_or(0.0);
    let count = |v: Option<&serde_json::Value>| v.and_then(|v| v.as_u64()).unwrap_or(0);
    let lease = status.get("lease");
    let lease_field = |k: &str| text(lease.and_then(|l| l.get(k)));
    let axes: &[serde_json::Value] = status
        .get("axes")
        .and_then(|a| a.as_array())
        .map_or(&[], |a| a.as_slice());
    let per_axis = |k: &str| axes.iter().map(|a| text(a.get(k))).collect::<Vec<_>>();
    let per_axis_num = |k: &str| axes.iter().map(|a| num(a.get(k))).collect::<Vec<_>>();
    ros_msgs::Status {
        stamp: ros_msgs::Time::now(),
        state: text(status.get("state")),
        fault: text(status.get("fault")),
        mode: text(status.get("mode")),
        time_s: num(status.get("time_s")),
        cycles: count(status.get("cycles")),
        overruns: count(status.get("overruns")),
        lease_state: lease_field("state"),
        lease_reason: lease_field("reason"),
        lease_fallback: lease_field("fallback"),
        axis_names: per_axis("name"),
        axis_states: per_axis("state"),
        axis_modes: per_axis("mode"),
        axis_reference_n: per_axis_num("reference_n"),
        axis_force_n: per_axis_num("force_n"),
        connected: bridge.connected,
        telemetry_received: bridge.telemetry_received,
        telemetry_lost: bridge.telemetry_lost,
        commanders: counters.commanders.load(Ordering::Relaxed),
        commands_relayed: counters.relayed.load(Ordering::Relaxed),
        commands_refused: counters.refused.load(Ordering::Relaxed),
        status_json: serde_json::to_string(status).unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_fields_come_from_seads_status_object() {
        let status: Status = serde_json::from_str(
            r#"{"state":"enabled","fault":null,"mode":"tracking","time_s":1.5,"cycles":1500,"overruns":2,
                "lease":{"state":"expired","reason":"timeout","fallback":"zero-force"},
                "axes":[{"name":"hip","state":"enabled","mode":"tracking","reference_n":3.5,"force_n":3.4}]}"#,
        )
        .unwrap();
        let counters = Counters::default();
        counters.refused.store(4, Ordering::Relaxed);
        let bridge = BridgeStatus {
            connected: true,
            telemetry_received: 9,
            ..BridgeStatus::default()
        };
        let m = status_msg(&status, &bridge, &counters);
        assert_eq!((m.state.as_str(), m.fault.as_str()), ("enabled", ""));
        assert_eq!((m.cycles, m.overruns, m.time_s), (1500, 2, 1.5));
        assert_eq!(
            (
                m.lease_state.as_str(),
                m.lease_reason.as_str(),
                m.lease_fallback.as_str()
            ),
            ("expired", "timeout", "zero-force")
        );
        assert_eq!(m.axis_names, vec!["hip".to_string()]);
        assert_eq!(m.axis_reference_n, vec![3.5]);
        assert!(m.connected && m.telemetry_received == 9 && m.commands_refused == 4);
        let back: Status = serde_json::from_str(&m.status_json).unwrap();
        assert_eq!(back, status);
    }

    #[test]
    fn network_commands_become_seads_requests() {
        let mode = NetCommand::Mode {
            axis: "sea".into(),
            mode: wire::Mode::Impedance,
            stiffness_nm_per_deg: Some(0.02),
        };
        assert_eq!(
            serde_json::to_string(&mode.request()).unwrap(),
            r#"{"cmd":"mode","mode":"impedance","stiffness_nm_per_deg":0.02,"axis":"sea"}"#
        );
        let sp = NetCommand::Setpoint {
            axis: "sea".into(),
            force_n: 4.0,
        };
        assert_eq!(
            serde_json::to_string(&sp.request()).unwrap(),
            r#"{"cmd":"setpoint","force_n":4.0,"axis":"sea"}"#
        );
    }

    #[test]
    fn keys_are_under_the_instance() {
        let k = Keys::new("left");
        assert_eq!(k.telemetry("knee"), "sead/left/knee/telemetry");
        assert_eq!(k.joint_states(), "sead/left/joint_states");
        assert_eq!(k.commanders(), "sead/left/commander/*");
        assert_eq!(k.setpoint(), "sead/left/*/setpoint");
    }
}
