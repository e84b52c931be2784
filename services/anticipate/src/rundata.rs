//! Reads a finished run back, from an output folder (`summary.json` +
//! `trace.csv`) or from an MCAP recording, into trace rows and the run's facts.

use crate::Failure;
use anticipate_ipc::collect::RowAssembler;
use anticipate_ipc::ipc::RunInfo;
use anticipate_ipc::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, PerceptSample, TruthSample,
};
use anticipate_ipc::topics;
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
    };
    Ok(RunData {
        rows,
        info,
        ball: None,
    })
}

fn load_mcap(path: &Path) -> Result<RunData, Failure> {
    let bytes = read(path)?;
    let bad = |e: String| {
        Failure::usage(anyhow!(
            "{}: not a readable MCAP recording: {e}",
            path.display()
        ))
    };
    let meta = mcap_metadata(&bytes).map_err(|e| bad(e.to_string()))?;
    let info = RunInfo::from_pairs(|k| meta.get(k).cloned()).ok_or_else(|| {
        bad("it has no anticipate run metadata (was it recorded from a launched pipeline?)".into())
    })?;
    // The rows held at once are bounded whatever the file says: a
    // recording's samples of one tick lie close together.
    let capacity = anticipate_ipc::ipc::buffer_for_delay(info.delay_ticks).min(1 << 14) * 4;
    let mut asm = RowAssembler::new(info.rate_hz, capacity)
        .with_last_tick(info.ticks.saturating_sub(1))
        .from_first_sample();
    let mut balls: Vec<(u64, [f64; 4])> = Vec::new();
    for msg in mcap::MessageStream::new(&bytes).map_err(|e| bad(e.to_string()))? {
        let msg = msg.map_err(|e| bad(e.to_string()))?;
        let topic = msg
            .channel
            .topic
            .rsplit('/')
            .next()
            .unwrap_or_default()
            .to_owned();
        let json = |e: serde_json::Error| bad(format!("message on {}: {e}", msg.channel.topic));
        match topic.as_str() {
            topics::DRIVE => {
                asm.drive(serde_json::from_slice::<DriveSample>(&msg.data).map_err(json)?)
            }
            topics::TRUTH => {
                let t: TruthSample = serde_json::from_slice(&msg.data).map_err(json)?;
                balls.push((t.header.tick, t.ball));
                asm.truth(t);
            }
            topics::PERCEPT => {
                asm.percept(serde_json::from_slice::<PerceptSample>(&msg.data).map_err(json)?)
            }
            topics::ADAPTIVE => {
                asm.adaptive(serde_json::from_slice::<AdaptiveSample>(&msg.data).map_err(json)?)
            }
            topics::CONTROL => {
                asm.control(serde_json::from_slice::<ControlSample>(&msg.data).map_err(json)?)
            }
            topics::DETECTION => {
                asm.detection(serde_json::from_slice::<DetectionSample>(&msg.data).map_err(json)?)
            }
            _ => {}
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

/// The run's facts a recording carries (its `anticipate` metadata record;
/// empty when it has none).
pub fn mcap_metadata(
    bytes: &[u8],
) -> Result<std::collections::BTreeMap<String, String>, mcap::McapError> {
    let mut meta = std::collections::BTreeMap::new();
    for rec in mcap::read::ChunkFlattener::new(bytes)? {
        if let mcap::records::Record::Metadata(m) = rec?
            && m.name == "anticipate"
        {
            meta = m.metadata;
        }
    }
    Ok(meta)
}
