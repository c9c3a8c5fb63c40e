//! Not real-time. The Foxglove face: the `foxglove` crate's WebSocket server (the v1 protocol, which the
//! crate negotiates as `foxglove.sdk.v1`) with one JSON telemetry channel per axis (`/sead/axis<N>/telemetry`, made
//! when the axis first appears), `/sead/status` and `/sead/bridge` at the status interval,
//! `/sead/events` as `foxglove.Log`, and sead's raw frames when asked (`/sead/can<N>/frames`,
//! `/sead/ethercat/process_data`: while a client is subscribed to one, [`FrameFeed`] streams them from
//! sead). Parameters `mode` and `gains.*` are shown; set only with `allow_set`, through the [`Relay`]
//! (sead validates; its refusal is shown to the client as an error).

use std::collections::HashMap;
use std::path::Path;
use std::sync::mpsc::{Sender, channel};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread;

use foxglove::messages::{Log, Timestamp, log};
use foxglove::websocket::{
    AnyClient, Capability, ChannelView, Client, Parameter, ParameterHandler, ServerListener,
    SetParametersResponder,
};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema, WebSocketServerHandle};

use crate::config::FoxgloveSettings;
use crate::events::{Event, Level};
use crate::face::{BridgeStatus, Face, Status};
use crate::frame_feed::FrameFeed;
use crate::frames::{self, FrameLine};
use crate::params::{self, Known, ParamRequest};
use crate::relay::Relay;
use crate::wire::Telemetry;

/// JSON schema of a telemetry message: sead's telemetry line, forwarded as sead wrote it (scripts/bridge-tests.sh
/// checks these properties against the lines of a running sead).
pub const TELEMETRY_SCHEMA: &str = r#"{"title":"sead.Telemetry","type":"object","properties":{
"axis":{"type":"string","description":"the axis' name ([[axis]] name)"},
"axis_index":{"type":"integer","description":"the axis' index in sead's configuration (absent: 0)"},
"cycle":{"type":"integer","description":"the loop's cycle count (a missed period skips t_s, not the cycle)"},
"t_s":{"type":"number","description":"loop time, s"},
"ref_n":{"type":"number","description":"force reference F_d, N"},
"force_n":{"type":"number","description":"measured spring force, N"},
"cmd_nm":{"type":"number","description":"motor torque command, Nm"},
"d_hat":{"type":"number","description":"observer's disturbance estimate"},
"alpha_hat":{"type":"number","description":"input gain estimate, N/s^2 per Nm"},
"force_rate_hat":{"type":"number","description":"observer's force-rate estimate F_hat', N/s"},
"state":{"type":"string","enum":["disabled","enabled","fault"]},
"fault":{"type":["string","null"]},
"mode":{"type":"string","enum":["tracking","zero-force","impedance"]},
"wake_latency_us":{"type":"number","description":"loop wake-up latency, us"},
"compute_us":{"type":"number","description":"cycle compute time, us"}}}"#;

/// JSON schema of `/sead/status`: sead's `status` reply object (docs/control-socket.md; checked likewise).
pub const STATUS_SCHEMA: &str = r#"{"title":"sead.Status","type":"object","properties":{
"state":{"type":"string"},"fault":{"type":["string","null"]},"mode":{"type":"string"},
"time_s":{"type":"number"},"cycles":{"type":"integer"},"overruns":{"type":"integer"},
"missed_periods":{"type":"integer"},"telemetry_dropped":{"type":"integer"},
"force_n":{"type":"number"},"reference_n":{"type":"number"},"command_nm":{"type":"number"},
"wake_latency_us":{"type":"object"},"compute_us":{"type":"object"},"frame_to_command_us":{"type":"object"},
"cmd_tv_nm_per_s":{"type":"number"},"at_limit_pct":{"type":"number"},
"drive_voltage_enabled":{"type":"boolean"},"recording":{"type":["string","null"]},
"realtime":{"type":"boolean"},"lease":{"type":"object"},"clients":{"type":"integer"},
"max_clients":{"type":"integer"},"force_zero_n":{"type":"number"},"spring_zero_lsb":{"type":"number"},
"law":{"type":["string","null"],"description":"the law axis 0 runs"},
"gains":{"type":["object","null"],"description":"the gains axis 0's law runs"},
"axes":{"type":"array","description":"every axis: name, state, mode, forces, law, gains, ..."}}}"#;

