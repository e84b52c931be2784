//! `anticipate frames-bench`: the latency of one hop between two processes
//! against the payload's size, for the transports a camera frame could take:
//! iceoryx2 with the frame written in place into the loaned sample
//! (`loaned`), iceoryx2 with the frame copied in from the sender's own
//! buffer (`copy`, what `send_copy` costs), zenoh over TCP loopback as the
//! bridge puts a real-time frame (`zenoh`: the header and pixels copied into
//! one message, `anticipate_bridge::ProbeSender`; skipped in a build without
//! the link), and a Unix-domain stream socket (`uds`, a copy into the kernel
//! and one out). The whole bridge, iceoryx2 on both ends, is measured by
//! `deploy/camera-bench.sh`'s `remote` leg.
//!
//! One hop: the sender (this process) produces each frame's pixels (a fill
//! of every byte: the same work for every transport) and hands it over at
//! `rate_hz`; the receiver (`anticipate frames-node`, hidden) takes it.
//! Latency is from the moment the pixels exist where the sender made them
//! (in the loan; in its own buffer) to the moment the receiver holds the
//! frame (iceoryx2: the sample in its hands, the pixels readable in place;
//! zenoh: the message's bytes in one piece; the socket: every byte read
//! into its buffer), on CLOCK_MONOTONIC, which
//! both processes share. CPU per frame is each process's CPU time
//! (CLOCK_PROCESS_CPUTIME_ID) over the frames, the fill included.

use anticipate_bridge::{Endpoint, ProbeReceiver, ProbeSender};
use anticipate_contract::clock;
use anticipate_contract::failure::Failure;
use anticipate_contract::samples::{ENCODING_MONO8, FrameHeader, Header};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc::{Ipc, Mode};
use anticipate_model::camera::MAX_SIDE;
use anyhow::{Context as _, anyhow, bail};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The payloads the issue asks for: a sample's 96 bytes, 64 KiB, VGA mono
/// (640 x 480), VGA rgb, 1080p rgb (1920 x 1080 x 3).
pub const DEFAULT_SIZES: [usize; 5] = [96, 64 << 10, 640 * 480, 640 * 480 * 3, 1920 * 1080 * 3];

/// A transport of the bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// iceoryx2, the frame written in place into the loaned sample.
    Loaned,
    /// iceoryx2, the frame copied into the loan from the sender's buffer.
    Copy,
    /// zenoh over TCP loopback, as the bridge puts a real-time frame.
    Zenoh,
    /// A Unix-domain stream socket.
    Uds,
}

/// `anticipate frames-bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct FramesBenchArgs {
    /// Payload sizes, bytes (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_SIZES)]
    pub sizes: Vec<usize>,
    /// Transports, in the order they run at each size (comma-separated).
    #[arg(long, value_delimiter = ',', default_values = ["loaned", "copy", "zenoh", "uds"])]
    pub transports: Vec<Transport>,
    /// Frames per transport and size (the first 10 are not measured: warm-up).
    #[arg(long, default_value_t = 300)]
    pub frames: u64,
    /// Frames per second, on an absolute schedule.
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
    /// Also write the results as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// `anticipate frames-node` (spawned by `frames-bench`): the receiving end.
#[derive(Debug, Clone, clap::Args)]
pub struct FramesNodeArgs {
    /// The transport.
    #[arg(long)]
    pub transport: Transport,
    /// Namespace of the iceoryx2 topic.
    #[arg(long, value_name = "NS")]
    pub namespace: Namespace,
    /// The socket's path (`uds`).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// The sender's endpoint (`zenoh`).
    #[arg(long, value_name = "ENDPOINT")]
    pub endpoint: Option<Endpoint>,
    /// Frames to take before it reports.
    #[arg(long)]
    pub frames: u64,
    /// The payload's size, bytes.
    #[arg(long)]
    pub size: usize,
}

/// What the receiver measured (its stdout, one JSON line).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct NodeResult {
    /// Latency of each frame taken, ns.
    pub latency_ns: Vec<u64>,
    /// The receiver's CPU time over them, ns.
    pub cpu_ns: u64,
    /// Frames the receiver missed (iceoryx2: sequence gaps; zenoh: frames
    /// that never came).
    pub lost: u64,
}

/// One row of the result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// Transport.
    pub transport: Transport,
    /// Payload, bytes.
    pub bytes: usize,
    /// Frames measured.
    pub frames: usize,
    /// Median latency, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: f64,
    /// Sender's CPU per frame, µs (the fill included).
    pub send_cpu_us: f64,
    /// Receiver's CPU per frame, µs.
    pub recv_cpu_us: f64,
    /// Frames the receiver missed.
    pub lost: u64,
}

