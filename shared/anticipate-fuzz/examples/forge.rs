//! The soak's forger (deploy/soak-faults.sh): puts forged samples into a
//! running pipeline, as a buggy tool or a stranger would, and says how
//! many. `forge local NS` publishes in this host's domain
//! (`ANTICIPATE_DOMAIN`) on `control` and `drive`; `forge link NS
//! ENDPOINT` puts on the link's `detection` key as an unknown zenoh peer
//! (what a launcher takes from a remote `event-detector`).
//! Each waits for the run to pass tick 100, then sends one burst: a tick
//! beyond any run, tick 0 (behind), one 300 ahead, and on the link a short
//! payload, another type's tag and NaN. The pipeline must refuse every one
//! (and, but for those behind, count it in summary.json's
//! `samples_refused`). Not sent: a well-formed next tick, which neither
//! the local topics nor a link without TLS can tell from the stream's own.

use anticipate_contract::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, HasHeader, Header,
};
use anticipate_contract::topics::Namespace;
use anticipate_ipc::ipc::{self, Ipc, Mode, Outbox, raw};
use std::time::{Duration, Instant};
use zenoh::Wait;

const FAR: u64 = 1_000_000_000;

fn forged<T: Default + HasHeader>(tick: u64) -> T {
    let mut s = T::default();
    *s.header_mut() = Header {
        tick,
        seq: tick,
        ..Header::default()
    };
    s
}

/// Waits (at most `wait`) until `newest()` passes 100; returns the tick.
fn past_100(mut newest: impl FnMut() -> u64, wait: Duration) -> Result<u64, String> {
    let until = Instant::now() + wait;
    loop {
        let n = newest();
        if n > 100 {
            return Ok(n);
        }
        if Instant::now() > until {
            return Err(format!("the run never passed tick 100 (newest {n})"));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The forger's node and ports in the run's mode (a lock-step run's topics
/// do not overflow, a real-time run's do: iceoryx2 opens only the same).
type Ports = (
    Ipc,
    ipc::Inbox<DriveSample>,
    Outbox<ControlSample>,
    Outbox<DriveSample>,
);

fn ports(ns: &Namespace, mode: Mode) -> Result<Ports, String> {
    let me = Ipc::new(ns, &format!("forger-{}", std::process::id()), mode, 256)
        .map_err(|e| e.to_string())?;
    let drive_in = me
        .subscribe::<DriveSample>("forger", false, false)
        .map_err(|e| e.to_string())?;
    let control = me.publish().map_err(|e| e.to_string())?;
    let drive = me.publish().map_err(|e| e.to_string())?;
    Ok((me, drive_in, control, drive))
}

fn local(ns: &Namespace) -> Result<u64, String> {
    let (_me, drive_in, mut control, mut drive) =
        ports(ns, Mode::RealTime).or_else(|_| ports(ns, Mode::LockStep))?;
    let mut seen = 0;
    let newest = past_100(
        || {
            let _ = drive_in.take_all(|s| seen = s.header.tick);
            seen
        },
        Duration::from_secs(60),
    )?;
    let mut sent = 0;
    // Not the next tick or the one after: a well-formed sample of those,
    // from a publisher in the run's own domain, is taken as the stream's
    // (in lock-step it changes the trace; in real time its stamps are
    // believed): RELIABILITY.md, "Faults combined".
    for tick in [newest + 300, 0, FAR] {
        control.forward(forged(tick)).map_err(|e| e.to_string())?;
        drive.forward(forged(tick)).map_err(|e| e.to_string())?;
        sent += 2;
    }
    control.flush().map_err(|e| e.to_string())?;
    drive.flush().map_err(|e| e.to_string())?;
    // The readers take them from this publisher: it stays a moment.
    std::thread::sleep(Duration::from_millis(500));
    Ok(sent)
}

fn link(ns: &Namespace, endpoint: &str) -> Result<u64, String> {
    let mut cfg = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"client\"".to_owned()),
        ("connect/endpoints", format!("[\"{endpoint}\"]")),
        ("connect/timeout_ms", "20000".to_owned()),
        ("connect/exit_on_failure", "true".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("scouting/gossip/enabled", "false".to_owned()),
    ] {
        cfg.insert_json5(k, &v)
            .map_err(|e| format!("zenoh config {k}: {e}"))?;
    }
    let session = zenoh::open(cfg).wait().map_err(|e| e.to_string())?;
    // The run's progress from `adaptive`, which the launcher sends the
    // remote event-detector reliably.
    let adaptive = session
        .declare_subscriber(format!("anticipate/{ns}/adaptive"))
        .wait()
        .map_err(|e| e.to_string())?;
    let mut seen = 0;
    let newest = past_100(
        || {
            while let Ok(Some(s)) = adaptive.try_recv() {
                if let Some(p) = raw::from_bytes::<AdaptiveSample>(&s.payload().to_bytes()) {
                    seen = seen.max(p.header.tick);
                }
            }
            seen
        },
        Duration::from_secs(60),
    )?;
    let tag = raw::type_tag::<DetectionSample>();
    let whole = |tick: u64, b: f64| {
        let mut s: DetectionSample = forged(tick);
        s.b = b;
        raw::to_bytes(&s).to_vec()
    };
    let key = format!("anticipate/{ns}/detection");
    let mut sent = 0;
    for (bytes, t) in [
        (whole(FAR, 0.0), tag.clone()),
        (whole(0, 0.0), tag.clone()),
        (whole(newest + 300, 0.0), tag.clone()),
        // Not NaN at the next tick: on a link without TLS (`--insecure`)
        // a stranger's well-formed next tick cannot be told from the
        // stage's own (deploy/certs.sh and quic/ make strangers unable to
        // put at all: tests/link_trust.rs).
        (whole(0, f64::NAN), tag.clone()),
        (whole(newest + 1, 0.0)[..40].to_vec(), tag.clone()),
        (whole(newest + 1, 0.0), "anticipate::Other/96".to_owned()),
    ] {
        if session.put(&key, bytes).attachment(t).wait().is_ok() {
            sent += 1;
        }
    }
    // Let zenoh send them before the session closes.
    std::thread::sleep(Duration::from_millis(200));
    Ok(sent)
}

fn main() {
    ipc::init_logging();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let ns = |s: &str| Namespace::new(s).map_err(|e| e.to_string());
    let r = match args.as_slice() {
        [w, n] if w == "local" => ns(n).and_then(|n| local(&n)),
        [w, n, ep] if w == "link" => ns(n).and_then(|n| link(&n, ep)),
        _ => Err("usage: forge local NAMESPACE | forge link NAMESPACE ENDPOINT".into()),
    };
    match r {
        Ok(n) => println!("forge: {n} forged samples sent"),
        Err(e) => {
            eprintln!("forge: {e}");
            std::process::exit(1);
        }
    }
}
