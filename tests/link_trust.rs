//! Who may use the link, and what it may bring: a stranger on the
//! launcher's port (a plain zenoh client, nothing of ours) puts forged
//! samples on a topic of a remote stage; peers without a certificate of
//! the lab's CA, with an expired one or with another CA's are refused; a
//! host of the CA that does not serve a stage may not put on its topics;
//! lock-step over TLS is simulate's trace byte for byte. Two domains of
//! this machine stand for hosts; everything is on 127.0.0.1.

use anticipate_contract::samples::{ControlSample, FrameHeader, Header, PerceptSample};
use anticipate_ipc::ipc::raw;
use anticipate_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use zenoh::Wait;

/// A scenario of 20,000 ticks: long enough for the forger to act while
/// the lock-step run goes on.
const LONG: &str = "[time]\nduration_s = 200.0\n";

/// `anticipate --domain D ARGS...`.
fn in_domain(domain: &str, what: &str, args: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["--domain", domain]).args(args);
    Proc::spawn(what, cmd)
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap_or_default()
}

/// The lab of these tests, made by deploy/certs.sh: the CA and the hosts
/// `launcher` (127.0.0.1), `robot` and `intruder`; `old`, expired; and
/// `robot` of another CA in `other/`. None where openssl is missing.
fn lab(dir: &Path) -> Option<PathBuf> {
    if !have_command("openssl") {
        skip(
            "the openssl command",
            "deploy/certs.sh makes the lab's certificates with it",
        );
        return None;
    }
    let lab = dir.join("lab");
    let certs = |args: &[&str]| {
        let out = Command::new("bash")
            .arg(root().join("deploy/certs.sh"))
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("cannot run deploy/certs.sh: {e}"));
        assert_success("deploy/certs.sh", &out);
    };
    certs(&[p(&lab), "launcher=127.0.0.1,localhost", "robot", "intruder"]);
    certs(&["--expired", p(&lab), "old"]);
    certs(&[p(&lab.join("other")), "robot"]);
    Some(lab)
}

/// The --tls-* arguments of host `host` of `lab` (`other/robot`: of the other CA).
fn tls_args(lab: &Path, host: &str) -> Vec<String> {
    vec![
        "--tls-ca".into(),
        p(&lab.join("ca.pem")).into(),
        "--tls-cert".into(),
        p(&lab.join(format!("{host}.pem"))).into(),
        "--tls-key".into(),
        p(&lab.join(format!("{host}.key"))).into(),
    ]
}

/// A zenoh client of `ep` of nobody's making: plain, or with host `host`'s
/// certificate of `lab`.
fn stranger(ep: &str, tls: Option<(&Path, &str)>) -> zenoh::Session {
    try_stranger(ep, tls, 20_000).unwrap_or_else(|e| panic!("the stranger cannot connect: {e}"))
}

/// `stranger`, trying for `timeout_ms`.
fn try_stranger(
    ep: &str,
    tls: Option<(&Path, &str)>,
    timeout_ms: u64,
) -> Result<zenoh::Session, String> {
    let mut cfg = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        cfg.insert_json5(k, &v)
            .unwrap_or_else(|e| panic!("zenoh config {k}: {e}"));
    };
    set("mode", "\"client\"".into());
    set("connect/endpoints", format!("[\"{ep}\"]"));
    set("connect/timeout_ms", timeout_ms.to_string());
    set("connect/exit_on_failure", "true".into());
    set("scouting/multicast/enabled", "false".into());
    set("scouting/gossip/enabled", "false".into());
    if let Some((lab, host)) = tls {
        let f = |name: String| format!("{:?}", p(&lab.join(name)));
        set("transport/link/tls/root_ca_certificate", f("ca.pem".into()));
        set("transport/link/tls/enable_mtls", "true".into());
        set(
            "transport/link/tls/connect_certificate",
            f(format!("{host}.pem")),
        );
        set(
            "transport/link/tls/connect_private_key",
            f(format!("{host}.key")),
        );
    }
    zenoh::open(cfg).wait().map_err(|e| e.to_string())
}

