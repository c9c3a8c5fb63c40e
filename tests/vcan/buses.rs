//! Two CAN buses, vcan0 and vcan1, one `sea-sim run` on each (the same node id 1 and sensor frame 0x120 on
//! both: two drives): the daemon's control cycle sends one SYNC per bus and collects on both; both axes
//! enabled and tracking; a drive fault on vcan1's drive stops the vcan0 axis in the same cycle
//! (`fault_policy = "all"`). Stepped on the lockstep grid with a slowed collect clock, as `axes.rs` does (the
//! guest is slow: behaviour only, no timing).

use sead::io::actuator::{ActuatorIo, Axis};
use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::os;
use sead::rt::channels::{Channels, Sample};
use sead::rt::cycle::ControlCycle;
use sead::rt::supervisor::{Fault, State};
use sead::service::app;
use sead::service::config::Settings;

use sead_test_support::vcan::SeaSim;

const MS: u64 = 1_000_000;

/// config/exo-vcan.toml with its two axes on two buses: left on vcan0, right on vcan1, both node 1.
fn settings() -> Settings {
    let text = include_str!("../../config/exo-vcan.toml")
        .replace("collect_deadline_us = 640", "collect_deadline_us = 900")
        .replace("master_heartbeat_ms = 10", "master_heartbeat_ms = 1")
        .replace("master_timeout_ms = 50", "master_timeout_ms = 5000")
        .replacen("[bus]\n", "[[bus]]\nname = \"left\"\n", 1)
        .replacen(
            "bitrate = 1000000\n",
            "bitrate = 1000000\n\n[[bus]]\nname = \"right\"\nkind = \"socketcan\"\niface = \"vcan1\"\n",
            1,
        )
        .replacen("name = \"left\"\nnode_id", "name = \"left\"\nbus = \"left\"\nnode_id", 1)
        .replacen(
            "name = \"right\"\nnode_id = 2\nsensor_frame_id = 0x121",
            "name = \"right\"\nbus = \"right\"\nnode_id = 1\nsensor_frame_id = 0x120",
            1,
        );
    let s = Settings::parse(&text).expect("exo-vcan.toml on two buses");
    assert_eq!(s.buses.len(), 2, "two buses");
    assert_eq!(s.axes.iter().map(|a| a.bus).collect::<Vec<_>>(), [0, 1]);
    s
}

fn slow_now() -> u64 {
    os::now_ns() / 1000
}

fn run<A: ActuatorIo>(
    c: &mut ControlCycle<A>,
    ch: &Channels,
    from: u64,
    n: u64,
) -> Vec<Vec<Sample>> {
    (from..from + n)
        .map(|k| {
            c.step(k * MS, false, ch);
            while ch.telemetry.pop().is_some() {}
            c.samples().to_vec()
        })
        .collect()
}

#[test]
fn two_buses_enabled_and_tracking_and_a_drive_fault_on_one_stops_both() {
    let options = SocketCanOptions {
        receive_own: true,
        ..SocketCanOptions::default()
    };
    let mut left = SocketCanBus::open("vcan0", &options).expect("open vcan0");
    let mut right = SocketCanBus::open("vcan1", &options).expect("open vcan1");
    let _sim0 = SeaSim::start_on("vcan0", &mut left, &["--lockstep", "--seed", "1"]);
    let _sim1 = SeaSim::start_on(
        "vcan1",
        &mut right,
        &[
            "--lockstep",
            "--seed",
            "2",
            "--drive-fault",
            "at_s = 3.0, duration_s = 0.2",
        ],
    );
    let s = settings();
    let mut io = app::can_actuators_on(vec![left, right], &s, slow_now).expect("actuators");
    io.expect_sync_echo();
    let mut c = ControlCycle::new(io, &s).expect("cycle");
    let ch = Channels::new(64);
    let mut cycles = run(&mut c, &ch, 0, 2900);
    for axis in 0..2 {
        let tail = &cycles[2000..];
        assert!(
            tail.iter().all(|k| k[axis].state == State::Enabled),
            "axis {axis}: {:?}",
            c.states().collect::<Vec<_>>()
        );
        let rmse = (tail
            .iter()
            .map(|k| (k[axis].ref_n - k[axis].force_n).powi(2))
            .sum::<f64>()
            / tail.len() as f64)
            .sqrt();
        eprintln!(
            "axis {axis} (bus {}): RMSE {rmse:.3} N",
            s.buses[s.axes[axis].bus].name
        );
        // A 20 N sine: not tracking would be about 14 N.
        assert!(rmse < 3.0, "axis {axis} tracks: RMSE {rmse} N");
    }
    let mut idle = [None; 2];
    for k in 2900..3300 {
        cycles.extend(run(&mut c, &ch, k, 1));
        for (i, slot) in idle.iter_mut().enumerate() {
            let d = c.io().feedback(Axis::new(i).expect("axis")).drive;
            if slot.is_none() && cycles[k as usize][i].state.fault().is_some() && !d.torque_enabled
            {
                *slot = Some(k);
            }
        }
    }
    let first = |i: usize| {
        cycles
            .iter()
            .position(|k| k[i].state.fault().is_some())
            .expect("a fault")
    };
    let (faulty, peer) = (first(1), first(0));
    assert_eq!(faulty, peer, "both buses' axes in fault in the same cycle");
    assert_eq!(cycles[faulty][1].state.fault(), Some(Fault::DriveFault));
    assert_eq!(cycles[faulty][0].state.fault(), Some(Fault::PeerFault));
    assert!(
        cycles[faulty..]
            .iter()
            .all(|k| k.iter().all(|s| s.cmd_nm == 0.0))
    );
    for (i, d) in idle.iter().enumerate() {
        let d = d.expect("drive off");
        eprintln!("axis {i}: fault at cycle {faulty}, drive off at {d}");
        assert!(
            d as usize <= faulty + 3,
            "axis {i}: drive off at {d}, fault at {faulty}"
        );
    }
}
