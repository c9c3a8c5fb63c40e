//! Not real-time. The ROS 2 messages the zenoh face speaks, as serde structs in their `.msg` field order,
//! and their CDR encoding (XCDR1 little endian with its 4-byte encapsulation header, as ROS 2's DDS layers
//! and zenoh-bridge-ros2dds carry them). Standard types where they fit (`builtin_interfaces`, `std_msgs`,
//! `sensor_msgs/JointState`, `rcl_interfaces/Log`); sead's own are `bridge/msg/*.msg` (`sead_msgs`).
//! The byte layout is cdr-encoding's (RustDDS's); scripts/zenoh-tests.sh decodes it with rosbags.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::wire::Telemetry;

/// CDR, little endian (`CDR_LE`), options 0.
const ENCAPSULATION_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// CDR, big endian (`CDR_BE`): accepted on input.
const ENCAPSULATION_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("payload of {0} bytes has no CDR encapsulation header")]
    TooShort(usize),
    #[error("encapsulation {0:02x?} is not plain CDR (little or big endian)")]
    Encapsulation([u8; 4]),
    #[error("not a {type_name}: {error}")]
    Malformed {
        type_name: &'static str,
        error: String,
    },
}

/// A message type and its ROS 2 name (`pkg/msg/Name`).
pub trait RosMessage: Serialize + DeserializeOwned {
    const TYPE_NAME: &'static str;
}

/// The encapsulation header and the message.
pub fn encode<T: RosMessage>(msg: &T) -> Vec<u8> {
    let mut out = ENCAPSULATION_LE.to_vec();
    // Serializing into a Vec fails only on a map without a length, which no message has.
    if let Ok(body) = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg) {
        out.extend_from_slice(&body);
    }
    out
}

/// A message from bytes a network peer sent.
pub fn decode<T: RosMessage>(bytes: &[u8]) -> Result<T, CdrError> {
    let (head, body) = bytes
        .split_first_chunk::<4>()
        .ok_or(CdrError::TooShort(bytes.len()))?;
    let malformed = |e: cdr_encoding::Error| CdrError::Malformed {
        type_name: T::TYPE_NAME,
        error: e.to_string(),
    };
    match *head {
        ENCAPSULATION_LE => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        ENCAPSULATION_BE => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(CdrError::Encapsulation(other)),
    }
    .map(|(msg, _)| msg)
    .map_err(malformed)
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The wall clock now (ROS 2's stamps are wall-clock time unless a sim clock is used).
    pub fn now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Self {
            sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX),
            nanosec: d.subsec_nanos(),
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `std_msgs/msg/Float64`: one axis' setpoint (N).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64 {
    pub data: f64,
}

/// `std_msgs/msg/String`: `enable`, `disable` or `reset` on `sead/<instance>/command`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RosString {
    pub data: String,
}

/// `sensor_msgs/msg/JointState`: the axes' state out (`effort` = spring force, N), and several axes'
/// setpoints in (`name` + `effort`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `rcl_interfaces/msg/Log`: the bridge's events (faults, state and mode changes, refusals).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Log {
    pub stamp: Time,
    pub level: u8,
    pub name: String,
    pub msg: String,
    pub file: String,
    pub function: String,
    pub line: u32,
}

impl Log {
    pub const INFO: u8 = 20;
    pub const WARN: u8 = 30;
    pub const ERROR: u8 = 40;
}

