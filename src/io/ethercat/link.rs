//! 1 kHz path. [`DriveLink`]: one CiA 402 drive over EtherCAT process data, sans-IO. Each cycle it gets
//! what the exchange brought back ([`Exchange`]: the working counter, whether the SubDevice is still in
//! OP, its input bytes) and fills the output bytes for the next one; the shared [`Sequencer`] walks the
//! drive, [`SensorDecoder`] turns the board's values into the same `SensorMeasurement` the CAN path gives,
//! and transport faults latch as [`EcatFault`] (→ `ActuatorFault`) until a fault reset with the cause gone.
//!
//! Architecture invariant: no clock (time passed in), no socket, no allocation.

use crate::io::actuator::{ActuatorFault, DriveCommand, DrivePhase, DriveStatus, Feedback, Power};
use crate::io::cia402::sequencer::{Sequencer, StatusEvent, gated_torque_per_mille};
use crate::io::cia402::{Cia402State, per_mille_to_torque};
use crate::io::ethercat::pdo::{Inputs, Outputs, PdoError};
use crate::io::sensor::{SensorDecoder, SensorError};

/// What one process-data exchange brought back.
#[derive(Clone, Copy, Debug)]
pub enum Exchange<'a> {
    /// No reply within the PDU timeout (or the frame could not be sent).
    Lost,
    /// No exchange: the segment is with the recovery thread (`recovery`), the fault stays latched.
    Away,
    Reply {
        working_counter: u16,
        /// The drive's AL state, read in the same frame, is OP.
        in_op: bool,
        inputs: &'a [u8],
    },
}

/// Why the EtherCAT path stopped trusting the drive; latched until a fault reset with the cause gone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EcatFault {
    #[error("working counter {got}, expected {expected}")]
    WorkingCounter { expected: u16, got: u16 },
    #[error("{cycles} process-data frames lost in a row")]
    FramesLost { cycles: u32 },
    #[error("the SubDevice left OP")]
    LeftOp,
    #[error("process data: {0}")]
    Pdi(PdoError),
    #[error("drive fault (statusword {statusword:#06x})")]
    Drive { statusword: u16 },
    #[error("enable sequence stuck in {0:?}")]
    EnableTimeout(Cia402State),
}

impl EcatFault {
    /// The transport-neutral fault the loop sees.
    pub fn neutral(self) -> ActuatorFault {
        match self {
            EcatFault::WorkingCounter { .. } | EcatFault::Pdi(_) => ActuatorFault::LinkError,
            EcatFault::FramesLost { .. } => ActuatorFault::LinkLost,
            EcatFault::LeftOp => ActuatorFault::LeftOperation,
            EcatFault::Drive { statusword } => ActuatorFault::Drive { code: statusword },
            EcatFault::EnableTimeout(s) => ActuatorFault::EnableTimeout(s),
        }
    }
}

/// Counts kept by the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub exchanges: u64,
    pub lost: u64,
    pub wrong_wkc: u64,
    pub not_op: u64,
    /// Cycles the segment spent with the recovery thread.
    pub away: u64,
}

/// What the link needs, fixed at start-up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkConfig {
    /// The drive's 0x6076 as read at start-up (Nm).
    pub rated_torque_nm: f64,
    /// The segment's working counter for one complete exchange.
    pub expected_wkc: u16,
    /// Frames lost in a row before [`EcatFault::FramesLost`].
    pub lost_cycles: u32,
    /// Longest wait for one step of the CiA 402 enable sequence.
    pub transition_timeout_ns: u64,
}

pub struct DriveLink {
    cfg: LinkConfig,
    seq: Sequencer,
    sensors: SensorDecoder,
    fault: Option<EcatFault>,
    lost_in_row: u32,
    /// The latest exchange was complete (reply, right working counter, OP).
    healthy: bool,
    power: Power,
    torque_nm: f64,
    feedback: Feedback,
    last_outputs: Outputs,
    stats: LinkStats,
    /// The latest statusword with the full working counter (0 before one came).
    statusword: u16,
}

