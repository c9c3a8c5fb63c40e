//! Not real-time. sead's control-socket wire format (docs/control-socket.md), only as much as the bridge
//! speaks. Written here instead of taken from sead's `service::protocol`: depending on the sead crate
//! compiled sead's whole tree a second time under the bridge's features (nalgebra, ethercrab, sead itself:
//! +7 min of release build here), for five small types. What the bridge does not read it forwards as sead
//! wrote it (telemetry lines, the status object), so it cannot drift from sead there; the rest is checked
//! against a running sead by scripts/bridge-tests.sh.

use serde::{Deserialize, Serialize};

/// Largest decimation sead accepts on `subscribe`.
pub const MAX_DECIMATION: u32 = 10_000;
/// The modes sead knows (`ModeKind::name`); sead validates what is sent.
pub const MODES: [&str; 3] = ["tracking", "zero-force", "impedance"];

/// The requests the bridge makes.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "cmd", rename_all = "kebab-case")]
pub enum Request {
    Status {},
    Subscribe {
        decimation: u32,
    },
    /// Every raw frame from now on, one line each (`crate::frames::FrameLine`).
    SubscribeFrames {},
    Mode {
        mode: String,
        /// `impedance` only (sead's default when absent).
        #[serde(skip_serializing_if = "Option::is_none")]
        stiffness_nm_per_deg: Option<f64>,
        /// The axis' name; needed only with several axes.
        #[serde(skip_serializing_if = "Option::is_none")]
        axis: Option<String>,
    },
    Gains(GainKeys),
    Setpoint {
        force_n: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        axis: Option<String>,
    },
    /// Several axes' setpoints in one cycle, by axis name.
    Setpoints {
        axes: std::collections::BTreeMap<String, f64>,
    },
    /// Take or extend the command lease (`ms: 0` releases it).
    Lease {
        ms: u64,
    },
    Enable {},
    Disable {},
    Reset {},
}

/// sead's gain keys (the body of `gains`, and what its reply says the law runs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GainKeys {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wc: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wo: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha0: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ki: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<f64>,
}

/// One reply line.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct Reply {
    pub ok: bool,
    #[serde(default)]
    pub error: Option<String>,
    /// `status`: the object as sead sent it (forwarded whole; the bridge reads `mode`).
    #[serde(default)]
    pub status: Option<serde_json::Map<String, serde_json::Value>>,
    #[serde(default)]
    pub gains: Option<GainKeys>,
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

/// A sample's numbers (the faces that re-encode samples read them; Foxglove's forwards the line).
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
pub struct Values {
    #[serde(default)]
    pub ref_n: f64,
    #[serde(default)]
    pub force_n: f64,
    #[serde(default)]
    pub cmd_nm: f64,
    #[serde(default)]
    pub d_hat: f64,
    #[serde(default)]
    pub alpha_hat: f64,
    /// F̂' (N/s); absent from a sead before it was sent.
    #[serde(default)]
    pub force_rate_hat: f64,
    #[serde(default)]
    pub wake_latency_us: f64,
    #[serde(default)]
    pub compute_us: f64,
}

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
        let cases = [
            (Request::Status {}, r#"{"cmd":"status"}"#),
            (
                Request::Subscribe { decimation: 10 },
                r#"{"cmd":"subscribe","decimation":10}"#,
            ),
            (Request::SubscribeFrames {}, r#"{"cmd":"subscribe-frames"}"#),
            (
                Request::Mode {
                    mode: "zero-force".into(),
                    stiffness_nm_per_deg: None,
                    axis: None,
                },
                r#"{"cmd":"mode","mode":"zero-force"}"#,
            ),
            (
                Request::Setpoint {
                    force_n: 12.5,
                    axis: Some("knee_l".into()),
                },
                r#"{"cmd":"setpoint","force_n":12.5,"axis":"knee_l"}"#,
            ),
            (
                Request::Setpoints {
                    axes: [("hip_l".to_string(), 12.0), ("knee_l".to_string(), -3.5)].into(),
                },
                r#"{"cmd":"setpoints","axes":{"hip_l":12.0,"knee_l":-3.5}}"#,
            ),
            (Request::Lease { ms: 200 }, r#"{"cmd":"lease","ms":200}"#),
            (Request::Enable {}, r#"{"cmd":"enable"}"#),
            (Request::Disable {}, r#"{"cmd":"disable"}"#),
            (Request::Reset {}, r#"{"cmd":"reset"}"#),
            (
                Request::Gains(GainKeys {
                    wc: Some(12.0),
                    ..GainKeys::default()
                }),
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
}
