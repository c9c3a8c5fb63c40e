//! Not on any real-time path (the bridge has none). `sead-bridge --config FILE`: TOML with closed tables →
//! validated [`Settings`]; every error names the key, the value and the problem.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

/// Where the Foxglove server listens when `[foxglove] listen` is absent: loopback only.
pub const DEFAULT_LISTEN: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 8765);
/// Telemetry decimation when `[foxglove] decimation` is absent (100 messages/s at 1 kHz).
pub const DEFAULT_DECIMATION: u32 = 10;
/// How often the bridge asks sead for `status` when `[socket] status_interval_ms` is absent.
pub const DEFAULT_STATUS_INTERVAL_MS: u64 = 500;
/// Where the zenoh face listens when `[zenoh] listen` is absent: loopback, not 7447 (zenohd's and
/// rmw_zenoh's router port).
pub const DEFAULT_ZENOH_LISTEN: &str = "tcp/127.0.0.1:7450";
/// A network commander silent this long loses the lease when `[zenoh] max_silence_ms` is absent.
pub const DEFAULT_MAX_SILENCE_MS: u64 = 200;
/// The transports an endpoint may name (`<protocol>/<address>`); the build's features decide which of them
/// the zenoh face can open (`tcp`, and `tls` with `zenoh-tls`), checked when it starts.
const ZENOH_PROTOCOLS: [&str; 6] = ["tcp", "tls", "udp", "quic", "ws", "unixsock-stream"];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    socket: SocketTable,
    #[serde(default)]
    foxglove: FoxgloveTable,
    zenoh: Option<ZenohTable>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ZenohTable {
    mode: Option<String>,
    listen: Option<Vec<String>>,
    #[serde(default)]
    connect: Vec<String>,
    instance: String,
    decimation: Option<u32>,
    #[serde(default)]
    accept_setpoints: bool,
    #[serde(default)]
    accept_enable: bool,
    max_silence_ms: Option<u64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SocketTable {
    path: PathBuf,
    status_interval_ms: Option<u64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FoxgloveTable {
    listen: Option<String>,
    decimation: Option<u32>,
    #[serde(default)]
    allow_set: bool,
}

/// Everything the bridge runs on, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// sead's control socket.
    pub socket: PathBuf,
    /// Period of the bridge's `status` requests (the status channel's rate).
    pub status_interval: Duration,
    pub foxglove: FoxgloveSettings,
    /// The zenoh face; `None` when the file has no `[zenoh]` table.
    pub zenoh: Option<ZenohSettings>,
}

/// zenoh's session mode: a peer talks to peers directly (and listens), a client only through the
/// routers it connects to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZenohMode {
    Peer,
    Client,
}

impl ZenohMode {
    pub fn name(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
        }
    }
}

/// The zenoh face (docs/ros2.md).
#[derive(Clone, Debug, PartialEq)]
pub struct ZenohSettings {
    pub mode: ZenohMode,
    /// Endpoints in zenoh's syntax (`tcp/127.0.0.1:7450`).
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// `sead/<instance>/...`: one key segment.
    pub instance: String,
    /// One telemetry sample per `decimation` cycles of each axis.
    pub decimation: u32,
    /// Setpoints and modes from the network, relayed through the socket under its lease.
    pub accept_setpoints: bool,
    /// `enable`, `disable`, `reset` from the network.
    pub accept_enable: bool,
    /// The commander's silence that ends its lease (also the lease length the bridge takes).
    pub max_silence: Duration,
}

/// The Foxglove face.
#[derive(Clone, Debug, PartialEq)]
pub struct FoxgloveSettings {
    pub listen: SocketAddr,
    /// One telemetry message per `decimation` cycles of each axis.
    pub decimation: u32,
    /// Foxglove clients may set gains and mode (relayed through the socket). The WebSocket has no
    /// authentication: anyone who reaches `listen` may then command the actuator.
    pub allow_set: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {key} = {value}: {problem}")]
    Invalid {
        path: String,
        key: &'static str,
        value: String,
        problem: &'static str,
    },
}

/// Read and validate a configuration file.
pub fn load(path: &Path) -> Result<Settings, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.display().to_string(),
        source,
    })?;
    parse(&text, path)
}

