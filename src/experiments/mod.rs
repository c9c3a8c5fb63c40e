//! The paper's experiments on the simulated plant, as library functions `sea-sim experiment` calls: each
//! returns rows (tables / JSON) and figures (SVG).

pub mod bode;
pub mod harness;

pub use harness::{DT, ExperimentError, Setup, Trace, Tuning, run};
pub mod identify;
pub mod interaction;
pub mod report;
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
        _ => Err(ExperimentError::Unknown),
    }
}
