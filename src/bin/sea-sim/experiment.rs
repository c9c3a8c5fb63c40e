//! `sea-sim experiment NAME [--json] [--plot DIR] [--seed N] [--plants N]`: run one of the paper's experiments on the
//! simulated plant and print a table (or JSON), optionally writing SVG figures.

use std::path::PathBuf;

use anyhow::Context;
use sead::experiments::{self, Length, Report, Tuning};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Name {
    AlphaSweep,
    Tracking,
    ZeroForce,
    Impedance,
    Identify,
    Bode,
    Robustness,
}

impl Name {
    fn as_str(self) -> &'static str {
        match self {
            Name::AlphaSweep => "alpha-sweep",
            Name::Tracking => "tracking",
            Name::ZeroForce => "zero-force",
            Name::Impedance => "impedance",
            Name::Identify => "identify",
            Name::Bode => "bode",
            Name::Robustness => "robustness",
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Which experiment.
    #[arg(value_enum)]
    name: Name,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Write SVG figures into this directory.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Plants of the robustness experiment (seeds SEED … SEED + N − 1).
    #[arg(long, default_value_t = experiments::robustness::DEFAULT_PLANTS)]
    plants: usize,
    /// Shorter runs (what the integration tests use).
    #[arg(long)]
    quick: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let len = if args.quick {
        Length::Quick
    } else {
        Length::Full
    };
    let name = args.name.as_str();
    let tuning = Tuning::default();
    let report: Report = match args.name {
        Name::Robustness => {
            experiments::robustness::robustness(&tuning, args.seed, args.plants.max(1), len)
        }
        _ => experiments::run_named(name, &tuning, args.seed, len),
    }
    .with_context(|| format!("experiment {name} failed"))?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&experiments::to_json(name, &report.rows))?
        );
    } else {
        print!("{}", experiments::to_table(&report.rows));
    }
    if let Some(dir) = args.plot {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for fig in &report.figures {
            let path = dir.join(format!("{}.svg", fig.name));
            experiments::plot::write_svg(fig, &path)
                .with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}