impl DriveLink {
    pub fn new(cfg: LinkConfig, sensors: SensorDecoder) -> Self {
        let mut link = Self {
            cfg,
            seq: Sequencer::new(cfg.transition_timeout_ns, false),
            sensors,
            fault: None,
            lost_in_row: 0,
            healthy: false,
            power: Power::Off,
            torque_nm: 0.0,
            feedback: Feedback::DISCONNECTED,
            last_outputs: Outputs::default(),
            stats: LinkStats::default(),
            statusword: 0,
        };
        link.feedback.drive = link.drive_status(0, 0);
        link
    }

    pub fn feedback(&self) -> &Feedback {
        &self.feedback
    }

    pub fn fault(&self) -> Option<EcatFault> {
        self.fault
    }

    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    pub fn last_outputs(&self) -> Outputs {
        self.last_outputs
    }

    fn latch(&mut self, f: EcatFault) {
        if self.fault.is_none() {
            self.fault = Some(f);
        }
        self.seq.force_off();
    }

    fn drive_status(&self, torque_actual: i16, position: i32) -> DriveStatus {
        DriveStatus {
            phase: DrivePhase::Running,
            state: self.seq.state(),
            torque_enabled: self.fault.is_none() && self.seq.operation_enabled(),
            fault: self.fault.map(EcatFault::neutral),
            torque_actual_nm: per_mille_to_torque(torque_actual, self.cfg.rated_torque_nm),
            position_counts: position,
            voltage_enabled: self.statusword & crate::io::cia402::sw::VOLTAGE_ENABLED != 0,
            // The CoE identity is checked at bring-up (service::ethercat); the link does not carry it.
            identity: None,
        }
    }

    /// This cycle's exchange; refreshes the feedback.
    pub fn on_exchange(&mut self, ex: Exchange<'_>) {
        self.stats.exchanges += 1;
        self.healthy = false;
        let mut sensor = None;
        let mut implausible = false;
        let (mut torque, mut position) = (0, self.feedback.drive.position_counts);
        match ex {
            Exchange::Away => {
                self.stats.away += 1;
                if self.fault.is_none() {
                    self.latch(EcatFault::LeftOp);
                }
            }
            Exchange::Lost => {
                self.stats.lost += 1;
                self.lost_in_row = self.lost_in_row.saturating_add(1);
                if self.lost_in_row >= self.cfg.lost_cycles {
                    self.latch(EcatFault::FramesLost {
                        cycles: self.lost_in_row,
                    });
                }
            }
            Exchange::Reply {
                working_counter,
                in_op,
                inputs,
            } => {
                self.lost_in_row = 0;
                if !in_op {
                    self.stats.not_op += 1;
                    self.latch(EcatFault::LeftOp);
                }
                if working_counter != self.cfg.expected_wkc {
                    self.stats.wrong_wkc += 1;
                    self.latch(EcatFault::WorkingCounter {
                        expected: self.cfg.expected_wkc,
                        got: working_counter,
                    });
                }
                match Inputs::decode(inputs) {
                    Err(e) => self.latch(EcatFault::Pdi(e)),
                    // Inputs are only fresh with the full working counter (SAFE-OP inputs do update,
                    // but then the fault above is latched anyway).
                    Ok(i) if working_counter == self.cfg.expected_wkc => {
                        self.healthy = in_op;
                        self.statusword = i.statusword;
                        if let Some(StatusEvent::Faulted { statusword }) =
                            self.seq.on_statusword(i.statusword)
                        {
                            self.latch(EcatFault::Drive { statusword });
                        }
                        torque = i.torque_actual;
                        position = i.position_actual;
                        match self.sensors.decode_sample(i.sensor) {
                            Ok(s) => sensor = Some(s),
                            Err(
                                SensorError::SpringOutOfRange(_) | SensorError::JointOutOfRange(_),
                            ) => implausible = true,
                            Err(_) => {}
                        }
                    }
                    Ok(_) => {}
                }
            }
        }
        self.feedback = Feedback {
            sensor,
            sensor_implausible: implausible,
            // The board's counter gaps and restarts are not tracked on this transport yet.
            sensor_lost: 0,
            sensor_restarted: false,
            sensor_late: 0,
            drive: self.drive_status(torque, position),
        };
    }

