//! `anticipate evaluate`: every detector on a suite of seeded random
//! scenarios, calibrated to one false-alarm rate
//! (`anticipate_research::evaluate`); writes evaluation.json, evaluation.png
//! and, if asked, a Markdown report.

use crate::Failure;
use anticipate_research::evaluate::{Config, Regime, evaluate};
use anyhow::anyhow;
use std::path::PathBuf;

/// `anticipate evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// Random scenarios with changes in the suite.
    #[arg(long, default_value_t = 40)]
    pub scenarios: usize,
    /// Simulated hours of change-free runs (for calibration and false alarms).
    #[arg(long, default_value_t = 2.0)]
    pub calibration_hours: f64,
    /// The false-alarm rate every detector is set to, per hour.
    #[arg(long, default_value_t = 1.0)]
    pub false_alarms_per_hour: f64,
    /// Seed of the suite.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder for evaluation.json and evaluation.png.
    #[arg(long, value_name = "DIR", default_value = "out/evaluate")]
    pub out: PathBuf,
    /// Also write a Markdown report here (e.g. EVALUATION.md).
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// See through the camera (`[camera]` at its defaults, 640 x 480 mono8)
    /// with this sensor noise, grey levels (0 to 64), instead of the state
    /// with `perception.noise_std`: the same scenarios through pixels and
    /// the tracker (about 45 µs a tick).
    #[arg(long, value_name = "GREY")]
    pub camera_noise: Option<f64>,
    /// The ranges the scenarios are drawn from: `report` (the report's
    /// neighbourhood, EVALUATION.md's suite) or `stress` (planes 3 degrees
    /// apart, perception noise to 0.1, learning rates 0.5 to 2, delays 10
    /// to 130 ticks but at most 0.9 s, rates 50 to 200 Hz).
    #[arg(long, value_name = "REGIME", default_value = "report")]
    pub regime: Regime,
}

/// Runs the evaluation and writes its files.
pub fn run(args: &EvaluateArgs) -> Result<(), Failure> {
    if args.scenarios == 0 || !(args.calibration_hours > 0.0 && args.calibration_hours.is_finite())
    {
        return Err(Failure::usage(anyhow!(
            "need --scenarios >= 1 and --calibration-hours > 0"
        )));
    }
    if !(args.false_alarms_per_hour > 0.0 && args.false_alarms_per_hour.is_finite()) {
        return Err(Failure::usage(anyhow!(
            "--false-alarms-per-hour must be > 0"
        )));
    }
    if let Some(n) = args.camera_noise
        && !(0.0..=64.0).contains(&n)
    {
        return Err(Failure::usage(anyhow!(
            "--camera-noise must be 0 to 64 grey levels, not {n}"
        )));
    }
    crate::check_out_dir(&args.out)?;
    let cfg = Config {
        scenarios: args.scenarios,
        calibration_hours: args.calibration_hours,
        false_alarms_per_hour: args.false_alarms_per_hour,
        seed: args.seed,
        camera_noise: args.camera_noise,
        regime: args.regime,
    };
    let bar = indicatif::ProgressBar::new(0);
    let ev = evaluate(&cfg, &|n| {
        bar.set_length(n as u64);
        bar.inc(1);
    });
    bar.finish_and_clear();
    let table = ev.tables();
    println!("{table}");
    let (target, noise_max) = (cfg.false_alarms_per_hour, ev.noise_std_max);
    let json = serde_json::json!({
        "scenarios": args.scenarios, "seed": args.seed, "calibration_hours": args.calibration_hours,
        "false_alarms_per_hour_target": target, "noise_std_max": noise_max,
        "changes": ev.changes, "results": ev.results, "camera_noise": args.camera_noise,
        "paired_delays": ev.paired_delays, "per_scenario": ev.per_scenario,
        "regime": args.regime.name(),
    });
    let bytes = serde_json::to_vec_pretty(&json).map_err(|e| Failure {
        error: e.into(),
        code: 1,
    })?;
    anticipate_model::output::write_atomic(&args.out.join("evaluation.json"), &bytes)
        .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
    let png = args.out.join("evaluation.png");
    anticipate_research::charts::evaluation_chart(&png, &ev.results).map_err(|e| Failure {
        error: anyhow!("{e}"),
        code: 1,
    })?;
    println!(
        "wrote {} and {}",
        args.out.join("evaluation.json").display(),
        png.display()
    );
    if let Some(report) = &args.report {
        let md = format!(
            "Suite: {} seeded scenarios (seed {}, regime `{}`), {} changes of plane, {}; {} h of change-free runs for calibration; every detector set to {} false alarm(s) per hour.\n\n{table}",
            args.scenarios,
            args.seed,
            args.regime.name(),
            json["changes"],
            match args.camera_noise {
                Some(n) => format!("seen through the camera with {n} grey levels of sensor noise"),
                None => format!("noise_std up to {noise_max:.3}"),
            },
            args.calibration_hours,
            target
        );
        anticipate_model::output::write_atomic(report, md.as_bytes())
            .map_err(|e| Failure::usage(anyhow!("cannot write {e}")))?;
        println!("wrote {}", report.display());
    }
    Ok(())
}
