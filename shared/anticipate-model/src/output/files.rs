//! Writing the output files safely: through a temporary name in the same
//! folder, renamed when whole; on a failure (a full disk) nothing is left
//! behind, an earlier file stays as it was, and the error names the file.

use super::trace::write_trace;
use super::{Summary, TraceRow, naming, partial_of};
use std::io;
use std::path::Path;

/// Writes `DIR/trace.csv` and `DIR/summary.json`, creating DIR. Both are
/// written to temporary names first and renamed only when both are whole:
/// a reader never sees half a file, and a failure (a full disk) leaves
/// nothing new behind and the previous pair as it was. Errors name the file.
pub fn write_run(dir: &Path, summary: &Summary, rows: &[TraceRow]) -> io::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| naming(dir, e))?;
    let mut csv = Vec::with_capacity(rows.len() * 400);
    write_trace(&mut csv, rows)?;
    let json = serde_json::to_vec_pretty(summary).map_err(io::Error::other)?;
    let files = [
        (dir.join("trace.csv"), csv),
        (dir.join("summary.json"), json),
    ];
    let mut written: Vec<std::path::PathBuf> = Vec::new();
    for (path, bytes) in &files {
        let tmp = partial_of(path);
        if let Err(e) = std::fs::write(&tmp, bytes) {
            for t in written.iter().chain([&tmp]) {
                let _ = std::fs::remove_file(t);
            }
            return Err(naming(path, e));
        }
        written.push(tmp);
    }
    for (path, _) in &files {
        std::fs::rename(partial_of(path), path).map_err(|e| naming(path, e))?;
    }
    Ok(())
}

/// Writes `DIR/timing.json`: how long each phase of the run took, in ms
/// (wall clock; not part of the determinism contract, unlike trace.csv).
pub fn write_timing(dir: &Path, phases: &[(&str, std::time::Duration)]) -> io::Result<()> {
    let map: serde_json::Map<String, serde_json::Value> = phases
        .iter()
        .map(|(k, d)| {
            (
                format!("{k}_ms"),
                serde_json::Value::from(d.as_secs_f64() * 1e3),
            )
        })
        .collect();
    let json = serde_json::to_vec_pretty(&map).map_err(io::Error::other)?;
    write_atomic(&dir.join("timing.json"), &json)
}

/// Writes `bytes` to `path` through a temporary file in the same folder: a
/// reader never sees half a file, and a failure (a full disk, a read-only
/// folder) leaves no temporary file and an earlier `path` as it was. The
/// error names `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = partial_of(path);
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            naming(path, e)
        })
}

/// Checks that `dir` can be created and written before any work is done, so
/// that a bad `--out` fails at once and leaves nothing behind (a folder it
/// created is removed again).
pub fn check_out_dir(dir: &Path) -> Result<(), String> {
    let existed = dir.exists();
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create output folder {}: {e}", dir.display()))?;
    let probe = dir.join(".anticipate-write-probe");
    let res = std::fs::write(&probe, b"");
    let _ = std::fs::remove_file(&probe);
    if let Err(e) = res {
        if !existed {
            let _ = std::fs::remove_dir(dir);
        }
        return Err(format!(
            "cannot write in output folder {}: {e}",
            dir.display()
        ));
    }
    Ok(())
}
