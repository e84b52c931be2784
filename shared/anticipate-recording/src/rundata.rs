//! Reads a finished run back, from an output folder (`summary.json` +
//! `trace.csv`) or from an MCAP recording, into trace rows and the run's facts.

use crate::Failure;
use anticipate_contract::samples::TruthSample;
use anticipate_contract::topics;
use anticipate_ipc::collect::RowAssembler;
use anticipate_ipc::ipc::RunInfo;
use anticipate_model::output::{self, Summary};
use anyhow::anyhow;
use std::path::Path;

pub use anticipate_research::RunData;

/// Loads `from`: a folder written by `simulate` or `launch`, or an `.mcap` file written by `record`.
pub fn load(from: &Path) -> Result<RunData, Failure> {
    if from.is_dir() {
        load_dir(from)
    } else if from.is_file() {
        load_mcap(from)
    } else {
        Err(Failure::usage(anyhow!(
            "{} is neither an output folder nor an MCAP file",
            from.display()
        )))
    }
}

fn read(p: &Path) -> Result<Vec<u8>, Failure> {
    std::fs::read(p).map_err(|e| Failure::usage(anyhow!("cannot read {}: {e}", p.display())))
}

fn load_dir(dir: &Path) -> Result<RunData, Failure> {
    let summary: Summary = serde_json::from_slice(&read(&dir.join("summary.json"))?)
        .map_err(|e| Failure::usage(anyhow!("{}: {e}", dir.join("summary.json").display())))?;
    let text = String::from_utf8(read(&dir.join("trace.csv"))?)
        .map_err(|e| Failure::usage(anyhow!("{}: {e}", dir.join("trace.csv").display())))?;
    let rows =
        output::read_trace(&text).map_err(|e| Failure::usage(anyhow!("{}: {e}", dir.display())))?;
    let info = RunInfo {
        rate_hz: summary.rate_hz,
        delay_ticks: summary.delay_ticks,
        ticks: summary.ticks,
        mode: summary.mode,
        anticipation: summary.anticipation,
        threshold: if summary.detector_threshold > 0.0 {
            summary.detector_threshold
        } else {
            3.0
        },
        method: summary.detector_method.clone(),
        camera: summary.camera.is_some(),
        // summary.json does not say it; nothing read from a run folder needs it.
        metres_per_pixel: None,
        ground_truth: summary.ground_truth,
    };
    Ok(RunData {
        rows,
        info,
        ball: None,
    })
}

fn load_mcap(path: &Path) -> Result<RunData, Failure> {
    from_mcap(path, &read(path)?)
}

/// The run a recording's `bytes` hold (`path` names it in errors): every
/// byte is checked before it is believed (fuzzed: fuzz/, target `recording`).
pub fn from_mcap(path: &Path, bytes: &[u8]) -> Result<RunData, Failure> {
    let bad = |e: String| {
        Failure::usage(anyhow!(
            "{}: not a readable MCAP recording: {e}",
            path.display()
        ))
    };
    let meta = mcap_metadata(bytes).map_err(|e| bad(unreadable(&e)))?;
    let info = RunInfo::from_pairs(|k| meta.get(k).cloned()).ok_or_else(|| {
        bad("it has no anticipate run metadata (was it recorded from a launched pipeline?)".into())
    })?;
    info.check()
        .map_err(|e| bad(format!("its run metadata is not a run's: {e}")))?;
    // The rows held at once are bounded whatever the file says: a
    // recording's samples of one tick lie close together.
    let capacity = anticipate_ipc::ipc::buffer_for_delay(info.delay_ticks).min(1 << 14) * 4;
    let mut asm = RowAssembler::new(info.rate_hz, capacity)
        .with_last_tick(info.ticks.saturating_sub(1))
        .from_first_sample();
    // A run without ground truth (frames from a bag) has no drive or truth
    // to wait for: its rows are of its own pipeline's topics.
    if !info.ground_truth {
        asm = asm.with_pipeline(anticipate_contract::graph::Pipeline::of_run(&info));
    }
    let mut balls: Vec<(u64, [f64; 4])> = Vec::new();
    for msg in crate::mcap_read::messages(bytes) {
        let msg = msg.map_err(|e| bad(unreadable(&e)))?;
        let topic = msg
            .channel
            .topic
            .rsplit('/')
            .next()
            .unwrap_or_default()
            .to_owned();
        let json = |e: serde_json::Error| bad(format!("message on {}: {e}", msg.channel.topic));
        // The report's topics of a row (a recording with the camera is
        // read as the report's pipeline: its rows do not wait for `measured`).
        if topic == topics::TRUTH {
            let t: TruthSample = serde_json::from_slice(&msg.data).map_err(json)?;
            balls.push((t.header.tick, t.ball));
            asm.add(t);
        } else if asm.awaits(&topic) {
            anticipate_contract::with_topic!(topic.as_str(), T => {
                asm.add(serde_json::from_slice::<T>(&msg.data).map_err(json)?);
                Ok::<(), Failure>(())
            })?;
        }
    }
    let mut rows = Vec::new();
    asm.pop(&mut rows);
    if rows.is_empty() {
        return Err(bad(
            "no complete tick (record every topic to plot or score)".into(),
        ));
    }
    balls.sort_by_key(|b| b.0);
    let ball: Vec<[f64; 4]> = rows
        .iter()
        .filter_map(|r| {
            balls
                .binary_search_by_key(&r.tick, |b| b.0)
                .ok()
                .map(|i| balls[i].1)
        })
        .collect();
    let ball = (ball.len() == rows.len()).then_some(ball);
    Ok(RunData { rows, info, ball })
}

