//! The shape of the workspace, as the architecture promises it: small
//! files, thin services, and a model crate that stands without the IPC,
//! the command line or the plotting.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Code lines of a Rust file: blank lines, comment lines and `#[cfg(test)]`
/// modules not counted.
fn code_lines(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (mut n, mut test_depth, mut cfg_test) = (0usize, 0i64, false);
    for line in text.lines() {
        let t = line.trim();
        if test_depth > 0 {
            test_depth += line.matches('{').count() as i64 - line.matches('}').count() as i64;
            continue;
        }
        if t.starts_with("#[cfg(test)]") {
            cfg_test = true;
            continue;
        }
        // A test made by a macro in one line (`graph_row_test!(...)`).
        if cfg_test && t.contains("!(") && t.ends_with(");") {
            cfg_test = false;
            continue;
        }
        if cfg_test && (t.starts_with("mod ") || t.starts_with("pub(crate) mod ")) {
            test_depth = line.matches('{').count() as i64 - line.matches('}').count() as i64;
            cfg_test = false;
            continue;
        }
        cfg_test = false;
        if !t.is_empty() && !t.starts_with("//") {
            n += 1;
        }
    }
    n
}

/// Every `.rs` file under `dir`'s `src` folders.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if p.is_dir() && !matches!(name, "tests" | "benches" | "examples" | "target") {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs")
            && p.components().any(|c| c.as_os_str() == "src")
        {
            out.push(p);
        }
    }
}

#[test]
fn no_source_file_in_services_or_shared_has_more_than_500_code_lines() {
    let mut files = Vec::new();
    sources(&root().join("services"), &mut files);
    sources(&root().join("shared"), &mut files);
    assert!(files.len() > 20, "found only {files:?}");
    let long: Vec<_> = files
        .iter()
        .map(|f| (code_lines(f), f))
        .filter(|(n, _)| *n > 500)
        .collect();
    assert!(long.is_empty(), "files over 500 code lines: {long:?}");
}

#[test]
fn every_service_is_a_stage_impl_of_at_most_60_code_lines_and_a_short_main() {
    for s in anticipate_contract::graph::SERVICES {
        let dir = root().join("services").join(s).join("src");
        let lib = code_lines(&dir.join("lib.rs"));
        assert!(lib <= 60, "{s}: lib.rs has {lib} code lines");
        let main = std::fs::read_to_string(dir.join("main.rs")).unwrap_or_default();
        assert!(
            main.lines().count() <= 9,
            "{s}: main.rs has {} lines",
            main.lines().count()
        );
        assert!(
            main.contains("stage::main::<"),
            "{s}: main.rs does not run its Stage"
        );
        let text = std::fs::read_to_string(dir.join("lib.rs")).unwrap_or_default();
        assert!(text.contains("impl Stage for"), "{s}: no Stage impl");
    }
}

#[test]
fn the_model_crate_depends_on_no_ipc_command_line_or_plotting_crate() {
    let tree = normal_dependencies("anticipate-model", &[]);
    assert!(
        tree.contains("nalgebra"),
        "unexpected cargo tree output: {tree}"
    );
    for banned in ["iceoryx2", "clap", "signal-hook", "plotters", "mcap"] {
        let found = tree.lines().find(|l| l.split(' ').next() == Some(banned));
        assert!(found.is_none(), "anticipate-model depends on {banned}");
    }
}

