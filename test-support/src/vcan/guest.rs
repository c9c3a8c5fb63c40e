//! The `sead` binary's configuration in the emulated guest, for every test that runs it: config/vcan.toml
//! with a socket of the test's own and room for a guest that runs code 15-20x slower than the host and can
//! stop a process for 100 ms and more: a 100 Hz loop with a 9 ms collect deadline, stall-tolerant timeouts,
//! and the LESO-MFFC law. The loop's timing at 1 kHz and the EESO's tracking are the host's to judge
//! (benches, `daemon_tracks_a_sine_over_vcan_like_in_process`), not these tests'.
//!
//! Why LESO here: the EESO-MFFC was designed and measured at 1 kHz. At 10 ms its command rings into the
//! torque limit (scripts/long-period-stalls.sh on the host: 3.9 % of enabled cycles without stalls, 5.0 %
//! with ten SIGSTOPs of 70 ms; 0 % at 1 ms), and one guest run of these tests drove the spring to its
//! pot's rail: sead stopped with `sensor-out-of-range` (the right reaction, not what these tests are about).
//! The LESO with α = α0 never reaches the limit there (0 %, largest command 0.019 Nm; it tracks worse,
//! which these tests do not judge).

/// The loop period in the guest; `sea-sim run` advances its plant by the same step per SYNC.
const GUEST_PERIOD_MS: u64 = 10;
/// Guest-sized consumer time of the drive's supervision of sead (0x1016).
pub const MASTER_TIMEOUT_MS: u64 = 1000;

/// config/vcan.toml for the guest, with `sock` as its control socket.
pub fn sead_config(sock: &str) -> String {
    let shipped = include_str!("../../../config/vcan.toml");
    let replacements = [
        (
            "path = \"/tmp/sead-vcan.sock\"",
            format!("path = \"{sock}\""),
        ),
        ("kind = \"eeso-mffc\"", "kind = \"leso-mffc\"".into()),
        ("stale_cycles = 2", "stale_cycles = 1000".into()),
        (
            "overrun_fault_after = 50",
            "overrun_fault_after = 100000".into(),
        ),
        (
            "heartbeat_timeout_ms = 100",
            "heartbeat_timeout_ms = 5000".into(),
        ),
        ("sdo_timeout_ms = 100", "sdo_timeout_ms = 5000".into()),
        ("state_timeout_ms = 200", "state_timeout_ms = 5000".into()),
        ("status_line = true", "status_line = false".into()),
        (
            "master_timeout_ms = 50",
            format!("master_timeout_ms = {MASTER_TIMEOUT_MS}"),
        ),
        (
            "tpdo_missing_cycles = 3",
            "tpdo_missing_cycles = 1000".into(),
        ),
        ("lost_max = 20", "lost_max = 100000".into()),
        (
            "period_us = 1000",
            format!("period_us = {}", GUEST_PERIOD_MS * 1000),
        ),
        (
            "collect_deadline_us = 500",
            "collect_deadline_us = 9000".into(),
        ),
    ];
    let mut text = shipped.to_owned();
    for (from, to) in replacements {
        assert!(
            text.contains(from),
            "config/vcan.toml changed: no `{from}` to make the guest's `{to}`"
        );
        text = text.replace(from, &to);
    }
    text
}

/// `sea-sim run`'s configuration in the guest: the plant steps by the guest's loop period.
pub fn sea_sim_config() -> String {
    format!("period_s = {}\n", GUEST_PERIOD_MS as f64 / 1e3)
}