/// Why a recording cannot be read, for a user.
pub fn unreadable(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::UnsupportedCompression(c) => format!(
            "its chunks are {c}-compressed, which anticipate does not read (it reads zstd, lz4 and uncompressed chunks)"
        ),
        e => e.to_string(),
    }
}

/// The run's facts a recording carries (its `anticipate` metadata record;
/// empty when it has none).
pub fn mcap_metadata(
    bytes: &[u8],
) -> Result<std::collections::BTreeMap<String, String>, mcap::McapError> {
    let mut meta = std::collections::BTreeMap::new();
    for rec in crate::mcap_read::records(bytes) {
        if let mcap::records::Record::Metadata(m) = rec?
            && m.name == "anticipate"
        {
            meta = m.metadata;
        }
    }
    Ok(meta)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recording of one chunk said to be compressed with `compression`
    /// (its content is not: a reader that knows the compression fails
    /// later, one that does not refuses it by name).
    fn recording_with_chunk(compression: &str) -> Vec<u8> {
        fn record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
            out.push(op);
            out.extend((body.len() as u64).to_le_bytes());
            out.extend(body);
        }
        fn string(out: &mut Vec<u8>, s: &str) {
            out.extend((s.len() as u32).to_le_bytes());
            out.extend(s.as_bytes());
        }
        let mut out = mcap::MAGIC.to_vec();
        let mut header = Vec::new();
        string(&mut header, "");
        string(&mut header, "test");
        record(&mut out, 0x01, &header);
        let mut chunk = Vec::new();
        for v in [0u64, 0, 8] {
            chunk.extend(v.to_le_bytes());
        }
        chunk.extend(0u32.to_le_bytes());
        string(&mut chunk, compression);
        chunk.extend(8u64.to_le_bytes());
        chunk.extend([0u8; 8]);
        record(&mut out, 0x06, &chunk);
        record(&mut out, 0x0F, &0u32.to_le_bytes());
        record(&mut out, 0x02, &[0u8; 20]);
        out.extend(mcap::MAGIC);
        out
    }

    /// Contract: every build reads zstd chunks (chunks.rs), and one that
    /// only says it is zstd is an error naming the compression.
    #[test]
    fn a_chunk_that_is_not_what_it_says_is_named() {
        let e = mcap_metadata(&recording_with_chunk("zstd"))
            .err()
            .map(|e| unreadable(&e))
            .unwrap_or_default();
        assert!(!e.is_empty() && !e.contains("does not read"), "{e}");
    }

    /// Contract: any other unreadable chunk is named as mcap says it.
    #[test]
    fn an_unknown_compression_is_named() {
        let e = mcap_metadata(&recording_with_chunk("brotli"))
            .err()
            .map(|e| unreadable(&e))
            .unwrap_or_default();
        assert!(
            e.contains("brotli-compressed") && e.contains("it reads zstd, lz4"),
            "{e}"
        );
    }
}