/// The contract (samples, topics, graph) names no transport: without its
/// `iceoryx2` feature nothing of iceoryx2 is built (and none of zenoh, the
/// web server or the command line), with it the samples are iceoryx2's
/// payloads. Its modules import each other one way only (`samples` <-
/// `topics` <- `graph`), so that none of them is a circle's part.
#[test]
fn the_contract_crate_names_no_transport_and_its_modules_form_no_circle() {
    let banned = ["iceoryx2", "zenoh", "axum", "tokio", "clap", "mcap"];
    let tree = normal_dependencies("anticipate-contract", &[]);
    assert!(tree.contains("anticipate-model"), "unexpected: {tree}");
    for b in banned {
        let found = tree.lines().find(|l| l.split(' ').next() == Some(b));
        assert!(found.is_none(), "anticipate-contract depends on {b}");
    }
    let with = normal_dependencies("anticipate-contract", &["--features", "iceoryx2"]);
    assert!(with.lines().any(|l| l.starts_with("iceoryx2 ")), "{with}");
    let src = root().join("shared/anticipate-contract/src");
    let imports = |module: &str| -> Vec<String> {
        let text = std::fs::read_to_string(src.join(format!("{module}.rs"))).unwrap_or_default();
        ["samples", "topics", "graph", "trust", "failure", "clock"]
            .iter()
            .filter(|m| **m != module && text.contains(&format!("crate::{m}")))
            .map(|m| (*m).to_owned())
            .collect()
    };
    let order = ["clock", "trust", "samples", "topics", "graph", "failure"];
    for (i, m) in order.iter().enumerate() {
        for dep in imports(m) {
            let j = order.iter().position(|o| *o == dep).unwrap_or(usize::MAX);
            assert!(
                j < i,
                "contract module {m} imports {dep}, which comes after it"
            );
        }
    }
    assert_eq!(imports("graph"), ["topics"]);
}

/// Each transport behind one crate: the manifests that name zenoh, the web
/// server and DDS are the bridge's, the view's and the ROS 2 crate's only
/// (iceoryx2 the contract's derive and the adapter's), and without the
/// ROS 2 crate's feature `dds` nothing of DDS is built.
#[test]
fn each_transport_is_named_by_one_crate_and_dds_is_behind_a_feature() {
    let owners = [
        ("zenoh", "anticipate-bridge"),
        ("axum", "anticipate-view"),
        ("ros2-client", "anticipate-ros2"),
        ("rustdds", "anticipate-ros2"),
    ];
    let mut manifests = Vec::new();
    for dir in ["shared", "services"] {
        for e in std::fs::read_dir(root().join(dir))
            .into_iter()
            .flatten()
            .flatten()
        {
            let m = e.path().join("Cargo.toml");
            if m.is_file() {
                manifests.push(m);
            }
        }
    }
    assert!(manifests.len() > 10, "{manifests:?}");
    for m in &manifests {
        let text = std::fs::read_to_string(m).unwrap_or_default();
        let crate_name = m
            .parent()
            .and_then(|p| p.file_name())
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        // Normal dependencies only (a test may name what it checks against).
        let mut section = "";
        for line in text.lines().map(str::trim_start) {
            if line.starts_with('[') {
                section = line;
                continue;
            }
            for (dep, owner) in owners {
                let names =
                    line.starts_with(&format!("{dep} ")) || line.starts_with(&format!("{dep}."));
                assert!(
                    !names || section != "[dependencies]" || crate_name == owner,
                    "{} names {dep}, which is {owner}'s",
                    m.display()
                );
            }
        }
    }
    let without = normal_dependencies("anticipate-ros2", &["--no-default-features"]);
    assert!(
        without.contains("anticipate-contract"),
        "unexpected: {without}"
    );
    assert!(
        !without.lines().any(|l| l.starts_with("rustdds ")),
        "{without}"
    );
    let with = normal_dependencies("anticipate-ros2", &["--features", "dds"]);
    assert!(with.lines().any(|l| l.starts_with("rustdds ")), "{with}");
}

