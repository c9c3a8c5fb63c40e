//! The shipped binaries on a real bus, watched by can-utils. `sea-sim run` answers `cansend` with the CiA
//! 301/402 identifiers and layouts (NMT 0x000, SYNC 0x080, TPDO1 0x181, SDO 0x601/0x581, heartbeat 0x701, the
//! sensor board's 0x120); the `sead` binary itself (RT thread, sleep loop, control socket, SIGTERM) drives
//! `sea-sim run` and stops it safely, as `candump` and `seactl` see it.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sead::io::can::candump::parse_line;
use sead::io::can::{BusEvent, CanFrame};
use sead::io::canopen::pdo::Rpdo1;

use sead_test_support::process::{Sead, Terminated, bin, status, temp_dir};
use sead_test_support::vcan::guest;

const IFACE: &str = "vcan0";
/// Generous: the emulated guest is 15-20x slower than the host. It only stops a hung test.
const BOUND: Duration = Duration::from_secs(30);

/// A child process ended (SIGTERM, then SIGKILL after 5 s) when dropped.
fn proc(child: Child) -> Terminated {
    Terminated::new(child, Duration::from_secs(5))
}

/// `candump -L vcan0`, its lines parsed into frames as they come.
struct Candump {
    _proc: Terminated,
    frames: Arc<Mutex<Vec<CanFrame>>>,
}

