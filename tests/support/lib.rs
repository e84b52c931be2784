//! Helpers for the end-to-end tests: build and locate the real binaries once,
//! give every test its own namespace and output folder, and kill spawned
//! processes when a test ends (printing their output when it fails).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Longest any spawned process may run before the test calls it hung.
pub const WATCHDOG: Duration = Duration::from_secs(120);

/// The folder of the workspace's binaries, built once per test process with
/// the same profile as the tests. A top-level `tests/` folder has no
/// `CARGO_BIN_EXE_*` for other packages, hence the build here.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let release = !cfg!(debug_assertions);
        // With the test target (`e2e`, already built by `cargo test`):
        // cargo then resolves the features as `cargo test` does, with the
        // dev-dependencies', and the binaries reuse the
        // test build's dependencies. Without one it resolves them without
        // and builds about sixty crates (zenoh's among them) a second time,
        // about 1.5 min on 2 cores and 3 GB of disk.
        let mut cmd = cargo();
        cmd.current_dir(root)
            .args(["build", "--workspace", "--bins", "--test", "e2e", "--quiet"]);
        if release {
            cmd.arg("--release");
        }
        let status = cmd
            .status()
            .unwrap_or_else(|e| panic!("cannot run cargo build: {e}"));
        assert!(status.success(), "cargo build of the binaries failed");
        let target =
            std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
        target.join(if release { "release" } else { "debug" })
    })
}

/// `cargo`, as the test was built by, without the variables cargo sets for
/// the test process itself (`CARGO_MANIFEST_DIR`, `CARGO_PKG_*`, ...).
/// ring's build script reruns when one of them differs from the last build
/// (`rerun-if-env-changed=CARGO_MANIFEST_DIR` and the like), so a build
/// started from a test with them set rebuilt ring and all above it (rustls,
/// quinn, zenoh, the bridge, the command line: about a minute on 2 cores),
/// and the next `cargo test` rebuilt them back.
pub fn cargo() -> Command {
    let mut cmd = Command::new(env!("CARGO"));
    for (name, _) in std::env::vars_os() {
        let Some(n) = name.to_str() else { continue };
        let set_by_cargo_for_crates = n.starts_with("CARGO_PKG_")
            || matches!(
                n,
                "CARGO_MANIFEST_DIR"
                    | "CARGO_MANIFEST_PATH"
                    | "CARGO_MANIFEST_LINKS"
                    | "CARGO_CRATE_NAME"
                    | "CARGO_BIN_NAME"
                    | "CARGO_PRIMARY_PACKAGE"
                    | "CARGO_TARGET_TMPDIR"
                    | "CARGO_RUSTC_CURRENT_DIR"
                    | "OUT_DIR"
            );
        if set_by_cargo_for_crates {
            cmd.env_remove(&name);
        }
    }
    cmd
}

/// Writes `body` as an executable shell script at `p`: a stub of a command
/// (cargo, a binary) for the tests of the deploy scripts.
pub fn write_stub(p: &Path, body: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(p, format!("#!/bin/sh\n{body}\n"))
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755))
        .unwrap_or_else(|e| panic!("chmod {}: {e}", p.display()));
}

/// This process's PATH with `stubs` first, so that its stubs are found
/// before the real commands.
pub fn path_with_stubs(stubs: &Path) -> String {
    format!(
        "{}:{}",
        stubs.display(),
        std::env::var("PATH").unwrap_or_default()
    )
}

/// The path of one binary.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// The repository root.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A namespace no other test (or test run) uses: `t<pid>-<tag>`.
pub fn namespace(tag: &str) -> String {
    let ns = format!("t{}-{tag}", std::process::id());
    ns.chars().take(32).collect()
}

/// A fresh temporary folder, removed when dropped.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap_or_else(|e| panic!("cannot create a temp dir: {e}"))
}

/// A spawned process that is killed when dropped.
pub struct Proc {
    /// What it is, for messages.
    pub name: String,
    child: Option<Child>,
}

