//! Every input kept for a fuzz target, run through its body on stable:
//! the seeds and what fuzzing kept (`fuzz/corpus/<target>/`) and every
//! input that ever crashed a target (`fuzz/regressions/<target>/`, named
//! after what it found). A target without a seed fails: its corpus is the
//! test's input.

use std::path::{Path, PathBuf};

fn inputs(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

#[test]
fn every_kept_input_of_every_fuzz_target_runs_without_a_crash() {
    let mut ran = Vec::new();
    for (name, body) in anticipate_fuzz::TARGETS {
        let seeds = inputs(&fuzz_dir().join("corpus").join(name));
        assert!(
            !seeds.is_empty(),
            "fuzz/corpus/{name}/ has no input (fuzz/seeds.sh makes them)"
        );
        let crashed = inputs(&fuzz_dir().join("regressions").join(name));
        for p in seeds.iter().chain(&crashed) {
            let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let r = std::panic::catch_unwind(|| body(&bytes));
            assert!(r.is_ok(), "fuzz target {name} crashed on {}", p.display());
        }
        ran.push(format!("{name} {}+{}", seeds.len(), crashed.len()));
    }
    eprintln!("fuzz inputs run (corpus+regressions): {}", ran.join(", "));
}

/// The targets `fuzz/` builds are exactly `TARGETS`: one file each in
/// fuzz/fuzz_targets/, calling the body of its name.
#[test]
fn every_fuzz_target_file_calls_the_body_of_its_name() {
    let dir = fuzz_dir().join("fuzz_targets");
    let mut files: Vec<String> = inputs(&dir)
        .iter()
        .filter_map(|p| p.file_stem().and_then(|s| s.to_str()).map(str::to_owned))
        .collect();
    files.sort();
    let mut names: Vec<String> = anticipate_fuzz::TARGETS
        .iter()
        .map(|(n, _)| (*n).to_owned())
        .collect();
    names.sort();
    assert_eq!(files, names);
    for n in &names {
        let text = std::fs::read_to_string(dir.join(format!("{n}.rs"))).unwrap_or_default();
        assert!(
            text.contains(&format!("anticipate_fuzz::{n}(data)")),
            "{n}.rs: {text}"
        );
    }
    let manifest = std::fs::read_to_string(fuzz_dir().join("Cargo.toml")).unwrap_or_default();
    for n in &names {
        assert!(
            manifest.contains(&format!("name = \"{n}\"")),
            "fuzz/Cargo.toml has no [[bin]] {n}"
        );
    }
}
