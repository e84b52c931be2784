//! Reassembles trace rows from the pipeline's topics: the sink side of the
//! output contract. Pure (no IPC): the launcher feeds it what it receives.

use crate::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, FLAG_BALL_NOT_FOUND,
    FLAG_DEADLINE_MISSED, MeasuredSample, PerceptSample, TruthSample,
};
use anticipate_model::camera::CameraTally;
use anticipate_model::output::{CameraCounts, MissClassifier, TraceRow};
use anticipate_model::{Params, State};
use std::collections::VecDeque;

#[derive(Debug, Clone, Copy, Default)]
struct Partial {
    drive: Option<DriveSample>,
    truth: Option<TruthSample>,
    percept: Option<PerceptSample>,
    adaptive: Option<AdaptiveSample>,
    control: Option<ControlSample>,
    detection: Option<DetectionSample>,
    measured: Option<MeasuredSample>,
}

/// Rows in tick order, each released once all six of its samples are in
/// (seven with the camera: `measured` too, which the row does not show but
/// the camera's counts are made of).
/// It holds at most `capacity` pending rows whatever ticks it is shown: a
/// sample beyond the run's last tick, or further ahead of everything seen
/// than `capacity`, is refused (counted in `refused`); one that is only
/// ahead of the oldest pending row by more makes that row give up.
#[derive(Debug)]
pub struct RowAssembler {
    rate_hz: f64,
    capacity: usize,
    base: u64,
    pending: VecDeque<Partial>,
    /// Complete rows moved out of `pending` to make room, for `pop`.
    released: Vec<TraceRow>,
    /// The run's last tick, if known.
    last_tick: Option<u64>,
    /// Samples refused for their tick.
    pub refused: u64,
    /// Whether the first sample seen sets the oldest row awaited (a
    /// recording that began in the middle of a run).
    from_first: bool,
    /// Rows given up on because a sample of theirs never came (real time only).
    pub incomplete: u64,
    /// Drive samples flagged with a deadline miss, by cause.
    pub misses: MissClassifier,
    /// Ticks whose adaptive sample was a held output (a stage rejected a
    /// non-finite input for that tick).
    pub inputs_rejected: u64,
    /// The newest tick seen per topic (drive, truth, percept, adaptive,
    /// control, detection, measured): ticks only grow on a topic, so a
    /// sample older than its topic's newest that is still missing will
    /// never come.
    newest: [Option<u64>; 7],
    /// With the camera: what the tracker made of the frames of the rows
    /// released.
    camera: Option<CameraTally>,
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
            released: Vec::new(),
            last_tick: None,
            refused: 0,
            from_first: false,
            incomplete: 0,
            misses: MissClassifier::new(rate_hz),
            inputs_rejected: 0,
            newest: [None; 7],
            camera: None,
        }
    }

    /// Awaits each row's `measured` sample too, and counts what the
    /// tracker made of the frames (a run with the camera).
    pub fn with_camera(mut self) -> Self {
        self.camera = Some(CameraTally::default());
        self
    }

    /// With the camera: what the tracker made of the frames of the rows
    /// released so far.
    pub fn camera_counts(&self) -> Option<CameraCounts> {
        self.camera.as_ref().map(CameraTally::counts)
    }

    /// Refuses every tick beyond `last_tick`, the run's last.
    pub fn with_last_tick(mut self, last_tick: u64) -> Self {
        self.last_tick = Some(last_tick);
        self
    }

    /// Awaits rows from the first sample's tick on, not from tick 0.
    pub fn from_first_sample(mut self) -> Self {
        self.from_first = true;
        self
    }

    /// Whether a sample of `tick` on `topic` is believed: not beyond the
    /// run, and at most `capacity` ticks ahead of everything seen so far
    /// (the oldest row awaited, every topic's newest). If so, it counts as
    /// that topic's newest.
    fn believe(&mut self, topic: usize, tick: u64) -> bool {
        let newest = self.newest.iter().flatten().copied().max();
        if newest.is_none() && self.from_first && self.last_tick.is_none_or(|l| tick <= l) {
            self.base = self.base.max(tick);
        }
        let reach = newest.unwrap_or(0).max(self.base);
        let cap = self.capacity as u64;
        if self.last_tick.is_some_and(|l| tick > l) || tick > reach.saturating_add(cap) {
            self.refused += 1;
            return false;
        }
        let n = &mut self.newest[topic];
        *n = Some(n.map_or(tick, |t| t.max(tick)));
        true
    }

    /// Whether a sample still missing from `p` (of tick `tick`) can still come.
    fn may_complete(&self, tick: u64, p: &Partial) -> bool {
        let missing = [
            p.drive.is_none(),
            p.truth.is_none(),
            p.percept.is_none(),
            p.adaptive.is_none(),
            p.control.is_none(),
            p.detection.is_none(),
            self.camera.is_some() && p.measured.is_none(),
        ];
        missing
            .iter()
            .zip(&self.newest)
            .any(|(m, n)| *m && n.is_none_or(|n| n <= tick))
    }

    /// The pending row of `tick` (a believed one): None if it is already
    /// out. Rows older than `capacity` ticks behind it give up first.
    fn slot(&mut self, tick: u64) -> Option<&mut Partial> {
        if tick < self.base {
            return None;
        }
        while tick - self.base > self.capacity as u64 {
            self.give_up_front();
        }
        let i = usize::try_from(tick - self.base).ok()?;
        while self.pending.len() <= i {
            self.pending.push_back(Partial::default());
        }
        self.pending.get_mut(i)
    }

    /// Moves the oldest pending row out: released if complete, else given up.
    fn give_up_front(&mut self) {
        if let Some(front) = self.pending.pop_front() {
            match self.release(self.base, &front) {
                Some(row) => self.released.push(row),
                None => self.incomplete += 1,
            }
        }
        self.base += 1;
    }

    /// Adds a drive sample.
    pub fn drive(&mut self, s: DriveSample) {
        let h = s.header;
        if !self.believe(0, h.tick) {
            return;
        }
        let missed = h.flags & FLAG_DEADLINE_MISSED != 0;
        self.misses.drive(h.tick, h.origin_ns, missed);
        if let Some(p) = self.slot(h.tick) {
            p.drive = Some(s);
        }
    }
    /// Adds a ground-truth sample.
    pub fn truth(&mut self, s: TruthSample) {
        if self.believe(1, s.header.tick)
            && let Some(p) = self.slot(s.header.tick)
        {
            p.truth = Some(s);
        }
    }
    /// Adds a percept sample.
    pub fn percept(&mut self, s: PerceptSample) {
        if self.believe(2, s.header.tick)
            && let Some(p) = self.slot(s.header.tick)
        {
            p.percept = Some(s);
        }
    }
    /// Adds an adaptive sample.
    pub fn adaptive(&mut self, s: AdaptiveSample) {
        if !self.believe(3, s.header.tick) {
            return;
        }
        if s.header.flags & crate::samples::FLAG_INPUT_REJECTED != 0 {
            self.inputs_rejected += 1;
        }
        if let Some(p) = self.slot(s.header.tick) {
            p.adaptive = Some(s);
        }
    }
    /// Adds a control sample.
    pub fn control(&mut self, s: ControlSample) {
        if self.believe(4, s.header.tick)
            && let Some(p) = self.slot(s.header.tick)
        {
            p.control = Some(s);
        }
    }
    /// Adds a measured sample (with the camera).
    pub fn measured(&mut self, s: MeasuredSample) {
        if self.believe(6, s.header.tick)
            && let Some(p) = self.slot(s.header.tick)
        {
            p.measured = Some(s);
        }
    }
    /// Adds a detection sample.
    pub fn detection(&mut self, s: DetectionSample) {
        if self.believe(5, s.header.tick)
            && let Some(p) = self.slot(s.header.tick)
        {
            p.detection = Some(s);
        }
    }

    /// The next tick a row is awaited for.
    pub fn next_tick(&self) -> u64 {
        self.base
    }

    /// Releases every complete row at the front, in tick order; gives up
    /// an incomplete one as soon as its missing samples cannot come any more
    /// (their topics have moved past it), or once more than `capacity`
    /// ticks are pending.
    pub fn pop(&mut self, out: &mut Vec<TraceRow>) {
        out.append(&mut self.released);
        while let Some(front) = self.pending.front().copied() {
            match self.release(self.base, &front) {
                Some(row) => out.push(row),
                None if self.pending.len() > self.capacity
                    || !self.may_complete(self.base, &front) =>
                {
                    self.incomplete += 1;
                }
                None => break,
            }
            self.pending.pop_front();
            self.base += 1;
        }
    }

    /// Releases the complete rows still pending and gives up the others
    /// (end of a run); returns how many rows were incomplete in all.
    pub fn finish(&mut self, out: &mut Vec<TraceRow>) -> u64 {
        self.pop(out);
        while let Some(front) = self.pending.pop_front() {
            match self.release(self.base, &front) {
                Some(row) => out.push(row),
                None if front.drive.is_some() || front.control.is_some() => self.incomplete += 1,
                None => {}
            }
            self.base += 1;
        }
        self.incomplete
    }

    /// The row of `tick` if it is complete, counted as released (the
    /// camera's counts take its frame).
    fn release(&mut self, tick: u64, p: &Partial) -> Option<TraceRow> {
        let row = self.row(tick, p)?;
        if let (Some(tally), Some(m)) = (&mut self.camera, p.measured) {
            let found = m.header.flags & FLAG_BALL_NOT_FOUND == 0;
            tally.add(&State::from(m.x), &row.x, found);
        }
        Some(row)
    }

    fn row(&self, tick: u64, p: &Partial) -> Option<TraceRow> {
        if self.camera.is_some() && p.measured.is_none() {
            return None;
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::Header;

    fn h(tick: u64) -> Header {
        Header {
            tick,
            ..Header::default()
        }
    }

    /// Feeds every topic's sample of `tick` but `skip_control`.
    fn feed(a: &mut RowAssembler, tick: u64, skip_control: bool) {
        a.drive(DriveSample {
            header: h(tick),
            ..DriveSample::default()
        });
        a.truth(TruthSample {
            header: h(tick),
            ..TruthSample::default()
        });
        a.percept(PerceptSample {
            header: h(tick),
            ..PerceptSample::default()
        });
        a.adaptive(AdaptiveSample {
            header: h(tick),
            ..AdaptiveSample::default()
        });
        if !skip_control {
            a.control(ControlSample {
                header: h(tick),
                ..ControlSample::default()
            });
        }
        a.detection(DetectionSample {
            header: h(tick),
            ..DetectionSample::default()
        });
    }

    /// A row whose missing sample can still come is held; once its topic
    /// has moved past it, it is given up and the complete rows behind it
    /// are released (a restarted stage in real time skips the ticks it
    /// missed).
    #[test]
    fn a_row_is_given_up_once_its_missing_sample_cannot_come() {
        let mut a = RowAssembler::new(100.0, 1000);
        let mut out = Vec::new();
        feed(&mut a, 0, false);
        feed(&mut a, 1, true);
        a.pop(&mut out);
        assert_eq!(out.len(), 1, "row 1 waits for its control");
        assert_eq!(a.incomplete, 0);
        feed(&mut a, 2, false);
        a.pop(&mut out);
        assert_eq!(out.iter().map(|r| r.tick).collect::<Vec<_>>(), [0, 2]);
        assert_eq!(a.incomplete, 1);
    }

    /// A sample of a tick beyond the run, or far ahead of everything seen,
    /// is refused and holds no row; one ahead of the oldest row by more
    /// than the capacity makes that row give up: the rows held stay
    /// within the capacity whatever arrives.
    #[test]
    fn forged_ticks_hold_no_rows_and_the_rows_held_stay_bounded() {
        let mut a = RowAssembler::new(100.0, 8).with_last_tick(99);
        let mut out = Vec::new();
        feed(&mut a, 0, false);
        for t in [1_000_000_000, 100, 20] {
            a.drive(DriveSample {
                header: h(t),
                ..DriveSample::default()
            });
        }
        assert_eq!(a.refused, 3);
        assert_eq!(a.pending.len(), 1);
        a.pop(&mut out);
        feed(&mut a, 1, true);
        for t in 2..=12 {
            feed(&mut a, t, false);
            assert!(a.pending.len() <= 9, "{} rows held", a.pending.len());
        }
        a.pop(&mut out);
        let ticks: Vec<u64> = out.iter().map(|r| r.tick).collect();
        assert_eq!(ticks, [0].into_iter().chain(2..=12).collect::<Vec<_>>());
        assert_eq!(a.incomplete, 1);
    }

    /// At the end, complete rows still pending are written, not dropped.
    #[test]
    fn finish_keeps_the_complete_rows_behind_an_incomplete_one() {
        let mut a = RowAssembler::new(100.0, 1000);
        let mut out = Vec::new();
        feed(&mut a, 0, true);
        a.drive(DriveSample {
            header: h(1),
            ..DriveSample::default()
        });
        a.pop(&mut out);
        assert!(out.is_empty());
        assert_eq!(a.finish(&mut out), 2);
        assert!(out.is_empty());
        let mut b = RowAssembler::new(100.0, 1000);
        feed(&mut b, 0, true);
        feed(&mut b, 1, false);
        assert_eq!(b.finish(&mut out), 1);
        assert_eq!(out.iter().map(|r| r.tick).collect::<Vec<_>>(), [1]);
    }
}
