//! The fault-injection campaign, in-process: the real loop (`ControlCycle` over the CANopen `ActuatorIo`)
//! on the embedded simulated SEA with `config/sim.toml` (a 20 N sine, enabled on start), one injected fault
//! per run at 3 s of loop time. Each run measures, on the loop's own clock, the cycles from the injection to
//! the latched fault, to zero torque and to a drive that no longer takes torque; then, once the cause is
//! gone, `reset` and `enable` through the command queue as `seactl` sends them, and checks that the same
//! loop tracks again. The table it prints (`cargo test --test fault_campaign -- --nocapture`) is the
//! in-process column of docs/safety.md.

use sead::io::can_actuators::CanActuators;
use sead::rt::channels::{Channels, Sample};
use sead::rt::command::Command;
use sead::rt::cycle::ControlCycle;
use sead::service::config::Settings;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;
use sead_test_support::inproc::sim_cycle;

const PERIOD_NS: u64 = 1_000_000;
/// The faults are scheduled at 3 s of simulated time. The simulator's lockstep clock is one period ahead of
/// the loop's grid (the SYNC of cycle k takes the plant to (k+1)·T), so cycle 2999 is the first to see them.
const FAULT_AT_CYCLE: u64 = 2_999;
/// The latest a fault may be noticed after its injection (cycles), and zero torque after that.
const DETECT_BOUND: u64 = 200;

type Loop = ControlCycle<CanActuators<SimBus>>;

fn settings() -> Settings {
    Settings::parse(include_str!("../config/sim.toml")).expect("sim.toml")
}

fn build(faults: &str) -> (Loop, Channels) {
    let s = settings();
    let faults: FaultsConfig = toml::from_str(faults).expect("fault schedule");
    (sim_cycle(&s, faults), Channels::new(16))
}

/// What one run showed.
#[derive(Debug)]
struct Outcome {
    fault: Option<&'static str>,
    /// Cycles from the injection to the latched fault, to the first zero command, to a drive that takes no
    /// torque.
    to_fault: Option<u64>,
    to_zero: Option<u64>,
    to_idle: Option<u64>,
    /// Once the cause was gone: reset and enable answered ok and the loop tracked again, same process.
    recovered: bool,
    recovery: String,
}

struct Run {
    c: Loop,
    ch: Channels,
    k: u64,
    next_id: u64,
    /// Cycles that start late (an overrun burst), as the runner would report them.
    late: std::ops::Range<u64>,
}

impl Run {
    fn step(&mut self) -> Sample {
        let late = self.late.contains(&self.k);
        let s = self.c.step(self.k * PERIOD_NS, late, &self.ch);
        self.k += 1;
        s
    }

    /// Send one command and step until its acknowledgement (at most `cycles`).
    fn command(&mut self, command: Command, cycles: u64) -> Result<(), String> {
        self.next_id += 1;
        let id = self.next_id;
        self.ch
            .queue(id, sead::rt::lease::LOCAL, 0, command)
            .map_err(|_| "queue full".to_string())?;
        for _ in 0..cycles {
            self.step();
            while let Some(a) = self.ch.acks.pop() {
                if a.id == id {
                    return a.result.map(|_| ()).map_err(|e| e.to_string());
                }
            }
        }
        Err(format!("no answer within {cycles} cycles"))
    }
}

/// Run with `faults` (times in s of loop time) and the `late` cycles, the cause gone by `clear_at_s`.
fn campaign(faults: &str, late: std::ops::Range<u64>, clear_at_s: f64) -> Outcome {
    let (c, ch) = build(faults);
    let mut r = Run {
        c,
        ch,
        k: 0,
        next_id: 0,
        late,
    };
    while r.k < FAULT_AT_CYCLE {
        let s = r.step();
        if r.k == FAULT_AT_CYCLE - 10 {
            assert_eq!(
                s.state.name(),
                "enabled",
                "tracking before the fault ({faults})"
            );
            assert!(s.cmd_nm != 0.0, "torque commanded before the fault");
        }
    }
    let (mut to_fault, mut to_zero, mut to_idle, mut fault) = (None, None, None, None);
    let clear_cycle = (clear_at_s * 1e3) as u64;
    while r.k < clear_cycle.max(FAULT_AT_CYCLE + DETECT_BOUND * 5) {
        let since = r.k - FAULT_AT_CYCLE;
        let s = r.step();
        if to_fault.is_none()
            && let Some(f) = s.state.fault()
        {
            to_fault = Some(since);
            fault = Some(f.name());
        }
        if to_zero.is_none() && to_fault.is_some() && s.cmd_nm == 0.0 {
            to_zero = Some(since);
        }
        if to_idle.is_none() && to_fault.is_some() && r.c.drive_idle() {
            to_idle = Some(since);
        }
        if to_fault.is_some() {
            assert_eq!(
                s.cmd_nm, 0.0,
                "torque after the fault latched ({faults}, cycle {since})"
            );
        }
    }
    // The cause is gone: reset (the drive start-up re-runs where needed), then enable, then track.
    let recovery = r
        .command(Command::Reset, 3_000)
        .map_err(|e| format!("reset: {e}"))
        .and_then(|()| {
            r.command(Command::Enable, 3_000)
                .map_err(|e| format!("enable: {e}"))
        });
    let mut recovered = false;
    if recovery.is_ok() {
        for _ in 0..2_000 {
            let s = r.step();
            if s.state.name() == "enabled" && s.cmd_nm != 0.0 && r.c.io().feedback_torque_enabled()
            {
                recovered = true;
                break;
            }
        }
    }
    Outcome {
        fault,
        to_fault,
        to_zero,
        to_idle,
        recovered,
        recovery: recovery.err().unwrap_or_default(),
    }
}