/// JSON schema of `/sead/bridge`: the bridge's own counters ([`BridgeStatus`]).
pub const BRIDGE_SCHEMA: &str = r#"{"title":"sead.BridgeStatus","type":"object","properties":{
"connected":{"type":"boolean"},"subscribed_decimation":{"type":"integer"},
"telemetry_received":{"type":"integer"},"telemetry_lost":{"type":"integer"},
"reconnects":{"type":"integer"}}}"#;

/// Why the Foxglove face could not start.
#[derive(Debug, thiserror::Error)]
pub enum FaceError {
    #[error("foxglove.listen = {addr}: {source}")]
    Listen {
        addr: std::net::SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error("channel {topic}: {source}")]
    Channel {
        topic: String,
        source: foxglove::FoxgloveError,
    },
    #[error("cannot start the {name} thread: {source}")]
    Thread {
        name: &'static str,
        source: std::io::Error,
    },
}

pub fn telemetry_topic(axis: usize) -> String {
    format!("/sead/axis{axis}/telemetry")
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    title: &str,
    schema: &'static str,
) -> Result<Arc<RawChannel>, FaceError> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding("json")
        .schema(Schema::new(title, "jsonschema", schema.as_bytes()))
        .build_raw()
        .map_err(|source| FaceError::Channel {
            topic: topic.to_string(),
            source,
        })
}

/// The parameters' state shared by the server's handler and the face.
struct Parameters {
    known: Mutex<Known>,
    server: OnceLock<WebSocketServerHandle>,
    /// `allow_set`: sets go to the worker thread (it blocks on the socket; the server's tasks must not).
    jobs: Option<Mutex<Sender<SetJob>>>,
}

struct SetJob {
    client: AnyClient,
    request: ParamRequest,
    responder: SetParametersResponder,
}

impl Parameters {
    fn known(&self) -> std::sync::MutexGuard<'_, Known> {
        self.known.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn publish(&self, names: &[String]) {
        if let Some(server) = self.server.get() {
            let values = self.known().parameters(names);
            if !values.is_empty() {
                server.publish_parameter_values(values);
            }
        }
    }
}

impl ParameterHandler for Parameters {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: foxglove::websocket::GetParametersResponder,
    ) {
        responder.respond(self.known().parameters(&names));
    }

    fn set(
        &self,
        client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        let names: Vec<String> = parameters.iter().map(|p| p.name.clone()).collect();
        let Some(jobs) = &self.jobs else {
            client.send_error(params::READ_ONLY);
            responder.respond(self.known().parameters(&names));
            return;
        };
        let request = match params::parse_set(&parameters) {
            Ok(r) => r,
            Err(e) => {
                client.send_error(e);
                responder.respond(self.known().parameters(&names));
                return;
            }
        };
        let job = SetJob {
            client,
            request,
            responder,
        };
        if let Err(e) = jobs.lock().unwrap_or_else(|p| p.into_inner()).send(job) {
            let job = e.0;
            job.client
                .send_error("sead-bridge: the command relay has stopped");
            job.responder.respond(self.known().parameters(&names));
        }
    }
}

/// The server's subscription callbacks, for the frame channels: they tell the feed who wants frames.
struct FrameListener {
    feed: Arc<FrameFeed>,
}

impl ServerListener for FrameListener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if frames::is_frame_topic(channel.topic()) {
            self.feed
                .subscribed(client.id().into(), channel.id().into());
        }
    }

    fn on_unsubscribe(&self, client: Client, channel: ChannelView) {
        if frames::is_frame_topic(channel.topic()) {
            self.feed
                .unsubscribed(client.id().into(), channel.id().into());
        }
    }
}

/// Where the feed thread puts the frames: a channel per CAN bus (bus 0's advertised at start-up, the
/// others when their first frame comes) and the process-data one.
struct FrameChannels {
    ctx: Arc<Context>,
    can: Vec<Arc<RawChannel>>,
    process_data: Arc<RawChannel>,
}

impl FrameChannels {
    fn can_channel(ctx: &Arc<Context>, bus: u8) -> Result<Arc<RawChannel>, FaceError> {
        json_channel(
            ctx,
            &frames::can_frames_topic(bus),
            frames::CAN_FRAME_SCHEMA_NAME,
            frames::CAN_FRAME_SCHEMA,
        )
    }

    fn new(ctx: &Arc<Context>) -> Result<Self, FaceError> {
        Ok(Self {
            ctx: ctx.clone(),
            can: vec![Self::can_channel(ctx, 0)?],
            process_data: json_channel(
                ctx,
                frames::PROCESS_DATA_TOPIC,
                frames::PROCESS_DATA_SCHEMA_NAME,
                frames::PROCESS_DATA_SCHEMA,
            )?,
        })
    }