impl Proc {
    /// Spawns `cmd` with stdout and stderr piped; timing-free work
    /// (`timing_free`) at `BACKGROUND_NICE`.
    pub fn spawn(name: &str, mut cmd: Command) -> Self {
        if timing_free(&cmd) {
            in_background(&mut cmd);
        }
        cmd.stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self {
            name: name.to_owned(),
            child: Some(child),
        }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Sends a signal.
    pub fn signal(&self, sig: rustix::process::Signal) {
        if let Some(pid) = rustix::process::Pid::from_raw(self.pid() as i32) {
            let _ = rustix::process::kill_process(pid, sig);
        }
    }

    /// Waits (at most `WATCHDOG`) and returns the exit status and output.
    pub fn wait(mut self) -> Output {
        let mut child = self
            .child
            .take()
            .unwrap_or_else(|| panic!("{} already waited for", self.name));
        let start = Instant::now();
        loop {
            match child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if start.elapsed() > WATCHDOG => {
                    let _ = child.kill();
                    let out = child.wait_with_output();
                    panic!("{} hung for {WATCHDOG:?}; output: {out:?}", self.name);
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => panic!("waiting for {}: {e}", self.name),
            }
        }
        child
            .wait_with_output()
            .unwrap_or_else(|e| panic!("output of {}: {e}", self.name))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The niceness, at least, of the tests' timing-free work. The end-to-end
/// tests run three at a time on two cores (.cargo/config.toml), and half
/// of them wait on real-time pipelines, whose deadlines their tests assert.
/// At nice 10 a lock-step run beside such a pipeline takes the cores it
/// leaves idle and yields them when one of its ticks is due.
pub const BACKGROUND_NICE: i32 = 10;

/// Whether `cmd` is `anticipate` work whose outcome is a function of its
/// input whatever the CPU it gets: a lock-step run (`--lockstep`, of
/// `launch` or a tool beside one), `simulate`, `evaluate`, `sweep`.
pub fn timing_free(cmd: &Command) -> bool {
    let args: Vec<&str> = cmd.get_args().filter_map(|a| a.to_str()).collect();
    let command = (0..args.len())
        .find(|&i| !args[i].starts_with('-') && (i == 0 || args[i - 1] != "--domain"))
        .map(|i| args[i]);
    args.contains(&"--lockstep") || matches!(command, Some("simulate" | "evaluate" | "sweep"))
}

/// Makes `cmd`'s process (and the processes it starts) run at
/// `BACKGROUND_NICE` or nicer, never less nice than the test itself (which
/// would need privilege).
pub fn in_background(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let nice = rustix::process::getpriority_process(None)
        .unwrap_or(0)
        .max(BACKGROUND_NICE);
    // SAFETY: the closure runs in the child between fork and exec and makes
    // one system call (setpriority), which is async-signal-safe; it
    // allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            rustix::process::setpriority_process(None, nice).map_err(std::io::Error::from)
        });
    }
}

/// Runs `anticipate` with `args` to the end; returns its output.
pub fn anticipate(args: &[&str]) -> Output {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(args);
    Proc::spawn("anticipate", cmd).wait()
}

/// Panics with everything the process printed unless it succeeded.
pub fn assert_success(what: &str, out: &Output) {
    assert!(
        out.status.success(),
        "{what} failed with {}:\n{}",
        out.status,
        show(out)
    );
}

/// Panics with everything the launcher printed and its services' logs in
/// `out_dir` unless it succeeded.
pub fn assert_ran(what: &str, out: &Output, out_dir: &Path) {
    assert!(
        out.status.success(),
        "{what} failed with {}:\n{}\n{}",
        out.status,
        show(out),
        logs(out_dir)
    );
}

/// stdout and stderr of an output, for failure messages.
pub fn show(out: &Output) -> String {
    format!(
        "--- stdout\n{}\n--- stderr\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The service logs of a launcher output folder, for failure messages.
pub fn logs(out_dir: &Path) -> String {
    let mut s = String::new();
    if let Ok(entries) = std::fs::read_dir(out_dir.join("logs")) {
        for e in entries.flatten() {
            s.push_str(&format!(
                "--- {}\n{}\n",
                e.path().display(),
                std::fs::read_to_string(e.path()).unwrap_or_default()
            ));
        }
    }
    s
}

/// The exit code, or 128 + signal.
pub fn code(status: &ExitStatus) -> i32 {
    use std::os::unix::process::ExitStatusExt;
    status
        .code()
        .unwrap_or_else(|| 128 + status.signal().unwrap_or(0))
}

/// Pids of live processes whose command line mentions `needle`.
pub fn processes_mentioning(needle: &str) -> Vec<u32> {
    let me = std::process::id();
    let mut pids = Vec::new();
    if let Ok(entries) = std::fs::read_dir("/proc") {
        for e in entries.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            if pid == me {
                continue;
            }
            let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
            let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
            // Zombies (state Z) are gone for our purposes.
            let zombie = stat
                .rsplit(')')
                .next()
                .is_some_and(|r| r.trim_start().starts_with('Z'));
            let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            if !zombie && text.contains(needle) {
                pids.push(pid);
            }
        }
    }
    pids
}

/// Starts `anticipate launch` under namespace `ns` writing to `out`, with `extra` arguments.
pub fn launch(ns: &str, out: &Path, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["launch", "--namespace", ns, "--out"])
        .arg(out)
        .args(extra);
    Proc::spawn("anticipate launch", cmd)
}

