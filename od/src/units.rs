//! The device's torque scale. CiA 402: 0x6071 (target torque) and 0x6077 (actual torque) are in per
//! mille of the motor rated torque 0x6076, which CiA 402 gives in mNm. Devices deviate: the rules below
//! say which one applied, so the axis config and the plan can state it.

use crate::model::{ObjectDictionary, ValueSel};

/// maxon's vendor id (CiA-assigned).
const MAXON: u32 = 0xFB;

/// ETG.1004 / CiA 303-2 unit code of newton metre (unit byte, bits 16..23).
const UNIT_NM: u32 = 0x56;

#[derive(Debug, Clone, PartialEq)]
pub enum TorqueScaleSource {
    /// 0x6076 in CiA 402's unit, mNm.
    RatedTorqueCia402 { value: u64 },
    /// 0x6076 with the unit the description gives for it (ESI `Unit`, newton metre with a prefix).
    RatedTorqueWithUnit { value: u64, unit_code: u32 },
    /// Vendor rule, maxon EPOS4: its firmware keeps 0x6076 in µNm, not mNm. Where 0x3001 motor data are
    /// there, `motor_data_agrees` tells whether 0x3001:01 (mA) × 0x3001:05 (µNm/A) / 1000 matches.
    RatedTorqueMaxonMicroNm {
        value: u64,
        motor_data_agrees: Option<bool>,
    },
    /// Vendor rule, maxon EPOS4: 0x6076 is 0 or missing, the rated torque is nominal current 0x3001:01
    /// (mA) × torque constant 0x3001:05 (µNm/A).
    MaxonMotorData {
        nominal_current_ma: u64,
        torque_constant_unm_per_a: u64,
    },
    /// No rated torque in the description: 0x6071/0x6077 are relative to a rating the file does not
    /// give (e.g. rated current on drives without 0x6076). The caller must state the scale.
    NotGiven(NotGivenReason),
    /// Stated by the caller (axis config), not read from the description.
    Stated,
    /// Rated current × a torque constant stated by the caller.
    StatedTorqueConstant { nm_per_a: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotGivenReason {
    /// 0x6076 is not in the dictionary.
    Absent,
    /// 0x6076 is there without a value (to be read from the drive).
    NoValue,
    /// 0x6076 is 0 (to be written before torque modes make sense).
    Zero,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TorqueScale {
    pub source: TorqueScaleSource,
    /// Motor rated torque in Nm, where known.
    pub rated_torque_nm: Option<f64>,
    /// CiA 402 motor rated current 0x6075 in mA, where the description gives a non-zero value: with a
    /// torque constant the caller knows, [`TorqueScale::from_torque_constant`] turns it into a scale.
    pub rated_current_ma: Option<u64>,
}

impl TorqueScale {
    /// Nm per unit of 0x6071/0x6077: per mille of the rated torque (CiA 402).
    pub fn nm_per_unit(&self) -> Option<f64> {
        self.rated_torque_nm.map(|t| t / 1000.0)
    }

    /// A scale the axis config states (for devices whose description gives none).
    pub fn stated(rated_torque_nm: f64) -> TorqueScale {
        TorqueScale {
            source: TorqueScaleSource::Stated,
            rated_torque_nm: Some(rated_torque_nm),
            rated_current_ma: None,
        }
    }

    /// Rated current (mA) × a torque constant the caller states (Nm/A): for drives whose torque values
    /// are relative to the rated current.
    pub fn from_torque_constant(rated_current_ma: u64, nm_per_a: f64) -> TorqueScale {
        TorqueScale {
            source: TorqueScaleSource::StatedTorqueConstant { nm_per_a },
            rated_torque_nm: Some(rated_current_ma as f64 * 1e-3 * nm_per_a),
            rated_current_ma: Some(rated_current_ma),
        }
    }
}

impl std::fmt::Display for TorqueScaleSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TorqueScaleSource::RatedTorqueCia402 { value } => {
                write!(f, "0x6076 = {value} mNm (CiA 402 unit)")
            }
            TorqueScaleSource::RatedTorqueWithUnit { value, unit_code } => {
                write!(
                    f,
                    "0x6076 = {value} in unit code 0x{unit_code:08X} (newton metre with prefix)"
                )
            }
            TorqueScaleSource::RatedTorqueMaxonMicroNm {
                value,
                motor_data_agrees,
            } => write!(
                f,
                "0x6076 = {value} µNm (vendor rule maxon EPOS4; 0x3001:01 × 0x3001:05 {})",
                match motor_data_agrees {
                    Some(true) => "agrees",
                    Some(false) => "DISAGREES",
                    None => "not given",
                }
            ),
            TorqueScaleSource::MaxonMotorData {
                nominal_current_ma,
                torque_constant_unm_per_a,
            } => write!(
                f,
                "0x3001:01 = {nominal_current_ma} mA × 0x3001:05 = {torque_constant_unm_per_a} µNm/A (vendor rule maxon EPOS4)"
            ),
            TorqueScaleSource::NotGiven(r) => write!(
                f,
                "not given ({}): the axis config must state it",
                match r {
                    NotGivenReason::Absent => "no 0x6076",
                    NotGivenReason::NoValue => "0x6076 has no value",
                    NotGivenReason::Zero => "0x6076 is 0",
                }
            ),
            TorqueScaleSource::Stated => write!(f, "stated by the axis config"),
            TorqueScaleSource::StatedTorqueConstant { nm_per_a } => {
                write!(
                    f,
                    "rated current × torque constant {nm_per_a} Nm/A stated by the axis config"
                )
            }
        }
    }
}