/// Parse and validate configuration text (`origin` names it in errors).
pub fn parse(text: &str, origin: &Path) -> Result<Settings, ConfigError> {
    let path = origin.display().to_string();
    let file: File = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.clone(),
        message: e.to_string().trim_end().to_string(),
    })?;
    let invalid = |key, value: String, problem| ConfigError::Invalid {
        path: path.clone(),
        key,
        value,
        problem,
    };

    let socket = file.socket.path;
    if !socket.is_absolute() {
        return Err(invalid(
            "socket.path",
            format!("{:?}", socket.display().to_string()),
            "must be an absolute path (sead's [socket] path)",
        ));
    }
    let status_ms = file
        .socket
        .status_interval_ms
        .unwrap_or(DEFAULT_STATUS_INTERVAL_MS);
    if !(100..=60_000).contains(&status_ms) {
        return Err(invalid(
            "socket.status_interval_ms",
            status_ms.to_string(),
            "must be 100 to 60000 ms",
        ));
    }

    let listen = match file.foxglove.listen {
        None => DEFAULT_LISTEN,
        Some(text) => text.parse::<SocketAddr>().map_err(|_| {
            invalid(
                "foxglove.listen",
                format!("{text:?}"),
                "must be an IP address and port, e.g. \"127.0.0.1:8765\" (no host names: the address \
                 the server is reachable on must be explicit)",
            )
        })?,
    };
    let decimation = file.foxglove.decimation.unwrap_or(DEFAULT_DECIMATION);
    if !(1..=crate::wire::MAX_DECIMATION).contains(&decimation) {
        return Err(invalid(
            "foxglove.decimation",
            decimation.to_string(),
            "must be 1 to 10000",
        ));
    }
    let zenoh = file
        .zenoh
        .map(|table| zenoh_settings(table, &invalid))
        .transpose()?;
    Ok(Settings {
        socket,
        status_interval: Duration::from_millis(status_ms),
        foxglove: FoxgloveSettings {
            listen,
            decimation,
            allow_set: file.foxglove.allow_set,
        },
        zenoh,
    })
}

fn zenoh_settings(
    table: ZenohTable,
    invalid: &dyn Fn(&'static str, String, &'static str) -> ConfigError,
) -> Result<ZenohSettings, ConfigError> {
    let mode = match table.mode.as_deref() {
        None | Some("peer") => ZenohMode::Peer,
        Some("client") => ZenohMode::Client,
        Some(other) => {
            return Err(invalid(
                "zenoh.mode",
                format!("{other:?}"),
                "must be \"peer\" or \"client\"",
            ));
        }
    };
    let listen_given = table.listen.as_ref().is_some_and(|l| !l.is_empty());
    let listen = table
        .listen
        .unwrap_or_else(|| vec![DEFAULT_ZENOH_LISTEN.to_string()]);
    for (key, list) in [("zenoh.listen", &listen), ("zenoh.connect", &table.connect)] {
        if let Some(bad) = list.iter().find(|e| !is_endpoint(e)) {
            return Err(invalid(
                key,
                format!("{bad:?}"),
                "must be a zenoh endpoint <protocol>/<address>, e.g. \"tcp/127.0.0.1:7450\" (protocol \
                 tcp, tls, udp, quic, ws or unixsock-stream)",
            ));
        }
    }
    if mode == ZenohMode::Client && table.connect.is_empty() {
        return Err(invalid(
            "zenoh.connect",
            "[]".into(),
            "a client (mode = \"client\") needs a router to connect to (multicast scouting is off)",
        ));
    }
    if mode == ZenohMode::Client && listen_given {
        return Err(invalid(
            "zenoh.listen",
            format!("{listen:?}"),
            "a client does not listen: leave it out or use mode = \"peer\"",
        ));
    }
    let listen = if mode == ZenohMode::Client {
        Vec::new()
    } else {
        listen
    };
    let instance = table.instance;
    if instance.is_empty()
        || !instance
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(invalid(
            "zenoh.instance",
            format!("{instance:?}"),
            "must be one key segment of letters, digits, '_' and '-' (the keys are sead/<instance>/...)",
        ));
    }
    let decimation = table.decimation.unwrap_or(DEFAULT_DECIMATION);
    if !(1..=crate::wire::MAX_DECIMATION).contains(&decimation) {
        return Err(invalid(
            "zenoh.decimation",
            decimation.to_string(),
            "must be 1 to 10000",
        ));
    }
    let silence_ms = table.max_silence_ms.unwrap_or(DEFAULT_MAX_SILENCE_MS);
    if !(10..=600_000).contains(&silence_ms) {
        return Err(invalid(
            "zenoh.max_silence_ms",
            silence_ms.to_string(),
            "must be 10 to 600000 (the range of sead's command lease)",
        ));
    }
    Ok(ZenohSettings {
        mode,
        listen,
        connect: table.connect,
        instance,
        decimation,
        accept_setpoints: table.accept_setpoints,
        accept_enable: table.accept_enable,
        max_silence: Duration::from_millis(silence_ms),
    })
}