    fn publish(&mut self, line: FrameLine<'_>) {
        let channel = match line {
            FrameLine::ProcessData { .. } => &self.process_data,
            FrameLine::Can { bus, .. } => {
                while self.can.len() <= usize::from(bus) {
                    match Self::can_channel(&self.ctx, self.can.len() as u8) {
                        Ok(c) => self.can.push(c),
                        Err(e) => {
                            tracing::error!("{e}");
                            return;
                        }
                    }
                }
                &self.can[usize::from(bus)]
            }
        };
        channel.log(line.message().as_bytes());
    }
}

pub struct FoxgloveFace {
    decimation: u32,
    ctx: Arc<Context>,
    axes: Mutex<Vec<Arc<RawChannel>>>,
    status: Arc<RawChannel>,
    bridge: Arc<RawChannel>,
    events: Arc<Channel<Log>>,
    params: Arc<Parameters>,
}

impl FoxgloveFace {
    /// Start the server on `settings.listen`; with `allow_set`, `relay` carries the sets to sead; frames
    /// come from sead's `socket` when asked.
    pub fn start(
        settings: &FoxgloveSettings,
        socket: &Path,
        relay: Option<Arc<Relay>>,
    ) -> Result<Self, FaceError> {
        let ctx = Context::new();
        let jobs = match (settings.allow_set, relay) {
            (true, Some(relay)) => {
                let (tx, rx) = channel::<SetJob>();
                let params_slot: Arc<OnceLock<Arc<Parameters>>> = Arc::new(OnceLock::new());
                let slot = params_slot.clone();
                thread::Builder::new()
                    .name("bridge-relay".into())
                    .spawn(move || {
                        for job in rx {
                            if let Some(p) = slot.get() {
                                apply(p, &relay, job);
                            }
                        }
                    })
                    .map_err(|source| FaceError::Thread {
                        name: "bridge-relay",
                        source,
                    })?;
                Some((Mutex::new(tx), params_slot))
            }
            _ => None,
        };
        let (jobs, slot) = match jobs {
            Some((tx, slot)) => (Some(tx), Some(slot)),
            None => (None, None),
        };
        let params = Arc::new(Parameters {
            known: Mutex::new(Known::default()),
            server: OnceLock::new(),
            jobs,
        });
        if let Some(slot) = slot {
            let _ = slot.set(params.clone());
        }
        let status = json_channel(&ctx, "/sead/status", "sead.Status", STATUS_SCHEMA)?;
        let bridge = json_channel(&ctx, "/sead/bridge", "sead.BridgeStatus", BRIDGE_SCHEMA)?;
        let events = Arc::new(
            ChannelBuilder::new("/sead/events")
                .context(&ctx)
                .build::<Log>(),
        );
        let axis0 = json_channel(
            &ctx,
            &telemetry_topic(0),
            "sead.Telemetry",
            TELEMETRY_SCHEMA,
        )?;
        // Advertised before any frame: frames flow only once a client subscribes to one of them.
        let mut frame_channels = FrameChannels::new(&ctx)?;
        let feed = Arc::new(FrameFeed::default());
        {
            let (feed, events, socket) = (feed.clone(), events.clone(), socket.to_path_buf());
            thread::Builder::new()
                .name("bridge-frames".into())
                .spawn(move || {
                    feed.run(
                        &socket,
                        |line| frame_channels.publish(line),
                        |event| {
                            // The feed's events are this face's alone (the zenoh face has no frames).
                            event.trace();
                            log_event(&events, event);
                        },
                    )
                })
                .map_err(|source| FaceError::Thread {
                    name: "bridge-frames",
                    source,
                })?;
        }
        let server = ctx
            .websocket_server()
            .name("sead-bridge")
            .bind(settings.listen.ip().to_string(), settings.listen.port())
            .capabilities([Capability::Parameters])
            .parameter_handler(params.clone())
            .listener(Arc::new(FrameListener { feed }))
            .server_info(HashMap::from([(
                "allow_set".to_string(),
                settings.allow_set.to_string(),
            )]))
            .start_blocking()
            .map_err(|source| FaceError::Listen {
                addr: settings.listen,
                source,
            })?;
        // The handler publishes what it learns through the server, which lives as long as the process.
        let _ = params.server.set(server);
        Ok(Self {
            decimation: settings.decimation,
            ctx,
            axes: Mutex::new(vec![axis0]),
            status,
            bridge,
            events,
            params,
        })
    }