fn maxon_motor_data(od: &ObjectDictionary, sel: ValueSel) -> Option<(u64, u64)> {
    let i = od.uint(0x3001, 1, sel)?;
    let k = od.uint(0x3001, 5, sel)?;
    (i > 0 && k > 0).then_some((i, k))
}

/// The torque scale of a device from its dictionary (defaults, or a DCF's commissioned values).
pub fn torque_scale(od: &ObjectDictionary, sel: ValueSel) -> TorqueScale {
    let mut t = scale_of(od, sel);
    t.rated_current_ma = od.uint(0x6075, 0, sel).filter(|c| *c > 0);
    t
}

fn scale_of(od: &ObjectDictionary, sel: ValueSel) -> TorqueScale {
    let maxon = od.identity.vendor_id == Some(MAXON);
    let Some(sub) = od.sub(0x6076, 0) else {
        return not_given(NotGivenReason::Absent);
    };
    let value = od.uint(0x6076, 0, sel);
    if maxon {
        let md = maxon_motor_data(od, sel);
        match (value, md) {
            (Some(v), _) if v > 0 => {
                let agrees = md.map(|(i, k)| {
                    i.checked_mul(k)
                        .is_some_and(|p| (p / 1000).abs_diff(v) <= 1)
                });
                return TorqueScale {
                    source: TorqueScaleSource::RatedTorqueMaxonMicroNm {
                        value: v,
                        motor_data_agrees: agrees,
                    },
                    rated_torque_nm: Some(v as f64 * 1e-6),
                    rated_current_ma: None,
                };
            }
            (_, Some((i, k))) => {
                return TorqueScale {
                    source: TorqueScaleSource::MaxonMotorData {
                        nominal_current_ma: i,
                        torque_constant_unm_per_a: k,
                    },
                    rated_torque_nm: Some(i as f64 * 1e-3 * k as f64 * 1e-6),
                    rated_current_ma: None,
                };
            }
            _ => {}
        }
    }
    match value {
        None => not_given(NotGivenReason::NoValue),
        Some(0) => not_given(NotGivenReason::Zero),
        Some(v) => match sub.unit.filter(|u| (u >> 16) & 0xFF == UNIT_NM) {
            Some(unit_code) => {
                // The prefix byte (bits 24..31) is a signed power of ten: 0xFD is milli.
                let exp = i32::from((unit_code >> 24) as u8 as i8);
                TorqueScale {
                    source: TorqueScaleSource::RatedTorqueWithUnit {
                        value: v,
                        unit_code,
                    },
                    rated_torque_nm: Some(v as f64 * 10f64.powi(exp)),
                    rated_current_ma: None,
                }
            }
            None => TorqueScale {
                source: TorqueScaleSource::RatedTorqueCia402 { value: v },
                rated_torque_nm: Some(v as f64 * 1e-3),
                rated_current_ma: None,
            },
        },
    }
}