/// A lock-step run under `ns` into `out` (with `extra` arguments),
/// recorded into `file` by `anticipate record --lossless` from its first
/// tick (`--wait-for-tools 1`); both have succeeded. Returns what the
/// recorder said.
pub fn lossless_recording(ns: &str, out: &Path, extra: &[&str], file: &Path) -> Output {
    let mut args = vec!["--lockstep", "--no-plots", "--wait-for-tools", "1"];
    args.extend_from_slice(extra);
    let p = launch(ns, out, &args);
    let r = anticipate(&[
        "record",
        "--namespace",
        ns,
        "--out",
        file.to_str().unwrap_or_default(),
        "--lossless",
        "--wait-s",
        "30",
    ]);
    assert_success("record --lossless", &r);
    assert_success("the recorded run", &p.wait());
    r
}

/// Waits (at most 10 s) until the launcher and the five services of `ns` are up.
pub fn wait_until_up(ns: &str) {
    let ns = anticipate_contract::topics::Namespace::new(ns).unwrap_or_default();
    let start = Instant::now();
    while anticipate_ipc::ipc::live_nodes(&ns).len() < 6 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the pipeline never came up"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A real-time pipeline of `scenario` (TOML text) under the fresh namespace
/// `namespace(tag)`, without figures, up and running when this returns.
/// Returns the temporary folder (its output is `o/`), the namespace and the launcher.
pub fn running_pipeline(tag: &str, scenario: &str) -> (tempfile::TempDir, String, Proc) {
    let tmp = tempdir();
    let ns = namespace(tag);
    let scen = scenario_file(tmp.path(), "scenario.toml", scenario);
    let p = launch(
        &ns,
        &tmp.path().join("o"),
        &[
            "--scenario",
            scen.to_str().unwrap_or_default(),
            "--no-plots",
        ],
    );
    wait_until_up(&ns);
    (tmp, ns, p)
}

/// A JSON file's value (`Null` when it cannot be read).
pub fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_default()).unwrap_or(serde_json::Value::Null)
}

/// Writes a scenario file into `dir` and returns its path.
pub fn scenario_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", p.display()));
    p
}

/// A short scenario for real-time tests: 6 s, one change at 4 s, delay 20
/// ticks, a 1 s detector window and a fast learning rate.
pub const SHORT_SCENARIO: &str = "[time]\nduration_s = 6.0\n[world]\nsegments = [ { slope_deg = 15.0, duration_s = 4.0 }, { slope_deg = 30.0 } ]\n[perception]\ndelay_ticks = 20\n[response]\nlearning_rate = 5.0\n[detector]\nwindow_s = 1.0\n";

/// Sends `sig` to the process of `service` in namespace `ns`.
pub fn signal_service(ns: &str, service: &str, sig: rustix::process::Signal) {
    let victim = processes_mentioning(&format!("--namespace {ns} "))
        .into_iter()
        .find(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| String::from_utf8_lossy(&c).contains(service))
                .unwrap_or(false)
        });
    let Some(victim) = victim else {
        panic!("no {service} process in {ns}");
    };
    if let Some(pid) = rustix::process::Pid::from_raw(victim as i32) {
        let _ = rustix::process::kill_process(pid, sig);
    }
}

