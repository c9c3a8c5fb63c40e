//! `sea-sim replay FILE.mcap [--config OTHER.toml] [--other-build]`: step the loop offline over a
//! recording's inputs from its snapshot and compare every cycle's command with the recorded one
//! (`sead::service::replay`); exits non-zero on a mismatch.

use std::path::PathBuf;

use anyhow::Context;

#[derive(clap::Args)]
pub struct Args {
    /// An MCAP recording made by `seactl record FILE.mcap`.
    file: PathBuf,
    /// Another configuration: report the open-loop difference of the commands it would have sent to the
    /// recorded inputs (its gains; everything else from the recording).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Replay a recording made by another build (labelled; not an exact comparison).
    #[arg(long)]
    other_build: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let bytes =
        std::fs::read(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    let rec = sead::service::replay::read_recording(&bytes)
        .with_context(|| format!("{}", args.file.display()))?;
    let other_config = match &args.config {
        Some(p) => {
            Some(std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?)
        }
        None => None,
    };
    let opts = sead::service::replay::ReplayOptions {
        other_config,
        other_build: args.other_build,
    };
    let report = sead::service::replay::replay(&rec, &opts)
        .with_context(|| format!("replaying {}", args.file.display()))?;
    print!("{}", report.render());
    if report.mismatched_cycles > 0 {
        anyhow::bail!(
            "{} of {} cycles differ from the recording",
            report.mismatched_cycles,
            report.cycles
        );
    }
    if report.cycles == 0 {
        anyhow::bail!("no cycle could be compared");
    }
    Ok(())
}