fn not_given(r: NotGivenReason) -> TorqueScale {
    TorqueScale {
        source: TorqueScaleSource::NotGiven(r),
        rated_torque_nm: None,
        rated_current_ma: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Access, DataType, Object, ObjectKind, SubObject, Value};
    use std::collections::BTreeMap;

    fn var(od: &mut ObjectDictionary, index: u16, sub: u8, default: Option<u64>, pv: Option<u64>) {
        let obj = od.objects.entry(index).or_insert_with(|| Object {
            index,
            name: format!("{index:04X}"),
            kind: if sub == 0 {
                ObjectKind::Var
            } else {
                ObjectKind::Record
            },
            subs: BTreeMap::new(),
            obj_flags: 0,
        });
        let mut s = SubObject::new("x", DataType::Unsigned32, Access::Rw);
        s.default = default.map(Value::Unsigned);
        s.parameter = pv.map(Value::Unsigned);
        obj.subs.insert(sub, s);
    }

    #[test]
    fn cia402_rated_torque_is_mnm() {
        let mut od = ObjectDictionary::default();
        var(&mut od, 0x6076, 0, Some(1000), None);
        let s = torque_scale(&od, ValueSel::Default);
        assert_eq!(
            s.source,
            TorqueScaleSource::RatedTorqueCia402 { value: 1000 }
        );
        assert_eq!(s.nm_per_unit(), Some(0.001));
    }

    #[test]
    fn unit_code_gives_the_prefix() {
        let mut od = ObjectDictionary::default();
        var(&mut od, 0x6076, 0, Some(2500), None);
        if let Some(s) = od.objects.get_mut(&0x6076).and_then(|o| o.subs.get_mut(&0)) {
            s.unit = Some(0xFA56_0000); // micro newton metre
        }
        let s = torque_scale(&od, ValueSel::Default);
        assert!(matches!(
            s.source,
            TorqueScaleSource::RatedTorqueWithUnit { .. }
        ));
        let nm = s.rated_torque_nm.unwrap_or(0.0);
        assert!((nm - 0.0025).abs() < 1e-12, "{nm}");
    }

    #[test]
    fn absent_zero_and_missing_values_are_not_guessed() {
        let od = ObjectDictionary::default();
        assert_eq!(
            torque_scale(&od, ValueSel::Default).source,
            TorqueScaleSource::NotGiven(NotGivenReason::Absent)
        );
        let mut od = ObjectDictionary::default();
        var(&mut od, 0x6076, 0, None, None);
        assert_eq!(
            torque_scale(&od, ValueSel::Default).source,
            TorqueScaleSource::NotGiven(NotGivenReason::NoValue)
        );
        var(&mut od, 0x6076, 0, Some(0), None);
        let s = torque_scale(&od, ValueSel::Default);
        assert_eq!(s.source, TorqueScaleSource::NotGiven(NotGivenReason::Zero));
        assert_eq!(s.nm_per_unit(), None);
    }

    #[test]
    fn maxon_rule_reads_micro_nm_and_checks_motor_data() {
        let mut od = ObjectDictionary::default();
        od.identity.vendor_id = Some(MAXON);
        var(&mut od, 0x6076, 0, Some(0), Some(512_871));
        var(&mut od, 0x3001, 1, Some(15_000), Some(4760));
        var(&mut od, 0x3001, 5, Some(0), Some(107_746));
        let s = torque_scale(&od, ValueSel::Commissioned);
        assert_eq!(
            s.source,
            TorqueScaleSource::RatedTorqueMaxonMicroNm {
                value: 512_871,
                motor_data_agrees: Some(true)
            }
        );
        let per_unit = s.nm_per_unit().unwrap_or(0.0);
        assert!((per_unit - 0.000_512_871).abs() < 1e-12);
        // Defaults: 0x6076 = 0 and torque constant 0, nothing to go by.
        assert_eq!(
            torque_scale(&od, ValueSel::Default).source,
            TorqueScaleSource::NotGiven(NotGivenReason::Zero)
        );
        // 0x6076 zero but motor data set: the product.
        var(&mut od, 0x6076, 0, Some(0), Some(0));
        let s = torque_scale(&od, ValueSel::Commissioned);
        assert!(matches!(
            s.source,
            TorqueScaleSource::MaxonMotorData {
                nominal_current_ma: 4760,
                ..
            }
        ));
        assert!((s.rated_torque_nm.unwrap_or(0.0) - 0.512_871).abs() < 1e-6);
    }

    #[test]
    fn rated_current_is_carried_for_a_stated_torque_constant() {
        let mut od = ObjectDictionary::default();
        var(&mut od, 0x6075, 0, Some(4760), None);
        let s = torque_scale(&od, ValueSel::Default);
        assert_eq!(
            (s.source.clone(), s.rated_current_ma),
            (
                TorqueScaleSource::NotGiven(NotGivenReason::Absent),
                Some(4760)
            )
        );
        let c = TorqueScale::from_torque_constant(4760, 0.107_746);
        assert!((c.nm_per_unit().unwrap_or(0.0) - 0.000_512_871).abs() < 1e-9);
        assert!(s.source.to_string().contains("must state"));
    }

    #[test]
    fn the_same_numbers_from_another_vendor_are_mnm() {
        let mut od = ObjectDictionary::default();
        od.identity.vendor_id = Some(0x9A);
        var(&mut od, 0x6076, 0, Some(512_871), None);
        assert_eq!(
            torque_scale(&od, ValueSel::Default).rated_torque_nm,
            Some(512.871)
        );
    }
}