/// The six binaries where an unprivileged user can run them (the build
/// folder may lie in a folder only root can enter): hard links, else copies,
/// in `dir/bin`, made once per folder.
pub fn binaries_for_anyone(dir: &Path) -> PathBuf {
    let bins = dir.join("bin");
    if !bins.is_dir() {
        std::fs::create_dir_all(&bins).unwrap_or_else(|e| panic!("{e}"));
        let names = ["anticipate"]
            .into_iter()
            .chain(anticipate_contract::graph::SERVICES);
        for name in names {
            let (from, to) = (bin(name), bins.join(name));
            if std::fs::hard_link(&from, &to).is_err() {
                std::fs::copy(&from, &to).unwrap_or_else(|e| panic!("{}: {e}", from.display()));
            }
        }
    }
    bins
}

/// `anticipate simulate` of `scenario` (the built-in one if None) into
/// `out` without figures; returns `out/trace.csv`.
pub fn simulate_into(out: &Path, scenario: Option<&Path>) -> PathBuf {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["simulate", "--no-plots", "--out"]).arg(out);
    if let Some(s) = scenario {
        cmd.arg("--scenario").arg(s);
    }
    assert_success("simulate", &Proc::spawn("anticipate simulate", cmd).wait());
    out.join("trace.csv")
}

/// A TCP port on 127.0.0.1 that nothing listens on now (the kernel's pick),
/// as a zenoh endpoint `tcp/127.0.0.1:PORT`.
pub fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap_or_else(|e| panic!("cannot bind 127.0.0.1:0: {e}"));
    let port = l.local_addr().map(|a| a.port()).unwrap_or_default();
    format!("tcp/127.0.0.1:{port}")
}

/// A domain name no other test (or test run) uses: `<tag><pid>`. Its
/// iceoryx2 folder (`/tmp/anticipate-<domain>`) is removed when the test
/// process exits, if it is empty by then (`remove_empty_domains`).
pub fn domain(tag: &str) -> String {
    static ONCE: std::sync::Once = std::sync::Once::new();
    let name = format!("{tag}{}", std::process::id());
    ONCE.call_once(|| {
        // SAFETY: atexit takes a plain function, which runs once at exit
        // (the test harness returns from main or calls exit); it touches
        // only the Mutex below.
        let _ = unsafe { libc::atexit(remove_empty_domains) };
    });
    if let Ok(d) = name.parse::<anticipate_ipc::ipc::Domain>() {
        MADE.lock().map(|mut m| m.push(d)).ok();
    }
    name
}

/// The domains `domain` named.
static MADE: std::sync::Mutex<Vec<anticipate_ipc::ipc::Domain>> = std::sync::Mutex::new(Vec::new());

/// Removes the domains of `MADE` whose folders are empty (iceoryx2 leaves
/// `nodes/` and `services/` behind when the last process of a domain has
/// gone), with their node counters in /dev/shm (`Domain::remove_unused`);
/// a folder something still uses is not empty, and stays.
extern "C" fn remove_empty_domains() {
    let Ok(made) = MADE.lock() else { return };
    for d in made.iter() {
        let root = d.root_path();
        for sub in ["nodes", "services"] {
            let _ = std::fs::remove_dir(root.join(sub));
        }
        if std::fs::remove_dir(&root).is_ok() || !root.exists() {
            d.remove_unused();
        }
    }
}

/// Set (by `.ci/run`) when every test must run: a test whose requirement
/// is missing then fails instead of skipping.
pub const REQUIRE_ALL_ENV: &str = "ANTICIPATE_TESTS_REQUIRE_ALL";

/// Whether a test that needs `what` (missing here, because `why`) should
/// go on: it says in one line that it skipped and returns false; under
/// `ANTICIPATE_TESTS_REQUIRE_ALL=1` it fails instead.
pub fn skip(what: &str, why: &str) -> bool {
    if std::env::var_os(REQUIRE_ALL_ENV).is_some_and(|v| v == "1") {
        panic!("{what} is needed and missing: {why} ({REQUIRE_ALL_ENV}=1)");
    }
    say_past_the_harness(&format!("skipped: needs {what}: {why}"));
    false
}

