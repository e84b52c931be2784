//! `anticipate replay`: a recording's world drives the downstream stages
//! again (`launch --external world-simulator`); in lock-step the trace is
//! the recorded run's, byte for byte; bad recordings are refused clearly.

use anticipate_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

/// A lossless recording of a lock-step run of `scenario` (its launcher's
/// output folder `out`), with the topics of `topics` (all if empty).
fn record_run(dir: &Path, tag: &str, scenario: &Path, topics: &str) -> (PathBuf, PathBuf) {
    let ns = namespace(tag);
    let out = dir.join(format!("{tag}-run"));
    let file = dir.join(format!("{tag}.mcap"));
    let l = launch(
        &ns,
        &out,
        &[
            "--lockstep",
            "--wait-for-tools",
            "1",
            "--no-plots",
            "--scenario",
            s(scenario),
        ],
    );
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args([
        "record",
        "--namespace",
        &ns,
        "--lossless",
        "--wait-s",
        "10",
        "--out",
        s(&file),
    ]);
    if !topics.is_empty() {
        cmd.args(["--topics", topics]);
    }
    assert_success("record --lossless", &Proc::spawn("record", cmd).wait());
    assert_success("the recorded run", &l.wait());
    (file, out)
}

/// A lock-step launch with an external world fed by `replay FILE`.
fn replayed(
    dir: &Path,
    tag: &str,
    scenario: &Path,
    file: &Path,
) -> (PathBuf, std::process::Output) {
    let ns = namespace(tag);
    let out = dir.join(tag);
    let l = launch(
        &ns,
        &out,
        &[
            "--lockstep",
            "--external",
            "world-simulator",
            "--no-plots",
            "--scenario",
            s(scenario),
        ],
    );
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["replay", s(file), "--namespace", &ns]);
    let rep = Proc::spawn("replay", cmd).wait();
    let run = l.wait();
    assert_success("replay", &rep);
    assert_success("the replaying launch", &run);
    (out, rep)
}

