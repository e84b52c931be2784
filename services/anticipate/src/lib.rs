//! The `anticipate` command line as a library: each subcommand is a function
//! that can be called in-process. Model arithmetic lives in `anticipate-model`, transport in `anticipate-ipc`.

use anticipate_model::output::{self, Summary};
use anticipate_model::reference;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

pub mod domain_cmd;
pub mod evaluate;
pub mod frame_tools;
pub mod plot;
pub use anticipate_recording::{record, replay, rundata};
pub mod score_cmd;
pub mod sweep;
pub mod tools;

use anticipate_bench::{frames, latency, ring};
use anticipate_supervisor::{launch, serve};
#[cfg(feature = "view")]
use anticipate_view as view;

/// Online event segmentation by adaptive strong anticipation (Nery and Ventura, RT-701-10).
#[derive(Debug, Parser)]
#[command(name = "anticipate", version = anticipate_model::build_info::VERSION, about)]
pub struct Cli {
    /// The domain: an isolated iceoryx2 world on this machine (default: this
    /// user's own, user<UID>); see `anticipate domain`.
    #[arg(long, global = true, value_name = "NAME", env = anticipate_ipc::ipc::DOMAIN_ENV)]
    pub domain: Option<anticipate_ipc::ipc::Domain>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the whole loop in one process (the reference run) and write DIR/summary.json and DIR/trace.csv.
    Simulate(SimulateArgs),
    /// Start the five-process pipeline over iceoryx2 (what deploy/launch.sh runs) and collect its run.
    Launch(launch::LaunchArgs),
    /// List the live topics of a pipeline with type, publishers, subscribers and measured rate.
    Topics(tools::TopicsArgs),
    /// Print a topic's samples as JSON Lines (header fields included), e.g. `anticipate tap adaptive | jq .v`.
    Tap(tools::TapArgs),
    /// Record topics to an MCAP file (JSON messages with JSON schemas) that Foxglove and mcap readers open.
    Record(record::RecordArgs),
    /// Publish a recording's samples into a namespace (real time on the recorded schedule, or lock-step), e.g. as the world of `launch --external world-simulator`.
    Replay(replay::ReplayArgs),
    /// Watch a running pipeline live: a Foxglove WebSocket server (Foxglove, Lichtblick) and, on the same port, a page of our own at /.
    #[cfg(feature = "view")]
    View(view::ViewArgs),
    /// Watch a running pipeline live: a Foxglove WebSocket server (Foxglove, Lichtblick) and, on the same port, a page of our own at /.
    #[cfg(not(feature = "view"))]
    #[command(disable_help_flag = true)]
    View(NotBuilt),
    /// Publish a running pipeline's topics on ROS 2 as stock messages (sensor_msgs, geometry_msgs), over DDS.
    Ros2(anticipate_ros2::Ros2Args),
    /// Render the report's figures as PNG from a run's output folder or an MCAP recording.
    Plot(plot::PlotArgs),
    /// Match detected events to the true changes: delays, misses, false alarms, precision, recall, F1.
    Score(score_cmd::ScoreArgs),
    /// Every detector on a suite of seeded random scenarios, calibrated to one false-alarm rate: recall, false alarms, delays, F1.
    Evaluate(evaluate::EvaluateArgs),
    /// Run the scenario across the values of one key, with and without anticipation (e.g. --set perception.delay_ticks=5:200:5).
    Sweep(sweep::SweepArgs),
    /// A latency measurement run on a real-time pipeline: per hop, end to end, jitter, CPU, memory.
    Latency(latency::LatencyArgs),
    /// Run the bare iceoryx2 ring (the transport's floor) on its own and print what it measured as JSON.
    Ring(ring::RingRunArgs),
    /// The latency of one hop against the payload's size (96 B to 6 MiB): iceoryx2 loaned in place, iceoryx2 with a copy, a Unix socket.
    FramesBench(frames::FramesBenchArgs),
    /// Run some of the pipeline's services on this host for a launcher on another (`launch --remote SERVICE --listen ENDPOINT` there).
    Serve(serve::ServeArgs),
    /// Show a domain (iceoryx2's folder and prefix, what runs in it), or print its iceoryx2 config for iox2 and the language bindings.
    Domain(domain_cmd::DomainArgs),
    /// Print the sample definitions for another language, generated from the Rust types: a C header or a Python ctypes module.
    Headers(HeadersArgs),
    /// One node of the bare iceoryx2 ring used as the baseline (spawned by `latency --baseline`).
    #[command(hide = true)]
    RingNode(ring::RingArgs),
    /// The receiving end of `frames-bench` (spawned by it).
    #[command(hide = true)]
    FramesNode(frames::FramesNodeArgs),
}

