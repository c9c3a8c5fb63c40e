//! Service side. The checker: the TOML tables as written (`file`) validated into `Settings`, one key at a
//! time, each refusal pointing at its line. The tables of their own (`axes`, `buses`, `ethercat`,
//! `simulator`) add their methods to the same `Checker`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::settings::{
    AxisSettings, BusSettings, DEFAULT_MAX_CLIENTS, DriveSettings, MasterLoss, SensorSettings,
    Settings, SocketSettings, TelemetrySettings,
};
use super::{
    ActuatorSettings, ConfigError, DEFAULT_JOINT_MARGIN_RAD, DEFAULT_JOINT_WALL_NM_PER_RAD,
    FaultPolicy, GroupSettings, JointRange, Limits, LoopSettings, OverrunPolicy, PeerFaultReaction,
    ReferenceSettings, SensorChecks, file, locate,
};
use crate::control::gains::{BANDWIDTH_NYQUIST_CAP, GainRanges};
use crate::control::{ControllerKind, Gains};
use crate::io::can::frame::STD_ID_MAX;
use crate::io::sensor::{Linear, SHIPPED_DBC, SensorLayout, SensorScaling};
use crate::rt::lease::{Fallback, MAX_LEASE_MS, MIN_LEASE_MS};

impl Settings {
    /// Read and validate a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = read(path)?;
        Checker {
            text: &text,
            dir: path.parent(),
            axis: None,
        }
        .parse()
    }

    /// Parse and validate TOML text; a relative `sensor.dbc` is taken from the working directory.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        Checker {
            text,
            dir: None,
            axis: None,
        }
        .parse()
    }
}

/// Validation with access to the source text, to point at the offending line.
pub(super) struct Checker<'a> {
    pub(super) text: &'a str,
    /// Folder of the config file, against which a relative DBC path is resolved.
    pub(super) dir: Option<&'a Path>,
    /// The `[[axis]]` being validated (its index in the file), to point at its own lines first.
    pub(super) axis: Option<usize>,
}

