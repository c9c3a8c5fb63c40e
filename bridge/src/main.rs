//! `sead-bridge --config FILE`: sead's live view (Foxglove WebSocket, and zenoh with the `zenoh` feature) as
//! a client of its control socket.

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
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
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
    let face = FoxgloveFace::start(fox, &settings.socket, relay)
        .context("starting the Foxglove WebSocket server")?;
    tracing::info!(
        "Foxglove WebSocket on ws://{} (decimation {}, allow_set = {}); sead at {}",
        fox.listen,
        fox.decimation,
        fox.allow_set,
        settings.socket.display()
    );
    let mut faces: Vec<Arc<dyn Face>> = vec![Arc::new(face)];
    if let Some(z) = &settings.zenoh {
        faces.extend(zenoh_face(z, &settings)?);
    }
    match bridge::run(&settings, faces).context("starting the bridge's status thread")? {}
}

#[cfg(feature = "zenoh")]
fn zenoh_face(
    z: &config::ZenohSettings,
    settings: &config::Settings,
) -> anyhow::Result<Option<Arc<dyn Face>>> {
    let loopback_only = z.listen.iter().all(|e| {
        let address = e.split_once('/').map_or("", |(_, a)| a);
        address.starts_with("127.")
            || address.starts_with("[::1]")
            || address.starts_with("localhost:")
    });
    if !loopback_only {
        tracing::warn!(
            "zenoh.listen = {:?}: reachable from the network (docs/ros2.md: TLS and access control){}",
            z.listen,
            if z.accept_setpoints {
                " with accept_setpoints = true"
            } else {
                ""
            }
        );
    }
    // Its own connection: the lease it takes is this connection's, apart from Foxglove's.
    let relay = (z.accept_setpoints || z.accept_enable)
        .then(|| Arc::new(Relay::new(settings.socket.clone())));
    let face =
        sead_bridge::zenoh_face::ZenohFace::start(z, relay).context("starting the zenoh face")?;
    tracing::info!(
        "zenoh {} on {:?} (connect {:?}), keys sead/{}/..., decimation {}, accept_setpoints = {}, \
         accept_enable = {}",
        z.mode.name(),
        z.listen,
        z.connect,
        z.instance,
        z.decimation,
        z.accept_setpoints,
        z.accept_enable
    );
    Ok(Some(Arc::new(face)))
}

#[cfg(not(feature = "zenoh"))]
fn zenoh_face(
    _: &config::ZenohSettings,
    _: &config::Settings,
) -> anyhow::Result<Option<Arc<dyn Face>>> {
    // Observability only (a build without zenoh accepts no network command either): said, not fatal.
    tracing::warn!(
        "the configuration has a [zenoh] table, but this sead-bridge was built without the `zenoh` \
         feature: no zenoh face (cargo build -p sead-bridge --features zenoh)"
    );
    Ok(None)
}
