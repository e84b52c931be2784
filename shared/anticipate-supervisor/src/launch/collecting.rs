//! The launcher's collecting loop: every wake-up takes what came, writes
//! the rows that completed, drives the restarts and decides whether the run
//! goes on.

use super::args::LaunchArgs;
use super::children::{EXTERNAL_CHECK, Service, external_gone, stalled};
use super::restart::{Restarts, Supervisor};
use anticipate_bridge::Link;
use anticipate_contract::failure::{Failure, fail1};
use anticipate_contract::graph::Plan;
use anticipate_ipc::collect::RowAssembler;
use anticipate_ipc::collector::Collector;
use anticipate_ipc::ipc::{self, Flow, Ipc, TransferError};
use anticipate_model::output::{self, MissClassifier, SummaryBuilder, TraceRow, TraceWriter};
use anyhow::anyhow;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How the run ended, for the exit code.
pub(super) enum End {
    Done,
    Signal(&'static str),
    Died(String),
}

impl End {
    /// The launcher's exit for this end.
    pub(super) fn exit(self) -> Result<(), Failure> {
        match self {
            End::Done => Ok(()),
            End::Signal("SIGINT") => Err(Failure {
                error: anyhow!("interrupted; outputs hold the ticks collected so far"),
                code: 130,
            }),
            End::Signal(s) => {
                eprintln!("anticipate: stopped by {s}; outputs hold the ticks collected so far");
                Ok(())
            }
            End::Died(what) => Err(fail1(anyhow!(
                "{what}; the other services were stopped and the namespace cleaned"
            ))),
        }
    }
}

/// What the collector gathered, and how long the phases took.
pub(super) struct Collected {
    /// trace.csv so far (rows are written as they complete).
    pub(super) writer: TraceWriter,
    /// The summary so far.
    pub(super) builder: SummaryBuilder,
    pub(super) end: End,
    pub(super) misses: MissClassifier,
    pub(super) rejected: u64,
    /// Ticks held because their input had not come (real time).
    pub(super) missing: u64,
    pub(super) lost: Vec<(String, u64)>,
    /// Samples the collector refused, per reason.
    pub(super) refused: BTreeMap<String, u64>,
    pub(super) incomplete: u64,
    pub(super) restarts: Vec<output::RestartRecord>,
    /// From the launcher's start until every service was connected.
    pub(super) connect: Duration,
    /// From the start event until the last row was collected.
    pub(super) run: Duration,
}

/// What the collecting loop looks at besides its own state.
pub(super) struct Around<'a, 'b> {
    pub(super) node: &'a Ipc,
    pub(super) inputs: &'a Collector,
    pub(super) services: &'a mut [Service],
    pub(super) supervisor: &'a Supervisor<'b>,
    pub(super) link: Option<&'a Link>,
}

/// The collecting loop's state: rows assembled and written as they
/// complete, the progress bar, and how the run is ending.
pub(super) struct Collecting<'a> {
    writer: TraceWriter,
    builder: SummaryBuilder,
    args: &'a LaunchArgs,
    ticks: u64,
    asm: RowAssembler,
    batch: Vec<TraceRow>,
    last_row: Option<TraceRow>,
    write_error: Option<std::io::Error>,
    pub(super) bar: ProgressBar,
    events: u64,
    pub(super) end: End,
    pub(super) restarts: Restarts,
    pub(super) fatal: Option<Failure>,
    last_draw: Instant,
    /// Lock-step: the newest complete row and when it came (see --stall-timeout-s).
    progress: (u64, Instant),
    stall: Duration,
    last_check: Instant,
}

