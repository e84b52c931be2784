//! `anticipate plot`: the report's figures as PNG, from a run's output folder
//! or an MCAP recording (drawn by `anticipate_research::figures`).

use crate::{Failure, rundata};
use anticipate_research::ChartError;
use anyhow::anyhow;
use std::path::{Path, PathBuf};

/// `anticipate plot`.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// An output folder (summary.json + trace.csv) or an MCAP recording.
    #[arg(long, value_name = "DIR|FILE.mcap")]
    pub from: PathBuf,
    /// Folder for the PNG files (default: the run's folder, or beside the recording).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Renders every figure of a run and says which files it wrote.
pub fn run(args: &PlotArgs) -> Result<(), Failure> {
    let data = rundata::load(&args.from)?;
    let out = args.out.clone().unwrap_or_else(|| {
        if args.from.is_dir() {
            args.from.clone()
        } else {
            args.from.with_extension("plots")
        }
    });
    let files = render_all(&data, &out)?;
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Renders every figure of `data` into `out`.
pub fn render_all(data: &rundata::RunData, out: &Path) -> Result<Vec<PathBuf>, Failure> {
    anticipate_research::figures::render_all(data, out).map_err(chart_failure)
}

/// A chart that could not be drawn: bad input (exit 2) when the folder
/// cannot be made, 1 otherwise.
pub fn chart_failure(e: ChartError) -> Failure {
    match e {
        ChartError::Folder { .. } => Failure::usage(anyhow!("{e}")),
        _ => Failure {
            error: anyhow!("{e}"),
            code: 1,
        },
    }
}
