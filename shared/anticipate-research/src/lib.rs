//! The research tooling over the model: the detectors' evaluation, parameter
//! sweeps, and the figures and charts (PNG) of runs and results. Pure
//! computation and drawing over `anticipate-model`: no IPC, no command line;
//! `anticipate evaluate`, `sweep`, `plot` and `latency` call it and write the
//! files.

pub mod charts;
pub mod evaluate;
pub mod figures;
pub mod sweep;

use anticipate_model::output::{RunInfo, Summary, TraceRow};
use std::fmt;
use std::path::PathBuf;

/// A finished run, as the figures need it (read back by the CLI from an
/// output folder or an MCAP recording).
#[derive(Debug)]
pub struct RunData {
    /// Its rows in tick order.
    pub rows: Vec<TraceRow>,
    /// Rate, delay, mode, anticipation, threshold, method.
    pub info: RunInfo,
    /// Ball state v(k) per row, when the source has it (MCAP `truth`).
    pub ball: Option<Vec<[f64; 4]>>,
}

impl RunData {
    /// The summary of the rows.
    pub fn summary(&self) -> Summary {
        let mut s = anticipate_model::Scenario::default();
        s.time.rate_hz = self.info.rate_hz;
        s.perception.delay_ticks = self.info.delay_ticks;
        s.controller.anticipation = self.info.anticipation;
        s.detector.threshold = self.info.threshold;
        let mut summary = Summary::from_rows(self.info.mode, &s, &self.rows);
        summary.detector_method = self.info.method.clone();
        match self.info.ground_truth {
            true => summary,
            false => summary.without_truth(),
        }
    }
}

/// Why a figure could not be drawn.
#[derive(Debug, Clone, PartialEq)]
pub enum ChartError {
    /// No TrueType font for the labels (the message says where it looked).
    Font(String),
    /// The output folder could not be made.
    Folder {
        /// The folder.
        path: PathBuf,
        /// The system's reason.
        detail: String,
    },
    /// plotters failed to draw or to write the PNG.
    Draw(String),
}

impl fmt::Display for ChartError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Font(e) => f.write_str(e),
            Self::Folder { path, detail } => {
                write!(f, "cannot create {}: {detail}", path.display())
            }
            Self::Draw(e) => write!(f, "cannot draw: {e}"),
        }
    }
}

impl std::error::Error for ChartError {}
