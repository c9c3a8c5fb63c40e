//! The `sead` binary supervised by `sea-sim run` over vcan0: SIGKILL while enabled leaves the simulated
//! drive at zero torque on its own (consumer heartbeat 0x1016 → quick stop on 0x6087), the supervision
//! objects read back by SDO, a clean SIGTERM trips no EMCY 0x8130; an NMT reset node mid-run is a fault,
//! and `seactl reset` + `seactl enable` bring the same process back to operation enabled in CST.
//! Times are the simulator's (its log), never the guest's wall clock; bounds are guest-sized.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::sim_safety::{Sim, field_ms};
use sead::io::can::socketcan::{SocketCanBus, SocketCanOptions};
use sead::io::can::{Bus, BusEvent, CanFrame};
use sead::io::canopen::NodeId;
use sead::io::canopen::sdo::{Initiate, ObjAddr, SdoRequest, SdoResponse};
use sead_test_support::process::{self, Sead, temp_dir};
use sead_test_support::vcan::IFACE;
use sead_test_support::vcan::guest::{self, MASTER_TIMEOUT_MS};

/// Generous for an emulated guest: it only stops a hung test.
const BOUND: Duration = Duration::from_secs(60);
/// The drive's quick-stop ramp, config/vcan.toml's `quick_stop_ramp_ms`.
const RAMP_MS: u64 = 100;

struct Files {
    dir: PathBuf,
    sock: PathBuf,
    config: PathBuf,
    sim_config: PathBuf,
}

