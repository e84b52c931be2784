//! The baseline: a bare ring of processes passing one token per tick with
//! the same transport and the same wake-up mechanism as the pipeline (our
//! IPC adapter: publish, notify once, sleep in a WaitSet), and nothing else.
//! What it costs is the floor our pipeline is compared with.

use anticipate_contract::clock;
use anticipate_contract::failure::Failure;
use anticipate_contract::samples::{FLAG_LAST_TICK, Header, RingToken};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc::{Exit, Flow, Ipc, Mode, TransferError, wait_loop};
use anyhow::anyhow;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// `anticipate ring-node` (spawned by `latency --baseline` and `deploy/bench.sh`).
#[derive(Debug, Clone, clap::Args)]
pub struct RingArgs {
    /// Namespace of the ring's topics (`<ns>/ring/<i>`).
    #[arg(long, value_name = "NS")]
    pub namespace: Namespace,
    /// This node's place in the ring; 0 is the driver.
    #[arg(long)]
    pub index: usize,
    /// Processes in the ring (= hops per round).
    #[arg(long, default_value_t = 4)]
    pub processes: usize,
    /// Lock-step: pass the token round as fast as possible, `ticks` times.
    #[arg(long)]
    pub lockstep: bool,
    /// Rounds to run.
    #[arg(long, default_value_t = 1000)]
    pub ticks: u64,
    /// Real time: rounds per second, on an absolute schedule.
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
}

/// What the driver measured.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RingResult {
    /// Processes in the ring.
    pub processes: usize,
    /// Rounds completed.
    pub rounds: u64,
    /// Round-trip time of each round, ns (real time).
    pub round_trip_ns: Vec<u64>,
    /// From the first send to the last receive, ns.
    pub elapsed_ns: u64,
}

fn topic(i: usize) -> String {
    format!("ring/{i}")
}

/// Runs one node of the ring. The driver prints its `RingResult` as JSON on stdout.
pub fn node(args: &RingArgs) -> Result<(), Failure> {
    let fail = |e: anyhow::Error| Failure { error: e, code: 1 };
    let p = args.processes.max(2);
    let mode = if args.lockstep {
        Mode::LockStep
    } else {
        Mode::RealTime
    };
    let ipc = Ipc::new(&args.namespace, &format!("ring-{}", args.index), mode, 256)
        .map_err(|e| fail(e.into()))?;
    let me = args.index % p;
    let next = (me + 1) % p;
    let startup = Duration::from_secs(10);
    if me == 0 {
        let mut out = ipc
            .publish_on::<RingToken>(&topic(next))
            .map_err(|e| fail(e.into()))?;
        let inbox = ipc
            .subscribe_on::<RingToken>(&topic(0), "ring", true, true)
            .map_err(|e| fail(e.into()))?;
        inbox.await_publisher(startup).map_err(|e| fail(e.into()))?;
        let period = (1e9 / args.rate_hz).round() as u64;
        let t0 = clock::now_ns() + 1_000_000;
        let mut sent = 0u64;
        let mut got = 0u64;
        let mut rtt = Vec::with_capacity(usize::try_from(args.ticks).unwrap_or(0));
        let send = |out: &mut anticipate_ipc::ipc::Outbox<RingToken>,
                    k: u64|
         -> Result<(), TransferError> {
            let flags = if k + 1 == args.ticks {
                FLAG_LAST_TICK
            } else {
                0
            };
            out.send(RingToken {
                header: Header {
                    tick: k,
                    origin_ns: clock::now_ns(),
                    flags,
                    ..Header::default()
                },
            })?;
            out.flush()
        };
        let start = if args.lockstep { clock::now_ns() } else { t0 };
        if args.lockstep {
            send(&mut out, 0).map_err(|e| fail(e.into()))?;
            sent = 1;
        }
        let exit = wait_loop::<TransferError>(&[&inbox], |_| {
            inbox.drain(|t| {
                got += 1;
                rtt.push(clock::now_ns().saturating_sub(t.header.origin_ns));
                Ok(())
            })?;
            if got >= args.ticks {
                return Ok(Flow::Stop);
            }
            if args.lockstep {
                while sent <= got && sent < args.ticks {
                    send(&mut out, sent)?;
                    sent += 1;
                }
                return Ok(Flow::Wait(None));
            }
            // Real time: send round k at t0 + k period.
            let due = t0 + sent * period;
            if sent < args.ticks && sent == got {
                clock::sleep_until_ns(due);
                send(&mut out, sent)?;
                sent += 1;
            }
            Ok(Flow::Wait(Some(Duration::from_millis(100))))
        })
        .map_err(|e| fail(e.into()))?;
        if let Exit::Signal(s) = exit {
            return Err(fail(anyhow!("ring driver stopped by {s}")));
        }
        let elapsed = clock::now_ns().saturating_sub(start);
        let result = RingResult {
            processes: p,
            rounds: got,
            round_trip_ns: rtt,
            elapsed_ns: elapsed,
        };
        println!(
            "{}",
            serde_json::to_string(&result).map_err(|e| fail(e.into()))?
        );
        return Ok(());
    }
    let inbox = ipc
        .subscribe_on::<RingToken>(&topic(me), "ring", true, true)
        .map_err(|e| fail(e.into()))?;
    inbox.await_publisher(startup).map_err(|e| fail(e.into()))?;
    let mut out = ipc
        .publish_on::<RingToken>(&topic(next))
        .map_err(|e| fail(e.into()))?;
    let mut done = false;
    wait_loop::<TransferError>(&[&inbox], |_| {
        inbox.drain(|t| {
            done |= t.header.flags & FLAG_LAST_TICK != 0;
            out.send(RingToken {
                header: Header {
                    received_ns: clock::now_ns(),
                    ..t.header
                },
            })
        })?;
        out.flush()?;
        Ok(if done { Flow::Stop } else { Flow::Wait(None) })
    })
    .map_err(|e| fail(e.into()))?;
    // Let the next node take the last token before our publisher goes.
    anticipate_ipc::stage::linger(&mut [&mut out], Duration::from_secs(2));
    Ok(())
}