    /// The loop's wish for the drive (power at once, torque for the next outputs).
    pub fn set_command(&mut self, command: DriveCommand) {
        match command.power {
            Power::FaultReset => {
                if self.healthy {
                    self.fault = None;
                }
                self.seq.request_fault_reset();
                self.power = Power::Off;
            }
            p if p == self.power => {}
            p => {
                match p {
                    Power::On => self.seq.request_enable(),
                    Power::QuickStop => self.seq.quick_stop(),
                    _ => self.seq.request_disable(),
                }
                self.power = p;
            }
        }
        if self.fault.is_some() {
            self.seq.force_off();
        }
        self.torque_nm = command.torque_nm;
    }

    /// The outputs for the next exchange, into the SubDevice's output bytes.
    pub fn fill_outputs(&mut self, now_ns: u64, out: &mut [u8]) {
        if self.fault.is_some() {
            self.seq.force_off();
        }
        let d = self.seq.next_controlword(now_ns);
        if let Some(s) = d.enable_timeout {
            self.latch(EcatFault::EnableTimeout(s));
        }
        let gate = self.fault.is_none() && self.seq.operation_enabled();
        let o = Outputs {
            controlword: d.controlword,
            target_torque: gated_torque_per_mille(
                gate,
                self.torque_nm,
                Some(self.cfg.rated_torque_nm),
            ),
        };
        if let Err(e) = o.encode(out) {
            self.latch(EcatFault::Pdi(e));
        }
        self.last_outputs = o;
        self.feedback.drive.torque_enabled = gate;
        self.feedback.drive.fault = self.fault.map(EcatFault::neutral);
        self.feedback.drive.state = self.seq.state();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::cia402::{Command, transition};
    use crate::io::ethercat::pdo::INPUT_BYTES;
    use crate::io::sensor::{Linear, RawSample, SHIPPED_DBC, SensorLayout, SensorScaling};

    fn link() -> DriveLink {
        let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
        let scaling = SensorScaling {
            can_id: 0x120,
            encoder: Linear {
                scale: 1e-3,
                offset: 0.0,
            },
            spring: Linear {
                scale: 0.1,
                offset: -204.8,
            },
            joint: Linear {
                scale: 1e-3,
                offset: -2.0,
            },
            spring_adc_range: (1, 4094),
            joint_adc_range: (1, 4094),
        };
        DriveLink::new(
            LinkConfig {
                rated_torque_nm: 0.05,
                expected_wkc: 3,
                lost_cycles: 2,
                transition_timeout_ns: 100_000_000,
            },
            SensorDecoder::new(layout, scaling).unwrap(),
        )
    }

    fn inputs(state: Cia402State, counter: u8) -> [u8; INPUT_BYTES] {
        let mut b = [0u8; INPUT_BYTES];
        Inputs {
            statusword: state.statusword_bits(),
            torque_actual: 100,
            position_actual: 5,
            sensor: RawSample {
                encoder_counts: 10,
                spring_adc: 2048,
                joint_adc: 2048,
                counter,
            },
        }
        .encode(&mut b)
        .unwrap();
        b
    }

    /// Cycles of a drive that follows the controlwords; returns the state and the last target torque.
    fn run(
        l: &mut DriveLink,
        state: &mut Cia402State,
        k0: u8,
        n: u8,
        wkc: u16,
        in_op: bool,
    ) -> i16 {
        let mut out = [0u8; 4];
        for k in k0..k0 + n {
            let b = inputs(*state, k);
            l.on_exchange(Exchange::Reply {
                working_counter: wkc,
                in_op,
                inputs: &b,
            });
            l.set_command(DriveCommand {
                power: Power::On,
                torque_nm: 0.025,
            });
            l.fill_outputs(u64::from(k) * 1_000_000, &mut out);
            let o = Outputs::decode(&out).unwrap();
            *state = transition(*state, Command::from_controlword(o.controlword), false);
        }
        Outputs::decode(&out).unwrap().target_torque
    }

    #[test]
    fn enables_sends_torque_and_decodes_the_sensor() {
        let mut l = link();
        let mut s = Cia402State::SwitchOnDisabled;
        let t = run(&mut l, &mut s, 0, 6, 3, true);
        assert_eq!(s, Cia402State::OperationEnabled);
        assert_eq!(t, 500, "0.025 Nm of 0.05 Nm");
        let f = l.feedback();
        assert!(f.drive.torque_enabled && f.drive.fault.is_none());
        let m = f.sensor.expect("sensor sample");
        assert!((m.spring_force_n - 0.0).abs() < 1e-9);
        assert!((f.drive.torque_actual_nm - 0.005).abs() < 1e-12);
    }

    #[test]
    fn transport_faults_latch_zero_torque_and_reset_only_when_gone() {
        let mut l = link();
        let mut s = Cia402State::SwitchOnDisabled;
        run(&mut l, &mut s, 0, 6, 3, true);
        // Left OP: zero torque in the very outputs of this cycle.
        assert_eq!(run(&mut l, &mut s, 6, 1, 3, false), 0);
        assert_eq!(l.fault(), Some(EcatFault::LeftOp));
        assert_eq!(l.feedback().drive.fault, Some(ActuatorFault::LeftOperation));
        // A reset while the cause is still there keeps the fault.
        l.set_command(DriveCommand {
            power: Power::FaultReset,
            torque_nm: 0.0,
        });
        assert!(l.fault().is_some());
        // Back in OP: the reset clears it.
        let b = inputs(s, 7);
        l.on_exchange(Exchange::Reply {
            working_counter: 3,
            in_op: true,
            inputs: &b,
        });
        l.set_command(DriveCommand {
            power: Power::FaultReset,
            torque_nm: 0.0,
        });
        assert_eq!(l.fault(), None);

        // Wrong working counter.
        let mut l = link();
        let mut s = Cia402State::SwitchOnDisabled;
        run(&mut l, &mut s, 0, 6, 3, true);
        assert_eq!(run(&mut l, &mut s, 6, 1, 2, true), 0);
        assert_eq!(
            l.fault(),
            Some(EcatFault::WorkingCounter {
                expected: 3,
                got: 2
            })
        );
        assert!(l.feedback().sensor.is_none());

        // One lost frame costs the sample; the second in a row is the link-lost fault.
        let mut l = link();
        let mut s = Cia402State::SwitchOnDisabled;
        run(&mut l, &mut s, 0, 6, 3, true);
        l.on_exchange(Exchange::Lost);
        assert_eq!(l.fault(), None);
        assert!(l.feedback().sensor.is_none());
        l.on_exchange(Exchange::Lost);
        assert_eq!(l.fault(), Some(EcatFault::FramesLost { cycles: 2 }));
        assert_eq!(l.feedback().drive.fault, Some(ActuatorFault::LinkLost));
        let mut out = [0u8; 4];
        l.fill_outputs(10_000_000, &mut out);
        assert_eq!(Outputs::decode(&out).unwrap().target_torque, 0);
    }

    #[test]
    fn short_inputs_are_a_fault_not_a_panic() {
        let mut l = link();
        l.on_exchange(Exchange::Reply {
            working_counter: 3,
            in_op: true,
            inputs: &[0u8; 5],
        });
        assert_eq!(
            l.fault(),
            Some(EcatFault::Pdi(PdoError::InputsShort { got: 5, need: 17 }))
        );
    }
}