/// `anticipate simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Scenario file (TOML); default: the built-in report experiment (deploy/scenarios/paper.toml).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Feed the controller the adaptive response y* instead of the anticipated y (the report's fig. 3).
    #[arg(long)]
    pub no_anticipation: bool,
    /// Do not render the figures (PNG) into DIR at the end.
    #[arg(long)]
    pub no_plots: bool,
}

/// `anticipate headers`.
#[derive(Debug, clap::Args)]
pub struct HeadersArgs {
    /// The language.
    #[arg(long, value_enum)]
    pub lang: anticipate_ipc::headers::Lang,
}

/// `anticipate headers`: the definitions on stdout.
pub fn headers(args: &HeadersArgs) -> Result<(), Failure> {
    let text = anticipate_ipc::headers::generate(args.lang)
        .map_err(|e| fail1(anyhow::anyhow!("cannot generate the definitions: {e}")))?;
    print!("{text}");
    Ok(())
}

pub use anticipate_contract::failure::Failure;
pub(crate) use anticipate_contract::failure::{check_out_dir, fail1, load_scenario};

impl Command {
    /// Whether the command only reads files and prints a report (no
    /// socket, no pipeline): `anticipate score ... | head` then ends
    /// quietly when `head` closes the pipe, as a Unix tool does, instead
    /// of panicking on the write (Rust ignores SIGPIPE; `main` restores it
    /// for these).
    pub fn is_report(&self) -> bool {
        matches!(
            self,
            Self::Simulate(_)
                | Self::Plot(_)
                | Self::Score(_)
                | Self::Evaluate(_)
                | Self::Sweep(_)
                | Self::Domain(_)
                | Self::Headers(_)
        )
    }
}