/// Runs a whole ring of `processes` processes (spawned `anticipate ring-node`)
/// and returns the driver's result.
pub fn run_ring(
    exe: &Path,
    ns: &Namespace,
    processes: usize,
    lockstep: bool,
    ticks: u64,
    rate_hz: f64,
) -> Result<RingResult, Failure> {
    let fail = |e: anyhow::Error| Failure { error: e, code: 1 };
    let mut children = Vec::new();
    for i in (0..processes).rev() {
        let mut cmd = Command::new(exe);
        cmd.args([
            "--domain",
            anticipate_ipc::ipc::domain().as_str(),
            "ring-node",
            "--namespace",
            ns.as_str(),
            "--index",
            &i.to_string(),
        ])
        .args([
            "--processes",
            &processes.to_string(),
            "--ticks",
            &ticks.to_string(),
        ])
        .args(["--rate-hz", &format!("{rate_hz}")])
        .stdin(Stdio::null())
        .stdout(if i == 0 {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stderr(Stdio::inherit());
        if lockstep {
            cmd.arg("--lockstep");
        }
        children.push(
            cmd.spawn()
                .map_err(|e| fail(anyhow!("cannot start a ring node: {e}")))?,
        );
    }
    // The driver was spawned last.
    let driver = children.pop().ok_or_else(|| fail(anyhow!("empty ring")))?;
    let out = driver.wait_with_output().map_err(|e| fail(e.into()))?;
    for mut c in children {
        let _ = c.wait();
    }
    if !out.status.success() {
        return Err(fail(anyhow!("the ring driver failed ({})", out.status)));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| fail(anyhow!("ring driver output: {e}")))
}

/// `anticipate ring`: the baseline on its own.
#[derive(Debug, Clone, clap::Args)]
pub struct RingRunArgs {
    /// Processes in the ring (= hops per round).
    #[arg(long, default_value_t = 5)]
    pub processes: usize,
    /// Rounds.
    #[arg(long, default_value_t = 10_000)]
    pub ticks: u64,
    /// Pass the token as fast as possible instead of on a real-time schedule.
    #[arg(long)]
    pub lockstep: bool,
    /// Rounds per second in real time.
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
}

/// Runs the ring and prints what it measured as one JSON object.
pub fn run_standalone(args: &RingRunArgs) -> Result<(), Failure> {
    if args.processes < 2 || args.ticks == 0 || !args.rate_hz.is_finite() || args.rate_hz <= 0.0 {
        return Err(Failure::usage(anyhow!(
            "need --processes >= 2, --ticks >= 1 and --rate-hz > 0"
        )));
    }
    let ns = Namespace::new(&format!("ring-{}", std::process::id())).map_err(Failure::usage)?;
    let exe = std::env::current_exe().map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    let r = run_ring(
        &exe,
        &ns,
        args.processes,
        args.lockstep,
        args.ticks,
        args.rate_hz,
    )?;
    let mut sorted = r.round_trip_ns.clone();
    sorted.sort_unstable();
    let q = |p: f64| {
        sorted
            .get(((sorted.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0) as f64
            / 1e3
    };
    // A round slower than the period is what a late control is to the
    // pipeline (the driver's own lateness is not in it: each round is timed
    // from when it was sent).
    let period_ns = 1e9 / args.rate_hz;
    let over = (!args.lockstep).then(|| sorted.iter().filter(|&&t| t as f64 > period_ns).count());
    let out = serde_json::json!({
        "processes": r.processes,
        "lockstep": args.lockstep,
        "rounds": r.rounds,
        "elapsed_ms": r.elapsed_ns as f64 / 1e6,
        "us_per_round": r.elapsed_ns as f64 / 1e3 / r.rounds.max(1) as f64,
        "round_trip_p50_us": q(0.5),
        "round_trip_p99_us": q(0.99),
        "round_trip_max_us": q(1.0),
        "rounds_over_period": over,
    });
    println!("{out}");
    Ok(())
}
