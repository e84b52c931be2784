//! `trace.csv`: one row per tick, written in the floats' shortest
//! round-trip form (two runs' traces compare byte for byte), read back
//! bit-exactly, and streamed row by row by a long run.

use super::{Summary, naming, partial_of};
use crate::{Params, State};
use std::io::{self, Write};
use std::path::Path;

/// The header of `trace.csv`, exactly.
pub const TRACE_HEADER: &str = "tick,t_s,x0,x1,x2,x3,xtau0,xtau1,xtau2,xtau3,ystar0,ystar1,ystar2,ystar3,\
alpha0,alpha1,y0,y1,y2,y3,u0,u1,V,b,event,theta0,theta1,segment";

/// Everything recorded of one tick k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// k.
    pub tick: u64,
    /// k / rate_hz, s.
    pub t_s: f64,
    /// x(k), the drive state in the image plane (m/s, m).
    pub x: State,
    /// x_tau(k), what was perceived.
    pub x_tau: State,
    /// y*(k), the adaptive response.
    pub ystar: State,
    /// alpha(k), m/s^2.
    pub alpha: Params,
    /// y(k), the anticipating response.
    pub y: State,
    /// u(k)[0..2] = -cddot(k), m/s^2.
    pub u: [f64; 2],
    /// V(k).
    pub v: f64,
    /// b(k).
    pub b: f64,
    /// Whether an event boundary was reported at k.
    pub event: bool,
    /// theta(k), the truth, m/s^2.
    pub theta: Params,
    /// The true plane index at k.
    pub segment: usize,
}

/// Why a `trace.csv` could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong there.
    pub message: String,
}

impl std::fmt::Display for TraceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "trace.csv line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for TraceError {}

/// Reads `trace.csv` text back into rows (the inverse of `write_trace`).
pub fn read_trace(text: &str) -> Result<Vec<TraceRow>, TraceError> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h == TRACE_HEADER => {}
        _ => {
            return Err(TraceError {
                line: 1,
                message: "the header is not the trace.csv header".into(),
            });
        }
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        let err = |m: String| TraceError {
            line: i + 1,
            message: m,
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 28 {
            return Err(err(format!("{} fields, expected 28", f.len())));
        }
        let num = |j: usize| {
            f[j].parse::<f64>()
                .map_err(|_| err(format!("field {j} = {:?} is not a number", f[j])))
        };
        let int = |j: usize| {
            f[j].parse::<u64>()
                .map_err(|_| err(format!("field {j} = {:?} is not an integer", f[j])))
        };
        let v4 = |j: usize| -> Result<State, TraceError> {
            Ok(State::new(num(j)?, num(j + 1)?, num(j + 2)?, num(j + 3)?))
        };
        rows.push(TraceRow {
            tick: int(0)?,
            t_s: num(1)?,
            x: v4(2)?,
            x_tau: v4(6)?,
            ystar: v4(10)?,
            alpha: Params::new(num(14)?, num(15)?),
            y: v4(16)?,
            u: [num(20)?, num(21)?],
            v: num(22)?,
            b: num(23)?,
            event: int(24)? != 0,
            theta: Params::new(num(25)?, num(26)?),
            segment: int(27)? as usize,
        });
    }
    Ok(rows)
}

/// Writes rows as `trace.csv` text.
pub fn write_trace<W: Write>(out: W, rows: &[TraceRow]) -> io::Result<()> {
    let mut out = io::BufWriter::with_capacity(1 << 16, out);
    let mut bufs = RowBuffers::default();
    out.write_all(TRACE_HEADER.as_bytes())?;
    out.write_all(b"\n")?;
    for r in rows {
        write_row(&mut out, r, &mut bufs)?;
    }
    out.flush()
}

/// Formatting buffers reused from row to row (no allocation per row).
#[derive(Default)]
struct RowBuffers {
    float: ryu::Buffer,
    int: itoa::Buffer,
}

