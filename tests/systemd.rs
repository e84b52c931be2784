//! The systemd unit of deploy/systemd/ is one that systemd accepts.

use anticipate_tests::*;
use std::process::Command;

/// Contract: `systemd-analyze verify` accepts the unit (an instance of the
/// template, with ExecStart pointing at the binary built here) without an
/// error or a warning, and the unit asks for what docs/operations.md says.
#[test]
fn the_systemd_unit_verifies() {
    let unit = std::fs::read_to_string(root().join("deploy/systemd/anticipate@.service"))
        .unwrap_or_else(|e| panic!("{e}"));
    for key in [
        "User=anticipate",
        "LimitRTPRIO=",
        "LimitMEMLOCK=",
        "Restart=on-failure",
        "KillSignal=SIGTERM",
        "StateDirectory=anticipate/%i",
        "--rt-priority",
        "--lock-memory",
    ] {
        assert!(unit.contains(key), "the unit lacks {key}");
    }
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        skip("systemd-analyze", "not installed (apt-get install systemd)");
        return;
    }
    let tmp = tempdir();
    let local = unit.replace(
        "/usr/local/bin/anticipate",
        bin("anticipate").to_str().unwrap_or_default(),
    );
    std::fs::write(tmp.path().join("anticipate@.service"), local).unwrap_or_else(|e| panic!("{e}"));
    let out = Command::new("systemd-analyze")
        .current_dir(tmp.path())
        .args(["verify", "./anticipate@paper.service"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_success("systemd-analyze verify", &out);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        said.trim().is_empty(),
        "systemd-analyze complained:\n{said}"
    );
}
