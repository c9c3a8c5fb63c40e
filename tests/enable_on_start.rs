//! `enable_on_start` on a CAN bus: honoured only for a drive whose identity 0x1018 is the project's
//! simulator (here the simulated drive itself, on the in-process bus), refused with a message otherwise
//! (here a drive that never answers). The message for another vendor's drive is in `service::identity`.

use std::time::Duration;

use sead::io::can::{Bus, BusError, CanFrame, Received};
use sead::service::app::{self, AppError};
use sead::service::config::Settings;
use sead::service::simulated::sim_params;
use sead::sim::SimBus;
use sead::sim::faults::FaultsConfig;

/// A bus on which nothing answers.
struct Silent;

impl Bus for Silent {
    fn send(&mut self, _: &CanFrame) -> Result<(), BusError> {
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        Ok(None)
    }
    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        std::thread::sleep(timeout);
        Ok(false)
    }
}

fn settings() -> Settings {
    Settings::parse(include_str!("../config/vcan.toml")).expect("vcan.toml")
}

#[test]
fn the_simulated_drive_may_be_enabled_on_start() {
    let s = settings();
    assert!(s.cycle.enable_on_start, "vcan.toml enables on start");
    let mut bus = SimBus::new(&sim_params(&s, 1, FaultsConfig::default())).expect("sim");
    app::check_drive_may_enable_on_start(&mut bus, &s, 0).expect("the project's simulator");
}

#[test]
fn a_drive_whose_identity_cannot_be_read_is_refused() {
    let s = settings();
    let err = app::check_drive_may_enable_on_start(&mut Silent, &s, 0).expect_err("refused");
    let text = err.to_string();
    println!("{text}");
    assert!(matches!(err, AppError::EnableOnStart(_)), "{err:?}");
    for part in [
        "enable_on_start = true is refused",
        "0x1018",
        "node 1",
        "timed out",
        "set enable_on_start = false",
    ] {
        assert!(text.contains(part), "{part:?} missing in: {text}");
    }
}
