//! Not real-time. The parameters a face shows and may set: `mode` (a mode's name) and `gains.<key>` (sead's
//! gain keys). Pure: Foxglove parameters ↔ sead's `mode` / `gains` requests; ranges are sead's to check.

use crate::face::Status;
use crate::wire::{GainKeys, MODES, Mode, Reply, Request, status_gains, status_mode};
use foxglove::websocket::{Parameter, ParameterValue};

pub const MODE: &str = "mode";
/// The gain parameters, in sead's key order.
pub const GAINS: [&str; 6] = [
    "gains.wc",
    "gains.wo",
    "gains.alpha0",
    "gains.kp",
    "gains.ki",
    "gains.kd",
];
pub const READ_ONLY: &str =
    "sead-bridge: parameters are read-only here ([foxglove] allow_set = false)";

fn gain_slot<'a>(g: &'a mut GainKeys, name: &str) -> Option<&'a mut Option<f64>> {
    Some(match name {
        "gains.wc" => &mut g.wc,
        "gains.wo" => &mut g.wo,
        "gains.alpha0" => &mut g.alpha0,
        "gains.kp" => &mut g.kp,
        "gains.ki" => &mut g.ki,
        "gains.kd" => &mut g.kd,
        _ => return None,
    })
}

/// What the bridge knows sead runs: the mode and the gains from `status` (so they are known from the first
/// poll on), and what sead's replies to `mode` / `gains` say runs after a set (until the next poll).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Known {
    pub mode: Option<String>,
    pub gains: GainKeys,
}

impl Known {
    /// The known values of `names` (all when empty); unknown ones are left out.
    pub fn parameters(&self, names: &[String]) -> Vec<Parameter> {
        let all: Vec<String>;
        let names = if names.is_empty() {
            all = std::iter::once(MODE)
                .chain(GAINS)
                .map(String::from)
                .collect();
            &all
        } else {
            names
        };
        let mut gains = self.gains;
        names
            .iter()
            .filter_map(|n| {
                if n == MODE {
                    return self
                        .mode
                        .as_ref()
                        .map(|m| Parameter::string(MODE, m.clone()));
                }
                let v = (*gain_slot(&mut gains, n)?)?;
                Some(Parameter::float64(n.clone(), v))
            })
            .collect()
    }

    /// Take in what an accepted request now runs.
    pub fn learn(&mut self, req: &Request, reply: &Reply) {
        match req {
            Request::Gains(_) => {
                if let Some(g) = reply.gains {
                    self.gains = g;
                }
            }
            Request::Mode { mode, .. } => self.mode = Some(mode.name().to_string()),
            _ => {}
        }
    }

    /// Take in the mode and the gains `status` shows; the names of the parameters that changed.
    pub fn learn_status(&mut self, status: &Status) -> Vec<String> {
        let mut changed = Vec::new();
        if let Some(mode) = status_mode(status)
            && self.mode.as_deref() != Some(mode)
        {
            self.mode = Some(mode.to_string());
            changed.push(MODE.to_string());
        }
        if let Some(mut gains) = status_gains(status) {
            let mut old = self.gains;
            for name in GAINS {
                // Both exist: `GAINS` is what `gain_slot` maps.
                if let (Some(new), Some(was)) =
                    (gain_slot(&mut gains, name), gain_slot(&mut old, name))
                    && new != was
                {
                    changed.push(name.to_string());
                }
            }
            self.gains = gains;
        }
        changed
    }
}

/// A client's set, as sead requests.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamRequest {
    pub mode: Option<Mode>,
    pub gains: GainKeys,
    names: Vec<String>,
}

impl ParamRequest {
    /// The requests to send, each with the parameter names it sets.
    pub fn requests(&self) -> Vec<(Request, Vec<String>)> {
        let mut out = Vec::new();
        if self.gains != GainKeys::default() {
            let names = self.names.iter().filter(|n| *n != MODE).cloned().collect();
            out.push((Request::Gains(self.gains), names));
        }
        if let Some(mode) = &self.mode {
            out.push((
                Request::Mode {
                    mode: *mode,
                    stiffness_nm_per_deg: None,
                },
                vec![MODE.to_string()],
            ));
        }
        out
    }

    pub fn names(&self) -> Vec<String> {
        self.names.clone()
    }
}

