//! Not real-time. sead's control-socket wire format (docs/control-socket.md): the `sead-wire` crate's
//! types (one definition with sead and seactl; it depends on serde only, so the bridge does not compile
//! sead's tree). What is here is the bridge's own reading of them: a request addressed to an axis, the
//! status object kept as sead wrote it (forwarded whole), and a lenient telemetry line (older seads lack
//! fields) whose values come from the wire crate's one list.

use serde::{Deserialize, Serialize};

pub use sead_wire::{ForAxis, GainKeys, MAX_DECIMATION, MODES, Mode, Request};

/// One reply line; `status` is the object as sead sent it (forwarded whole; the bridge reads `mode` and
/// `gains`).
pub type Reply = sead_wire::Reply<serde_json::Map<String, serde_json::Value>>;

/// A request and, with several axes, the name of the axis it addresses.
#[derive(Clone, Debug, PartialEq)]
pub struct Addressed {
    pub request: Request,
    pub axis: Option<String>,
}

impl From<Request> for Addressed {
    fn from(request: Request) -> Self {
        Self {
            request,
            axis: None,
        }
    }
}

impl Addressed {
    pub fn to(axis: &str, request: Request) -> Self {
        Self {
            request,
            axis: Some(axis.to_string()),
        }
    }
}

impl Serialize for Addressed {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        ForAxis {
            request: &self.request,
            axis: self.axis.as_deref(),
        }
        .serialize(s)
    }
}

/// The mode a status object shows.
pub fn status_mode(status: &serde_json::Map<String, serde_json::Value>) -> Option<&str> {
    status.get("mode").and_then(|m| m.as_str())
}

/// The gains a status object shows axis 0's law running (`gains`; absent from a sead before it reported
/// them, `null` before its loop's first cycle).
pub fn status_gains(status: &serde_json::Map<String, serde_json::Value>) -> Option<GainKeys> {
    status
        .get("gains")
        .and_then(|g| GainKeys::deserialize(g).ok())
}

/// What the bridge reads of a telemetry line (the line itself is forwarded unchanged).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Telemetry {
    /// The axis' index (`axis_index`; sead's `axis` is its name, for people). Lines before the
    /// several-axes protocol carry neither: they are axis 0's.
    #[serde(default, rename = "axis_index")]
    pub axis: usize,
    /// The axis' name (`axis`), absent in lines before the several-axes protocol.
    #[serde(default, rename = "axis")]
    pub name: Option<String>,
    /// The loop's cycle count (`cycle`), absent in lines of a sead before it was sent.
    #[serde(default, rename = "cycle")]
    pub line_cycle: Option<u64>,
    pub t_s: f64,
    #[serde(flatten)]
    pub values: Values,
    pub state: String,
    #[serde(default)]
    pub fault: Option<String>,
    pub mode: String,
}