impl<'a> Collecting<'a> {
    pub(super) fn new(
        writer: TraceWriter,
        builder: SummaryBuilder,
        scenario: &anticipate_model::Scenario,
        plan: &Plan,
        args: &'a LaunchArgs,
    ) -> Self {
        let ticks = scenario.ticks();
        let asm = RowAssembler::new(
            scenario.time.rate_hz,
            // Rows wait for their slowest topic: across a link (a reader's
            // buffer, the window on the way, the buffer there) up to about 3.5
            // buffers behind, so the rows held are doubled with remote services.
            ipc::buffer_for_delay(scenario.perception.delay_ticks)
                * if plan.has_remote() { 8 } else { 4 },
        )
        .with_last_tick(ticks.saturating_sub(1))
        .with_pipeline(plan.pipeline());
        let bar = ProgressBar::new(ticks);
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] tick {pos}/{len} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Self {
            writer,
            builder,
            args,
            ticks,
            progress: (asm.next_tick(), Instant::now()),
            asm,
            batch: Vec::with_capacity(4096),
            last_row: None,
            write_error: None,
            bar,
            events: 0,
            end: End::Done,
            restarts: Restarts::default(),
            fatal: None,
            last_draw: Instant::now(),
            stall: Duration::from_secs_f64(args.stall_timeout_s),
            last_check: Instant::now(),
        }
    }

    /// One wake-up: takes what came, writes the rows that completed, and
    /// decides whether the run goes on.
    pub(super) fn step(&mut self, at: &mut Around<'_, '_>) -> Result<Flow, TransferError> {
        let ticks = self.ticks;
        self.events += at.inputs.drain(&mut self.asm)?;
        self.asm.pop(&mut self.batch);
        for r in self.batch.drain(..) {
            if let Err(e) = self.writer.push(&r) {
                self.write_error = Some(e);
                return Ok(Flow::Stop);
            }
            self.builder.push(&r);
            self.last_row = Some(r);
        }
        self.draw();
        if self.asm.next_tick() >= ticks {
            return Ok(Flow::Stop);
        }
        if self.asm.next_tick() > self.progress.0 {
            self.progress = (self.asm.next_tick(), Instant::now());
        } else if self.args.lockstep
            && !self.restarts.busy()
            && self.progress.1.elapsed() > self.stall
        {
            self.end = End::Died(stalled(self.progress.0, at.inputs, self.stall));
            return Ok(Flow::Stop);
        }
        match self
            .restarts
            .poll(at.supervisor, at.node, at.inputs, at.services)
        {
            Ok(None) => {}
            Ok(Some(died)) => {
                self.end = End::Died(died);
                return Ok(Flow::Stop);
            }
            Err(e) => {
                self.fatal = Some(e);
                return Ok(Flow::Stop);
            }
        }
        if self.last_check.elapsed() >= EXTERNAL_CHECK {
            self.last_check = Instant::now();
            let gone = external_gone(at.node, at.inputs, at.services, ticks - 1)
                .or_else(|| at.link.and_then(Link::gone));
            if let Some(gone) = gone {
                self.end = End::Died(gone);
                return Ok(Flow::Stop);
            }
        }
        // Every service finished but some rows never completed (real
        // time, a sample lost): nothing more will come.
        if at.services.iter().all(|s| s.finished) && !self.restarts.busy() {
            return Ok(Flow::Stop);
        }
        let poll = if self.restarts.busy() { 1 } else { 100 };
        Ok(Flow::Wait(Some(Duration::from_millis(poll))))
    }

    /// The progress bar, at most five times a second (and at the end).
    fn draw(&mut self) {
        let next = self.asm.next_tick();
        if self.last_draw.elapsed() < Duration::from_millis(200) && next < self.ticks {
            return;
        }
        self.last_draw = Instant::now();
        self.bar.set_position(next.min(self.ticks));
        if let Some(r) = &self.last_row {
            self.bar.set_message(format!(
                "events {}  alpha [{:.4}, {:.4}]  theta [{:.4}, {:.4}]",
                self.events, r.alpha[0], r.alpha[1], r.theta[0], r.theta[1]
            ));
        }
    }

    /// After the loop: the rows still held (all of them if the run is
    /// done; otherwise they stay incomplete), and what was counted.
    pub(super) fn finish(
        mut self,
        inputs: &Collector,
        connect: Duration,
        run: Duration,
    ) -> Result<Collected, Failure> {
        if let Some(e) = self.write_error {
            return Err(fail1(anyhow!("cannot write {e}")));
        }
        let incomplete = if matches!(self.end, End::Done) {
            self.asm.finish(&mut self.batch)
        } else {
            self.asm.incomplete
        };
        for r in self.batch.drain(..) {
            self.writer
                .push(&r)
                .map_err(|e| fail1(anyhow!("cannot write {e}")))?;
            self.builder.push(&r);
        }
        self.builder.camera(self.asm.camera_counts());
        Ok(Collected {
            writer: self.writer,
            builder: self.builder,
            end: self.end,
            misses: self.asm.misses,
            rejected: self.asm.inputs_rejected,
            missing: self.asm.inputs_missing,
            lost: inputs.lost(),
            refused: inputs.refused_by_reason(self.asm.refused),
            incomplete,
            restarts: self.restarts.records,
            connect,
            run,
        })
    }
}