const WARM_UP: u64 = 10;

use anticipate_contract::clock::process_cpu_ns as cpu_ns;

/// The header of frame `k` of `bytes`: a mono8 image of that many bytes
/// with the fewest rows whose width is within `MAX_SIDE` (the bench
/// measures bytes, not images), if there is one.
fn header(k: u64, bytes: usize) -> Option<FrameHeader> {
    let side = MAX_SIDE as usize;
    let rows = (1..=side).find(|h| bytes.is_multiple_of(*h) && bytes / h <= side)?;
    let width = u32::try_from(bytes / rows).ok()?;
    Some(FrameHeader {
        header: Header {
            tick: k,
            ..Header::default()
        },
        width,
        height: u32::try_from(rows).ok()?,
        stride: width,
        encoding: ENCODING_MONO8,
        u_applied: [0.0; 2],
    })
}

/// Runs every transport at every size; prints a table and returns the rows.
pub fn run(args: &FramesBenchArgs) -> Result<Vec<Row>, Failure> {
    let fail = |e: anyhow::Error| Failure { error: e, code: 1 };
    let bad = |m: String| Failure {
        error: anyhow!(m),
        code: 2,
    };
    if args.frames <= WARM_UP {
        return Err(bad(format!(
            "--frames must be over {WARM_UP} (the warm-up)"
        )));
    }
    if !(args.rate_hz > 0.0 && args.rate_hz <= 10_000.0) {
        return Err(bad(format!(
            "--rate-hz {} must be in (0, 10000]",
            args.rate_hz
        )));
    }
    if let Some(s) = args.sizes.iter().find(|s| header(0, **s).is_none()) {
        return Err(bad(format!(
            "--sizes: {s} bytes is no frame of at most {MAX_SIDE} x {MAX_SIDE} mono8 pixels"
        )));
    }
    let exe = std::env::current_exe().map_err(|e| fail(e.into()))?;
    let mut rows = Vec::new();
    println!(
        "transport  bytes      frames  p50 µs   p99 µs   max µs   send CPU µs  recv CPU µs  lost"
    );
    if !anticipate_bridge::LINKED && args.transports.contains(&Transport::Zenoh) {
        println!("zenoh: skipped (this build has no link: deploy/install.sh builds it)");
    }
    for &bytes in &args.sizes {
        for &t in &args.transports {
            if t == Transport::Zenoh && !anticipate_bridge::LINKED {
                continue;
            }
            let row = one(&exe, args, t, bytes).map_err(fail)?;
            println!(
                "{:<10} {:<10} {:<7} {:<8.1} {:<8.1} {:<8.1} {:<12.1} {:<12.1} {}",
                format!("{t:?}").to_lowercase(),
                row.bytes,
                row.frames,
                row.p50_us,
                row.p99_us,
                row.max_us,
                row.send_cpu_us,
                row.recv_cpu_us,
                row.lost
            );
            rows.push(row);
        }
    }
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&rows).map_err(|e| fail(e.into()))?;
        std::fs::write(p, text)
            .with_context(|| format!("cannot write {}", p.display()))
            .map_err(fail)?;
    }
    Ok(rows)
}