/// Writes `line` to the terminal even from a passing test: the test harness
/// captures what `eprintln!` prints and shows it only for a failing test,
/// but not what is written to the standard error stream directly.
fn say_past_the_harness(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Set to 1 to run the slow tests too (`.ci/run` runs them: it sets
/// `ANTICIPATE_TESTS_REQUIRE_ALL=1`, which implies this).
pub const SLOW_ENV: &str = "ANTICIPATE_TESTS_SLOW";

/// Whether a slow test (one that takes `what` on 2 cores: a real-time run
/// of the report's 100 s, a build of the workspace with other features)
/// should go on. Without `ANTICIPATE_TESTS_SLOW=1` (or
/// `ANTICIPATE_TESTS_REQUIRE_ALL=1`) it says in one line that it skipped
/// and how to run it, and returns false, so that a first `cargo test
/// --workspace` stays within minutes (the practice of rust-analyzer's
/// `RUN_SLOW_TESTS`).
pub fn run_slow(what: &str) -> bool {
    let set = |name: &str| std::env::var_os(name).is_some_and(|v| v == "1");
    if set(SLOW_ENV) || set(REQUIRE_ALL_ENV) {
        return true;
    }
    say_past_the_harness(&format!("skipped: slow ({what}); {SLOW_ENV}=1 runs it"));
    false
}

/// Whether the command `name` runs here (`name --version` or `name version`).
pub fn have_command(name: &str) -> bool {
    ["--version", "version"].iter().any(|a| {
        Command::new(name)
            .arg(a)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    })
}

/// Waits (at most 20 s) until the launcher writing to `out` has collected a
/// row (its `trace.csv.partial` holds more than the header): the run is
/// under way, whatever the machine's load made of its start.
pub fn wait_for_rows(out: &Path) {
    let t0 = Instant::now();
    let partial = out.join("trace.csv.partial");
    while std::fs::read_to_string(&partial).map_or(0, |t| t.lines().count()) < 2 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no row was collected in 20 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The python of `deploy/python-env.sh` (a venv with PyPI's iceoryx2 0.10.0,
/// mcap and foxglove-schemas-protobuf, made once), or `ANTICIPATE_PYTHON`;
/// `Err` with the reason where it cannot be made (no venv module, no PyPI).
pub fn python() -> Result<&'static Path, &'static str> {
    static PY: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let py = PY.get_or_init(|| {
        if let Some(p) = std::env::var_os("ANTICIPATE_PYTHON") {
            return Ok(PathBuf::from(p));
        }
        let out = Command::new(root().join("deploy/python-env.sh"))
            .output()
            .map_err(|e| format!("cannot run deploy/python-env.sh: {e}"))?;
        if !out.status.success() {
            let said = String::from_utf8_lossy(&out.stderr);
            let last = said.lines().rev().find(|l| !l.trim().is_empty());
            return Err(format!(
                "deploy/python-env.sh failed ({})",
                last.unwrap_or("no output").trim()
            ));
        }
        Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
    });
    py.as_deref().map_err(String::as_str)
}

/// The python of `python()`, or None after saying why the test skips.
pub fn python_or_skip() -> Option<&'static Path> {
    match python() {
        Ok(p) => Some(p),
        Err(why) => {
            skip(
                "python3 with PyPI's iceoryx2 0.10.0, mcap and foxglove-schemas-protobuf",
                why,
            );
            None
        }
    }
}

/// deploy/scenarios/camera.toml (the report's run through the camera) cut
/// to `seconds`, as TOML text (the first change of plane is at 33 s).
pub fn camera_toml_for(seconds: f64) -> String {
    let text = std::fs::read_to_string(root().join("deploy/scenarios/camera.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    format!("{text}\n[time]\nduration_s = {seconds}\n")
}

/// deploy/scenarios/camera.toml's text with its camera `width` x `height`
/// pixels of `metres_per_pixel`, the ball `ball_radius_m` (everything else
/// as there).
pub fn camera_toml_sized(
    width: u32,
    height: u32,
    metres_per_pixel: f64,
    ball_radius_m: f64,
) -> String {
    let text = std::fs::read_to_string(root().join("deploy/scenarios/camera.toml"))
        .unwrap_or_else(|e| panic!("{e}"))
        .replace("width = 640", &format!("width = {width}"))
        .replace("height = 480", &format!("height = {height}"))
        .replace(
            "metres_per_pixel = 0.03 ",
            &format!("metres_per_pixel = {metres_per_pixel:?} "),
        )
        .replace(
            "ball_radius_m = 0.15 ",
            &format!("ball_radius_m = {ball_radius_m:?} "),
        );
    let want = format!("ball_radius_m = {ball_radius_m:?} ");
    assert!(
        text.contains(&format!("width = {width}")) && text.contains(&want),
        "{text}"
    );
    text
}
