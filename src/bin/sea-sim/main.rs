//! `sea-sim`: the simulated SEA. `experiment` runs the paper's experiments offline; `run` puts the emulated
//! drive and sensor board on a CAN interface; `plot` turns a recording into a figure.

mod ethercat;
mod experiment;
mod plot;
mod replay;
mod run;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "sea-sim", version, about = "Simulated Series Elastic Actuator")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one of the paper's experiments on the simulated plant.
    Experiment(experiment::Args),
    /// Emulate the sensor board and the CiA 402 drive on a CAN interface.
    Run(run::Args),
    /// Turn a telemetry recording (CSV) into a figure.
    Plot(plot::Args),
    /// Emulate an EtherCAT SubDevice (register-level ESC) on a network interface.
    Ethercat(ethercat::Args),
    /// Replay an MCAP recording through the same loop offline and compare every command exactly.
    Replay(replay::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Experiment(a) => experiment::main(a),
        Cmd::Run(a) => run::main(a),
        Cmd::Plot(a) => plot::main(a),
        Cmd::Ethercat(a) => ethercat::main(a),
        Cmd::Replay(a) => replay::main(a),
    }
}