/// Contract: a lossless recording of a lock-step run, replayed as the world
/// of a lock-step launch, gives the recorded run's trace byte for byte; with
/// another detector method the drive and the loop are the same and only the
/// detection differs.
#[test]
fn a_replayed_lockstep_recording_gives_the_recorded_trace_byte_for_byte() {
    let tmp = tempdir();
    let dir = tmp.path();
    let scen = scenario_file(dir, "s.toml", SHORT_SCENARIO);
    let (file, recorded) = record_run(dir, "rec", &scen, "");
    let (out, rep) = replayed(dir, "again", &scen, &file);
    let (a, b) = (
        read(&recorded.join("trace.csv")),
        read(&out.join("trace.csv")),
    );
    assert!(
        !a.is_empty() && a == b,
        "replayed trace differs\n{}",
        show(&rep)
    );
    assert!(String::from_utf8_lossy(&rep.stderr).contains("published ticks 0..=599"));

    let cusum = scenario_file(
        dir,
        "c.toml",
        &format!("{SHORT_SCENARIO}method = \"cusum\"\n"),
    );
    let (out, _) = replayed(dir, "cusum", &cusum, &file);
    let text = |p: &Path| String::from_utf8_lossy(&read(&p.join("trace.csv"))).into_owned();
    let (rec_t, cus_t) = (text(&recorded), text(&out));
    let head: Vec<&str> = rec_t
        .lines()
        .next()
        .unwrap_or_default()
        .split(',')
        .collect();
    let detection: Vec<usize> = ["b", "event"]
        .iter()
        .filter_map(|c| head.iter().position(|h| h == c))
        .collect();
    let strip = |t: &str| -> Vec<String> {
        t.lines()
            .map(|l| {
                l.split(',')
                    .enumerate()
                    .filter(|(i, _)| !detection.contains(i))
                    .map(|(_, f)| f)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    assert!(
        strip(&rec_t) == strip(&cus_t),
        "the loop changed with the detector"
    );
    assert!(rec_t != cus_t, "the cusum detector left b unchanged");
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["detector_method"], "cusum", "{summary}");
}

/// Contract (issue #38, item 7): a recording whose chunks another writer
/// (PyPI's mcap) compressed with zstd or lz4, or left uncompressed, replays
/// to the recorded trace byte for byte. Reading both is not a feature: this
/// (default) build reads zstd with libzstd and lz4 with lz4_flex; a build
/// without `zstd` reads zstd with ruzstd (chunks.rs's own tests).
#[test]
fn recordings_in_zstd_lz4_or_plain_chunks_of_another_writer_replay_the_same() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let tmp = tempdir();
    let dir = tmp.path();
    let scen = scenario_file(dir, "s.toml", SHORT_SCENARIO);
    let (file, recorded) = record_run(dir, "rec", &scen, "");
    let want = read(&recorded.join("trace.csv"));
    // Small chunks: each file has many, and each is decoded on its own.
    for how in ["zstd", "lz4", "none"] {
        let again = dir.join(format!("{how}.mcap"));
        let o = Command::new(python)
            .arg(root().join("tests/support/recompress.py"))
            .args([s(&file), s(&again), how, "65536"])
            .output()
            .unwrap_or_else(|e| panic!("cannot run recompress.py: {e}"));
        assert_success("recompress.py", &o);
        let (out, rep) = replayed(dir, how, &scen, &again);
        assert!(
            !want.is_empty() && read(&out.join("trace.csv")) == want,
            "the {how} recording replays another trace\n{}",
            show(&rep)
        );
    }
}

/// Contract: a file that is not MCAP, a recording without the requested
/// topic, a payload that does not match the schema (named: topic and
/// message) and a recording at another rate than the pipeline's are each
/// refused with exit 2 and a message naming what is wrong.
#[test]
fn bad_recordings_are_refused_naming_what_is_wrong() {
    let tmp = tempdir();
    let dir = tmp.path();
    let scen = scenario_file(dir, "s.toml", "[time]\nduration_s = 2.0\n");
    let refused = |args: &[&str], want: &str| {
        let out = anticipate(args);
        assert_eq!(code(&out.status), 2, "{}", show(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{want:?} missing from: {err}");
        assert!(err.trim_end().lines().count() <= 1, "{err}");
    };
    let text = scenario_file(dir, "not.mcap", "hello");
    refused(
        &["replay", s(&text), "--namespace", &namespace("r-bad")],
        "not an MCAP file",
    );

    let (file, _) = record_run(dir, "drive", &scen, "drive");
    refused(
        &[
            "replay",
            s(&file),
            "--namespace",
            &namespace("r-none"),
            "--topics",
            "drive,truth",
        ],
        "the recording has no truth samples (its topics:",
    );

    // A recording whose fifth drive message lacks a field.
    let bad = dir.join("bad.mcap");
    drive_recording(&bad, |k, good| match k {
        4 => good.replace(",\"u_applied\":[0,0]", ""),
        _ => good,
    });
    refused(
        &[
            "replay",
            s(&bad),
            "--namespace",
            &namespace("r-schema"),
            "--topics",
            "drive",
        ],
        "topic x/drive, message 4 of the file (from 0) does not match the anticipate::DriveState schema: missing field `u_applied`",
    );

    // Nothing of a file is believed before it is checked: a tick beyond the
    // run, or one that does not follow the tick before it.
    for (tick, why) in [
        (
            1_000_000_000u64,
            "has tick 1000000000, beyond the recorded run's last tick 9",
        ),
        (2, "has tick 2, after tick 3: ticks only grow on a topic"),
    ] {
        let forged = dir.join(format!("tick-{tick}.mcap"));
        drive_recording(&forged, |k, good| match k {
            4 => good.replacen("\"tick\":4", &format!("\"tick\":{tick}"), 1),
            _ => good,
        });
        refused(
            &[
                "replay",
                s(&forged),
                "--namespace",
                &namespace("r-tick"),
                "--topics",
                "drive",
            ],
            &format!(
                "topic x/drive, message 4 of the file (from 0) {why}; the recording is refused"
            ),
        );
    }

    // Recorded at 100 Hz; a pipeline at 50 Hz is waiting for its world.
    let slow = scenario_file(
        dir,
        "slow.toml",
        "[time]\nduration_s = 2.0\nrate_hz = 50.0\n",
    );
    let ns = namespace("r-rate");
    let l = launch(
        &ns,
        &dir.join("slow"),
        &[
            "--lockstep",
            "--external",
            "world-simulator",
            "--no-plots",
            "--scenario",
            s(&slow),
            "--connect-timeout-s",
            "20",
        ],
    );
    wait_for_topic(&ns);
    refused(
        &["replay", s(&file), "--namespace", &ns, "--topics", "drive"],
        &format!("recorded at 100 Hz, but the pipeline under {ns} runs at 50 Hz"),
    );
    drop(l);
}

/// Writes a recording of 10 drive messages (ticks 0 to 9) on `x/drive`,
/// message k being `data(k, the valid JSON of tick k)`.
fn drive_recording(path: &Path, data: impl Fn(u64, String) -> String) {
    let f = std::fs::File::create(path).unwrap_or_else(|e| panic!("{e}"));
    let mut w = mcap::Writer::new(std::io::BufWriter::new(f)).unwrap_or_else(|e| panic!("{e}"));
    let mut meta = std::collections::BTreeMap::new();
    for (k, v) in [
        ("anticipate.rate_hz", "100"),
        ("anticipate.delay_ticks", "65"),
        ("anticipate.ticks", "10"),
        ("anticipate.mode", "lockstep"),
        ("anticipate.anticipation", "true"),
        ("anticipate.threshold", "3"),
        ("anticipate.method", "paper"),
    ] {
        meta.insert(k.to_owned(), v.to_owned());
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "anticipate".into(),
        metadata: meta,
    })
    .unwrap_or_else(|e| panic!("{e}"));
    let schema = w
        .add_schema("anticipate::DriveState", "jsonschema", b"{}")
        .unwrap_or_else(|e| panic!("{e}"));
    let ch = w
        .add_channel(schema, "x/drive", "json", &Default::default())
        .unwrap_or_else(|e| panic!("{e}"));
    for k in 0..10u64 {
        let good = format!(
            "{{\"header\":{{\"tick\":{k},\"seq\":{k},\"origin_ns\":0,\"received_ns\":0,\"published_ns\":0,\"flags\":0,\"reserved\":0}},\"x\":[0,0,0,0],\"u_applied\":[0,0]}}"
        );
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: k as u32,
            log_time: k,
            publish_time: k,
        };
        w.write_to_known_channel(&header, data(k, good).as_bytes())
            .unwrap_or_else(|e| panic!("{e}"));
    }
    w.finish().unwrap_or_else(|e| panic!("{e}"));
}

/// Waits until the launcher of `ns` has created its topics.
fn wait_for_topic(ns: &str) {
    let t0 = std::time::Instant::now();
    let ns = anticipate_contract::topics::Namespace::new(ns).unwrap_or_default();
    while !anticipate_ipc::ipc::live_nodes(&ns).contains(&ns.node("launcher")) {
        assert!(t0.elapsed().as_secs() < 10, "the launcher never came up");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Checks `file`'s frames with tests/support/foxglove_frames.py (Foxglove's
/// schema package and PyPI's mcap reader); returns what it printed.
fn foxglove_check(python: &Path, file: &Path, every: u64) -> serde_json::Value {
    let o = Command::new(python)
        .arg(root().join("tests/support/foxglove_frames.py"))
        .arg(file)
        .args([&every.to_string(), "640", "480", "mono8"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_success("foxglove_frames.py", &o);
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", show(&o)))
}

/// Copies the recording `src` to `dst` (its metadata and every message),
/// changing the JSON of message `at` (its index in the file) with `edit`.
fn rewritten(src: &Path, dst: &Path, at: usize, edit: impl Fn(String) -> String) {
    let bytes = read(src);
    let f = std::fs::File::create(dst).unwrap_or_else(|e| panic!("{e}"));
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(std::io::BufWriter::new(f))
        .unwrap_or_else(|e| panic!("{e}"));
    for r in mcap::read::LinearReader::new(&bytes).unwrap_or_else(|e| panic!("{e}")) {
        if let Ok(mcap::records::Record::Metadata(m)) = r {
            w.write_metadata(&m).unwrap_or_else(|e| panic!("{e}"));
        }
    }
    for (i, m) in mcap::MessageStream::new(&bytes)
        .unwrap_or_else(|e| panic!("{e}"))
        .enumerate()
    {
        let mut m = m.unwrap_or_else(|e| panic!("{e}"));
        if i == at {
            let text = edit(String::from_utf8_lossy(&m.data).into_owned());
            m.data = std::borrow::Cow::Owned(text.into_bytes());
        }
        w.write(&m).unwrap_or_else(|e| panic!("{e}"));
    }
    w.finish().unwrap_or_else(|e| panic!("{e}"));
}

/// The index in `file` of the `n`-th message (from 0) on a topic ending in `suffix`.
fn nth_message(file: &Path, suffix: &str, n: usize) -> usize {
    let bytes = read(file);
    mcap::MessageStream::new(&bytes)
        .unwrap_or_else(|e| panic!("{e}"))
        .enumerate()
        .filter(|(_, m)| m.as_ref().is_ok_and(|m| m.channel.topic.ends_with(suffix)))
        .nth(n)
        .map(|(i, _)| i)
        .unwrap_or_else(|| panic!("no message {n} on *{suffix}"))
}

/// Contract (issue #26, item 5): with the camera `record` stores the frames
/// as Foxglove's `foxglove.RawImage`, which Foxglove's own schema package
/// reads (the descriptor is theirs, every picture decodes with the camera's
/// size and has its header beside it), every frame or with `--frame-every
/// N` those of the ticks that are multiples of N; a lossless recording,
/// replayed with its frames as the world of a lock-step launch, gives the
/// recorded trace byte for byte; a thinned recording in lock-step, a forged
/// frame tick, a header that does not describe its picture and a replay
/// without frames into a pipeline that sees through the camera are refused,
/// exit 2, naming what is wrong.
#[test]
fn frames_are_recorded_as_foxglove_images_and_replay_to_the_byte() {
    let tmp = tempdir();
    let dir = tmp.path();
    let scen = scenario_file(dir, "camera.toml", &camera_toml_for(2.0));
    let ns = namespace("rec-cam");
    let recorded = dir.join("cam-run");
    let l = launch(
        &ns,
        &recorded,
        &[
            "--lockstep",
            "--wait-for-tools",
            "2",
            "--no-plots",
            "--scenario",
            s(&scen),
        ],
    );
    let record = |file: &Path, extra: &[&str]| {
        let mut cmd = Command::new(bin("anticipate"));
        cmd.args(["record", "--namespace", &ns, "--lossless", "--wait-s", "10"])
            .args(["--out", s(file)])
            .args(extra);
        Proc::spawn("record", cmd)
    };
    let (all, thin) = (dir.join("all.mcap"), dir.join("thin.mcap"));
    let a = record(&all, &[]);
    let b = record(&thin, &["--topics", "drive,frame", "--frame-every", "10"]);
    let (a, b) = (a.wait(), b.wait());
    assert_success("record", &a);
    assert_success("record --frame-every 10", &b);
    assert_success("the recorded run", &l.wait());
    let row = |o: &std::process::Output| {
        String::from_utf8_lossy(&o.stderr)
            .lines()
            .find(|l| l.starts_with(&format!("{ns}/frame ")))
            .map(|l| l.split_whitespace().nth(1).unwrap_or_default().to_owned())
    };
    assert_eq!(row(&a).as_deref(), Some("200"), "{}", show(&a));
    assert_eq!(row(&b).as_deref(), Some("20"), "{}", show(&b));
    if let Some(py) = python_or_skip() {
        let got = foxglove_check(py, &all, 1);
        assert_eq!(
            (&got["frames"], &got["first_tick"], &got["last_tick"]),
            (&200.into(), &0.into(), &199.into()),
            "{got}"
        );
        let got = foxglove_check(py, &thin, 10);
        assert_eq!(
            (&got["frames"], &got["last_tick"]),
            (&20.into(), &190.into()),
            "{got}"
        );
    }

    let (out, rep) = replayed(dir, "cam-again", &scen, &all);
    let trace = read(&recorded.join("trace.csv"));
    assert!(
        !trace.is_empty() && trace == read(&out.join("trace.csv")),
        "the trace replayed from frames differs\n{}",
        show(&rep)
    );
    assert!(
        String::from_utf8_lossy(&rep.stderr).contains("of drive, truth, frame from"),
        "{}",
        show(&rep)
    );
    let camera = |d: &Path| read_json(&d.join("summary.json"))["camera"].clone();
    assert_eq!(camera(&recorded), camera(&out));
    assert_eq!(camera(&out)["frames"], 200);

    let refused = |file: &Path, extra: &[&str], want: &str| {
        let mut args = vec!["replay", s(file), "--wait-s", "0"];
        args.extend(extra);
        let o = anticipate(&args);
        assert_eq!(code(&o.status), 2, "{}", show(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{want:?} missing from: {err}");
    };
    let lone = namespace("cam-lone");
    let alone = ["--lockstep", "--namespace", lone.as_str()];
    refused(
        &thin,
        &[&alone[..], &["--topics", "frame"]].concat(),
        "topic frame jumps from tick 0 to 10: lock-step needs every tick",
    );
    let header = nth_message(&all, "/frame/header", 50);
    let forged = dir.join("forged.mcap");
    rewritten(&all, &forged, header, |h| {
        h.replacen("\"tick\":50", "\"tick\":1000000000", 1)
    });
    refused(
        &forged,
        &alone,
        &format!(
            "frame header at message {header} of the file (from 0): tick 1000000000 is beyond the recorded run's last tick 199; the recording is refused"
        ),
    );
    rewritten(&all, &forged, header, |h| {
        h.replacen("\"height\":480", "\"height\":479", 1)
    });
    refused(
        &forged,
        &alone,
        &format!("frame header at message {header} of the file (from 0): "),
    );

    let ns = namespace("cam-noframes");
    let l = launch(
        &ns,
        &dir.join("noframes"),
        &[
            "--lockstep",
            "--external",
            "world-simulator",
            "--no-plots",
            "--scenario",
            s(&scen),
            "--connect-timeout-s",
            "20",
        ],
    );
    wait_for_topic(&ns);
    refused(
        &all,
        &["--namespace", &ns, "--topics", "drive,truth"],
        "sees the world through its camera",
    );
    drop(l);
}
