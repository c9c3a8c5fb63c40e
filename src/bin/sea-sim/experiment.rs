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
    Smoothness,
    AlphaUpdate,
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
            Name::Smoothness => "smoothness",
            Name::AlphaUpdate => "alpha-update",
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
    if let Name::AlphaUpdate = args.name {
        return alpha_update(args.plants.max(1), len, args.json);
    }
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

/// `alpha-update`: the EESO's α̂ updates compared (one line or JSON object per candidate).
fn alpha_update(plants: usize, len: Length, json: bool) -> anyhow::Result<()> {
    let cands = experiments::alpha_update::compare(plants, len).context("alpha-update failed")?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "experiment": "alpha-update",
                "results": cands,
            }))?
        );
        return Ok(());
    }
    println!(
        "{:<32} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>4}",
        "update",
        "d_rmse",
        "d_tv",
        "d_lim%",
        "spr0.3",
        "spr3",
        "ratio",
        "w_0.3",
        "w_3",
        "w_zf",
        "w_imp",
        "zf_med",
        "unst"
    );
    for c in &cands {
        let w = c.robust_worst_n;
        println!(
            "{:<32} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>4}",
            c.update,
            c.daemon_rmse_n,
            c.daemon_cmd_tv_nm_per_s,
            c.daemon_at_limit_pct,
            c.spread_03,
            c.spread_3,
            c.worst_ratio_to_before,
            w[0],
            w[1],
            w[2],
            w[3],
            c.zero_force_median_n,
            c.unstable
        );
    }
    Ok(())
}