macro_rules! axis_telemetry {
    (
        first { $($f:ident: $ft:ty, $fu:literal, $fd:literal;)* }
        added { $($a:ident: $at:ty, $au:literal, $ad:literal;)* }
    ) => {
        /// `sead_msgs/msg/AxisTelemetry` (bridge/msg/AxisTelemetry.msg, [`axis_telemetry_msg`]): the
        /// socket's telemetry line; its values are the wire crate's list, in its order (the CDR layout).
        #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
        pub struct AxisTelemetry {
            pub stamp: Time,
            pub axis: String,
            pub axis_index: u32,
            pub cycle: u64,
            pub t_s: f64,
            $(#[doc = $fd] pub $f: $ft,)*
            $(#[doc = $ad] pub $a: $at,)*
            pub state: String,
            pub fault: String,
            pub mode: String,
            pub wake_latency_us: f64,
            pub compute_us: f64,
        }

        impl AxisTelemetry {
            /// One telemetry line, stamped.
            pub fn of(line: &Telemetry, stamp: Time) -> Self {
                let v = &line.values;
                Self {
                    stamp,
                    axis: line.axis_name(),
                    axis_index: u32::try_from(line.axis).unwrap_or(u32::MAX),
                    cycle: line.cycle(),
                    t_s: line.t_s,
                    $($f: v.$f,)*
                    $($a: v.$a,)*
                    state: line.state.clone(),
                    fault: line.fault.clone().unwrap_or_default(),
                    mode: line.mode.clone(),
                    wake_latency_us: v.wake_latency_us,
                    compute_us: v.compute_us,
                }
            }
        }
    };
}

sead_wire::telemetry_values!(axis_telemetry);

/// bridge/msg/AxisTelemetry.msg, generated from the wire crate's value list (a test holds the file to it).
pub fn axis_telemetry_msg() -> String {
    let field = |decl: String, comment: &str| {
        if comment.is_empty() {
            format!("{decl}\n")
        } else {
            format!("{decl:<32}# {comment}\n")
        }
    };
    let mut out = String::from(
        "# sead_msgs/msg/AxisTelemetry: one sample of one axis of sead's loop, its telemetry line re-encoded by\n\
         # sead-bridge (docs/ros2.md). Published on sead/<instance>/<axis>/telemetry.\n",
    );
    for (decl, comment) in [
        (
            "builtin_interfaces/Time stamp",
            "when the bridge received the sample (wall clock)",
        ),
        (
            "string axis",
            "the axis' name ([[axis]] name; \"sea\" with one axis)",
        ),
        ("uint32 axis_index", "its index in sead's configuration"),
        (
            "uint64 cycle",
            "sead's loop cycle: t_s = cycle x 1 ms; consecutive at decimation 1",
        ),
        ("float64 t_s", ""),
    ] {
        out.push_str(&field(decl.to_string(), comment));
    }
    for v in sead_wire::VALUES {
        out.push_str(&field(
            format!("{} {}", v.ros_type, v.name),
            &v.description(),
        ));
    }
    for (decl, comment) in [
        ("string state", "disabled | enabled | fault"),
        ("string fault", "the fault's name; empty when none"),
        ("string mode", "tracking | zero-force | impedance"),
        ("float64 wake_latency_us", ""),
        ("float64 compute_us", ""),
    ] {
        out.push_str(&field(decl.to_string(), comment));
    }
    out
}

/// `sead_msgs/msg/Status` (bridge/msg/Status.msg).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub stamp: Time,
    pub state: String,
    pub fault: String,
    pub mode: String,
    pub time_s: f64,
    pub cycles: u64,
    pub overruns: u64,
    pub lease_state: String,
    pub lease_reason: String,
    pub lease_fallback: String,
    pub axis_names: Vec<String>,
    pub axis_states: Vec<String>,
    pub axis_modes: Vec<String>,
    pub axis_reference_n: Vec<f64>,
    pub axis_force_n: Vec<f64>,
    pub connected: bool,
    pub telemetry_received: u64,
    pub telemetry_lost: u64,
    pub commanders: u32,
    pub commands_relayed: u64,
    pub commands_refused: u64,
    pub status_json: String,
}

/// `sead_msgs/msg/Mode` (bridge/msg/Mode.msg).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mode {
    pub mode: String,
    pub stiffness_nm_per_deg: f64,
}

impl RosMessage for Float64 {
    const TYPE_NAME: &'static str = "std_msgs/msg/Float64";
}
impl RosMessage for RosString {
    const TYPE_NAME: &'static str = "std_msgs/msg/String";
}
impl RosMessage for JointState {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/JointState";
}
impl RosMessage for Log {
    const TYPE_NAME: &'static str = "rcl_interfaces/msg/Log";
}
impl RosMessage for AxisTelemetry {
    const TYPE_NAME: &'static str = "sead_msgs/msg/AxisTelemetry";
}
impl RosMessage for Status {
    const TYPE_NAME: &'static str = "sead_msgs/msg/Status";
}
impl RosMessage for Mode {
    const TYPE_NAME: &'static str = "sead_msgs/msg/Mode";
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::Values;
    use proptest::prelude::*;

