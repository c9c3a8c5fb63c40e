//! `sead-bridge --config FILE`: sead's live view (Foxglove WebSocket) as a client of its control socket.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Parser;
use sead_bridge::face::Face;
use sead_bridge::foxglove_face::FoxgloveFace;
use sead_bridge::relay::Relay;
use sead_bridge::{bridge, config};

#[derive(Parser)]
#[command(
    version,
    about = "sead's live view: a control-socket client serving the Foxglove WebSocket protocol"
)]
struct Cli {
    /// The bridge's TOML configuration (see config/bridge-sim.toml).
    #[arg(long)]
    config: PathBuf,
    /// Check the configuration and exit.
    #[arg(long)]
    check: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_max_level(tracing::Level::INFO)
        .init();
    let cli = Cli::parse();
    let settings = config::load(&cli.config)?;
    if cli.check {
        println!("{settings:#?}");
        return Ok(());
    }
    let fox = &settings.foxglove;
    if !fox.listen.ip().is_loopback() {
        tracing::warn!(
            "foxglove.listen = {}: reachable from the network, and the WebSocket has no authentication{}",
            fox.listen,
            if fox.allow_set {
                " (allow_set = true: anyone there may set gains and mode)"
            } else {
                ""
            }
        );
    }
    let relay = fox
        .allow_set
        .then(|| Arc::new(Relay::new(settings.socket.clone())));
    let face = FoxgloveFace::start(fox, relay).context("starting the Foxglove WebSocket server")?;
    tracing::info!(
        "Foxglove WebSocket on ws://{} (decimation {}, allow_set = {}); sead at {}",
        fox.listen,
        fox.decimation,
        fox.allow_set,
        settings.socket.display()
    );
    let faces: Vec<Arc<dyn Face>> = vec![Arc::new(face)];
    match bridge::run(&settings, faces).context("starting the bridge's status thread")? {}
}
