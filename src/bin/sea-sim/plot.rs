//! `sea-sim plot FILE [-o OUT.svg]`: draw a daemon telemetry recording, CSV or MCAP (reference vs force,
//! command, α̂).

use std::path::PathBuf;

use anyhow::Context;

#[derive(clap::Args)]
pub struct Args {
    /// Telemetry recording: a .mcap file, or a CSV with at least the columns t_s, ref_n, force_n, cmd_nm,
    /// alpha_hat.
    file: PathBuf,
    /// Output SVG (default: FILE with the extension .svg).
    #[arg(short, long)]
    out: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let out = args.out.unwrap_or_else(|| args.file.with_extension("svg"));
    sead::experiments::plot::plot_telemetry(&args.file, &out)
        .with_context(|| format!("plotting {}", args.file.display()))?;
    eprintln!("wrote {}", out.display());
    Ok(())
}
