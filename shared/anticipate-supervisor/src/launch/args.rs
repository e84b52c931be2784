//! `anticipate launch`'s command line.

use anticipate_contract::topics::Namespace;
use std::path::PathBuf;

/// `anticipate launch` (what `deploy/launch.sh` runs).
#[derive(Debug, clap::Args)]
pub struct LaunchArgs {
    /// Deterministic lock-step mode (results are a pure function of the scenario).
    #[arg(long)]
    pub lockstep: bool,
    /// Scenario file (TOML); default: the built-in report experiment.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Output folder: summary.json, trace.csv and logs/.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Namespace prefix of every topic and node of this pipeline.
    #[arg(long, value_name = "NS", default_value = anticipate_contract::topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// Feed the controller y* instead of y (the report's fig. 3).
    #[arg(long)]
    pub no_anticipation: bool,
    /// Do not render the figures (PNG) into DIR at the end.
    #[arg(long)]
    pub no_plots: bool,
    /// Folder holding the service binaries (default: the folder of this
    /// executable, else the first folder on PATH that holds all five).
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Before starting, wait until this many tools (e.g. `anticipate record
    /// --lossless`) read the `drive` topic, so that they see tick 0
    /// (`record` opens `drive` after every other topic).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub wait_for_tools: usize,
    /// Seconds the services (and tools) get to connect (default 5, or 60
    /// with --external: time to start those by hand).
    #[arg(long, value_name = "S")]
    pub connect_timeout_s: Option<f64>,
    /// Do not spawn these services (comma-separated): wait for processes
    /// that open their ports as the graph says (our binaries run by hand, or
    /// your own, e.g. a camera tracker as world-simulator).
    #[arg(long, value_name = "SERVICE[,SERVICE...]", value_delimiter = ',')]
    pub external: Vec<String>,
    /// Run a zenoh bridge on ENDPOINT (e.g. tcp/127.0.0.1:7447 on this
    /// machine, or quic/0.0.0.0:7447 with --tls-ca, --tls-cert and --tls-key
    /// for a LAN): remote stages (`anticipate serve`) and tools on other
    /// hosts (`--connect`) attach there.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<anticipate_bridge::Endpoint>,
    /// With --listen on an address other hosts can reach: allow plain TCP
    /// (neither encrypted nor authenticated: anyone who reaches the port
    /// reads every topic and may put samples on the remote services' topics).
    #[arg(long, requires = "listen")]
    pub insecure: bool,
    /// This host's certificates, for a quic/ endpoint.
    #[command(flatten)]
    pub tls: anticipate_bridge::TlsArgs,
    /// Do not spawn these services (comma-separated): another host runs
    /// them with `anticipate serve SERVICE --connect ENDPOINT` (needs
    /// --listen). With TLS, SERVICE@HOST lets only the host whose
    /// certificate's common name is HOST serve it.
    #[arg(
        long,
        value_name = "SERVICE[@HOST][,SERVICE...]",
        value_delimiter = ',',
        requires = "listen"
    )]
    pub remote: Vec<String>,
    /// With --listen: let zenoh scout for peers by multicast and gossip
    /// (off by default: endpoints are explicit).
    #[arg(long, requires = "listen")]
    pub scouting: bool,
    /// SCHED_FIFO for the pipeline: the loop's stages at N, event-detector
    /// at N - 1, the collector at N - 2 (refused without CAP_SYS_NICE or
    /// RLIMIT_RTPRIO: said in one line, then the run goes on without it).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub rt_priority: Option<u8>,
    /// CPU affinity: LIST (e.g. 1 or 0-1) for every process, or
    /// SERVICE=LIST for one (repeat the flag; `launcher` is the collector).
    #[arg(long, value_name = "LIST|SERVICE=LIST")]
    pub cpus: Vec<String>,
    /// Lock every process's memory in RAM after start-up (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// Lock-step: end the run when no row completes for this long, s
    /// (longer than any wait a stage makes by design: a publisher waits at
    /// most 30 s for a restarted reader).
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub stall_timeout_s: f64,
    /// Restart a service that crashes, from its last checkpoint: every
    /// service then saves its state after a batch once 32 ticks have passed
    /// (in /dev/shm/anticipate-DOMAIN-NS/), and in lock-step the trace stays
    /// identical to an uninterrupted run. A service that dies before the
    /// pipeline is connected is not restarted.
    #[arg(long)]
    pub restart: bool,
    /// With --restart: most restarts of one service before the run is given up.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub max_restarts: u32,
    /// Run on a rosbag2 recording (MCAP, CDR) instead of the simulated
    /// world, open loop, in lock-step: the camera's images of --camera
    /// through the tracker and the rest; no ground truth (docs/ros2.md).
    /// The scenario needs a [camera] (its metres a pixel, its tracker).
    #[arg(long, value_name = "FILE", requires = "camera")]
    pub bag: Option<PathBuf>,
    /// The camera's `sensor_msgs/msg/Image` topic: with --bag, the bag's;
    /// without, a live camera on ROS 2 (real time only, no simulated world,
    /// no ground truth; the scenario's [camera] says its size and encoding
    /// and [time] rate_hz its frame rate; docs/ros2.md, "A live camera").
    #[arg(long, value_name = "TOPIC")]
    pub camera: Option<String>,
    /// The `geometry_msgs/msg/Vector3Stamped` control topic: with --bag,
    /// the bag's control that moved the camera (none: it stood still);
    /// with a live camera, where u goes to the pan-tilt (none: nothing
    /// steers the camera).
    #[arg(long, value_name = "TOPIC", requires = "camera")]
    pub control: Option<String>,
}