trait TorqueEnabled {
    fn feedback_torque_enabled(&self) -> bool;
}

impl TorqueEnabled for CanActuators<SimBus> {
    fn feedback_torque_enabled(&self) -> bool {
        use sead::io::actuator::{ActuatorIo, Axis};
        self.feedback(Axis::FIRST).drive.torque_enabled
    }
}

fn report(name: &str, o: &Outcome) {
    let c = |v: Option<u64>| v.map_or("-".to_string(), |n| n.to_string());
    println!(
        "\n| {name} | {} | {} | {} | {} | {} |",
        o.fault.unwrap_or("(none)"),
        c(o.to_fault),
        c(o.to_zero),
        c(o.to_idle),
        if o.recovered {
            "yes".to_string()
        } else {
            format!("no: {}", o.recovery)
        }
    );
}

/// The fault is latched under `name` within the bound, torque is zero in the same cycle, the drive stops
/// taking torque within 3 cycles of that, and reset + enable bring the loop back.
fn expect_caught_and_recovered(what: &str, faults: &str, clear_at_s: f64, name: &str) -> Outcome {
    expect_outcome(what, faults, 0..0, clear_at_s, name)
}

fn expect_outcome(
    what: &str,
    faults: &str,
    late: std::ops::Range<u64>,
    clear_at_s: f64,
    name: &str,
) -> Outcome {
    let o = campaign(faults, late, clear_at_s);
    report(what, &o);
    assert_eq!(o.fault, Some(name), "{what}: {o:?}");
    let f = o.to_fault.expect("latched");
    assert!(f <= DETECT_BOUND, "{what}: noticed after {f} cycles");
    assert_eq!(
        o.to_zero,
        Some(f),
        "{what}: zero torque in the cycle the fault latched"
    );
    let idle = o.to_idle.expect("drive idle");
    assert!(
        idle <= f + 3,
        "{what}: drive still took torque {} cycles after the fault",
        idle - f
    );
    assert!(o.recovered, "{what}: no recovery without a restart: {o:?}");
    o
}

#[test]
fn sensor_frames_lost() {
    expect_caught_and_recovered(
        "sensor frames lost",
        "[drop_sensor]\nfrom_s = 3.0\nto_s = 3.5\n",
        3.6,
        "sensor-stale",
    );
}

#[test]
fn spring_reading_beyond_the_force_limit() {
    // A noisy spring pot: ±2000 counts read as forces far beyond `limits.force_n`.
    expect_caught_and_recovered(
        "spring pot noise burst",
        "[noise_burst]\nfrom_s = 3.0\nto_s = 3.2\nchannel = \"spring\"\namplitude = 2000\n",
        3.3,
        "force-over-limit",
    );
}

#[test]
fn joint_reading_out_of_range() {
    // A broken joint-pot wire: readings outside the pot's plausible band.
    expect_caught_and_recovered(
        "joint pot noise burst",
        "[noise_burst]\nfrom_s = 3.0\nto_s = 3.2\nchannel = \"joint\"\namplitude = 4000\n",
        3.3,
        "sensor-out-of-range",
    );
}

#[test]
fn drive_fault_with_emcy() {
    expect_caught_and_recovered(
        "drive fault + EMCY 0x2310",
        "[drive_fault]\nat_s = 3.0\nduration_s = 0.2\n",
        3.3,
        "drive-fault",
    );
}

#[test]
fn drive_heartbeat_lost() {
    expect_caught_and_recovered(
        "drive heartbeat lost",
        "[heartbeat_loss]\nfrom_s = 3.0\nto_s = 3.6\n",
        3.8,
        "heartbeat-lost",
    );
}

#[test]
fn bus_off_error_frame() {
    expect_caught_and_recovered(
        "bus-off error frame",
        "[error_frames]\nat_s = 3.0\ncount = 1\nkind = \"bus-off\"\n",
        3.2,
        "bus-error",
    );
}

#[test]
fn overrun_burst() {
    // 200 cycles in a row start late (a stalled CPU): `overrun_fault_after` = 50 in config/sim.toml.
    expect_outcome(
        "overrun burst (200 late cycles)",
        "",
        FAULT_AT_CYCLE..FAULT_AT_CYCLE + 200,
        3.3,
        "overrun",
    );
}

#[test]
fn deflection_beyond_the_spring_stop() {
    // A slipping or noisy motor encoder: the deflection estimate G·θm − r·q jumps past `limits.deflection_m`.
    expect_caught_and_recovered(
        "motor encoder noise burst",
        "[noise_burst]\nfrom_s = 3.0\nto_s = 3.2\nchannel = \"encoder\"\namplitude = 200000\n",
        3.3,
        "deflection-over-limit",
    );
}

#[test]
fn sto_is_a_named_fault_and_status_shows_the_voltage_gone() {
    let o =
        expect_caught_and_recovered("STO", "[sto]\nfrom_s = 3.0\nto_s = 3.3\n", 3.4, "drive-sto");
    assert!(o.recovered);
    // The status block carries the drive's "voltage enabled": there while tracking, gone during STO (after
    // it the drive stays disabled until reset and enable, which the run above showed).
    let (c, ch) = build("[sto]\nfrom_s = 3.0\nto_s = 3.3\n");
    let mut r = Run {
        c,
        ch,
        k: 0,
        next_id: 0,
        late: 0..0,
    };
    let mut seen = Vec::new();
    while r.k < 3_200 {
        let s = r.step();
        r.ch.status.publish(&s);
        if matches!(r.k, 2_900 | 3_100) {
            seen.push(r.ch.status.snapshot().voltage_enabled);
        }
    }
    assert_eq!(seen, [true, false], "voltage enabled before and during STO");
}
