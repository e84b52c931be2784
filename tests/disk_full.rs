//! A full disk: every writer says which file it could not write, exits
//! non-zero, leaves nothing half-written behind and the previous complete
//! files as they were, so that the next run into the same filesystem works.
//! Each test mounts its own 1 MiB tmpfs (the tests run as root).

use anticipate_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A 1 MiB tmpfs, unmounted when dropped.
struct SmallDisk {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

impl SmallDisk {
    /// None when not root (then the test says so and checks nothing).
    fn mount() -> Option<Self> {
        if !rustix::process::geteuid().is_root() {
            skip("root", "mounting a tmpfs needs it");
            return None;
        }
        let dir = tempdir();
        let path = dir.path().join("disk");
        std::fs::create_dir_all(&path).unwrap_or_default();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
            .arg(&path)
            .output()
            .unwrap_or_else(|e| panic!("cannot run mount: {e}"));
        assert!(o.status.success(), "mount failed: {}", show(&o));
        Some(Self { _dir: dir, path })
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.path).status();
    }
}

/// Every file below `dir` whose name says it is half-written.
fn partials(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(partials(&p));
        } else if p.to_string_lossy().contains("partial") {
            out.push(p);
        }
    }
    out
}

fn assert_nothing_half_written(disk: &Path) {
    let left = partials(disk);
    assert!(left.is_empty(), "left behind: {left:?}");
}

fn assert_failed_naming(what: &str, o: &Output, file: &str) {
    assert_ne!(
        code(&o.status),
        0,
        "{what} succeeded on a full disk: {}",
        show(o)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(file) && err.contains("No space left"),
        "{what}: the error does not name {file}: {err}"
    );
}

fn arg(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

#[test]
fn simulate_on_a_full_disk_names_the_file_and_keeps_the_previous_run() {
    let Some(disk) = SmallDisk::mount() else {
        return;
    };
    let tmp = tempdir();
    let short = scenario_file(tmp.path(), "short.toml", "[time]\nduration_s = 2.0\n");
    let out = disk.path.join("o");
    assert_success(
        "a short run",
        &anticipate(&[
            "simulate",
            "--no-plots",
            "--scenario",
            arg(&short),
            "--out",
            arg(&out),
        ]),
    );
    let before: Vec<Vec<u8>> = ["trace.csv", "summary.json"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap_or_default())
        .collect();
    // The report's 10,000 rows do not fit in what is left of 1 MiB.
    let o = anticipate(&["simulate", "--no-plots", "--out", arg(&out)]);
    assert_failed_naming("simulate", &o, "trace.csv");
    assert_nothing_half_written(&disk.path);
    for (f, old) in ["trace.csv", "summary.json"].iter().zip(before) {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap_or_default(),
            old,
            "{f} was touched"
        );
    }
    // Nothing was left to fill the disk: the next run fails at the same file.
    let o = anticipate(&[
        "simulate",
        "--no-plots",
        "--out",
        arg(&disk.path.join("again")),
    ]);
    assert_failed_naming("simulate again", &o, "trace.csv");
}

#[test]
fn launch_on_a_full_disk_names_the_trace_and_the_next_launch_works() {
    let Some(disk) = SmallDisk::mount() else {
        return;
    };
    let tmp = tempdir();
    let short = scenario_file(tmp.path(), "short.toml", "[time]\nduration_s = 2.0\n");
    let ns = namespace("full");
    let o = anticipate(&[
        "launch",
        "--lockstep",
        "--no-plots",
        "--namespace",
        &ns,
        "--out",
        arg(&disk.path.join("l")),
    ]);
    assert_failed_naming("launch", &o, "trace.csv");
    assert_nothing_half_written(&disk.path);
    let next = disk.path.join("next");
    let o = anticipate(&[
        "launch",
        "--lockstep",
        "--no-plots",
        "--namespace",
        &ns,
        "--scenario",
        arg(&short),
        "--out",
        arg(&next),
    ]);
    assert_success("the next launch", &o);
    assert!(next.join("trace.csv").is_file() && next.join("summary.json").is_file());
}

#[test]
fn plot_on_a_full_disk_names_the_figure_and_leaves_no_half_png() {
    let Some(disk) = SmallDisk::mount() else {
        return;
    };
    let tmp = tempdir();
    let run = tmp.path().join("run");
    assert_success(
        "simulate",
        &anticipate(&["simulate", "--no-plots", "--out", arg(&run)]),
    );
    let o = anticipate(&[
        "plot",
        "--from",
        arg(&run),
        "--out",
        arg(&disk.path.join("plots")),
    ]);
    assert_failed_naming("plot", &o, ".png");
    assert_nothing_half_written(&disk.path);
}

/// Fills `disk` but for `free` bytes.
fn fill(disk: &Path, free: u64) {
    let st = rustix::fs::statvfs(disk).unwrap_or_else(|e| panic!("statvfs: {e}"));
    let avail = st.f_bavail * st.f_frsize;
    let filler = vec![0u8; avail.saturating_sub(free) as usize];
    // Whatever does not fit is fine: the point is a disk with little room.
    let _ = std::fs::write(disk.join("filler"), filler);
}

#[test]
fn sweep_and_evaluate_on_a_full_disk_name_their_file_and_leave_nothing_half_written() {
    let Some(disk) = SmallDisk::mount() else {
        return;
    };
    fill(&disk.path, 4096);
    let sw = disk.path.join("sweep");
    let o = anticipate(&[
        "sweep",
        "--set",
        "perception.delay_ticks=20:40:20",
        "--out",
        arg(&sw),
    ]);
    assert_failed_naming("sweep", &o, "sweep.");
    let ev = disk.path.join("eval");
    let o = anticipate(&[
        "evaluate",
        "--scenarios",
        "1",
        "--calibration-hours",
        "0.04",
        "--out",
        arg(&ev),
    ]);
    assert_failed_naming("evaluate", &o, "evaluation.");
    assert_nothing_half_written(&disk.path);
}

/// `record` and `latency` attached to a real-time pipeline, writing onto a
/// nearly full disk: each names its file, exits non-zero, and leaves
/// nothing half-written; the pipeline itself (writing elsewhere) is unharmed.
#[test]
fn record_and_latency_on_a_full_disk_name_their_file_and_leave_nothing_half_written() {
    let Some(disk) = SmallDisk::mount() else {
        return;
    };
    fill(&disk.path, 4096);
    let (_tmp, ns, _launcher) = running_pipeline("fullrec", "[time]\nduration_s = 20.0\n");
    let rec = disk.path.join("run.mcap");
    let o = anticipate(&["record", "--namespace", &ns, "--out", arg(&rec)]);
    assert_failed_naming("record", &o, "run.mcap");
    let lat = disk.path.join("latency.json");
    let o = anticipate(&[
        "latency",
        "--namespace",
        &ns,
        "--duration",
        "1",
        "--out",
        arg(&lat),
    ]);
    assert_failed_naming("latency", &o, "latency");
    assert_nothing_half_written(&disk.path);
    assert!(
        !rec.exists(),
        "an unfinished recording was left as {}",
        rec.display()
    );
    // What latency did write before the disk filled (its JSON) is whole.
    if lat.exists() {
        assert!(
            read_json(&lat).is_object(),
            "{} is not whole",
            lat.display()
        );
    }
}