/// `cargo tree -e normal` of one package of the workspace, one crate a line.
fn normal_dependencies(package: &str, extra: &[&str]) -> String {
    let out = anticipate_tests::cargo()
        .args(["tree", "--offline", "-p", package, "-e", "normal"])
        .args(["--prefix", "none"])
        .args(extra)
        .current_dir(root())
        .output()
        .unwrap_or_else(|e| panic!("cannot run cargo tree: {e}"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Every `deploy/*.sh` that README.md or docs/ tells a user to run has its
/// run bit, in the checkout and in git's index (a fresh clone takes the
/// index's): `deploy/certs.sh` once lacked it and failed with "Permission
/// denied" as documented.
#[test]
fn every_deploy_script_the_docs_name_can_be_run() {
    use std::os::unix::fs::PermissionsExt;
    let mut docs = vec![root().join("README.md")];
    if let Ok(entries) = std::fs::read_dir(root().join("docs")) {
        docs.extend(
            entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "md"))
                // A journal, not instructions: it names scripts as they were.
                .filter(|p| !p.ends_with("docs/benchmarks-history.md")),
        );
    }
    let mut named = std::collections::BTreeSet::new();
    for d in &docs {
        let text = std::fs::read_to_string(d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
        for (i, _) in text.match_indices("deploy/") {
            let name: String = text[i..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || matches!(c, '/' | '-' | '_' | '.'))
                .collect();
            if let Some(script) = name.strip_suffix('.').or(Some(&name))
                && script.ends_with(".sh")
                && script.matches('/').count() == 1
            {
                named.insert(script.to_owned());
            }
        }
    }
    assert!(
        named.contains("deploy/launch.sh") && named.contains("deploy/certs.sh"),
        "the docs' scripts were not found: {named:?}"
    );
    let index = std::process::Command::new("git")
        .args(["ls-files", "-s", "--", "deploy"])
        .current_dir(root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned());
    for script in &named {
        let path = root().join(script);
        let mode = std::fs::metadata(&path)
            .unwrap_or_else(|e| panic!("{script}, named in the docs: {e}"))
            .permissions()
            .mode();
        assert!(mode & 0o111 != 0, "{script} has no run bit ({mode:o})");
        if let Some(index) = &index {
            let line = index.lines().find(|l| l.ends_with(&format!("\t{script}")));
            if let Some(l) = line {
                assert!(
                    l.starts_with("100755"),
                    "{script} lacks its run bit in git's index: {l} (git update-index --chmod=+x {script})"
                );
            }
        }
    }
}

/// Contract (issue #38, item 5): BENCHMARKS.md is a reference of at most
/// 400 lines; the sittings are history (docs/benchmarks-history.md), and
/// nothing in the repository cites a benchmark by a sitting's number.
#[test]
fn benchmarks_are_a_short_reference_that_nothing_cites_by_section_number() {
    let text = std::fs::read_to_string(root().join("BENCHMARKS.md")).unwrap_or_default();
    let lines = text.lines().count();
    assert!(
        (20..=400).contains(&lines),
        "BENCHMARKS.md has {lines} lines"
    );
    assert!(root().join("docs/benchmarks-history.md").is_file());
    fn texts(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let p = e.path();
            let ext = p.extension().and_then(|x| x.to_str()).unwrap_or_default();
            if p.is_dir() && !p.ends_with("target") {
                texts(&p, out);
            } else if ["rs", "md", "toml", "sh"].contains(&ext) {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    for d in ["services", "shared", "tests", "deploy", "docs"] {
        texts(&root().join(d), &mut files);
    }
    for f in [
        "README.md",
        "Cargo.toml",
        "RELIABILITY.md",
        "EVALUATION.md",
        "BENCHMARKS.md",
    ] {
        files.push(root().join(f));
    }
    for f in files {
        if f.ends_with("docs/benchmarks-history.md") {
            continue;
        }
        let t = std::fs::read_to_string(&f).unwrap_or_default();
        let flat = t.split_whitespace().collect::<Vec<_>>().join(" ");
        for cited in [
            "BENCHMARKS.md, section",
            "BENCHMARKS.md section",
            "benchmarks-history.md, section",
            "BENCHMARKS.md#",
        ] {
            for (at, _) in flat.match_indices(cited) {
                let rest = &flat[at + cited.len()..];
                let numbered = rest
                    .trim_start_matches(['s', ' '])
                    .starts_with(|c: char| c.is_ascii_digit());
                assert!(
                    !numbered,
                    "{} cites {cited}{}",
                    f.display(),
                    rest.chars().take(12).collect::<String>()
                );
            }
        }
    }
}