/// One transport at one size.
fn one(exe: &Path, args: &FramesBenchArgs, t: Transport, bytes: usize) -> anyhow::Result<Row> {
    let ns = Namespace::new(&format!("fb{}-{bytes}", std::process::id()))?;
    let socket = std::env::temp_dir().join(format!("anticipate-fb-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&socket);
    let listener = match t {
        Transport::Uds => Some(UnixListener::bind(&socket).context("cannot bind the socket")?),
        _ => None,
    };
    // The sender's topic exists before the receiver opens it.
    let ipc = Ipc::new(&ns, "frames-bench", Mode::RealTime, 4)?;
    let mut out = match t {
        Transport::Loaned | Transport::Copy => Some(ipc.publish_frames("frame", bytes)?),
        _ => None,
    };
    let endpoint = free_endpoint()?;
    let zenoh = match t {
        Transport::Zenoh => {
            Some(ProbeSender::listen(&endpoint, &ns, "frame").map_err(|f| f.error)?)
        }
        _ => None,
    };
    let mut child = spawn(exe, t, &ns, (&socket, &endpoint), args.frames, bytes)?;
    let mut stream = match listener {
        Some(l) => Some(l.accept().context("the receiver did not connect")?.0),
        None => None,
    };
    match (&out, &zenoh) {
        (Some(o), _) => wait_for_reader(&mut child, o.service_name(), || o.subscribers() > 0)?,
        (_, Some(z)) => wait_for_reader(&mut child, "the zenoh key", || z.has_receiver())?,
        _ => {}
    }
    let period = (1e9 / args.rate_hz) as u64;
    let mut own = vec![0u8; bytes];
    let t0 = clock::now_ns() + 1_000_000;
    let mut cpu0 = 0;
    for k in 0..args.frames {
        clock::sleep_until_ns(t0 + k * period);
        if k == WARM_UP {
            cpu0 = cpu_ns();
        }
        let fill = k as u8;
        let h = header(k, bytes).context("no header")?;
        match (t, &mut out, &mut stream) {
            (Transport::Loaned, Some(o), _) => o.send_in_place(h, |p| p.fill(fill))?,
            (Transport::Copy, Some(o), _) => {
                own.fill(fill);
                o.send_copy(h, &own)?
            }
            (Transport::Zenoh, _, _) => {
                own.fill(fill);
                let mut h = h;
                h.header.published_ns = clock::now_ns();
                let mut msg = Vec::with_capacity(size_of::<FrameHeader>() + bytes);
                msg.extend_from_slice(bytemuck::bytes_of(&h));
                msg.extend_from_slice(&own);
                let z = zenoh.as_ref().context("no zenoh publisher")?;
                z.put(msg).map_err(|f| f.error)?;
            }
            (Transport::Uds, _, Some(s)) => {
                own.fill(fill);
                let mut h = h;
                h.header.published_ns = clock::now_ns();
                s.write_all(bytemuck::bytes_of(&h))?;
                s.write_all(&own)?;
            }
            _ => bail!("no port for {t:?}"),
        }
    }
    let send_cpu = cpu_ns().saturating_sub(cpu0);
    let result = finish(&mut child)?;
    drop(out);
    drop(zenoh);
    let _ = std::fs::remove_file(&socket);
    let measured = (args.frames - WARM_UP) as f64;
    let mut lat = result.latency_ns.clone();
    lat.sort_unstable();
    let q = |p: f64| {
        let i = ((lat.len() as f64 - 1.0) * p).round() as usize;
        lat.get(i).map_or(f64::NAN, |v| *v as f64 / 1e3)
    };
    Ok(Row {
        transport: t,
        bytes,
        frames: lat.len(),
        p50_us: q(0.5),
        p99_us: q(0.99),
        max_us: q(1.0),
        send_cpu_us: send_cpu as f64 / 1e3 / measured,
        recv_cpu_us: result.cpu_ns as f64 / 1e3 / measured,
        lost: result.lost,
    })
}

fn spawn(
    exe: &Path,
    t: Transport,
    ns: &Namespace,
    (socket, endpoint): (&Path, &Endpoint),
    frames: u64,
    bytes: usize,
) -> anyhow::Result<Child> {
    let mut cmd = Command::new(exe);
    cmd.args([
        "--domain",
        anticipate_ipc::ipc::domain().as_str(),
        "frames-node",
    ])
    .args(["--transport", &format!("{t:?}").to_lowercase()])
    .args(["--namespace", ns.as_str(), "--frames", &frames.to_string()])
    .args(["--size", &bytes.to_string()])
    .arg("--socket")
    .arg(socket)
    .args(["--endpoint", &endpoint.to_string()])
    .stdout(Stdio::piped());
    cmd.spawn().context("cannot start anticipate frames-node")
}

/// A TCP endpoint on 127.0.0.1 whose port was free a moment ago.
fn free_endpoint() -> anyhow::Result<Endpoint> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    format!("tcp/127.0.0.1:{port}")
        .parse()
        .map_err(|e: String| anyhow!(e))
}

/// Waits until the receiver has subscribed to `what` (`subscribed`), or
/// died.
fn wait_for_reader(
    child: &mut Child,
    what: &str,
    subscribed: impl Fn() -> bool,
) -> anyhow::Result<()> {
    let until = std::time::Instant::now() + Duration::from_secs(10);
    while !subscribed() {
        if child.try_wait()?.is_some() || std::time::Instant::now() > until {
            bail!("the receiver did not subscribe to {what}");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // Its first receive connects it: give it the moment.
    std::thread::sleep(Duration::from_millis(50));
    Ok(())
}

fn finish(child: &mut Child) -> anyhow::Result<NodeResult> {
    let mut line = String::new();
    if let Some(out) = child.stdout.take() {
        BufReader::new(out).read_line(&mut line)?;
    }
    let status = child.wait()?;
    if !status.success() {
        bail!("anticipate frames-node failed ({status})");
    }
    serde_json::from_str(&line).context("frames-node's result")
}

/// `anticipate frames-node`: takes `frames` frames, prints a `NodeResult`.
pub fn node(args: &FramesNodeArgs) -> Result<(), Failure> {
    let fail = |e: anyhow::Error| Failure { error: e, code: 1 };
    let result = match args.transport {
        Transport::Uds => node_uds(args),
        Transport::Zenoh => node_zenoh(args),
        _ => node_iceoryx2(args),
    }
    .map_err(fail)?;
    println!(
        "{}",
        serde_json::to_string(&result).map_err(|e| fail(e.into()))?
    );
    Ok(())
}

fn node_iceoryx2(args: &FramesNodeArgs) -> anyhow::Result<NodeResult> {
    let ipc = Ipc::new(&args.namespace, "frames-node", Mode::RealTime, 4)?;
    let inbox = ipc.subscribe_frames("frame", "bench", false, false)?;
    inbox.connect()?;
    let mut r = NodeResult::default();
    let (mut taken, mut cpu0) = (0u64, 0);
    let last = std::time::Instant::now() + Duration::from_secs(30 + args.frames / 10);
    while taken < args.frames && std::time::Instant::now() < last {
        inbox.wait(Duration::from_millis(100))?;
        inbox.drain(|f| {
            let now = clock::now_ns();
            let h = f.header().header;
            if h.tick >= WARM_UP {
                r.latency_ns.push(now.saturating_sub(h.published_ns));
            }
            if h.tick + 1 == WARM_UP {
                cpu0 = cpu_ns();
            }
            taken = h.tick + 1;
            Ok::<_, anyhow::Error>(())
        })?;
    }
    r.cpu_ns = cpu_ns().saturating_sub(cpu0);
    r.lost = inbox.lost();
    Ok(r)
}

fn node_zenoh(args: &FramesNodeArgs) -> anyhow::Result<NodeResult> {
    let ep = args
        .endpoint
        .as_ref()
        .context("--endpoint is needed for zenoh")?;
    let rx = ProbeReceiver::connect(ep, &args.namespace, "frame").map_err(|f| f.error)?;
    let mut r = NodeResult::default();
    let (mut taken, mut cpu0) = (0u64, 0);
    let hlen = size_of::<FrameHeader>();
    // Until the last frame, or a second without one once they came.
    let last = std::time::Instant::now() + Duration::from_secs(30 + args.frames / 10);
    while std::time::Instant::now() < last {
        let wait = Duration::from_millis(if taken == 0 { 100 } else { 1000 });
        let Some(got) = rx.recv(wait, |b| {
            let now = clock::now_ns();
            let h: FrameHeader = bytemuck::pod_read_unaligned(b.get(..hlen)?);
            (b.len() - hlen == args.size).then_some((now, h.header))
        }) else {
            if taken > 0 {
                break;
            }
            continue;
        };
        let (now, h) = got.context("a message that is no frame of --size bytes")?;
        if h.tick >= WARM_UP {
            r.latency_ns.push(now.saturating_sub(h.published_ns));
        }
        if h.tick + 1 == WARM_UP {
            cpu0 = cpu_ns();
        }
        taken += 1;
        if h.tick + 1 == args.frames {
            break;
        }
    }
    r.cpu_ns = cpu_ns().saturating_sub(cpu0);
    r.lost = args.frames - taken.min(args.frames);
    Ok(r)
}

fn node_uds(args: &FramesNodeArgs) -> anyhow::Result<NodeResult> {
    let path = args
        .socket
        .as_deref()
        .context("--socket is needed for uds")?;
    let mut s =
        UnixStream::connect(path).with_context(|| format!("cannot connect {}", path.display()))?;
    let mut h = FrameHeader::default();
    let mut buf = vec![0u8; args.size];
    let mut r = NodeResult::default();
    let mut cpu0 = 0;
    for _ in 0..args.frames {
        s.read_exact(bytemuck::bytes_of_mut(&mut h))?;
        if h.bytes() != args.size as u64 {
            bail!(
                "a frame of {} bytes where {} were expected",
                h.bytes(),
                args.size
            );
        }
        s.read_exact(&mut buf)?;
        let now = clock::now_ns();
        let k = h.header.tick;
        if k >= WARM_UP {
            r.latency_ns.push(now.saturating_sub(h.header.published_ns));
        }
        if k + 1 == WARM_UP {
            cpu0 = cpu_ns();
        }
    }
    r.cpu_ns = cpu_ns().saturating_sub(cpu0);
    Ok(r)
}