/// Runs one subcommand.
pub fn run(cli: Cli) -> Result<(), Failure> {
    let connects = match &cli.command {
        Command::Topics(a) => a.remote.connect.is_some(),
        Command::Tap(a) => a.remote.connect.is_some(),
        Command::Record(a) => a.remote.connect.is_some(),
        Command::Latency(a) => a.remote.connect.is_some(),
        #[cfg(feature = "view")]
        Command::View(a) => a.remote.connect.is_some(),
        _ => false,
    };
    if connects {
        // ANTICIPATE_DOMAIN exported for the local pipelines does not stop
        // a tool that reads a remote one; only an explicit --domain does.
        let from_env = std::env::var("ANTICIPATE_DOMAIN").ok();
        let explicit = cli
            .domain
            .as_ref()
            .is_some_and(|d| from_env.as_deref() != Some(d.to_string().as_str()));
        if explicit {
            return Err(Failure::usage(anyhow::anyhow!(
                "--connect reads the remote pipeline in a private domain of its own: leave out --domain"
            )));
        }
        anticipate_ipc::ipc::set_domain(anticipate_bridge::Mirror::domain());
    } else if let Some(d) = cli.domain {
        anticipate_ipc::ipc::set_domain(d);
    }
    match cli.command {
        Command::Simulate(args) => simulate(&args),
        Command::Launch(args) => launch::launch(&args, &plot_run),
        Command::Topics(args) => tools::topics(&args),
        Command::Tap(args) => tools::tap(&args),
        Command::Record(args) => record::record(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Replay(args) => replay::run(&args),
        #[cfg(feature = "view")]
        Command::View(args) => view::run(&args),
        #[cfg(not(feature = "view"))]
        Command::View(_) => Err(NotBuilt::error("view", "live view")),
        Command::Ros2(args) => anticipate_ros2::run(&args),
        Command::Score(args) => score_cmd::run(&args),
        Command::Latency(args) => latency::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Domain(args) => domain_cmd::run(&args),
        Command::Headers(args) => headers(&args),
        Command::RingNode(args) => ring::node(&args),
        Command::Ring(args) => ring::run_standalone(&args),
        Command::FramesBench(args) => frames::run(&args).map(|_| ()),
        Command::FramesNode(args) => frames::node(&args),
    }
}

/// A command this build leaves out (`deploy/launch.sh` builds the report's
/// run only); whatever follows it on the command line is not read.
#[derive(Debug, clap::Args)]
pub struct NotBuilt {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

impl NotBuilt {
    /// The error of running `command`, which needs `what`.
    #[allow(dead_code)]
    fn error(command: &str, what: &str) -> Failure {
        Failure::usage(anyhow::anyhow!(
            "this build of anticipate has no {what} (`anticipate {command}`): deploy/install.sh builds everything, or cargo build --release -p anticipate"
        ))
    }
}

/// `anticipate simulate`.
pub fn simulate(args: &SimulateArgs) -> Result<(), Failure> {
    let mut scenario = load_scenario(args.scenario.as_deref())?;
    if args.no_anticipation {
        scenario.controller.anticipation = false;
    }
    check_out_dir(&args.out)?;
    let t_run = std::time::Instant::now();
    let mut lp = reference::ReferenceLoop::new(&scenario);
    let rows: Vec<_> = (0..scenario.ticks()).map(|_| lp.step()).collect();
    let run = t_run.elapsed();
    let mut summary = Summary::from_rows(
        anticipate_model::output::RunMode::InProcess,
        &scenario,
        &rows,
    );
    summary.camera = lp.camera_counts();
    let t_write = std::time::Instant::now();
    let written = output::write_run(&args.out, &summary, &rows).and_then(|()| {
        output::write_timing(&args.out, &[("run", run), ("write", t_write.elapsed())])
    });
    written.map_err(|e| Failure {
        error: anyhow::anyhow!("cannot write {e}"),
        code: 1,
    })?;
    print!("{}", summary.human());
    println!(
        "wrote {} and {}",
        args.out.join("summary.json").display(),
        args.out.join("trace.csv").display()
    );
    if !args.no_plots {
        plot_run(&args.out);
    }
    Ok(())
}

/// Renders the figures of a finished run into its folder; a failure to plot
/// is reported but does not fail the run (its data files are written).
pub fn plot_run(dir: &Path) {
    let res = rundata::load(dir).and_then(|d| plot::render_all(&d, dir));
    match res {
        Ok(files) => println!("figures: {} PNG files in {}", files.len(), dir.display()),
        Err(e) => eprintln!("anticipate: no figures: {:#}", e.error),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The command stays in the help of a build without the view, and
    /// running it says how to build it instead of "unrecognized subcommand".
    #[cfg(not(feature = "view"))]
    #[test]
    fn view_in_a_build_without_it_is_refused_naming_how_to_build_it() {
        let cli = Cli::try_parse_from(["anticipate", "view", "--port", "9"])
            .unwrap_or_else(|e| panic!("{e}"));
        let Err(e) = run(cli) else {
            panic!("view ran in a build without it");
        };
        assert_eq!(e.code, 2);
        let said = format!("{:#}", e.error);
        assert!(
            said.starts_with("this build of anticipate has no live view (`anticipate view`)"),
            "{said}"
        );
    }

    #[test]
    fn every_command_is_in_the_help_whatever_the_build() {
        use clap::CommandFactory;
        let names: Vec<String> = Cli::command()
            .get_subcommands()
            .filter(|c| !c.is_hide_set())
            .map(|c| c.get_name().to_owned())
            .collect();
        for want in ["launch", "serve", "view", "tap", "latency", "replay"] {
            assert!(
                names.iter().any(|n| n == want),
                "{want} missing from {names:?}"
            );
        }
    }
}
