//! The paper's experiments on the simulated plant, as library functions `sea-sim experiment` calls: each
//! returns rows (tables / JSON) and figures (SVG).
//!
//! Conventions: every run closes the loop on `plant::Sea` through its sensors (force from the spring ADC,
//! joint angle from the joint pot), u (Nm) → current u / k_m, applied one 1 ms period late. RMSE is taken
//! between the reference and the measured force (spring ADC, as the paper measured) over the whole run,
//! start-up transient included.
//! Tracking tasks are 40 N sines about zero force at 0.3 Hz (3 periods) and 3 Hz (12 periods) on the
//! clamped joint. All controllers use their `Default` tuning (`Tuning::default`): the MFFCs at the paper's
//! ωc = 10, ωo = 200; PID-FC and DOBC pole-placed on (61) at the same bandwidth.

pub mod alpha_update;
pub mod bode;
pub mod harness;

pub use harness::{DT, ExperimentError, Setup, Trace, Tuning, run};
pub mod identify;
pub mod interaction;
pub mod report;
pub mod robustness;
pub mod smoothness;
pub mod tracking;

pub use report::{Figure, Panel, Report, Row, Series, to_json, to_table};
pub mod plot;

pub use tracking::Length;

/// Run an experiment by its CLI name.
pub fn run_named(
    name: &str,
    tuning: &Tuning,
    seed: u64,
    len: Length,
) -> Result<Report, ExperimentError> {
    match name {
        "alpha-sweep" => tracking::alpha_sweep(tuning, seed, len),
        "tracking" => tracking::tracking(tuning, seed, len),
        "zero-force" => interaction::zero_force(tuning, seed, len),
        "impedance" => interaction::impedance(tuning, seed, len),
        "identify" => identify::identify(seed, len),
        "bode" => bode::bode(tuning, seed, len),
        "smoothness" => smoothness::smoothness(tuning, seed, len),
        "robustness" => robustness::robustness(tuning, seed, robustness::DEFAULT_PLANTS, len),
        _ => Err(ExperimentError::Unknown),
    }
}