/// Puts forged `control` samples on the link until `stop`, once the run
/// is past tick 3,000: a tick beyond the run, tick 0 (behind), one 5,000
/// ticks ahead (short of the run's end), a short payload, another type's
/// tag and NaN at tick 0. In lock-step the bridge takes only the tick
/// after the newest, so none of these can enter. Returns the puts made.
fn forge(session: &zenoh::Session, ns: &str, stop: &AtomicBool) -> u64 {
    let key = format!("anticipate/{ns}/control");
    let tag = raw::type_tag::<ControlSample>();
    let sample = |tick: u64, u: f64| ControlSample {
        header: Header {
            tick,
            seq: tick,
            ..Header::default()
        },
        u: [u, u],
        ..ControlSample::default()
    };
    // The run's progress from `percept`, which the served stage reads: the
    // launcher puts it on the link reliably. (Not `drive`: nothing over
    // there reads it, so its copies on the link stop after the first 32,
    // and the forgery began only after the last tick, racing the
    // launcher's end: a flaky test, once in a CI rehearsal.)
    let percept = session
        .declare_subscriber(format!("anticipate/{ns}/percept"))
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    let (mut newest, mut puts) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        while let Ok(Some(s)) = percept.try_recv() {
            let bytes = s.payload().to_bytes();
            if let Some(d) = raw::from_bytes::<PerceptSample>(&bytes) {
                newest = newest.max(d.header.tick);
            }
        }
        if newest > 3000 {
            let whole = |s: ControlSample| raw::to_bytes(&s).to_vec();
            let mut forged = vec![
                (whole(sample(1_000_000_000, 0.0)), tag.clone()),
                (whole(sample(0, 0.0)), tag.clone()),
                (whole(sample(0, f64::NAN)), tag.clone()),
                (whole(sample(newest, 0.0))[..40].to_vec(), tag.clone()),
                (
                    whole(sample(newest, 0.0)),
                    "anticipate::Other/96".to_owned(),
                ),
            ];
            if newest + 5000 < 19_999 {
                forged.push((whole(sample(newest + 5000, 0.0)), tag.clone()));
            }
            for (bytes, t) in forged {
                if session.put(&key, bytes).attachment(t).wait().is_ok() {
                    puts += 1;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    puts
}

/// What a forger does with its session: puts until the flag says stop,
/// returns how many.
type Forge = fn(&zenoh::Session, &str, &AtomicBool) -> u64;

/// A lock-step launch of `LONG` in domain `hosta` with
/// anticipating-response served from `hostb` over `ep`, while `forger`
/// (if any) connects and forges. Returns the launcher's and serve's
/// outputs and the forger's puts.
fn remote_run(
    dir: &Path,
    ns: &str,
    ep: &str,
    launch_tls: &[String],
    serve_tls: &[String],
    forger: Option<Box<dyn FnOnce() -> zenoh::Session + Send>>,
) -> (Output, Output, u64) {
    let run = ("long.toml", LONG, "anticipating-response", forge as Forge);
    remote_run_of(dir, ns, ep, (launch_tls, serve_tls), forger, run)
}

/// `remote_run` of another scenario (file name, text), served service
/// and forgery.
fn remote_run_of(
    dir: &Path,
    ns: &str,
    ep: &str,
    (launch_tls, serve_tls): (&[String], &[String]),
    forger: Option<Box<dyn FnOnce() -> zenoh::Session + Send>>,
    (file, scenario, service, forge): (&str, &str, &str, Forge),
) -> (Output, Output, u64) {
    let scen = scenario_file(dir, file, scenario);
    let mut args: Vec<String> = ["launch", "--lockstep", "--no-plots", "--namespace", ns]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend([
        "--out".into(),
        p(&dir.join("a")).into(),
        "--scenario".into(),
    ]);
    args.extend([p(&scen).to_owned(), "--listen".into(), ep.to_owned()]);
    args.extend(launch_tls.iter().cloned());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let l = in_domain(&domain("hosta"), "launch", &args);
    let mut sargs = vec!["serve", service, "--namespace", ns, "--connect", ep];
    let b = dir.join("b");
    sargs.extend(["--out", p(&b)]);
    sargs.extend(serve_tls.iter().map(String::as_str));
    let s = in_domain(&domain("hostb"), "serve", &sargs);
    let stop = Arc::new(AtomicBool::new(false));
    let forging = forger.map(|open| {
        let (ns, stop) = (ns.to_owned(), Arc::clone(&stop));
        std::thread::spawn(move || {
            let session = open();
            let n = forge(&session, &ns, &stop);
            let _ = session.close().wait();
            n
        })
    });
    let (lo, so) = (l.wait(), s.wait());
    stop.store(true, Ordering::Relaxed);
    let puts = forging.map_or(0, |h| h.join().unwrap_or(0));
    (lo, so, puts)
}

fn trace_of(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("a/trace.csv")).unwrap_or_default()
}

/// Contract: a stranger on a plain-TCP loopback port puts forged samples
/// on `control`, a topic the launcher takes from the link (its writer is
/// served from another host): each forgery is refused before use (a tick
/// beyond the run, behind, not the next; a short payload or another
/// type's tag), counted by reason in summary.json, and trace.csv is
/// simulate's byte for byte.
#[test]
fn forged_samples_from_a_stranger_on_the_port_are_refused_and_counted() {
    let tmp = tempdir();
    let dir = tmp.path();
    let sim = std::fs::read(simulate_into(
        &dir.join("sim"),
        Some(&scenario_file(dir, "long.toml", LONG)),
    ))
    .unwrap_or_default();
    let (ns, ep) = (namespace("lt-forge"), free_endpoint());
    let launch_args = ["--remote".to_owned(), "anticipating-response".to_owned()];
    let e2 = ep.clone();
    let forger: Box<dyn FnOnce() -> zenoh::Session + Send> = Box::new(move || stranger(&e2, None));
    let (lo, so, puts) = remote_run(dir, &ns, &ep, &launch_args, &[], Some(forger));
    assert_success("the forged launch", &lo);
    assert_success("serve", &so);
    assert!(puts > 0, "the stranger put nothing");
    assert!(
        sim == trace_of(dir),
        "trace differs\n{}\n{}",
        show(&lo),
        show(&so)
    );
    let summary = read_json(&dir.join("a/summary.json"));
    let bridge = &summary["samples_refused"]["bridge"];
    for reason in ["beyond_run", "behind", "type"] {
        assert!(
            bridge[reason].as_u64().unwrap_or(0) > 0,
            "{reason}: {summary}"
        );
    }
    let err = String::from_utf8_lossy(&lo.stderr);
    assert!(
        err.contains("refused: ") && err.contains("anticipate: bridge: refused a sample"),
        "{err}"
    );
}

/// Puts forged `frame`s on the link (where the launcher takes the frames
/// from it: the world served from another host), made from a real frame
/// the stranger read once the run is past tick 300: a tick beyond the
/// run, tick 0 (behind), a frame cut short, one tagged as another type,
/// and once a message of 64 MiB and a byte, longer than any frame (not
/// even queued). Returns the puts made.
fn forge_frames(session: &zenoh::Session, ns: &str, stop: &AtomicBool) -> u64 {
    let key = format!("anticipate/{ns}/frame");
    let frames = session
        .declare_subscriber(&key)
        .wait()
        .unwrap_or_else(|e| panic!("{e}"));
    let tag = raw::frame_tag();
    let (mut real, mut puts, mut huge) = (None::<(FrameHeader, Vec<u8>)>, 0u64, true);
    while !stop.load(Ordering::Relaxed) {
        while let Ok(Some(s)) = frames.try_recv() {
            if let Some((h, px)) = raw::frame_from_bytes(&s.payload().to_bytes()) {
                real = Some((h, px.to_vec()));
            }
        }
        if let Some((h, px)) = real.as_ref().filter(|(h, _)| h.header.tick > 300) {
            let at = |tick: u64| {
                let mut h = *h;
                (h.header.tick, h.header.seq) = (tick, tick);
                raw::frame_to_bytes(&h, px)
            };
            let now = h.header.tick;
            let mut forged = vec![
                (at(1_000_000_000), tag.clone()),
                (at(0), tag.clone()),
                (at(now)[..1000].to_vec(), tag.clone()),
                (at(now + 1), "anticipate::Other/96".to_owned()),
            ];
            if std::mem::take(&mut huge) {
                forged.push((vec![0u8; (64 << 20) + 1], tag.clone()));
            }
            for (bytes, t) in forged {
                if session.put(&key, bytes).attachment(t).wait().is_ok() {
                    puts += 1;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    puts
}

/// Contract (issues #24 and #26): the camera's frames from the link are
/// trusted no more than any sample. With the world served from another
/// host, a stranger on the port puts forged frames: each is refused
/// before use and counted by reason (a tick beyond the run, behind, not a
/// frame of the run's camera), and the lock-step trace is simulate's with
/// the camera byte for byte.
#[test]
fn forged_frames_from_a_stranger_are_refused_and_counted() {
    let tmp = tempdir();
    let dir = tmp.path();
    let text = camera_toml_for(8.0);
    let scen = scenario_file(dir, "cam.toml", &text);
    let sim = std::fs::read(simulate_into(&dir.join("sim"), Some(&scen))).unwrap_or_default();
    let (ns, ep) = (namespace("lt-frames"), free_endpoint());
    let launch_args = ["--remote".to_owned(), "world-simulator".to_owned()];
    let e2 = ep.clone();
    let forger: Box<dyn FnOnce() -> zenoh::Session + Send> = Box::new(move || stranger(&e2, None));
    let run = (
        "cam.toml",
        text.as_str(),
        "world-simulator",
        forge_frames as Forge,
    );
    let (lo, so, puts) = remote_run_of(dir, &ns, &ep, (&launch_args, &[]), Some(forger), run);
    assert_success("the launch with forged frames", &lo);
    assert_success("serve world-simulator", &so);
    assert!(puts > 0, "the stranger put nothing");
    assert!(
        sim == trace_of(dir),
        "trace differs\n{}\n{}",
        show(&lo),
        show(&so)
    );
    let summary = read_json(&dir.join("a/summary.json"));
    assert_eq!(summary["camera"]["frames"].as_u64(), Some(800), "{summary}");
    let bridge = &summary["samples_refused"]["bridge"];
    for reason in ["beyond_run", "behind", "type"] {
        assert!(
            bridge[reason].as_u64().unwrap_or(0) > 0,
            "{reason}: {summary}"
        );
    }
    let err = String::from_utf8_lossy(&lo.stderr);
    assert!(err.contains("anticipate: bridge: refused a frame"), "{err}");
}

/// Contract: lock-step over TLS with mutual authentication, the stage
/// served by the host its `--remote SERVICE@HOST` names, is simulate's
/// trace byte for byte, though a host of the same CA that serves nothing
/// puts forged samples on the stage's topic all along (the launcher's
/// access control drops them: none reaches the bridge).
#[test]
fn lockstep_over_tls_is_simulates_trace_and_other_hosts_may_not_put() {
    let tmp = tempdir();
    let dir = tmp.path();
    let Some(lab) = lab(dir) else { return };
    let sim = std::fs::read(simulate_into(
        &dir.join("sim"),
        Some(&scenario_file(dir, "long.toml", LONG)),
    ))
    .unwrap_or_default();
    let ns = namespace("lt-tls");
    let ep = free_endpoint().replace("tcp/", "quic/");
    let mut launch_args = tls_args(&lab, "launcher");
    launch_args.extend(["--remote".into(), "anticipating-response@robot".into()]);
    let (e2, l2) = (ep.clone(), lab.clone());
    let forger: Box<dyn FnOnce() -> zenoh::Session + Send> =
        Box::new(move || stranger(&e2, Some((&l2, "intruder"))));
    let (lo, so, puts) = remote_run(
        dir,
        &ns,
        &ep,
        &launch_args,
        &tls_args(&lab, "robot"),
        Some(forger),
    );
    assert_success("the launch over TLS", &lo);
    assert_success("serve over TLS", &so);
    assert!(puts > 0, "the intruder put nothing");
    assert!(
        sim == trace_of(dir),
        "trace differs\n{}\n{}",
        show(&lo),
        show(&so)
    );
    let summary = read_json(&dir.join("a/summary.json"));
    assert!(summary["samples_refused"]["bridge"].is_null(), "{summary}");
}

/// Contract: a peer without a certificate (plain TCP on a TLS port), with
/// an expired one, or with one of another CA cannot attach; the tool says
/// why in one line and the launcher names each refusal in one line too.
/// `--listen` on an address other hosts reach refuses plain TCP without
/// --insecure, naming the way out.
#[test]
fn peers_without_a_valid_certificate_of_the_ca_are_refused_on_both_sides() {
    let tmp = tempdir();
    let dir = tmp.path();
    let out = anticipate(&[
        "launch",
        "--listen",
        "tcp/0.0.0.0:7447",
        "--out",
        p(&dir.join("w")),
    ]);
    assert_eq!(code(&out.status), 2, "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--listen tcp/0.0.0.0:7447 is reachable from other hosts")
            && err.contains("--insecure"),
        "{err}"
    );
    let Some(lab) = lab(dir) else { return };
    let ns = namespace("lt-refuse");
    let ep = free_endpoint().replace("tcp/", "quic/");
    let mut args: Vec<String> = [
        "launch",
        "--lockstep",
        "--no-plots",
        "--namespace",
        &ns,
        "--listen",
        &ep,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend([
        "--out".into(),
        p(&dir.join("a")).into(),
        "--connect-timeout-s".into(),
    ]);
    args.push("15".into());
    args.extend(["--remote".into(), "anticipating-response@robot".into()]);
    args.extend(tls_args(&lab, "launcher"));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let l = in_domain(&domain("hosta"), "launch", &args);
    let tap = |extra: &[String]| {
        let mut a = vec![
            "tap",
            "drive",
            "--count",
            "1",
            "--namespace",
            &ns,
            "--connect",
            &ep,
        ];
        a.extend(["--connect-timeout-s", "3"]);
        a.extend(extra.iter().map(String::as_str));
        anticipate(&a)
    };
    let plain = tap(&[]);
    assert_eq!(code(&plain.status), 2, "{}", show(&plain));
    assert!(
        String::from_utf8_lossy(&plain.stderr).contains("needs --tls-ca, --tls-cert, --tls-key"),
        "{}",
        show(&plain)
    );
    let plain_tcp = {
        let tcp = ep.replace("quic/", "tcp/");
        anticipate(&[
            "tap",
            "drive",
            "--count",
            "1",
            "--namespace",
            &ns,
            "--connect",
            &tcp,
            "--connect-timeout-s",
            "3",
        ])
    };
    assert_eq!(code(&plain_tcp.status), 1, "{}", show(&plain_tcp));
    // An expired certificate is refused before a link is tried, naming it.
    let old = tap(&tls_args(&lab, "old"));
    assert_eq!(code(&old.status), 2, "{}", show(&old));
    let err = String::from_utf8_lossy(&old.stderr);
    assert!(
        err.contains("old.pem: the certificate expired on") && err.trim_end().lines().count() == 1,
        "{err}"
    );
    // Another CA's certificate: the launcher refuses it, and the tool says so.
    let mut other = tls_args(&lab.join("other"), "robot");
    other[1] = p(&lab.join("ca.pem")).into();
    let o = tap(&other);
    assert_eq!(code(&o.status), 1, "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    // (BadSignature itself when the refusal reaches the tool in time.)
    assert!(
        (err.contains("BadSignature") || err.contains("refused this host's certificate"))
            && err.trim_end().lines().count() == 1,
        "{err}"
    );
    // A client that tries an expired certificate anyway is refused by the launcher.
    assert!(try_stranger(&ep, Some((&lab, "old")), 3000).is_err());
    let lo = l.wait();
    let err = String::from_utf8_lossy(&lo.stderr);
    assert!(
        err.contains("refused a peer: invalid peer certificate: certificate expired"),
        "{err}"
    );
    assert!(
        err.contains("refused a peer: invalid peer certificate: BadSignature"),
        "{err}"
    );
}
