//! `anticipate sweep`: one scenario key across a range, with and without
//! anticipation (`anticipate_research::sweep`); prints the table and writes
//! sweep.json, sweep.csv and sweep.png.

use crate::{Failure, load_scenario};
use anticipate_research::sweep::{SweepError, parse_range, scenarios, sweep};
use anyhow::anyhow;
use std::path::PathBuf;

/// `anticipate sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// The key and its range, e.g. `perception.delay_ticks=5:200:5`.
    #[arg(long = "set", value_name = "KEY=FROM:TO:STEP")]
    pub set: String,
    /// The scenario to vary (default: the built-in report experiment).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Output folder for sweep.json, sweep.csv and sweep.png.
    #[arg(long, value_name = "DIR", default_value = "out/sweep")]
    pub out: PathBuf,
}

/// Runs the sweep on every core and writes its files.
pub fn run(args: &SweepArgs) -> Result<(), Failure> {
    let usage = |e: SweepError| Failure::usage(anyhow!("{e}"));
    let (key, values) = parse_range(&args.set).map_err(usage)?;
    let base = load_scenario(args.scenario.as_deref())?;
    // Every value is validated before anything is run or written.
    let runs = scenarios(&base, &key, &values).map_err(usage)?;
    crate::check_out_dir(&args.out)?;
    let bar = indicatif::ProgressBar::new(values.len() as u64);
    let sweep = sweep(&key, &runs, &|_| bar.inc(1));
    bar.finish_and_clear();
    let needed = sweep.anticipation_needed_from;
    println!(
        "{:>12} {:>16} {:>16} {:>8} {:>8}",
        key.rsplit('.').next().unwrap_or(&key),
        "RMS with (m)",
        "RMS without (m)",
        "events",
        "found"
    );
    for p in &sweep.points {
        println!(
            "{:>12} {:>16.4e} {:>16.4e} {:>8} {:>8}",
            p.value,
            p.rms_with_m,
            p.rms_without_m,
            p.events_with,
            if p.events_found_with { "yes" } else { "no" }
        );
    }
    match needed {
        Some(v) => {
            println!("without anticipation the ball is no longer held within 1 cm from {key} = {v}")
        }
        None => println!(
            "without anticipation the ball is held within 1 cm over the whole range of {key}"
        ),
    }
    match sweep.synchronisation_lost_from {
        Some(v) => {
            println!("the ball is no longer held within 1 cm (settled RMS) from {key} = {v}")
        }
        None => {
            println!("the ball is held within 1 cm (settled RMS) over the whole range of {key}")
        }
    }
    let json = serde_json::to_vec_pretty(&sweep).map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    anticipate_model::output::write_atomic(&args.out.join("sweep.json"), &json)
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
    let mut csv = format!(
        "{key},rms_with_m,rms_without_m,events_found_with,events_found_without,events_with\n"
    );
    for p in &sweep.points {
        csv.push_str(&format!(
            "{:?},{:?},{:?},{},{},{}\n",
            p.value,
            p.rms_with_m,
            p.rms_without_m,
            u8::from(p.events_found_with),
            u8::from(p.events_found_without),
            p.events_with
        ));
    }
    anticipate_model::output::write_atomic(&args.out.join("sweep.csv"), csv.as_bytes())
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
    anticipate_research::charts::sweep_chart(&args.out.join("sweep.png"), &sweep).map_err(|e| {
        Failure {
            error: anyhow!("{e}"),
            code: 1,
        }
    })?;
    println!(
        "wrote sweep.json, sweep.csv and sweep.png in {}",
        args.out.display()
    );
    Ok(())
}
