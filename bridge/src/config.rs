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

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    socket: SocketTable,
    #[serde(default)]
    foxglove: FoxgloveTable,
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
    Ok(Settings {
        socket,
        status_interval: Duration::from_millis(status_ms),
        foxglove: FoxgloveSettings {
            listen,
            decimation,
            allow_set: file.foxglove.allow_set,
        },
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
    }
}