    fn axis_channel(&self, axis: usize) -> Option<Arc<RawChannel>> {
        let mut axes = self.axes.lock().unwrap_or_else(|p| p.into_inner());
        while axes.len() <= axis {
            let topic = telemetry_topic(axes.len());
            match json_channel(&self.ctx, &topic, "sead.Telemetry", TELEMETRY_SCHEMA) {
                Ok(c) => axes.push(c),
                Err(e) => {
                    tracing::error!("cannot make {topic}: {e}");
                    return None;
                }
            }
        }
        Some(axes[axis].clone())
    }
}

/// Relay one set to sead and answer the client with what now runs.
fn apply(params: &Parameters, relay: &Relay, job: SetJob) {
    let SetJob {
        client,
        request,
        responder,
    } = job;
    let mut names = Vec::new();
    for (req, touched) in request.requests() {
        match relay.request(&req) {
            Ok(reply) if reply.ok => {
                params.known().learn(&req, &reply);
                names.extend(touched);
            }
            Ok(reply) => client.send_error(format!(
                "sead refused {}: {}",
                touched.join(", "),
                reply.error.unwrap_or_default()
            )),
            Err(e) => client.send_error(format!("sead-bridge: {}: {e}", touched.join(", "))),
        }
    }
    let asked = request.names();
    responder.respond(params.known().parameters(&asked));
    params.publish(&names);
}

impl Face for FoxgloveFace {
    fn name(&self) -> &'static str {
        "foxglove"
    }

    fn decimation(&self) -> u32 {
        self.decimation
    }

    fn telemetry(&self, sample: &Telemetry, json: &str) {
        if let Some(c) = self.axis_channel(sample.axis) {
            c.log(json.as_bytes());
        }
    }

    fn status(&self, status: &Status, bridge: &BridgeStatus) {
        if let Ok(s) = serde_json::to_vec(status) {
            self.status.log(&s);
        }
        if let Ok(b) = serde_json::to_vec(bridge) {
            self.bridge.log(&b);
        }
        let changed = self.params.known().learn_status(status);
        if !changed.is_empty() {
            self.params.publish(&changed);
        }
    }

    fn event(&self, event: &Event) {
        log_event(&self.events, event);
    }
}

/// An event as a `foxglove.Log` on `/sead/events`.
fn log_event(events: &Channel<Log>, event: &Event) {
    let level = match event.level {
        Level::Info => log::Level::Info,
        Level::Warning => log::Level::Warning,
        Level::Error => log::Level::Error,
    };
    events.log(&Log {
        timestamp: Some(Timestamp::now()),
        level: level as i32,
        message: event.message.clone(),
        name: match event.axis {
            Some(a) => format!("sead/axis{a}"),
            None => "sead-bridge".into(),
        },
        file: String::new(),
        line: 0,
    });
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    fn properties(schema: &str) -> BTreeSet<String> {
        let v: serde_json::Value = serde_json::from_str(schema).unwrap();
        v["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect()
    }

    fn keys<T: serde::Serialize>(value: &T) -> BTreeSet<String> {
        let v = serde_json::to_value(value).unwrap();
        v.as_object().unwrap().keys().cloned().collect()
    }

    #[test]
    fn the_bridge_schema_names_exactly_its_fields() {
        assert_eq!(properties(BRIDGE_SCHEMA), keys(&BridgeStatus::default()));
        assert!(properties(TELEMETRY_SCHEMA).contains("axis"));
    }

    /// Every message path of the saved layout is a topic the bridge advertises and a field it carries.
    #[test]
    fn the_saved_layout_plots_only_what_the_bridge_serves() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/foxglove-layout.json"
        );
        let layout: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let fields = properties(TELEMETRY_SCHEMA);
        let topics = [
            telemetry_topic(0),
            "/sead/status".into(),
            "/sead/events".into(),
            "/sead/bridge".into(),
        ];
        let mut plotted = BTreeSet::new();
        for (id, panel) in layout["configById"].as_object().unwrap() {
            for p in panel["paths"].as_array().into_iter().flatten() {
                let value = p["value"].as_str().unwrap();
                let (topic, field) = value.split_once('.').unwrap();
                assert!(topics.iter().any(|t| t == topic), "{id}: {value}");
                assert!(fields.contains(field), "{id}: {value}");
                plotted.insert(field.to_string());
            }
            for key in ["topicToRender", "topicPath"] {
                if let Some(t) = panel[key].as_str() {
                    assert!(topics.iter().any(|x| x == t), "{id}: {t}");
                }
            }
        }
        for must in [
            "force_n",
            "ref_n",
            "cmd_nm",
            "alpha_hat",
            "force_rate_hat",
            "wake_latency_us",
            "compute_us",
        ] {
            assert!(plotted.contains(must), "the layout does not plot {must}");
        }
    }
}