fn write_row<W: Write>(out: &mut W, r: &TraceRow, b: &mut RowBuffers) -> io::Result<()> {
    out.write_all(b.int.format(r.tick).as_bytes())?;
    let floats = [r.t_s]
        .into_iter()
        .chain(r.x.iter().copied())
        .chain(r.x_tau.iter().copied())
        .chain(r.ystar.iter().copied())
        .chain(r.alpha.iter().copied())
        .chain(r.y.iter().copied())
        .chain(r.u)
        .chain([r.v, r.b]);
    for v in floats {
        out.write_all(b",")?;
        out.write_all(b.float.format(v).as_bytes())?;
    }
    out.write_all(if r.event { b",1" } else { b",0" })?;
    for v in r.theta.iter() {
        out.write_all(b",")?;
        out.write_all(b.float.format(*v).as_bytes())?;
    }
    out.write_all(b",")?;
    out.write_all(b.int.format(r.segment).as_bytes())?;
    out.write_all(b"\n")
}

/// Writes `DIR/trace.csv` row by row as a run goes, so that a long run's
/// rows are never all held in memory. The rows go to `trace.csv.partial`,
/// renamed to `trace.csv` by `finish`: a reader never sees half a file, and
/// what was written before an interruption is whole rows.
pub struct TraceWriter {
    out: Option<io::BufWriter<std::fs::File>>,
    partial: std::path::PathBuf,
    path: std::path::PathBuf,
    bufs: RowBuffers,
}

impl TraceWriter {
    /// Starts `dir/trace.csv` (creating `dir`). Errors name the file.
    pub fn create(dir: &Path) -> io::Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| naming(dir, e))?;
        let path = dir.join("trace.csv");
        let partial = path.with_extension("csv.partial");
        let file = std::fs::File::create(&partial).map_err(|e| naming(&path, e))?;
        let mut w = Self {
            out: Some(io::BufWriter::with_capacity(1 << 16, file)),
            partial,
            path,
            bufs: RowBuffers::default(),
        };
        if let Some(out) = &mut w.out {
            let header = out
                .write_all(TRACE_HEADER.as_bytes())
                .and_then(|()| out.write_all(b"\n"));
            // Dropping `w` removes the partial file.
            header.map_err(|e| naming(&w.path, e))?;
        }
        Ok(w)
    }

    /// Appends one row. An error names the file; the partial file is
    /// removed when the writer is dropped.
    pub fn push(&mut self, r: &TraceRow) -> io::Result<()> {
        match &mut self.out {
            Some(out) => write_row(out, r, &mut self.bufs).map_err(|e| naming(&self.path, e)),
            None => Err(io::Error::other("trace.csv already finished")),
        }
    }

    /// Flushes and renames the file to `trace.csv`; on failure nothing is
    /// left of it (an earlier `trace.csv` stays as it was).
    pub fn finish(mut self) -> io::Result<()> {
        let flushed = match self.out.as_mut() {
            Some(out) => out.flush(),
            None => Ok(()),
        };
        flushed.map_err(|e| naming(&self.path, e))?;
        self.out = None;
        std::fs::rename(&self.partial, &self.path).map_err(|e| {
            let _ = std::fs::remove_file(&self.partial);
            naming(&self.path, e)
        })
    }
}

impl TraceWriter {
    /// `finish`, with `summary.json` beside it: both are renamed into place
    /// only once both are whole, so a failure leaves the previous pair as
    /// it was and nothing new behind.
    pub fn finish_with_summary(self, summary: &Summary) -> io::Result<()> {
        let dir = self
            .path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let path = dir.join("summary.json");
        let json = serde_json::to_vec_pretty(summary).map_err(io::Error::other)?;
        let tmp = partial_of(&path);
        // On an error `self` is dropped, which removes the partial trace.
        std::fs::write(&tmp, &json).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            naming(&path, e)
        })?;
        if let Err(e) = self.finish() {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        std::fs::rename(&tmp, &path).map_err(|e| naming(&path, e))
    }
}

impl Drop for TraceWriter {
    /// A writer dropped without `finish` (a run that failed) leaves nothing.
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}