impl Drop for Files {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn files(tag: &str) -> Files {
    let dir = temp_dir(&format!("master-{tag}"));
    let sock = dir.join("sead.sock");
    let text = guest::sead_config(sock.to_str().expect("utf-8"));
    assert!(
        text.contains(&format!("quick_stop_ramp_ms = {RAMP_MS}")),
        "config/vcan.toml changed: quick_stop_ramp_ms"
    );
    let config = dir.join("sead.toml");
    std::fs::write(&config, text).expect("write config");
    let sim_config = dir.join("sea-sim.toml");
    std::fs::write(&sim_config, guest::sea_sim_config()).expect("write sea-sim config");
    Files {
        dir,
        sock,
        config,
        sim_config,
    }
}

/// `seactl ARGS` on `sock`: its JSON output (`Null` for none), `None` when it failed.
fn seactl(sock: &Path, args: &[&str]) -> Option<serde_json::Value> {
    let out = process::seactl(sock, args);
    if !out.status.success() {
        eprintln!(
            "seactl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        return None;
    }
    serde_json::from_slice(&out.stdout)
        .ok()
        .or(Some(serde_json::Value::Null))
}

/// The simulator, then sead (killed if the test ends before it stops it), polled every 200 ms.
fn start(f: &Files, bus: &mut SocketCanBus) -> (Sim, Sead) {
    let sim_config = f.sim_config.to_str().expect("utf-8");
    let sim = Sim::start(bus, &["--config", sim_config]);
    let sead = Sead::spawn(&f.config, &f.sock, &f.dir.join("sead.log"))
        .polling(Duration::from_millis(200));
    (sim, sead)
}

fn enabled(s: &serde_json::Value) -> bool {
    s["state"] == "enabled" && s["cycles"].as_u64().is_some_and(|c| c > 100)
}

/// A raw SDO upload of the drive's object (sead's master ignores answers it did not ask for).
fn sdo_read(bus: &mut SocketCanBus, index: u16, sub: u8) -> u32 {
    let node = NodeId::new(1).unwrap();
    let addr = ObjAddr::new(index, sub);
    // Whatever is queued (sead's own start-up read-backs among it) is older than this request.
    while bus.try_recv().unwrap().is_some() {}
    let t = Instant::now();
    'retry: while t.elapsed() < BOUND {
        bus.send(&SdoRequest::InitiateUpload { addr }.to_frame(node))
            .unwrap();
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_secs(2) {
            if !bus.wait(Duration::from_millis(50)).unwrap() {
                continue;
            }
            while let Some(r) = bus.try_recv().unwrap() {
                let BusEvent::Frame(f) = r.event else {
                    continue;
                };
                if f.id() != 0x581 {
                    continue;
                }
                match SdoResponse::from_bytes(f.data()) {
                    Ok(SdoResponse::InitiateUpload {
                        addr: a,
                        init: Initiate::Expedited(e),
                    }) if a == addr => return e.as_u32(),
                    _ => continue 'retry,
                }
            }
        }
    }
    panic!("no SDO answer for {index:#06x}:{sub}");
}

fn open_bus() -> SocketCanBus {
    SocketCanBus::open(
        IFACE,
        &SocketCanOptions {
            rx_buffer_bytes: Some(4 << 20),
            ..SocketCanOptions::default()
        },
    )
    .expect("open vcan0")
}

fn drive_state_lines(log: &[String]) -> Vec<&String> {
    log.iter().filter(|l| l.contains("drive state")).collect()
}

#[test]
fn sigkill_of_sead_leaves_the_drive_at_zero_torque_on_its_own() {
    let f = files("kill");
    let mut bus = open_bus();
    let (sim, mut sead) = start(&f, &mut bus);
    sead.wait_for("enabled", enabled);
    // Read back what sead's start-up wrote.
    assert_eq!(
        sdo_read(&mut bus, 0x1016, 1),
        0x7F << 16 | MASTER_TIMEOUT_MS as u32,
        "0x1016:1"
    );
    assert_eq!(sdo_read(&mut bus, 0x6007, 0) as u16 as i16, 3, "0x6007");
    // 0.15 Nm of 0.05 Nm rated; the simulated power stage caps below at 2760 ‰.
    assert_eq!(sdo_read(&mut bus, 0x6072, 0), 3000, "0x6072");
    assert_eq!(sdo_read(&mut bus, 0x6073, 0), 3000, "0x6073");
    let s = sead.status().expect("status");
    assert_eq!(s["state"], "enabled", "{s}");
    sead.kill();
    // The simulator goes on alone; give it the consumer time, the ramp and a guest's stall.
    let t = Instant::now();
    while sdo_read(&mut bus, 0x6077, 0) != 0 || sdo_read(&mut bus, 0x6041, 0) & 0x6F == 0x27 {
        assert!(t.elapsed() < BOUND, "the drive still holds torque");
        std::thread::sleep(Duration::from_millis(100));
    }
    let log = sim.stop();
    let states = drive_state_lines(&log);
    let off = states
        .iter()
        .rev()
        .find(|l| l.contains("cia402=SwitchOnDisabled") && l.contains("master_lost=true"))
        .unwrap_or_else(|| panic!("no switch on disabled after the master was lost: {log:#?}"));
    let deadline = field_ms(off, "consumer_timed_out_ms");
    let ramp = field_ms(off, "state_since_ms") - deadline;
    println!(
        "SIGKILL: consumer deadline (last heartbeat + {MASTER_TIMEOUT_MS} ms) at {deadline} ms, switch on \
         disabled {ramp:.1} ms later (ramp {RAMP_MS} ms), on the simulator's clock: {off}"
    );
    assert!(
        ramp <= RAMP_MS as f64 + 2.0,
        "zero torque {ramp} ms after the deadline"
    );
    if let Some(qs) = states
        .iter()
        .find(|l| l.contains("cia402=QuickStopActive") && l.contains("master_lost=true"))
    {
        assert!(
            (field_ms(qs, "state_since_ms") - deadline).abs() < 1e-6,
            "{qs}"
        );
    }
    assert!(
        log.iter().any(|l| l.contains("consumer_timeouts=1")),
        "{log:#?}"
    );
}

#[test]
fn sigterm_of_sead_trips_no_consumer_heartbeat_emcy() {
    let f = files("term");
    let mut bus = open_bus();
    let (sim, mut sead) = start(&f, &mut bus);
    sead.wait_for("enabled", enabled);
    let (code, log) = sead.stop();
    assert!(code.success(), "{code:?}: {log}");
    // What crossed the bus around the stop: the last SDO traffic and heartbeats of sead.
    let mut seen = Vec::new();
    while let Some(r) = bus.try_recv().unwrap() {
        if let BusEvent::Frame(f) = r.event
            && matches!(f.id(), 0x601 | 0x581 | 0x77F | 0x201 | 0x181)
        {
            seen.push(f);
        }
    }
    let tail: Vec<String> = seen
        .iter()
        .rev()
        .take(30)
        .rev()
        .map(|f| f.to_string())
        .collect();
    println!("last frames before the stop: {tail:?}");
    assert_eq!(
        sdo_read(&mut bus, 0x1016, 1),
        0,
        "0x1016:1 after a clean stop"
    );
    // Three consumer times of silence: no EMCY 0x8130.
    let quiet = Instant::now();
    let mut emcys: Vec<CanFrame> = Vec::new();
    while quiet.elapsed() < Duration::from_millis(3 * MASTER_TIMEOUT_MS) {
        if bus.wait(Duration::from_millis(50)).unwrap() {
            while let Some(r) = bus.try_recv().unwrap() {
                if let BusEvent::Frame(f) = r.event
                    && f.id() == 0x081
                {
                    emcys.push(f);
                }
            }
        }
    }
    assert!(
        !emcys.iter().any(|f| f.data()[..2] == [0x30, 0x81]),
        "{emcys:?}"
    );
    let log = sim.stop();
    assert!(
        log.iter().any(|l| l.contains("consumer_timeouts=0")),
        "{log:#?}"
    );
    assert!(
        !log.iter().any(|l| l.contains("master_lost=true")),
        "{log:#?}"
    );
}

#[test]
fn nmt_reset_node_mid_run_then_reset_and_enable_in_the_same_process() {
    let f = files("nmt");
    let mut bus = open_bus();
    let (sim, mut sead) = start(&f, &mut bus);
    sead.wait_for("enabled", enabled);
    let pid_before = sead.id();
    // NMT reset node 1 (as `cansend vcan0 000#8101`).
    bus.send(&CanFrame::new(0x000, &[0x81, 0x01]).unwrap())
        .unwrap();
    let s = sead.wait_for("a fault", |s| s["state"] == "fault");
    println!("after NMT reset node: {s}");
    assert_eq!(s["fault"], "drive-reboot", "{s}");
    assert_eq!(
        sdo_read(&mut bus, 0x6077, 0),
        0,
        "torque actual after the reset"
    );
    assert_ne!(
        sdo_read(&mut bus, 0x6041, 0) & 0x6F,
        0x27,
        "not operation enabled"
    );
    // Enable is refused until reset; reset re-runs the start-up, enable then works.
    assert!(
        seactl(&f.sock, &["enable"]).is_none(),
        "enable before reset"
    );
    let t = Instant::now();
    while seactl(&f.sock, &["reset"]).is_none() {
        assert!(t.elapsed() < BOUND, "reset refused");
        std::thread::sleep(Duration::from_millis(500));
    }
    sead.wait_for("disabled after reset", |s| s["state"] == "disabled");
    assert!(seactl(&f.sock, &["enable"]).is_some(), "enable after reset");
    sead.wait_for("enabled again", |s| s["state"] == "enabled");
    // The drive: configured again (CST, supervision) and in operation enabled.
    let t = Instant::now();
    while sdo_read(&mut bus, 0x6041, 0) & 0x6F != 0x27 {
        assert!(t.elapsed() < BOUND, "drive not in operation enabled");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(sdo_read(&mut bus, 0x6061, 0) as u8, 10, "CST");
    assert_eq!(
        sdo_read(&mut bus, 0x1016, 1),
        0x7F << 16 | MASTER_TIMEOUT_MS as u32
    );
    assert_eq!(sead.id(), pid_before);
    assert!(sead.child().try_wait().unwrap().is_none(), "same process");
    drop(sead);
    let log = sim.stop();
    let boots = log
        .iter()
        .filter(|l| l.contains("nmt=PreOperational"))
        .count();
    assert!(boots >= 1, "{log:#?}");
}
