//! `anticipate latency`: a latency measurement run on a real-time pipeline,
//! from the samples' header timestamps, optionally against the bare ring.

use crate::ring::{self, RingResult};
use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::graph::{Pipeline, Role};
use anticipate_contract::samples::{FLAG_DEADLINE_MISSED, FLAG_LAST_TICK, Header};
use anticipate_contract::topics::{self, Namespace, Topic, Visit};
use anticipate_ipc::ipc::{Flow, Inbox, Ipc, TransferError, Wakeable, wait_loop};
use anticipate_ipc::tool as tools;
use anyhow::anyhow;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `anticipate latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// Seconds to measure (or until the run ends).
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub duration: f64,
    /// The full figures as JSON (a histogram PNG is written beside it).
    #[arg(long, value_name = "FILE", default_value = "latency.json")]
    pub out: PathBuf,
    /// Also run a bare iceoryx2 ring (same hops, same wake-up mechanism) for as long, and print ratios to it.
    #[arg(long)]
    pub baseline: bool,
    /// Namespace of the pipeline.
    #[arg(long, value_name = "NS", default_value = topics::DEFAULT_NAMESPACE)]
    pub namespace: Namespace,
    /// A pipeline on another host.
    #[command(flatten)]
    pub remote: anticipate_bridge::ConnectArgs,
}

/// Percentiles of one latency, µs.
#[derive(Debug, Clone, Serialize)]
pub struct Stats {
    /// Samples measured.
    pub count: u64,
    /// Minimum, µs.
    pub min_us: f64,
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

fn hist() -> Histogram<u64> {
    // 1 ns to 10 s at 3 significant digits; the bounds are constants.
    Histogram::new_with_bounds(1, 10_000_000_000, 3)
        .unwrap_or_else(|_| unreachable!("valid histogram bounds"))
}

fn stats(h: &Histogram<u64>) -> Stats {
    let us = |v: u64| v as f64 / 1e3;
    Stats {
        count: h.len(),
        min_us: us(if h.is_empty() { 0 } else { h.min() }),
        p50_us: us(h.value_at_quantile(0.5)),
        p90_us: us(h.value_at_quantile(0.9)),
        p99_us: us(h.value_at_quantile(0.99)),
        p999_us: us(h.value_at_quantile(0.999)),
        max_us: us(h.max()),
    }
}

/// CPU use and peak memory of one service over the measurement.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessStats {
    /// Its pid.
    pub pid: u32,
    /// CPU time over wall time, % of one core.
    pub cpu_percent: f64,
    /// Peak resident set size, KiB (VmHWM).
    pub peak_rss_kib: u64,
}

/// Everything `latency` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Ticks measured.
    pub ticks: u64,
    /// Per edge of the pipeline: publish to receive.
    pub hops: BTreeMap<String, Stats>,
    /// x(k) published until the u(k) it produced is in the world.
    pub loop_latency: Stats,
    /// |actual - nominal| tick period of the world.
    pub tick_jitter: Stats,
    /// Ticks where the world held an old control.
    pub deadline_misses: u64,
    /// Why (as in summary.json): the host ran the world late, or u(k) was late.
    pub deadline_miss_causes: anticipate_model::output::MissCauses,
    /// The longest the host kept the world from running on time, ms.
    pub longest_world_stall_ms: f64,
    /// Samples this tool missed (its own losses; the pipeline's are in summary.json).
    pub samples_lost_by_tool: u64,
    /// Ticks that some stage never published (lost inside the pipeline).
    pub ticks_missing_in_pipeline: u64,
    /// CPU and memory of each service and of the launcher.
    pub processes: BTreeMap<String, ProcessStats>,
    /// The bare ring, when `--baseline`.
    pub baseline: Option<Stats>,
    /// Our loop latency over the ring's round trip (p50, p99), when `--baseline`.
    pub ratio_to_baseline: Option<(f64, f64)>,
    /// The cargo profile of each process measured (`release`, `launch`,
    /// `dev`; `unknown` when its binary says none): only `release`'s
    /// figures are the project's (BENCHMARKS.md).
    pub build_profiles: BTreeMap<String, String>,
}

/// The headers of one tick, by topic (its place in the registry): all the
/// tool keeps of a sample.
type Tick = [Option<Header>; topics::ALL.len()];

/// One hop of the pipeline's graph, between the stamps of two topics: a
/// stage's input, as its writer published it, and the stage's output, as
/// the stage received that input (the next tick's, across the loop's
/// feedback).
struct Hop {
    name: String,
    from: usize,
    to: usize,
    next_tick: bool,
}

/// Every hop of `pipeline`: for each read of each row, from the writer's
/// first topic (a frame's stamps are its drive's) to the row's first.
fn hops(pipeline: Pipeline) -> Vec<Hop> {
    let first = |service: &str| {
        let row = anticipate_contract::graph::row(service)?;
        pipeline.writes(row).find(|w| *w != topics::FRAME)
    };
    let mut out = Vec::new();
    for row in pipeline.rows() {
        let Some(to) = first(row.service) else {
            continue;
        };
        for read in pipeline.reads(row) {
            let writer = pipeline.writer_of(read.topic).unwrap_or_default();
            if let Some(from) = first(writer) {
                out.push(Hop {
                    name: format!("{writer} -> {}", row.service),
                    from: topics::index(from),
                    to: topics::index(to),
                    next_tick: read.role == Role::Feedback,
                });
            }
        }
    }
    out
}

/// /proc/<pid>/stat utime + stime, clock ticks.
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = stat.rsplit(')').next()?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

fn peak_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The pids of the services of a namespace and of its launcher (as
/// `launcher`), from their command lines.
pub fn service_pids(ns: &Namespace) -> BTreeMap<String, u32> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let Some(exe) = args.first() else { continue };
        let name = exe.rsplit('/').next().unwrap_or_default();
        let ours = args
            .windows(2)
            .any(|w| w[0] == "--namespace" && w[1] == ns.as_str());
        if ours && anticipate_contract::graph::SERVICES.contains(&name) {
            out.insert(name.to_owned(), pid);
        } else if name == "anticipate"
            && args.get(1).is_some_and(|a| a == "launch")
            && (ours
                || (ns.as_str() == anticipate_contract::topics::DEFAULT_NAMESPACE
                    && !args.iter().any(|a| a.starts_with("--namespace"))))
        {
            out.insert("launcher".to_owned(), pid);
        }
    }
    out
}

/// Measures a running real-time pipeline.
pub fn run(args: &LatencyArgs) -> Result<(), Failure> {
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(Failure::usage(anyhow!(
            "--duration must be a number of seconds > 0, not {}",
            args.duration
        )));
    }
    let _mirror = anticipate_bridge::Mirror::open(&args.remote, &args.namespace, &[])?;
    let ipc = tools::attach(&args.namespace, "latency")?;
    let info = ipc.run_info().ok().flatten();
    if info
        .as_ref()
        .is_some_and(|i| i.mode == anticipate_model::output::RunMode::LockStep)
    {
        return Err(Failure::usage(anyhow!(
            "the pipeline under {} runs in lock-step; latency needs a real-time run",
            args.namespace
        )));
    }
    let rate = info.as_ref().map_or(100.0, |i| i.rate_hz);
    let graph = hops(info.as_ref().map_or(Pipeline::REPORT, Pipeline::of_run));
    let inputs = Inputs::open(&ipc, &args.namespace, &graph)?;
    let pids = service_pids(&args.namespace);
    let profiles = tools::build_profiles(&pids);
    // First: what is measured is not a release build's.
    if let Some(which) = tools::not_release(&profiles) {
        println!(
            "latency: measuring {which}, not release: these are not the project's figures (ANTICIPATE_PROFILE=release deploy/launch.sh runs release)"
        );
    }
    let cpu0: BTreeMap<String, u64> = pids
        .iter()
        .filter_map(|(n, p)| Some((n.clone(), cpu_ticks(*p)?)))
        .collect();
    let started = Instant::now();
    let ticks = inputs.gather(args.duration).map_err(fail1)?;
    let processes = process_stats(&pids, &cpu0, started.elapsed().as_secs_f64());
    let lost = inputs.lost();
    drop(inputs);
    let (mut report, lp) = analyse(&ticks, rate, &graph);
    report.samples_lost_by_tool = lost;
    report.processes = processes;
    report.build_profiles = profiles;
    let mut ring_hist = None;
    if args.baseline {
        let h = baseline(&args.namespace, args.duration, rate)?;
        let b = stats(&h);
        report.ratio_to_baseline = Some((
            report.loop_latency.p50_us / b.p50_us,
            report.loop_latency.p99_us / b.p99_us,
        ));
        report.baseline = Some(b);
        ring_hist = Some(h);
    }
    print_report(&report);
    let json = serde_json::to_vec_pretty(&report).map_err(fail1)?;
    anticipate_model::output::write_atomic(&args.out, &json)
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
    let png = args.out.with_extension("png");
    anticipate_research::charts::latency_histogram(&png, &lp, ring_hist.as_ref())
        .map_err(|e| fail1(anyhow!("{e}")))?;
    println!("wrote {} and {}", args.out.display(), png.display());
    Ok(())
}

/// One of the tool's readers: a topic's inbox, whatever its sample type,
/// of which the headers are kept.
trait Stamps {
    fn wakeable(&self) -> &dyn Wakeable;
    /// Hands the header of every waiting sample to `f`, with the topic's
    /// place in the registry.
    fn drain_headers(&self, f: &mut dyn FnMut(usize, Header)) -> Result<(), TransferError>;
    fn lost(&self) -> u64;
}

impl<T: Topic + anticipate_ipc::ipc::Wire> Stamps for Inbox<T> {
    fn wakeable(&self) -> &dyn Wakeable {
        self
    }

    fn drain_headers(&self, f: &mut dyn FnMut(usize, Header)) -> Result<(), TransferError> {
        self.drain(|s| {
            f(T::INDEX, *s.header());
            Ok::<_, TransferError>(())
        })?;
        Ok(())
    }

    fn lost(&self) -> u64 {
        Inbox::lost(self)
    }
}

/// The tool's readers of every topic a hop of the run's pipeline stamps
/// (all but `truth` and `events`), in the registry's order.
struct Inputs {
    readers: Vec<Box<dyn Stamps>>,
}

/// Subscribes (lossy, as every tool) to each topic in `wanted`.
struct Subscriber<'a> {
    ipc: &'a Ipc,
    wanted: Vec<usize>,
    readers: Vec<Box<dyn Stamps>>,
    failed: Option<anticipate_ipc::ipc::ConnectError>,
}

impl Visit for Subscriber<'_> {
    fn topic<T: Topic>(&mut self, _rust_name: &'static str) {
        if self.failed.is_some() || !self.wanted.contains(&T::INDEX) {
            return;
        }
        let inbox = self.ipc.subscribe::<T>("latency", false, false);
        match inbox.and_then(|i| i.connect().map(|()| i)) {
            Ok(i) => self.readers.push(Box::new(i)),
            Err(e) => self.failed = Some(e),
        }
    }
}

impl Inputs {
    /// Subscribes to the topics of `hops` and connects to the publishers.
    fn open(ipc: &Ipc, ns: &Namespace, hops: &[Hop]) -> Result<Self, Failure> {
        let mut s = Subscriber {
            ipc,
            wanted: hops.iter().flat_map(|h| [h.from, h.to]).collect(),
            readers: Vec::new(),
            failed: None,
        };
        topics::visit(&mut s);
        match s.failed {
            Some(e) => Err(tools::not_running(e, ns)),
            None => Ok(Self { readers: s.readers }),
        }
    }

    /// Every sample's header of the next `duration` seconds (or until the
    /// run's last tick), by tick.
    fn gather(&self, duration: f64) -> Result<BTreeMap<u64, Tick>, TransferError> {
        let started = Instant::now();
        let until = started + Duration::from_secs_f64(duration);
        let mut ticks: BTreeMap<u64, Tick> = BTreeMap::new();
        let mut ended = false;
        let bar = indicatif::ProgressBar::new((duration * 10.0) as u64);
        let all: Vec<&dyn Wakeable> = self.readers.iter().map(|r| r.wakeable()).collect();
        wait_loop::<TransferError>(&all, |_| {
            for r in &self.readers {
                r.drain_headers(&mut |topic, h| {
                    ended |= h.flags & FLAG_LAST_TICK != 0;
                    ticks.entry(h.tick).or_insert([None; topics::ALL.len()])[topic] = Some(h);
                })?;
            }
            bar.set_position((started.elapsed().as_secs_f64() * 10.0) as u64);
            let left = until.saturating_duration_since(Instant::now());
            Ok(if left.is_zero() || ended {
                Flow::Stop
            } else {
                Flow::Wait(Some(left))
            })
        })?;
        bar.finish_and_clear();
        Ok(ticks)
    }

    /// Samples the tool's own readers lost.
    fn lost(&self) -> u64 {
        self.readers.iter().map(|r| r.lost()).sum()
    }
}

/// CPU share (of one core) over the `wall` seconds since `cpu0` and peak
/// RSS of each service.
fn process_stats(
    pids: &BTreeMap<String, u32>,
    cpu0: &BTreeMap<String, u64>,
    wall: f64,
) -> BTreeMap<String, ProcessStats> {
    let clk = rustix::param::clock_ticks_per_second() as f64;
    pids.iter()
        .map(|(n, p)| {
            let cpu = cpu_ticks(*p).zip(cpu0.get(n)).map_or(0.0, |(b, a)| {
                (b.saturating_sub(*a)) as f64 / clk / wall * 100.0
            });
            (
                n.clone(),
                ProcessStats {
                    pid: *p,
                    cpu_percent: cpu,
                    peak_rss_kib: peak_rss_kib(*p).unwrap_or(0),
                },
            )
        })
        .collect()
}

/// Per hop, the loop and the tick jitter from the gathered stamps (the
/// report without the processes, the tool's losses and the baseline), and
/// the loop's histogram.
fn analyse(ticks: &BTreeMap<u64, Tick>, rate: f64, graph: &[Hop]) -> (Report, Histogram<u64>) {
    let period_ns = (1e9 / rate).round() as i64;
    let mut hops: BTreeMap<&str, Histogram<u64>> = BTreeMap::new();
    let (mut lp, mut jitter) = (hist(), hist());
    let mut misses = anticipate_model::output::MissClassifier::new(rate);
    let mut missing = 0;
    let drive = topics::index(topics::DRIVE);
    let stamped: Vec<usize> = graph.iter().flat_map(|h| [h.from, h.to]).collect();
    let first = ticks.keys().next().copied().unwrap_or(0);
    let last = ticks.keys().next_back().copied().unwrap_or(0);
    for (&k, t) in ticks {
        let next = ticks.get(&(k + 1));
        for hop in graph {
            let to = match hop.next_tick {
                true => next.and_then(|n| n[hop.to]),
                false => t[hop.to],
            };
            if let (Some(f), Some(to)) = (t[hop.from], to)
                && to.received_ns >= f.published_ns
            {
                let h = hops.entry(hop.name.as_str()).or_insert_with(hist);
                let _ = h.record(to.received_ns - f.published_ns);
            }
        }
        // The loop: from the world's x(k) to its receiving u(k), as x(k + 1)'s
        // stamps say.
        if let (Some(d), Some(n)) = (t[drive], next.and_then(|n| n[drive])) {
            let missed = n.flags & FLAG_DEADLINE_MISSED != 0;
            misses.drive(n.tick, n.origin_ns, missed);
            if !missed && n.received_ns >= d.origin_ns {
                let _ = lp.record(n.received_ns - d.origin_ns);
            }
            let dt = n.origin_ns as i64 - d.origin_ns as i64 - period_ns;
            let _ = jitter.record(dt.unsigned_abs().max(1));
        }
        // The edges of ticks at the window's border may be cut off.
        let inner = k > first && k < last;
        if inner && stamped.iter().any(|i| t[*i].is_none()) {
            missing += 1;
        }
    }
    let report = Report {
        ticks: ticks.len() as u64,
        hops: hops
            .iter()
            .map(|(k, h)| ((*k).to_owned(), stats(h)))
            .collect(),
        loop_latency: stats(&lp),
        tick_jitter: stats(&jitter),
        deadline_misses: misses.misses(),
        deadline_miss_causes: misses.causes,
        longest_world_stall_ms: misses.longest_stall_ns as f64 / 1e6,
        samples_lost_by_tool: 0,
        ticks_missing_in_pipeline: missing,
        processes: BTreeMap::new(),
        baseline: None,
        ratio_to_baseline: None,
        build_profiles: BTreeMap::new(),
    };
    (report, lp)
}

/// The bare iceoryx2 ring at the same rate for as many rounds (after the
/// pipeline under `ns` ends, if it is about to): its round trips.
fn baseline(ns: &Namespace, duration: f64, rate: f64) -> Result<Histogram<u64>, Failure> {
    // Let the pipeline finish its run first, if it is about to, so that
    // the two do not share the machine.
    let wait_end = Instant::now() + Duration::from_secs(5);
    while !anticipate_ipc::ipc::live_nodes(ns)
        .iter()
        .all(|n| !n.ends_with("/world-simulator"))
        && Instant::now() < wait_end
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    let ring_ns =
        Namespace::new(&format!("ring-{}", std::process::id())).map_err(Failure::usage)?;
    let exe = std::env::current_exe().map_err(fail1)?;
    let rounds = (duration * rate).round().max(10.0) as u64;
    let res: RingResult = ring::run_ring(&exe, &ring_ns, 4, false, rounds, rate)?;
    let mut h = hist();
    for v in &res.round_trip_ns {
        let _ = h.record((*v).max(1));
    }
    Ok(h)
}

fn print_report(r: &Report) {
    let row = |name: &str, s: &Stats| {
        println!(
            "{name:<44} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            s.count, s.min_us, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
        )
    };
    println!(
        "{:<44} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "latency (µs)", "count", "min", "p50", "p90", "p99", "p99.9", "max"
    );
    for (k, s) in &r.hops {
        row(k, s);
    }
    row(
        "control loop: x(k) out -> u(k) in the world",
        &r.loop_latency,
    );
    row("tick period jitter |actual - nominal|", &r.tick_jitter);
    if let Some(b) = &r.baseline {
        row("baseline: bare 4-process ring round trip", b);
    }
    if let Some((p50, p99)) = r.ratio_to_baseline {
        println!("control loop / baseline ring: p50 {p50:.2}x, p99 {p99:.2}x");
    }
    println!(
        "ticks {}  deadline misses {} ({} while the host did not run the world on time, longest stall {:.0} ms; {} late controls)  ticks missing in the pipeline {}  samples lost by this tool {}",
        r.ticks,
        r.deadline_misses,
        r.deadline_miss_causes.world_late,
        r.longest_world_stall_ms,
        r.deadline_miss_causes.control_late,
        r.ticks_missing_in_pipeline,
        r.samples_lost_by_tool
    );
    for (n, p) in &r.processes {
        println!(
            "{n:<24} pid {:>7}  CPU {:>6.2} %  peak RSS {:>6} KiB",
            p.pid, p.cpu_percent, p.peak_rss_kib
        );
    }
}