/// Read a client's `setParameters` (names and types only; sead checks values against its limits).
pub fn parse_set(parameters: &[Parameter]) -> Result<ParamRequest, String> {
    let mut req = ParamRequest::default();
    for p in parameters {
        let name = p.name.as_str();
        let value = p.value.as_ref();
        if name == MODE {
            let Some(ParameterValue::String(m)) = value else {
                return Err(format!(
                    "sead-bridge: {MODE} must be a string, got {value:?}"
                ));
            };
            let Some(mode) = Mode::from_name(m) else {
                return Err(format!(
                    "sead-bridge: mode {m:?} is not one of {}",
                    MODES.join(", ")
                ));
            };
            req.mode = Some(mode);
        } else if let Some(slot) = gain_slot(&mut req.gains, name) {
            *slot = Some(match value {
                Some(ParameterValue::Float64(v)) => *v,
                Some(ParameterValue::Integer(v)) => *v as f64,
                other => {
                    return Err(format!(
                        "sead-bridge: {name} must be a number, got {other:?}"
                    ));
                }
            });
        } else {
            return Err(format!(
                "sead-bridge: unknown parameter {name:?} (known: {MODE}, {})",
                GAINS.join(", ")
            ));
        }
        req.names.push(name.to_string());
    }
    Ok(req)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_becomes_one_gains_and_one_mode_request() {
        let req = parse_set(&[
            Parameter::float64("gains.wc", 15.0),
            Parameter::integer("gains.wo", 300),
            Parameter::string("mode", "zero-force"),
        ])
        .unwrap();
        let r = req.requests();
        assert_eq!(r.len(), 2);
        assert_eq!(
            serde_json::to_string(&r[0].0).unwrap(),
            r#"{"cmd":"gains","wc":15.0,"wo":300.0}"#
        );
        assert_eq!(r[0].1, ["gains.wc", "gains.wo"]);
        assert_eq!(
            serde_json::to_string(&r[1].0).unwrap(),
            r#"{"cmd":"mode","mode":"zero-force"}"#
        );
    }

    #[test]
    fn names_and_types_the_bridge_cannot_map_are_refused_naming_them() {
        for (p, needle) in [
            (Parameter::float64("gains.zz", 1.0), "gains.zz"),
            (
                Parameter::string("gains.wc", "fast"),
                "gains.wc must be a number",
            ),
            (Parameter::float64("mode", 1.0), "mode must be a string"),
            (Parameter::string("mode", "sprint"), "\"sprint\""),
        ] {
            let err = parse_set(&[p]).unwrap_err();
            assert!(err.contains(needle), "{err}");
        }
    }

    #[test]
    fn known_values_come_from_replies_and_status() {
        let mut k = Known::default();
        assert!(k.parameters(&[]).is_empty(), "nothing known yet");
        let mut status = Status::new();
        assert!(
            k.learn_status(&status).is_empty(),
            "a status without a mode changes nothing"
        );
        status.insert("mode".into(), "tracking".into());
        assert_eq!(k.learn_status(&status), ["mode"]);
        assert!(k.learn_status(&status).is_empty());
        status.insert("mode".into(), "impedance".into());
        assert_eq!(k.learn_status(&status), ["mode"]);
        let ran = GainKeys {
            wc: Some(15.0),
            wo: Some(240.0),
            alpha0: Some(1e6),
            ..GainKeys::default()
        };
        k.learn(
            &Request::Gains(GainKeys::default()),
            &Reply {
                ok: true,
                gains: Some(ran),
                ..Reply::default()
            },
        );
        let names: Vec<String> = k.parameters(&[]).iter().map(|p| p.name.clone()).collect();
        assert_eq!(names, ["mode", "gains.wc", "gains.wo", "gains.alpha0"]);
        let wc = k.parameters(&["gains.wc".into()]);
        assert_eq!(wc, [Parameter::float64("gains.wc", 15.0)]);
    }

    /// A status as sead writes it (`{"cmd":"status"}`'s reply object), with `gains` for EESO-MFFC.
    fn status_with(gains: &str) -> Status {
        let line = format!(
            r#"{{"ok":true,"status":{{"state":"enabled","fault":null,"mode":"tracking","cycles":5,"gains":{gains},"axes":[]}}}}"#
        );
        serde_json::from_str::<Reply>(&line)
            .unwrap()
            .status
            .unwrap()
    }

    #[test]
    fn the_gains_are_known_from_status_before_any_set() {
        let mut k = Known::default();
        let changed = k.learn_status(&status_with(r#"{"wc":10.0,"wo":200.0,"alpha0":1000000.0}"#));
        assert_eq!(changed, ["mode", "gains.wc", "gains.wo", "gains.alpha0"]);
        assert_eq!(
            k.parameters(&[]),
            [
                Parameter::string("mode", "tracking"),
                Parameter::float64("gains.wc", 10.0),
                Parameter::float64("gains.wo", 200.0),
                Parameter::float64("gains.alpha0", 1e6),
            ]
        );
        // A retune elsewhere (another client, SIGHUP): the next poll says so, only what changed.
        let changed = k.learn_status(&status_with(r#"{"wc":14.0,"wo":200.0,"alpha0":1000000.0}"#));
        assert_eq!(changed, ["gains.wc"]);
        assert_eq!(
            k.parameters(&["gains.wc".into()]),
            [Parameter::float64("gains.wc", 14.0)]
        );
        // SIGHUP switched the law: its keys replace the old ones.
        let changed = k.learn_status(&status_with(r#"{"kp":0.002,"ki":0.01,"kd":0.0001}"#));
        assert_eq!(
            changed,
            [
                "gains.wc",
                "gains.wo",
                "gains.alpha0",
                "gains.kp",
                "gains.ki",
                "gains.kd"
            ]
        );
        let names: Vec<String> = k.parameters(&[]).iter().map(|p| p.name.clone()).collect();
        assert_eq!(names, ["mode", "gains.kp", "gains.ki", "gains.kd"]);
        // A status of a sead before it reported gains (or before its first cycle) keeps what is known.
        assert!(k.learn_status(&status_with("null")).is_empty());
        assert_eq!(k.gains.kp, Some(0.002));
    }
}