    /// The checked-in message definition (what ROS 2 peers build `sead_msgs` from) is the generated one.
    #[test]
    fn the_msg_file_is_generated_from_the_wire_list() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/msg/AxisTelemetry.msg");
        assert_eq!(
            std::fs::read_to_string(path).unwrap(),
            axis_telemetry_msg(),
            "bridge/msg/AxisTelemetry.msg differs from ros_msgs::axis_telemetry_msg(): write it again"
        );
    }

    /// The CDR field order is the one of before the wire crate (tests/data/wire/AxisTelemetry.msg: names
    /// and types, comments aside).
    #[test]
    fn the_cdr_field_order_is_as_before() {
        let fields = |text: &str| -> Vec<String> {
            text.lines()
                .filter(|l| !l.starts_with('#'))
                .map(|l| l.split('#').next().unwrap().trim().to_string())
                .collect()
        };
        let before = include_str!("../../tests/data/wire/AxisTelemetry.msg");
        // Values added to the wire list since come after `force_rate_hat`, the rest unchanged.
        let now: Vec<String> = fields(&axis_telemetry_msg())
            .into_iter()
            .filter(|f| {
                let name = f.split(' ').nth(1).unwrap_or_default();
                before.contains(&format!(" {name} ")) || before.contains(&format!(" {name}\n"))
            })
            .collect();
        assert_eq!(now, fields(before));
        // And the encoding follows it: a value's bytes sit where its field is.
        let msg = AxisTelemetry {
            cycle: 7,
            ref_n: 1.5,
            force_rate_hat: -2.0,
            ..AxisTelemetry::default()
        };
        let bytes = encode(&msg);
        // Body offsets: stamp 0..8, axis "" (length 1, NUL, 3 pad) 8..16, axis_index 16..20, cycle at 24
        // (aligned to 8), t_s at 32, the values from 40 in the list's order.
        assert_eq!(&bytes[4 + 24..4 + 32], &7u64.to_le_bytes());
        assert_eq!(&bytes[4 + 40..4 + 48], &1.5f64.to_le_bytes());
        let at = 40
            + 8 * sead_wire::VALUES
                .iter()
                .position(|v| v.name == "force_rate_hat")
                .unwrap();
        assert_eq!(&bytes[4 + at..4 + at + 8], &(-2.0f64).to_le_bytes());
    }

    #[test]
    fn layout_is_ros2_cdr_with_alignment_from_the_body() {
        // Header{stamp{sec 1, nanosec 2}, frame_id "ab"}, name ["j"], position [], velocity [],
        // effort [1.5]. Alignment counts from the end of the encapsulation header: the f64 sits at body
        // offset 40 unpadded (counted from the buffer's start, 44, it would have been padded to 48).
        let msg = JointState {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "ab".into(),
            },
            name: vec!["j".into()],
            position: vec![],
            velocity: vec![],
            effort: vec![1.5],
        };
        let mut want = vec![0, 1, 0, 0];
        want.extend([1, 0, 0, 0, 2, 0, 0, 0]); // stamp
        want.extend([3, 0, 0, 0, b'a', b'b', 0, 0]); // "ab\0" + 1 pad
        want.extend([1, 0, 0, 0, 2, 0, 0, 0, b'j', 0, 0, 0]); // ["j"]: count, len 2, "j\0", pad
        want.extend([0, 0, 0, 0, 0, 0, 0, 0]); // position, velocity: empty
        want.extend([1, 0, 0, 0]); // effort count at 36; its f64 at 40
        want.extend(1.5f64.to_le_bytes());
        assert_eq!(encode(&msg), want);
        assert_eq!(decode::<JointState>(&want).unwrap(), msg);
    }

    #[test]
    fn bad_payloads_are_errors_naming_the_type() {
        assert!(matches!(
            decode::<Float64>(&[0, 1]),
            Err(CdrError::TooShort(2))
        ));
        assert!(matches!(
            decode::<Float64>(&[0, 7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
            Err(CdrError::Encapsulation(_))
        ));
        let e = decode::<Float64>(&[0, 1, 0, 0, 1, 2])
            .unwrap_err()
            .to_string();
        assert!(e.contains("std_msgs/msg/Float64"), "{e}");
        // A sequence claiming more elements than the payload holds.
        let mut huge = vec![0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        huge.extend([0xff, 0xff, 0xff, 0x7f]);
        assert!(decode::<JointState>(&huge).is_err());
    }

    #[test]
    fn big_endian_input_is_read() {
        let mut be = vec![0, 0, 0, 0];
        be.extend(12.5f64.to_be_bytes());
        assert_eq!(decode::<Float64>(&be).unwrap().data, 12.5);
    }

    fn text() -> impl Strategy<Value = String> {
        "[a-z_0-9 -]{0,12}"
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn telemetry_round_trips(
            sec in any::<i32>(), nanosec in 0u32..1_000_000_000, axis in text(), index in 0usize..64,
            cycle in any::<u64>(), x in proptest::collection::vec(-1e9f64..1e9, 32), state in text(),
            fault in text(), mode in text(),
        ) {
            let mut next = x.into_iter();
            let line = Telemetry {
                axis: index, name: Some(axis), line_cycle: Some(cycle), t_s: 1.5,
                values: Values::from_fn(|_| next.next().unwrap_or(0.0)),
                state, fault: Some(fault), mode,
            };
            let msg = AxisTelemetry::of(&line, Time { sec, nanosec });
            let bytes = encode(&msg);
            prop_assert_eq!(&bytes[..4], &ENCAPSULATION_LE);
            prop_assert_eq!(decode::<AxisTelemetry>(&bytes).unwrap(), msg);
        }

        #[test]
        fn joint_states_round_trip(
            names in proptest::collection::vec(text(), 0..6),
            effort in proptest::collection::vec(-1e6f64..1e6, 0..6), frame in text(),
        ) {
            let msg = JointState {
                header: Header { stamp: Time { sec: 5, nanosec: 6 }, frame_id: frame },
                position: effort.iter().map(|e| e * 0.5).collect(),
                name: names, velocity: vec![], effort,
            };
            prop_assert_eq!(decode::<JointState>(&encode(&msg)).unwrap(), msg);
        }

        #[test]
        fn status_round_trips(json in text(), n in 0usize..4, cycles in any::<u64>(), connected in any::<bool>()) {
            let msg = Status {
                state: "enabled".into(), cycles, connected, status_json: json,
                axis_names: vec!["a".into(); n], axis_reference_n: vec![1.25; n], commanders: 1,
                ..Status::default()
            };
            prop_assert_eq!(decode::<Status>(&encode(&msg)).unwrap(), msg);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = decode::<JointState>(&bytes);
            let _ = decode::<Status>(&bytes);
            let _ = decode::<Mode>(&bytes);
        }
    }
}
