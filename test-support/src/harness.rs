//! A test rig: the project's `DriveMaster` and sensor decoder on one side of a `Bus`, run the way the daemon
//! runs a control cycle (SYNC, collect, master frames). Shared by the in-process tests (over `SimBus`) and
//! the vcan tests (over SocketCAN to `sea-sim run`); it records all traffic for candump logs.

use core::time::Duration;

use sead::io::can::{Bus, BusEvent, CanErrorKind, CanFrame, Outbox};
use sead::io::canopen::master::{DriveConfig, DriveMaster};
use sead::io::canopen::nmt::encode_sync;
use sead::io::cia402::Cia402State;
use sead::io::sensor::{Linear, SHIPPED_DBC, SensorDecoder, SensorLayout, SensorScaling};

/// One frame as it crossed the bus, from the rig's side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Traffic {
    pub t_ns: u64,
    pub frame: CanFrame,
    /// Sent by the rig (the master side), else received.
    pub sent: bool,
}

pub struct Rig<B: Bus> {
    pub bus: B,
    pub master: DriveMaster,
    pub sensors: SensorDecoder,
    out: Outbox<64>,
    pub bus_errors: Vec<CanErrorKind>,
    pub sensor_rejects: u64,
    /// Each new 402 state the master saw, in order.
    pub states: Vec<Cia402State>,
    pub traffic: Vec<Traffic>,
    /// SYNCs the rig has sent.
    pub syncs: u64,
}

/// Sensor scaling that is plausible for the simulator's defaults; the tests look at raw counters.
pub fn sensor_params() -> SensorScaling {
    SensorScaling {
        can_id: 0x120,
        encoder: Linear {
            scale: 1.0,
            offset: 0.0,
        },
        spring: Linear {
            scale: 1.0,
            offset: -2048.0,
        },
        joint: Linear {
            scale: 1.0,
            offset: -2048.0,
        },
        spring_adc_range: (0, 4095),
        joint_adc_range: (0, 4095),
    }
}

impl<B: Bus> Rig<B> {
    pub fn new(bus: B, cfg: DriveConfig) -> Self {
        let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
        Self {
            bus,
            master: DriveMaster::new(cfg),
            sensors: SensorDecoder::new(layout, sensor_params()).unwrap(),
            out: Outbox::new(),
            bus_errors: Vec::new(),
            sensor_rejects: 0,
            states: Vec::new(),
            traffic: Vec::new(),
            syncs: 0,
        }
    }

    fn send(&mut self, frame: CanFrame, now_ns: u64) {
        self.bus.send(&frame).unwrap();
        self.traffic.push(Traffic {
            t_ns: now_ns,
            frame,
            sent: true,
        });
    }

    /// Reads until the bus stays quiet for `settle` (0: whatever is there).
    pub fn receive(&mut self, now_ns: u64, settle: Duration) {
        loop {
            while let Some(r) = self.bus.try_recv().unwrap() {
                match r.event {
                    BusEvent::Frame(f) => {
                        self.traffic.push(Traffic {
                            t_ns: now_ns,
                            frame: f,
                            sent: false,
                        });
                        if self.sensors.is_sensor_frame(&f) && self.sensors.decode(&f).is_err() {
                            self.sensor_rejects += 1;
                        }
                    }
                    BusEvent::Error(k) => self.bus_errors.push(k),
                }
                self.master.handle(&r.event, now_ns);
                let s = self.master.status().state;
                if let Some(s) = s
                    && self.states.last() != Some(&s)
                {
                    self.states.push(s);
                }
            }
            if settle.is_zero() || !self.bus.wait(settle).unwrap() {
                return;
            }
        }
    }

    /// The master's frames for `now_ns`, sent.
    pub fn flush(&mut self, now_ns: u64) {
        self.master.poll(now_ns, &mut self.out);
        let frames: Vec<CanFrame> = self.out.frames().to_vec();
        self.out.clear();
        for f in frames {
            self.send(f, now_ns);
        }
    }

    /// One control cycle at `now_ns`: SYNC, collect the samples, the master's frames, their answers.
    pub fn cycle(&mut self, now_ns: u64, settle: Duration) {
        self.send(encode_sync(), now_ns);
        self.syncs += 1;
        self.receive(now_ns, settle);
        self.flush(now_ns);
        self.receive(now_ns, settle);
    }
}