impl Candump {
    fn start() -> Self {
        let mut child = Command::new("stdbuf")
            .args(["-oL", "candump", "-L", IFACE])
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn candump (can-utils)");
        let out = child.stdout.take().expect("candump stdout");
        let frames = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&frames);
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let rec = parse_line(&line).unwrap_or_else(|e| {
                    panic!("candump wrote a line we cannot read: {line:?}: {e}")
                });
                assert_eq!(rec.iface, IFACE);
                if let BusEvent::Frame(f) = rec.event {
                    sink.lock().unwrap().push(f);
                }
            }
        });
        // candump has its socket bound once it has seen one frame; send one of our own until it shows up.
        let dump = Self {
            _proc: proc(child),
            frames,
        };
        dump.wait_for("candump to listen", || cansend("7FF#"), |f| f.id() == 0x7FF);
        dump
    }

    /// Repeats `act` every 200 ms until a frame matching `want` has been dumped; returns that frame.
    fn wait_for(
        &self,
        what: &str,
        mut act: impl FnMut(),
        want: impl Fn(&CanFrame) -> bool,
    ) -> CanFrame {
        let t = Instant::now();
        let mut seen = 0;
        while t.elapsed() < BOUND {
            act();
            let give_up = Instant::now() + Duration::from_millis(200);
            while Instant::now() < give_up {
                let frames = self.frames.lock().unwrap();
                if let Some(f) = frames[seen..].iter().find(|f| want(f)) {
                    return *f;
                }
                seen = frames.len();
                drop(frames);
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        panic!("no frame for {what} within {BOUND:?}");
    }
}

fn cansend(frame: &str) {
    let ok = Command::new("cansend")
        .args([IFACE, frame])
        .status()
        .expect("run cansend (can-utils)")
        .success();
    assert!(ok, "cansend {IFACE} {frame} failed");
}

#[test]
fn sea_sim_speaks_cia_301_402_to_cansend_and_candump() {
    let dump = Candump::start();
    let _sim = proc(
        Command::new(bin("sea-sim"))
            .args(["run", "--iface", IFACE])
            .spawn()
            .expect("spawn sea-sim run"),
    );

    // Boot-up: heartbeat id 0x700 + node, one byte, state 0 (boot-up) or a later one once it is up.
    let hb = dump.wait_for("the heartbeat", || {}, |f| f.id() == 0x701);
    assert_eq!(hb.len(), 1, "heartbeat carries one byte: {hb}");

    // SDO expedited upload of 0x1000:00 (device type): `43` = 4 bytes expedited, a 402 servo drive.
    let up = dump.wait_for(
        "an SDO answer to 601#40001000",
        || cansend("601#4000100000000000"),
        |f| f.id() == 0x581,
    );
    assert_eq!(
        up.data()[..4],
        [0x43, 0x00, 0x10, 0x00],
        "upload response {up}"
    );
    let device_type = u32::from_le_bytes([up.data()[4], up.data()[5], up.data()[6], up.data()[7]]);
    assert_eq!(
        device_type & 0xFFFF,
        402,
        "device profile in 0x1000 ({device_type:#x})"
    );

    // An object that does not exist: abort `80`, same index, code 0x06020000.
    let abort = dump.wait_for(
        "an SDO abort for 0x5FFF",
        || cansend("601#40FF5F0000000000"),
        |f| f.id() == 0x581 && f.data()[0] == 0x80,
    );
    assert_eq!(
        abort.data(),
        [0x80, 0xFF, 0x5F, 0x00, 0x00, 0x00, 0x02, 0x06],
        "abort frame {abort}"
    );

    // NMT start (0x000, [0x01, node]) → heartbeats say operational (0x05).
    dump.wait_for(
        "an operational heartbeat after NMT start",
        || cansend("000#0101"),
        |f| f.id() == 0x701 && f.data() == [0x05],
    );

    // SYNC (0x080, no data) → TPDO1 (statusword, torque actual, position actual: 8 bytes) and the sensor
    // board's 8-byte sample.
    let tpdo = dump.wait_for("TPDO1 after SYNC", || cansend("080#"), |f| f.id() == 0x181);
    assert_eq!(tpdo.len(), 8, "TPDO1 {tpdo}");
    let statusword = u16::from_le_bytes([tpdo.data()[0], tpdo.data()[1]]);
    assert_eq!(
        statusword & 0x004F,
        0x0040,
        "a fresh drive is 'switch on disabled' (statusword {statusword:#06x})"
    );
    let sensor = dump.wait_for(
        "a sensor frame after SYNC",
        || cansend("080#"),
        |f| f.id() == 0x120,
    );
    assert_eq!(sensor.len(), 8, "sensor frame {sensor}");
}

/// The guest's sead config and `sea-sim run`'s (`tag` in their names, in the temp folder), candump on the
/// bus, `sea-sim run` on it and booted: (candump, simulator, sead's config, its socket, the simulator's).
fn sea_sim_running(tag: &str) -> (Candump, Terminated, PathBuf, PathBuf) {
    let dir = temp_dir(&format!("binaries-{tag}"));
    let sock = dir.join("sead.sock");
    let config = dir.join("sead.toml");
    std::fs::write(&config, guest::sead_config(sock.to_str().expect("utf-8"))).expect("config");
    let sim_config = dir.join("sea-sim.toml");
    std::fs::write(&sim_config, guest::sea_sim_config()).expect("write sea-sim config");
    let dump = Candump::start();
    let sim = proc(
        Command::new(bin("sea-sim"))
            .args(["run", "--iface", IFACE, "--config"])
            .arg(&sim_config)
            .spawn()
            .expect("spawn sea-sim run"),
    );
    dump.wait_for("sea-sim's boot-up", || {}, |f| f.id() == 0x701);
    (dump, sim, config, sock)
}

#[test]
fn sead_binary_drives_sea_sim_and_stops_safely() {
    let (dump, _sim, config, sock) = sea_sim_running("drives");
    // Killed if a failing assertion below ends the test: a sead left running keeps sending SYNC and RPDO1
    // on vcan0 and breaks the tests after this one.
    let mut sead = Sead::spawn(&config, &sock, &sock.with_extension("log"));
    // Running: enabled, no fault, cycles advancing, torque actually commanded in operation enabled.
    let t = Instant::now();
    let first = loop {
        assert!(
            t.elapsed() < BOUND * 2,
            "sead never reported enabled: {:?}",
            status(&sock)
        );
        if let Some(s) = status(&sock) {
            // A fault latches until a reset: waiting on would only hide it.
            assert!(s["fault"].is_null(), "sead faulted before running: {s}");
            if s["state"] == "enabled" && s["cycles"].as_u64().is_some_and(|c| c > 200) {
                break s;
            }
        }
        assert!(
            sead.child().try_wait().expect("poll sead").is_none(),
            "sead exited early: {}",
            sead.log_text()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(first["fault"].is_null(), "fault while running: {first}");
    std::thread::sleep(Duration::from_secs(1));
    let later = status(&sock).expect("status while running");
    assert_eq!(later["state"], "enabled", "{later}");
    assert!(
        later["cycles"].as_u64() > first["cycles"].as_u64(),
        "cycles do not advance: {first} then {later}"
    );
    let rpdos = || -> Vec<Rpdo1> {
        let frames = dump.frames.lock().unwrap();
        frames
            .iter()
            .filter(|f| f.id() == 0x201)
            .map(|f| Rpdo1::decode(f).expect("RPDO1 is 4 bytes"))
            .collect()
    };
    assert!(
        rpdos()
            .iter()
            .any(|r| r.controlword & 0x000F == 0x000F && r.target_torque != 0),
        "no torque commanded in operation enabled"
    );

    // SIGTERM: exit 0, and the last command on the bus is zero torque with the drive no longer enabled.
    let (code, log) = sead.stop();
    assert!(code.success(), "sead exit status {code:?}: {log}");
    std::thread::sleep(Duration::from_millis(500));
    let last = *rpdos().last().expect("RPDOs were seen");
    assert_eq!(last.target_torque, 0, "last command {last:?}");
    assert_ne!(
        last.controlword & 0x000F,
        0x000F,
        "drive still told 'enable operation': {last:?}"
    );
    let _ = std::fs::remove_dir_all(config.parent().expect("its folder"));
}

#[test]
fn a_second_sead_on_the_same_config_sends_nothing_to_the_live_drive() {
    let (dump, _sim, config, sock) = sea_sim_running("second");
    let first = Sead::spawn(&config, &sock, &sock.with_extension("log"));
    // Running (its state is the guest's business: a stalled guest may fault it; the second must change
    // none of it).
    let t = Instant::now();
    let before = loop {
        assert!(
            t.elapsed() < BOUND * 2,
            "the first sead never ran: {:?}",
            status(&sock)
        );
        if let Some(s) = status(&sock)
            && s["cycles"].as_u64().is_some_and(|c| c > 200)
        {
            break s;
        }
        std::thread::sleep(Duration::from_millis(200));
    };

    // The second one: refused, naming the first's PID; nothing of it on the bus (no NMT 0x000, no SDO
    // request 0x601: the first one's start-up is long over, so any such frame would be the second's).
    let seen_before = dump.frames.lock().unwrap().len();
    let (code, err) = Sead::spawn(&config, &sock, &sock.with_extension("second.log")).wait_exit();
    assert!(!code.success(), "the second sead ran: {err}");
    assert!(
        err.contains(&format!("another sead (PID {})", first.id())),
        "{err}"
    );
    std::thread::sleep(Duration::from_millis(500));
    let frames = dump.frames.lock().unwrap()[seen_before..].to_vec();
    assert!(
        !frames.iter().any(|f| f.id() == 0x000 || f.id() == 0x601),
        "the second sead spoke to the drive: {:?}",
        frames
            .iter()
            .filter(|f| f.id() == 0x000 || f.id() == 0x601)
            .collect::<Vec<_>>()
    );
    let after = status(&sock).expect("the first still answers");
    println!("first sead before the second: {before}\nafter: {after}");
    // The first is still the one serving and running. Its state is not compared here: the emulated guest
    // stalls, and a stall alone has faulted the first one mid-test (seen once: `sensor-reboot`); that the
    // second changes nothing of a running daemon's state is `daemon_process`'s check, on the host.
    assert!(
        after["cycles"].as_u64() > before["cycles"].as_u64(),
        "the first stopped running: {before} -> {after}"
    );
    let _ = first.stop();
    let _ = std::fs::remove_dir_all(config.parent().expect("its folder"));
}

#[test]
fn enable_on_start_is_refused_when_no_drive_says_it_is_the_simulator() {
    // vcan.toml enables on start; with no sea-sim on the bus the identity 0x1018 cannot be read.
    let dir = temp_dir("binaries-noid");
    let sock = dir.join("sead.sock");
    let config = dir.join("sead.toml");
    let text = guest::sead_config(sock.to_str().expect("utf-8"))
        .replace("sdo_timeout_ms = 5000", "sdo_timeout_ms = 500");
    std::fs::write(&config, text).expect("write config");
    let sead = Sead::spawn(&config, &sock, &dir.join("sead.log"));
    let (code, err) = sead.wait_exit();
    assert!(!code.success(), "{err}");
    assert!(
        err.contains("enable_on_start = true is refused") && err.contains("could not be read"),
        "{err}"
    );
    assert!(!sock.exists(), "no socket was made");
    let _ = std::fs::remove_dir_all(&dir);
}
