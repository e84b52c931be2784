//! `anticipate score`: detected events against the true changes.

use crate::{Failure, rundata};
use anticipate_model::score::score;
use anyhow::anyhow;
use std::path::PathBuf;

/// `anticipate score`.
#[derive(Debug, clap::Args)]
pub struct ScoreArgs {
    /// An output folder (summary.json + trace.csv) or an MCAP recording.
    #[arg(long, value_name = "DIR|FILE.mcap")]
    pub from: PathBuf,
    /// A detection counts for a change if it comes at or after it and at most this late (s).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub margin_s: f64,
    /// Where to write the score as JSON (default: score.json in the folder, or beside the recording).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Scores a run and prints and writes the result.
pub fn run(args: &ScoreArgs) -> Result<(), Failure> {
    if !(args.margin_s.is_finite() && args.margin_s >= 0.0) {
        return Err(Failure::usage(anyhow!(
            "--margin-s must be a number >= 0, not {}",
            args.margin_s
        )));
    }
    let data = rundata::load(&args.from)?;
    let summary = data.summary();
    if !data.info.ground_truth {
        let at: Vec<String> = summary
            .events
            .iter()
            .map(|e| format!("{:.2} s", e.t_s))
            .collect();
        return Err(Failure::usage(anyhow!(
            "{}: this run has no ground truth (its frames came from outside: a bag), so there is nothing to score its events against; it found {} events, at [{}]",
            args.from.display(),
            summary.events.len(),
            at.join(", ")
        )));
    }
    let s = score(
        &summary.truth_changes,
        &summary.events,
        data.info.rate_hz,
        data.info.delay_ticks,
        args.margin_s,
    );
    for m in &s.changes {
        match (m.detected_tick, m.delay_s, m.delay_beyond_perception_s) {
            (Some(t), Some(d), Some(b)) => println!(
                "change at {:.2} s (tick {}): detected at tick {t}, delay {:.3} s, {:+.3} s beyond the perception delay",
                m.change_t_s, m.change_tick, d, b
            ),
            _ => println!(
                "change at {:.2} s (tick {}): missed",
                m.change_t_s, m.change_tick
            ),
        }
    }
    println!(
        "misses {}  false alarms {}  precision {:.3}  recall {:.3}  F1 {:.3}  (margin {} s)",
        s.misses, s.false_alarms, s.precision, s.recall, s.f1, s.margin_s
    );
    let out = args.out.clone().unwrap_or_else(|| {
        if args.from.is_dir() {
            args.from.join("score.json")
        } else {
            args.from.with_extension("score.json")
        }
    });
    let json = serde_json::to_vec_pretty(&s).map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    anticipate_model::output::write_atomic(&out, &json)
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
    println!("wrote {}", out.display());
    Ok(())
}