macro_rules! values {
    (
        first { $($f:ident: $ft:ty, $fu:literal, $fd:literal;)* }
        added { $($a:ident: $at:ty, $au:literal, $ad:literal;)* }
    ) => {
        /// A sample's numbers (the faces that re-encode samples read them; Foxglove's forwards the line):
        /// the wire crate's values, each 0 when a sead did not send it, and the latencies.
        #[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
        pub struct Values {
            $(#[doc = $fd] #[serde(default)] pub $f: $ft,)*
            $(#[doc = $ad] #[serde(default)] pub $a: $at,)*
            #[serde(default)]
            pub wake_latency_us: f64,
            #[serde(default)]
            pub compute_us: f64,
        }

        impl Values {
            /// Every value from `f(name)`, latencies included (tests build samples with it).
            pub fn from_fn(mut f: impl FnMut(&str) -> f64) -> Self {
                Self {
                    $($f: f(stringify!($f)),)*
                    $($a: f(stringify!($a)),)*
                    wake_latency_us: f("wake_latency_us"),
                    compute_us: f("compute_us"),
                }
            }
        }
    };
}

sead_wire::telemetry_values!(values);

impl Telemetry {
    /// The loop's cycle count: the line's own, else (an older sead) `t_s` at 1 ms a cycle, which a
    /// missed period moves on without a cycle.
    pub fn cycle(&self) -> u64 {
        self.line_cycle
            .unwrap_or_else(|| (self.t_s * 1e3).round().max(0.0) as u64)
    }

    /// The axis' name, or `axis<index>` for lines without one.
    pub fn axis_name(&self) -> String {
        self.name
            .clone()
            .unwrap_or_else(|| format!("axis{}", self.axis))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_written_as_sead_reads_them() {
        let cases: [(Addressed, &str); 11] = [
            (Request::Status {}.into(), r#"{"cmd":"status"}"#),
            (
                Request::Subscribe { decimation: 10 }.into(),
                r#"{"cmd":"subscribe","decimation":10}"#,
            ),
            (
                Request::SubscribeFrames {}.into(),
                r#"{"cmd":"subscribe-frames"}"#,
            ),
            (
                Request::Mode {
                    mode: Mode::ZeroForce,
                    stiffness_nm_per_deg: None,
                }
                .into(),
                r#"{"cmd":"mode","mode":"zero-force"}"#,
            ),
            (
                Addressed::to("knee_l", Request::Setpoint { force_n: 12.5 }),
                r#"{"cmd":"setpoint","force_n":12.5,"axis":"knee_l"}"#,
            ),
            (
                Request::Setpoints {
                    axes: [("hip_l".to_string(), 12.0), ("knee_l".to_string(), -3.5)].into(),
                }
                .into(),
                r#"{"cmd":"setpoints","axes":{"hip_l":12.0,"knee_l":-3.5}}"#,
            ),
            (
                Request::Lease { ms: Some(200) }.into(),
                r#"{"cmd":"lease","ms":200}"#,
            ),
            (Request::Enable {}.into(), r#"{"cmd":"enable"}"#),
            (Request::Disable {}.into(), r#"{"cmd":"disable"}"#),
            (Request::Reset {}.into(), r#"{"cmd":"reset"}"#),
            (
                Request::Gains(GainKeys {
                    wc: Some(12.0),
                    ..GainKeys::default()
                })
                .into(),
                r#"{"cmd":"gains","wc":12.0}"#,
            ),
        ];
        for (req, line) in cases {
            assert_eq!(serde_json::to_string(&req).unwrap(), line);
        }
    }

    #[test]
    fn replies_and_lines_as_sead_writes_them() {
        let r: Reply = serde_json::from_str(
            r#"{"ok":true,"gains":{"wc":12.0,"wo":240.0,"alpha0":1000000.0}}"#,
        )
        .unwrap();
        assert_eq!(r.gains.unwrap().wo, Some(240.0));
        let r: Reply = serde_json::from_str(r#"{"ok":false,"error":"busy"}"#).unwrap();
        assert_eq!((r.ok, r.error.as_deref()), (false, Some("busy")));
        let r: Reply =
            serde_json::from_str(r#"{"ok":true,"status":{"state":"enabled","mode":"impedance"}}"#)
                .unwrap();
        assert_eq!(status_mode(r.status.as_ref().unwrap()), Some("impedance"));

        let base = r#""t_s":1.5,"ref_n":2.0,"force_n":1.9,"cmd_nm":0.01,"d_hat":0.1,"alpha_hat":1e6,"state":"enabled","fault":null,"mode":"tracking","wake_latency_us":40.0,"compute_us":9.0"#;
        let t: Telemetry = serde_json::from_str(&format!("{{{base}}}")).unwrap();
        assert_eq!((t.axis, t.t_s, t.state.as_str()), (0, 1.5, "enabled"));
        let t: Telemetry =
            serde_json::from_str(&format!("{{\"axis\":\"knee_l\",\"axis_index\":3,{base}}}"))
                .unwrap();
        assert_eq!((t.axis, t.axis_name().as_str()), (3, "knee_l"));
        assert_eq!((t.values.force_n, t.values.compute_us), (1.9, 9.0));
        assert_eq!(t.cycle(), 1500);
        let t: Telemetry = serde_json::from_str(&format!("{{\"cycle\":1497,{base}}}")).unwrap();
        assert_eq!(t.cycle(), 1497, "the line's own cycle, not t_s's");
        assert!(serde_json::from_str::<Telemetry>(r#"{"t_s":1}"#).is_err());
    }

    /// Every telemetry line sead wrote (tests/data/wire) reads, with the values the line has.
    #[test]
    fn seads_lines_read_with_every_value() {
        let exchange = include_str!("../../tests/data/wire/socket_exchange.jsonl");
        let lines: Vec<String> = exchange
            .lines()
            .filter_map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                v["req"]
                    .is_null()
                    .then(|| v["reply"].as_str().unwrap().to_string())
            })
            .collect();
        assert_eq!(lines.len(), 3);
        for line in lines {
            let t: Telemetry = serde_json::from_str(&line).unwrap();
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            // Each value (by its name in the wire list) is the number the line has, to the bit; one the
            // line does not have (a value added since it was recorded) reads as 0.
            let want = Values::from_fn(|name| v.get(name).map_or(0.0, |x| x.as_f64().unwrap()));
            assert_eq!(t.values, want);
            assert_eq!(Some(t.cycle()), v["cycle"].as_u64());
        }
    }
}