impl Checker<'_> {
    fn parse(&self) -> Result<Settings, ConfigError> {
        let raw: file::File = toml::from_str(self.text).map_err(|e| ConfigError::Syntax {
            line: e.span().map(|s| locate::line_of_offset(self.text, s.start)),
            message: e.message().to_string(),
        })?;
        self.axes(raw)
    }

    pub(super) fn invalid(
        &self,
        key: &'static str,
        value: impl ToString,
        problem: impl Into<String>,
    ) -> ConfigError {
        ConfigError::Invalid {
            key,
            value: value.to_string(),
            problem: problem.into(),
            line: self.line_of(key),
        }
    }

    /// The line of `key`: in the current `[[axis]]` where it sets it, else in the top-level table.
    pub(super) fn line_of(&self, key: &str) -> Option<usize> {
        self.axis
            .and_then(|i| locate::line_of_axis_key(self.text, i, key))
            .or_else(|| locate::line_of_key(self.text, key))
    }

    pub(super) fn positive(&self, key: &'static str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "must be a finite number greater than 0"))
        }
    }

    pub(super) fn count(
        &self,
        key: &'static str,
        v: i64,
        min: i64,
        max: i64,
    ) -> Result<u32, ConfigError> {
        if (min..=max).contains(&v) {
            u32::try_from(v).map_err(|_| self.invalid(key, v, "out of range"))
        } else {
            Err(self.invalid(key, v, format!("must be an integer from {min} to {max}")))
        }
    }

    /// The loop, socket, telemetry, bus and group: what every axis shares.
    pub(super) fn settings(
        &self,
        f: &file::File,
        axes: Vec<AxisSettings>,
    ) -> Result<Settings, ConfigError> {
        let cycle = self.cycle(&f.cycle)?;
        let buses = self.buses(f, &cycle)?;
        let simulator = self.simulator(f.simulator.as_ref(), &buses[0].transport, &axes)?;
        Ok(Settings {
            simulator,
            bus: buses[0].transport.clone(),
            bitrate: buses[0].bitrate,
            buses,
            axes,
            group: self.group(f.group.as_ref())?,
            cycle,
            socket: self.socket(&f.socket)?,
            telemetry: TelemetrySettings {
                queue_len: self.count("telemetry.queue_len", f.telemetry.queue_len, 16, 1 << 20)?
                    as usize,
                status_line: f.telemetry.status_line,
            },
        })
    }

    /// One axis from a whole file (the top-level tables, or an `[[axis]]` merged over them).
    pub(super) fn axis_settings(
        &self,
        f: &file::File,
        name: String,
    ) -> Result<AxisSettings, ConfigError> {
        let cycle = self.cycle(&f.cycle)?;
        let limits = self.limits(&f.limits, cycle.period)?;
        let k_l = self.positive(
            "actuator.spring_stiffness_n_per_m",
            f.actuator.spring_stiffness_n_per_m,
        )?;
        let sensor = self.sensor(&f.sensor, k_l)?;
        if limits.force_n >= sensor.checks.force_range_n {
            return Err(self.invalid(
                "limits.force_n",
                limits.force_n,
                format!(
                    "must be below the force the spring potentiometer can report ({:.1} N): the sensor could not see the limit",
                    sensor.checks.force_range_n
                ),
            ));
        }
        let drive = self.drive(&f.drive, cycle.period, &limits)?;
        if sensor.params.can_id == 0x700 + u32::from(drive.master_node_id) {
            return Err(self.invalid(
                "drive.master_node_id",
                drive.master_node_id,
                format!(
                    "its heartbeat 0x{:03X} is the sensor frame's id (sensor.frame_id)",
                    0x700 + u32::from(drive.master_node_id)
                ),
            ));
        }
        Ok(AxisSettings {
            name,
            bus: 0,
            drive,
            sensor,
            actuator: ActuatorSettings {
                spring_stiffness_n_per_m: k_l,
                screw_lead_m: self.positive("actuator.screw_lead_m", f.actuator.screw_lead_m)?,
                joint_radius_m: self
                    .positive("actuator.joint_radius_m", f.actuator.joint_radius_m)?,
            },
            limits,
            controller: self.controller(&f.controller, &limits)?,
            reference: self.reference(&f.reference, &limits)?,
        })
    }

    fn group(&self, g: Option<&file::Group>) -> Result<GroupSettings, ConfigError> {
        let d = GroupSettings::default();
        let Some(g) = g else { return Ok(d) };
        Ok(GroupSettings {
            fault_policy: match g.fault_policy.as_deref() {
                None | Some("all") => FaultPolicy::All,
                Some("per-axis") => FaultPolicy::PerAxis,
                Some(other) => {
                    return Err(self.invalid(
                        "group.fault_policy",
                        other,
                        "must be \"all\" or \"per-axis\"",
                    ));
                }
            },
            on_peer_fault: match g.on_peer_fault.as_deref() {
                None | Some("zero-torque") => PeerFaultReaction::ZeroTorque,
                Some("zero-force") => PeerFaultReaction::ZeroForce,
                Some("hold") => PeerFaultReaction::Hold,
                Some(other) => {
                    return Err(self.invalid(
                        "group.on_peer_fault",
                        other,
                        "must be \"zero-torque\", \"zero-force\" or \"hold\"",
                    ));
                }
            },
            hold_stiffness_nm_per_rad: self.positive(
                "group.hold_stiffness_nm_per_rad",
                g.hold_stiffness_nm_per_rad
                    .unwrap_or(d.hold_stiffness_nm_per_rad),
            )?,
        })
    }

    pub(super) fn bus(&self, b: &file::Bus) -> Result<BusSettings, ConfigError> {
        match b.kind.as_str() {
            "sim" => Ok(BusSettings::Sim {
                seed: b.seed.unwrap_or(1),
            }),
            "socketcan" => match &b.iface {
                Some(i)
                    if !i.is_empty() && i.len() < 16 && i.bytes().all(|c| c.is_ascii_graphic()) =>
                {
                    Ok(BusSettings::SocketCan { iface: i.clone() })
                }
                Some(i) => Err(self.invalid(
                    "bus.iface",
                    i,
                    "must be an interface name of 1 to 15 characters",
                )),
                None => Err(self.invalid(
                    "bus.iface",
                    "(missing)",
                    "is required when bus.kind = \"socketcan\"",
                )),
            },
            other => Err(self.invalid(
                "bus.kind",
                other,
                "must be \"sim\", \"socketcan\" or \"ethercat\"",
            )),
        }
    }

    fn drive(
        &self,
        d: &file::Drive,
        period: Duration,
        limits: &Limits,
    ) -> Result<DriveSettings, ConfigError> {
        let hb = self.positive("drive.heartbeat_timeout_ms", d.heartbeat_timeout_ms)?;
        let heartbeat_timeout = Duration::from_secs_f64(hb / 1e3);
        if heartbeat_timeout < period {
            return Err(self.invalid(
                "drive.heartbeat_timeout_ms",
                hb,
                "must be at least one loop period",
            ));
        }
        let producer = self.count(
            "drive.heartbeat_producer_ms",
            d.heartbeat_producer_ms,
            1,
            10_000,
        )?;
        if f64::from(producer) * 2.0 > hb {
            return Err(self.invalid(
                "drive.heartbeat_producer_ms",
                producer,
                "must be at most half of drive.heartbeat_timeout_ms (one lost heartbeat must not be a fault)",
            ));
        }
        let ms = |key, v: Option<f64>, default: f64| -> Result<Duration, ConfigError> {
            Ok(Duration::from_secs_f64(
                self.positive(key, v.unwrap_or(default))? / 1e3,
            ))
        };
        let node_id = self.count("drive.node_id", d.node_id, 1, 127)? as u8;
        let rated_torque_nm = self.positive("drive.rated_torque_nm", d.rated_torque_nm)?;
        let master_node_id = self.count(
            "drive.master_node_id",
            d.master_node_id.unwrap_or(0x7F),
            1,
            127,
        )? as u8;
        if master_node_id == node_id {
            return Err(self.invalid(
                "drive.master_node_id",
                master_node_id,
                "must differ from drive.node_id (the drive's heartbeat is 0x700 + its node id)",
            ));
        }
        let period_ms = period.as_secs_f64() * 1e3;
        let hb_ms = self.count(
            "drive.master_heartbeat_ms",
            d.master_heartbeat_ms.unwrap_or(10),
            1,
            10_000,
        )?;
        if f64::from(hb_ms) < period_ms {
            return Err(self.invalid(
                "drive.master_heartbeat_ms",
                hb_ms,
                "must be at least one loop period (the loop's cycle produces it)",
            ));
        }
        let timeout_ms = self.count(
            "drive.master_timeout_ms",
            d.master_timeout_ms.unwrap_or(50),
            1,
            60_000,
        )?;
        if timeout_ms < 2 * hb_ms || f64::from(timeout_ms) < f64::from(hb_ms) + 2.0 * period_ms {
            return Err(self.invalid(
                "drive.master_timeout_ms",
                timeout_ms,
                "must be at least twice drive.master_heartbeat_ms and exceed it by two loop periods (one late heartbeat must not stop the drive)",
            ));
        }
        let on_master_loss = match d.on_master_loss.as_deref().unwrap_or("quick-stop") {
            "quick-stop" => MasterLoss::QuickStop,
            "disable-voltage" => MasterLoss::DisableVoltage,
            other => {
                return Err(self.invalid(
                    "drive.on_master_loss",
                    other,
                    "must be \"quick-stop\" or \"disable-voltage\"",
                ));
            }
        };
        let ramp_ms = self.count(
            "drive.quick_stop_ramp_ms",
            d.quick_stop_ramp_ms.unwrap_or(100),
            1,
            10_000,
        )?;
        let permille = (limits.torque_nm / rated_torque_nm * 1000.0).round();
        if !(1.0..=f64::from(u16::MAX)).contains(&permille) {
            return Err(self.invalid(
                "limits.torque_nm",
                limits.torque_nm,
                format!(
                    "is {permille} per mille of drive.rated_torque_nm: the drive's own limit 0x6072 takes 1 to 65535"
                ),
            ));
        }
        Ok(DriveSettings {
            sdo_timeout: ms("drive.sdo_timeout_ms", d.sdo_timeout_ms, 100.0)?,
            state_timeout: ms("drive.state_timeout_ms", d.state_timeout_ms, 200.0)?,
            heartbeat_producer_ms: producer as u16,
            node_id,
            rated_torque_nm,
            heartbeat_timeout,
            master_node_id,
            master_heartbeat: Duration::from_millis(u64::from(hb_ms)),
            master_timeout_ms: timeout_ms as u16,
            on_master_loss,
            quick_stop_ramp: Duration::from_millis(u64::from(ramp_ms)),
            limit_permille: permille as u16,
            tpdo_missing_cycles: self.count(
                "drive.tpdo_missing_cycles",
                d.tpdo_missing_cycles.unwrap_or(3),
                0,
                1_000_000,
            )?,
        })
    }

    fn sensor(&self, s: &file::Sensor, k_l: f64) -> Result<SensorSettings, ConfigError> {
        let layout = self.layout(s.dbc.as_deref())?;
        let adc_top = layout
            .spring
            .max_unsigned()
            .min(layout.joint.max_unsigned()) as i64;
        let adc_min = self.count("sensor.adc_min", s.adc_min, 0, adc_top)? as u16;
        let adc_max =
            self.count("sensor.adc_max", s.adc_max, i64::from(adc_min) + 1, adc_top)? as u16;
        let cpr = self.count(
            "sensor.encoder_counts_per_rev",
            s.encoder_counts_per_rev,
            1,
            1 << 30,
        )?;
        let spring_scale = k_l * self.positive("sensor.spring_m_per_lsb", s.spring_m_per_lsb)?;
        let spring_zero = self.finite("sensor.spring_zero_lsb", s.spring_zero_lsb)?;
        let joint_scale = self.positive("sensor.joint_rad_per_lsb", s.joint_rad_per_lsb)?;
        let joint_zero = self.finite("sensor.joint_zero_lsb", s.joint_zero_lsb)?;
        let params = SensorScaling {
            can_id: self.count("sensor.frame_id", s.frame_id, 0, i64::from(STD_ID_MAX))?,
            encoder: Linear {
                scale: 2.0 * std::f64::consts::PI / f64::from(cpr),
                offset: 0.0,
            },
            spring: Linear {
                scale: spring_scale,
                offset: -spring_zero * spring_scale,
            },
            joint: Linear {
                scale: joint_scale,
                offset: -joint_zero * joint_scale,
            },
            spring_adc_range: (adc_min, adc_max),
            joint_adc_range: (adc_min, adc_max),
        };
        params
            .validate(&layout)
            .map_err(|e| self.invalid("sensor", "(scaling)", e.to_string()))?;
        let force_range_n = params
            .spring
            .apply(f64::from(adc_min))
            .abs()
            .min(params.spring.apply(f64::from(adc_max)).abs());
        Ok(SensorSettings {
            layout,
            params,
            checks: SensorChecks {
                stale_cycles: self.count("sensor.stale_cycles", s.stale_cycles, 1, 1000)?,
                stuck_cycles: self.count("sensor.stuck_cycles", s.stuck_cycles, 0, 1_000_000)?,
                force_range_n,
                lost_max: self.count("sensor.lost_max", s.lost_max.unwrap_or(20), 0, 1_000_000)?,
                lost_window_cycles: self.count(
                    "sensor.lost_window_cycles",
                    s.lost_window_cycles.unwrap_or(1000),
                    0,
                    10_000_000,
                )?,
            },
        })
    }

    fn layout(&self, dbc: Option<&str>) -> Result<SensorLayout, ConfigError> {
        let Some(name) = dbc else {
            return SensorLayout::from_dbc(SHIPPED_DBC)
                .map_err(|e| self.invalid("sensor.dbc", "(shipped)", e.to_string()));
        };
        let path = match self.dir {
            Some(dir) if Path::new(name).is_relative() => dir.join(name),
            _ => PathBuf::from(name),
        };
        let text = std::fs::read_to_string(&path).map_err(|e| {
            self.invalid("sensor.dbc", path.display(), format!("cannot be read: {e}"))
        })?;
        SensorLayout::from_dbc(&text)
            .map_err(|e| self.invalid("sensor.dbc", path.display(), e.to_string()))
    }

    pub(super) fn finite(&self, key: &'static str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "must be a finite number"))
        }
    }

    fn limits(&self, l: &file::Limits, period: Duration) -> Result<Limits, ConfigError> {
        let period_s = period.as_secs_f64();
        let d = GainRanges::for_period(period_s);
        let cap = BANDWIDTH_NYQUIST_CAP * std::f64::consts::PI / period_s;
        let bandwidth = |key: &'static str, v: Option<f64>, default: f64| {
            let v = self.positive(key, v.unwrap_or(default))?;
            if v > cap {
                return Err(self.invalid(
                    key,
                    v,
                    format!(
                        "must not exceed the Nyquist rate π/T = {cap:.1} rad/s of the loop period"
                    ),
                ));
            }
            Ok(v)
        };
        let alpha0_min =
            self.positive("limits.alpha0_min", l.alpha0_min.unwrap_or(d.alpha0_min))?;
        let alpha0_max =
            self.positive("limits.alpha0_max", l.alpha0_max.unwrap_or(d.alpha0_max))?;
        if alpha0_max < alpha0_min {
            return Err(self.invalid(
                "limits.alpha0_max",
                alpha0_max,
                "must not be below limits.alpha0_min",
            ));
        }
        let gains = GainRanges {
            wc_max: bandwidth("limits.wc_max", l.wc_max, d.wc_max)?,
            wo_max: bandwidth("limits.wo_max", l.wo_max, d.wo_max)?,
            alpha0_min,
            alpha0_max,
            kp_max: self.positive("limits.kp_max", l.kp_max.unwrap_or(d.kp_max))?,
            ki_max: self.positive("limits.ki_max", l.ki_max.unwrap_or(d.ki_max))?,
            kd_max: self.positive("limits.kd_max", l.kd_max.unwrap_or(d.kd_max))?,
        };
        let joint = match (l.joint_min_rad, l.joint_max_rad) {
            (None, None) => {
                if let Some(v) = l.joint_margin_rad.or(l.joint_wall_nm_per_rad) {
                    return Err(self.invalid(
                        "limits.joint_margin_rad",
                        v,
                        "applies only with limits.joint_min_rad and limits.joint_max_rad",
                    ));
                }
                None
            }
            (Some(min), Some(max)) => {
                let min_rad = self.finite("limits.joint_min_rad", min)?;
                let max_rad = self.finite("limits.joint_max_rad", max)?;
                if max_rad <= min_rad {
                    return Err(self.invalid(
                        "limits.joint_max_rad",
                        max_rad,
                        "must be above limits.joint_min_rad",
                    ));
                }
                Some(JointRange {
                    min_rad,
                    max_rad,
                    margin_rad: self.positive(
                        "limits.joint_margin_rad",
                        l.joint_margin_rad.unwrap_or(DEFAULT_JOINT_MARGIN_RAD),
                    )?,
                    wall_nm_per_rad: self.positive(
                        "limits.joint_wall_nm_per_rad",
                        l.joint_wall_nm_per_rad
                            .unwrap_or(DEFAULT_JOINT_WALL_NM_PER_RAD),
                    )?,
                })
            }
            (Some(v), None) | (None, Some(v)) => {
                return Err(self.invalid(
                    if l.joint_min_rad.is_some() {
                        "limits.joint_max_rad"
                    } else {
                        "limits.joint_min_rad"
                    },
                    v,
                    "limits.joint_min_rad and limits.joint_max_rad go together",
                ));
            }
        };
        let joint_speed_rad_s = match l.joint_speed_rad_s {
            None => None,
            Some(v) => Some(self.positive("limits.joint_speed_rad_s", v)?),
        };
        let limits = Limits {
            gains,
            joint,
            joint_speed_rad_s,
            force_n: self.positive("limits.force_n", l.force_n)?,
            deflection_m: self.positive("limits.deflection_m", l.deflection_m)?,
            torque_nm: self.positive("limits.torque_nm", l.torque_nm)?,
            setpoint_force_n: self.positive("limits.setpoint_force_n", l.setpoint_force_n)?,
            setpoint_rate_n_per_s: self
                .positive("limits.setpoint_rate_n_per_s", l.setpoint_rate_n_per_s)?,
        };
        if limits.setpoint_force_n > limits.force_n {
            return Err(self.invalid(
                "limits.setpoint_force_n",
                limits.setpoint_force_n,
                "must not exceed limits.force_n (a legal setpoint would trip the supervisor)",
            ));
        }
        Ok(limits)
    }

    fn controller(&self, c: &file::Controller, limits: &Limits) -> Result<Gains, ConfigError> {
        let torque_limit_nm = limits.torque_nm;
        let Some(kind) = ControllerKind::from_name(&c.kind) else {
            return Err(self.invalid(
                "controller.kind",
                &c.kind,
                "must be one of \"eeso-mffc\", \"leso-mffc\", \"pid-fc\", \"dobc\"",
            ));
        };
        let keys = c.keys();
        crate::control::gains::apply(Gains::default_for(kind), &keys, torque_limit_nm)
            .and_then(|g| limits.gains.check(&g).map(|()| g))
            .map_err(|e| {
                let value = crate::control::gains::value_of(&keys, e.key())
                    .map_or_else(|| "(set)".to_string(), |v| v.to_string());
                ConfigError::Invalid {
                    key: e.key(),
                    value,
                    problem: e.problem(),
                    line: self.line_of(e.key()),
                }
            })
    }

    fn reference(
        &self,
        r: &file::Reference,
        limits: &Limits,
    ) -> Result<ReferenceSettings, ConfigError> {
        let within = |key: &'static str, v: f64| {
            if v.is_finite() && v.abs() <= limits.setpoint_force_n {
                Ok(v)
            } else {
                Err(self.invalid(key, v, "must be within ±limits.setpoint_force_n"))
            }
        };
        match r.kind.as_str() {
            "constant" => Ok(ReferenceSettings::Constant {
                force_n: within("reference.force_n", r.force_n)?,
            }),
            "zero-force" => Ok(ReferenceSettings::ZeroForce),
            "sine" => {
                let amplitude_n = within("reference.amplitude_n", r.amplitude_n)?;
                let frequency_hz = self.positive("reference.frequency_hz", r.frequency_hz)?;
                let offset_n = within("reference.offset_n", r.offset_n)?;
                if amplitude_n.abs() + offset_n.abs() > limits.setpoint_force_n {
                    return Err(self.invalid(
                        "reference.amplitude_n",
                        amplitude_n,
                        "amplitude plus offset must be within limits.setpoint_force_n",
                    ));
                }
                let peak_rate = 2.0 * std::f64::consts::PI * frequency_hz * amplitude_n.abs();
                if peak_rate > limits.setpoint_rate_n_per_s {
                    return Err(self.invalid(
                        "reference.frequency_hz",
                        frequency_hz,
                        "the sine's peak rate 2π·f·A exceeds limits.setpoint_rate_n_per_s",
                    ));
                }
                Ok(ReferenceSettings::Sine {
                    amplitude_n,
                    frequency_hz,
                    offset_n,
                })
            }
            other => Err(self.invalid(
                "reference.kind",
                other,
                "must be one of \"constant\", \"sine\", \"zero-force\"",
            )),
        }
    }

    fn cycle(&self, l: &file::Loop) -> Result<LoopSettings, ConfigError> {
        let period_us = self.count("loop.period_us", l.period_us, 100, 100_000)?;
        let deadline_us = self.count(
            "loop.collect_deadline_us",
            l.collect_deadline_us,
            1,
            100_000,
        )?;
        if deadline_us >= period_us {
            return Err(self.invalid(
                "loop.collect_deadline_us",
                deadline_us,
                "must be shorter than loop.period_us (compute needs the rest)",
            ));
        }
        let cpu = match l.cpu {
            None => None,
            Some(c) => Some(self.count("loop.cpu", c, 0, 1023)? as usize),
        };
        let overrun = match l.overrun.as_str() {
            "skip" => OverrunPolicy::Skip {
                fault_after: self.count(
                    "loop.overrun_fault_after",
                    l.overrun_fault_after,
                    1,
                    1_000_000,
                )?,
            },
            "fault" => OverrunPolicy::Fault,
            other => {
                return Err(self.invalid("loop.overrun", other, "must be \"skip\" or \"fault\""));
            }
        };
        Ok(LoopSettings {
            period: Duration::from_micros(u64::from(period_us)),
            collect_deadline: Duration::from_micros(u64::from(deadline_us)),
            priority: self.count("loop.priority", l.priority, 1, 99)? as i32,
            cpu,
            overrun,
            enable_on_start: l.enable_on_start,
        })
    }

    fn socket(&self, s: &file::Socket) -> Result<SocketSettings, ConfigError> {
        // sun_path holds 108 bytes including the terminating NUL.
        if s.path.is_empty() || s.path.len() > 107 || !s.path.starts_with('/') {
            return Err(self.invalid(
                "socket.path",
                &s.path,
                "must be an absolute path of at most 107 bytes",
            ));
        }
        let group = match &s.group {
            Some(g) if g.is_empty() => None,
            Some(g)
                if g.bytes()
                    .all(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b'-') =>
            {
                Some(g.clone())
            }
            Some(g) => return Err(self.invalid("socket.group", g, "must be a plain group name")),
            None => None,
        };
        let max_clients = match s.max_clients {
            None => DEFAULT_MAX_CLIENTS,
            Some(n) => self.count("socket.max_clients", n, 1, 1024)? as usize,
        };
        let lease_ms = match s.lease_ms {
            None | Some(0) => 0,
            Some(ms) => self.count(
                "socket.lease_ms",
                ms,
                i64::from(MIN_LEASE_MS),
                i64::from(MAX_LEASE_MS),
            )?,
        };
        let on_lease_expired = match s.on_lease_expired.as_deref() {
            None => Fallback::ZeroForce,
            Some(name) => Fallback::from_name(name).ok_or_else(|| {
                self.invalid(
                    "socket.on_lease_expired",
                    name,
                    "must be \"zero-force\" or \"disable\"",
                )
            })?,
        };
        Ok(SocketSettings {
            path: PathBuf::from(&s.path),
            group,
            max_clients,
            lease_ms,
            on_lease_expired,
        })
    }
}

fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })
}