/// `<protocol>/<address>[?metadata][#config]` with a protocol zenoh knows and an address.
fn is_endpoint(text: &str) -> bool {
    text.split_once('/').is_some_and(|(proto, rest)| {
        let address = rest.split(['?', '#']).next().unwrap_or("");
        ZENOH_PROTOCOLS.contains(&proto) && !address.is_empty()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(text: &str) -> Result<Settings, ConfigError> {
        parse(text, Path::new("bridge.toml"))
    }

    #[test]
    fn defaults_listen_on_loopback_and_allow_nothing() {
        let s = parse_str("[socket]\npath = \"/tmp/sead.sock\"\n").unwrap();
        assert_eq!(s.socket, PathBuf::from("/tmp/sead.sock"));
        assert!(s.foxglove.listen.ip().is_loopback());
        assert_eq!(s.foxglove.listen.port(), 8765);
        assert_eq!(s.foxglove.decimation, DEFAULT_DECIMATION);
        assert!(!s.foxglove.allow_set);
        assert_eq!(s.status_interval, Duration::from_millis(500));
        assert_eq!(s.zenoh, None);
    }

    #[test]
    fn a_zenoh_table_defaults_to_a_loopback_peer_that_accepts_nothing() {
        let s = parse_str("[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"left-leg\"\n").unwrap();
        let z = s.zenoh.unwrap();
        assert_eq!(z.mode, ZenohMode::Peer);
        assert_eq!(z.listen, vec![DEFAULT_ZENOH_LISTEN.to_string()]);
        assert!(z.connect.is_empty());
        assert_eq!(z.instance, "left-leg");
        assert_eq!(z.decimation, DEFAULT_DECIMATION);
        assert!(!z.accept_setpoints && !z.accept_enable);
        assert_eq!(z.max_silence, Duration::from_millis(DEFAULT_MAX_SILENCE_MS));

        let s = parse_str(
            "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nmode = \"client\"\n\
             connect = [\"tls/router.robot:7447#root_ca_certificate=/etc/ca.pem\"]\n\
             accept_setpoints = true\nmax_silence_ms = 50\n",
        )
        .unwrap();
        let z = s.zenoh.unwrap();
        assert_eq!(
            (z.mode, z.listen.len(), z.connect.len()),
            (ZenohMode::Client, 0, 1)
        );
        assert!(z.accept_setpoints && !z.accept_enable);
        assert_eq!(z.max_silence, Duration::from_millis(50));
    }

    #[test]
    fn a_non_loopback_address_is_taken_only_as_written() {
        let s = parse_str(
            "[socket]\npath = \"/run/sead.sock\"\n[foxglove]\nlisten = \"0.0.0.0:9000\"\nallow_set = true\n",
        )
        .unwrap();
        assert_eq!(s.foxglove.listen, "0.0.0.0:9000".parse().unwrap());
        assert!(s.foxglove.allow_set);
        let err = parse_str("[socket]\npath = \"/s\"\n[foxglove]\nlisten = \"robot.local:8765\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("foxglove.listen") && err.contains("robot.local"),
            "{err}"
        );
    }

    #[test]
    fn errors_name_key_value_and_problem() {
        let cases = [
            ("[socket]\npath = \"rel.sock\"\n", "socket.path"),
            (
                "[socket]\npath = \"/s\"\nstatus_interval_ms = 5\n",
                "socket.status_interval_ms = 5",
            ),
            (
                "[socket]\npath = \"/s\"\n[foxglove]\ndecimation = 0\n",
                "foxglove.decimation = 0",
            ),
            (
                "[socket]\npath = \"/s\"\n[foxglove]\ndecimation = 10001\n",
                "foxglove.decimation = 10001",
            ),
            (
                "[socket]\npath = \"/s\"\n[foxglove]\nallow = true\n",
                "allow",
            ),
            ("[socket]\npath = \"/s\"\nextra = 1\n", "extra"),
            ("[foxglove]\n", "socket"),
            ("[socket]\npath = \"/s\"\n[zenoh]\n", "instance"),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"a/b\"\n",
                "zenoh.instance = \"a/b\"",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"*\"\n",
                "zenoh.instance",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nmode = \"router\"\n",
                "zenoh.mode = \"router\"",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nlisten = [\"127.0.0.1:7450\"]\n",
                "zenoh.listen = \"127.0.0.1:7450\"",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nconnect = [\"tcp/\"]\n",
                "zenoh.connect = \"tcp/\"",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nmode = \"client\"\n",
                "zenoh.connect = []",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nmode = \"client\"\nconnect = [\"tcp/10.0.0.1:7447\"]\nlisten = [\"tcp/127.0.0.1:7450\"]\n",
                "zenoh.listen",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\ndecimation = 0\n",
                "zenoh.decimation = 0",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nmax_silence_ms = 5\n",
                "zenoh.max_silence_ms = 5",
            ),
            (
                "[socket]\npath = \"/s\"\n[zenoh]\ninstance = \"s\"\nscouting = true\n",
                "scouting",
            ),
        ];
        for (text, needle) in cases {
            let err = parse_str(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text:?} → {err}");
            assert!(err.starts_with("bridge.toml"), "{err}");
        }
    }

    #[test]
    fn the_shipped_sim_config_pairs_with_config_sim_toml() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let s = load(&root.join("config/bridge-sim.toml")).unwrap();
        let sim = std::fs::read_to_string(root.join("config/sim.toml")).unwrap();
        let socket = format!("path = \"{}\"", s.socket.display());
        assert!(sim.contains(&socket), "config/sim.toml has no {socket}");
        assert_eq!(s.foxglove.listen, "127.0.0.1:8765".parse().unwrap());
        let z = s
            .zenoh
            .expect("config/bridge-sim.toml turns the zenoh face on");
        assert_eq!(z.listen, vec!["tcp/127.0.0.1:7450".to_string()]);
        assert!(z.connect.is_empty());
    }
}
