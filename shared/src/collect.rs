//! Reassembles trace rows from the pipeline's topics: the sink side of the
//! output contract. Pure (no IPC): the launcher feeds it what it receives.

use crate::model::{Params, State};
use crate::output::TraceRow;
use crate::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveState, FLAG_DEADLINE_MISSED, GroundTruth,
    PerceptSample,
};
use std::collections::VecDeque;

#[derive(Debug, Clone, Copy, Default)]
struct Partial {
    drive: Option<DriveState>,
    truth: Option<GroundTruth>,
    percept: Option<PerceptSample>,
    adaptive: Option<AdaptiveSample>,
    control: Option<ControlSample>,
    detection: Option<DetectionSample>,
}

/// Rows in tick order, each released once all six of its samples are in.
#[derive(Debug)]
pub struct RowAssembler {
    rate_hz: f64,
    capacity: usize,
    base: u64,
    pending: VecDeque<Partial>,
    /// Rows given up on because a sample of theirs never came (real time only).
    pub incomplete: u64,
    /// Drive samples flagged with a deadline miss.
    pub deadline_misses: u64,
    /// Ticks whose adaptive sample was a held output (a stage rejected a
    /// non-finite input for that tick).
    pub inputs_rejected: u64,
}

impl RowAssembler {
    /// Rows at `rate_hz`; at most `capacity` ticks may be pending at once
    /// before the oldest incomplete one is given up.
    pub fn new(rate_hz: f64, capacity: usize) -> Self {
        Self {
            rate_hz,
            capacity: capacity.max(1),
            base: 0,
            pending: VecDeque::with_capacity(capacity.clamp(1, 4096)),
            incomplete: 0,
            deadline_misses: 0,
            inputs_rejected: 0,
        }
    }

    fn slot(&mut self, tick: u64) -> Option<&mut Partial> {
        if tick < self.base {
            return None;
        }
        let i = usize::try_from(tick - self.base).ok()?;
        while self.pending.len() <= i {
            self.pending.push_back(Partial::default());
        }
        self.pending.get_mut(i)
    }

    /// Adds a drive sample.
    pub fn drive(&mut self, s: DriveState) {
        if s.header.flags & FLAG_DEADLINE_MISSED != 0 {
            self.deadline_misses += 1;
        }
        if let Some(p) = self.slot(s.header.tick) {
            p.drive = Some(s);
        }
    }
    /// Adds a ground-truth sample.
    pub fn truth(&mut self, s: GroundTruth) {
        if let Some(p) = self.slot(s.header.tick) {
            p.truth = Some(s);
        }
    }
    /// Adds a percept sample.
    pub fn percept(&mut self, s: PerceptSample) {
        if let Some(p) = self.slot(s.header.tick) {
            p.percept = Some(s);
        }
    }
    /// Adds an adaptive sample.
    pub fn adaptive(&mut self, s: AdaptiveSample) {
        if s.header.flags & crate::samples::FLAG_INPUT_REJECTED != 0 {
            self.inputs_rejected += 1;
        }
        if let Some(p) = self.slot(s.header.tick) {
            p.adaptive = Some(s);
        }
    }
    /// Adds a control sample.
    pub fn control(&mut self, s: ControlSample) {
        if let Some(p) = self.slot(s.header.tick) {
            p.control = Some(s);
        }
    }
    /// Adds a detection sample.
    pub fn detection(&mut self, s: DetectionSample) {
        if let Some(p) = self.slot(s.header.tick) {
            p.detection = Some(s);
        }
    }

    /// The next tick a row is awaited for.
    pub fn next_tick(&self) -> u64 {
        self.base
    }

    /// Releases every complete row at the front, in tick order; gives up
    /// incomplete ones once more than `capacity` ticks are pending.
    pub fn pop(&mut self, out: &mut Vec<TraceRow>) {
        while let Some(front) = self.pending.front().copied() {
            match self.row(self.base, &front) {
                Some(row) => out.push(row),
                None if self.pending.len() > self.capacity => self.incomplete += 1,
                None => break,
            }
            self.pending.pop_front();
            self.base += 1;
        }
    }

    /// Gives up every pending row (end of a run); returns how many were incomplete.
    pub fn finish(&mut self, out: &mut Vec<TraceRow>) -> u64 {
        self.pop(out);
        let left = self
            .pending
            .iter()
            .filter(|p| p.drive.is_some() || p.control.is_some())
            .count() as u64;
        self.incomplete += left;
        self.pending.clear();
        left
    }

    fn row(&self, tick: u64, p: &Partial) -> Option<TraceRow> {
        let (d, t, pe, a, c, de) = (
            p.drive?,
            p.truth?,
            p.percept?,
            p.adaptive?,
            p.control?,
            p.detection?,
        );
        Some(TraceRow {
            tick,
            t_s: tick as f64 / self.rate_hz,
            x: State::from(d.x),
            x_tau: State::from(pe.x_tau),
            ystar: State::from(a.ystar),
            alpha: Params::from(a.alpha),
            y: State::from(c.y),
            u: c.u,
            v: a.v,
            b: de.b,
            event: de.event != 0,
            theta: Params::from(t.theta),
            segment: t.segment as usize,
        })
    }
}
