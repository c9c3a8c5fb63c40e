//! `sead`: the real-time force-control daemon. Thin: parses arguments, sets up logging, calls the library.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use sead::rt::histogram::Percentiles;
use sead::service::app::{self, Options};
use sead::service::bench::{self, BenchOptions, BenchReport};
use sead::service::config::Settings;
use sead::service::config::budget::can_budgets;

/// Counts heap allocations so that `bench-loop` can prove the loop makes none (one relaxed add each).
#[global_allocator]
static GLOBAL: sead::counting_alloc::Counting = sead::counting_alloc::Counting;

fn allocations() -> u64 {
    sead::counting_alloc::total()
}

#[derive(Parser)]
#[command(
    name = "sead",
    version,
    about = "Real-time force control of a Series Elastic Actuator"
)]
struct Cli {
    /// Configuration file (TOML); see config/sim.toml.
    #[arg(long, default_value = "config/sim.toml", global = true)]
    config: PathBuf,
    /// Validate the configuration and exit.
    #[arg(long)]
    check: bool,
    /// Refuse to run without mlockall, SCHED_FIFO and the CPU affinity.
    #[arg(long)]
    require_rt: bool,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the real loop on the in-process simulated SEA and report its timing.
    BenchLoop {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// SCHED_FIFO priority (default: the configuration's).
        #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
        priority: Option<i32>,
        /// Wake at whole multiples of the period plus this phase (µs), e.g. half a period away from
        /// `cyclictest --secaligned`, so that both can run on one CPU without waking together.
        #[arg(long)]
        phase_us: Option<u64>,
        #[arg(long)]
        json: bool,
    },
    /// Turn a telemetry recording (CSV, or MCAP by its .mcap extension) into an SVG figure.
    Plot {
        file: PathBuf,
        /// Output file (default: the input with .svg).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn init_logging() {
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::filter::LevelFilter::INFO;
    // Under systemd (JOURNAL_STREAM set) log to the journal, else to stderr.
    let journald = std::env::var_os("JOURNAL_STREAM").and_then(|_| tracing_journald::layer().ok());
    match journald {
        Some(layer) => tracing_subscriber::registry()
            .with(filter)
            .with(layer)
            .init(),
        None => tracing_subscriber::registry()
            .with(filter)
            .with(
                tracing_subscriber::fmt::layer()
                    .with_writer(std::io::stderr)
                    // Colours only for a terminal: a log file or a pipe gets plain text.
                    .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())),
            )
            .init(),
    }
}

fn row(name: &str, p: &Percentiles) -> String {
    format!(
        "{name:<22} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
        p.p50, p.p99, p.p999, p.max
    )
}

fn print_table(r: &BenchReport) {
    println!(
        "sead bench-loop: {} cycles at priority {} (real-time: {})",
        r.cycles, r.priority, r.realtime
    );
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9}",
        "µs", "p50", "p99", "p99.9", "max"
    );
    println!("{}", row("wake latency", &r.wake_latency_us));
    let ct = &r.wake_latency_cyclictest_style;
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9}",
        "wake, cyclictest-style", ct.p50_us, ct.p99_us, "", ct.max_us
    );
    println!("{}", row("compute (with sim)", &r.compute_us));
    println!("{}", row("compute (sead only)", &r.compute_without_sim_us));
    println!("{}", row("frame → command", &r.frame_to_command_us));
    println!(
        "overruns {}  allocations {}  minor faults {}",
        r.overruns, r.allocations, r.minor_faults
    );
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logging();
    match cli.cmd {
        None if cli.check => {
            let s =
                Settings::load(&cli.config).with_context(|| format!("{}", cli.config.display()))?;
            println!(
                "force zero: spring pot {:.1} LSB = 0 N (sensor.spring_zero_lsb; seactl tare re-takes it while running)",
                s.first().sensor.params.spring.invert(0.0)
            );
            if s.axes.len() > 1 {
                for a in &s.axes {
                    println!(
                        "axis {}: bus {}, node {}, sensor frame 0x{:03X}",
                        a.name, s.buses[a.bus].name, a.drive.node_id, a.sensor.params.can_id
                    );
                }
            }
            for a in s.advisories() {
                println!("note: {a}");
            }
            let faults = s.simulator.faults.kinds();
            if !faults.is_empty() {
                println!(
                    "simulator faults on axis {} (simulated time, [simulator.faults]): {}",
                    s.axes[s.simulator.faults_axis].name,
                    faults.join(", ")
                );
            }
            let budgets = can_budgets(&s);
            for b in &budgets {
                for l in &b.lines {
                    println!("{l}");
                }
            }
            let over: Vec<&str> = budgets
                .iter()
                .filter(|b| !b.fits)
                .map(|b| b.bus.as_str())
                .collect();
            if !over.is_empty() {
                bail!(
                    "{}: the cyclic frames do not fit on the CAN bus {} (see above)",
                    cli.config.display(),
                    over.join(", ")
                );
            }
            println!("{}: ok", cli.config.display());
        }
        None => app::run(&Options {
            config: cli.config.clone(),
            require_rt: cli.require_rt,
        })
        .with_context(|| format!("sead --config {}", cli.config.display()))?,
        Some(Cmd::BenchLoop {
            seconds,
            priority,
            phase_us,
            json,
        }) => {
            let r = bench::bench_loop(
                &BenchOptions {
                    config: cli.config,
                    seconds,
                    priority,
                    phase_us,
                },
                allocations,
            )?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print_table(&r);
            }
        }
        Some(Cmd::Plot { file, out }) => {
            let out = out.unwrap_or_else(|| file.with_extension("svg"));
            sead::experiments::plot::plot_telemetry(&file, &out)
                .with_context(|| format!("plotting {}", file.display()))?;
            println!("{}", out.display());
        }
    }
    Ok(())
}
