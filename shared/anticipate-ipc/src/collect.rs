//! Reassembles trace rows from the pipeline's topics: the sink side of the
//! output contract. Pure (no IPC): the launcher feeds it what it receives.
//! Which topics a row waits for and what each writes into it come from the
//! registry (`topics::Topic`, `topics::InTrace`) and the run's pipeline:
//! nothing here names a topic but the three whose headers carry a count
//! (`drive`'s and, without a world, `measured`'s misses; `adaptive`'s
//! rejections).

use crate::graph::Pipeline;
use crate::samples::{
    AdaptiveSample, ControlSample, DriveSample, FLAG_DEADLINE_MISSED, FLAG_INPUT_MISSING,
    FLAG_INPUT_REJECTED, MeasuredSample,
};
use crate::topics::{self, Checks, Topic};
use anticipate_model::camera::CameraTally;
use anticipate_model::output::{CameraCounts, MissClassifier, TraceRow};
use anticipate_model::{Params, State};
use std::collections::VecDeque;

/// How many topics the registry has (the size of per-topic tables).
const TOPICS: usize = topics::ALL.len();

/// A bit per topic, by its place in the registry.
const fn bit(index: usize) -> u32 {
    1 << index
}

/// The row of a tick as its samples come: the columns filled so far, which
/// topics have come, and what the tracker found (with the camera).
#[derive(Debug, Clone, Copy)]
struct Partial {
    row: TraceRow,
    have: u32,
    tracked: Option<(State, bool)>,
}

impl Default for Partial {
    fn default() -> Self {
        let (s, p) = (State::zeros(), Params::zeros());
        Self {
            row: TraceRow {
                tick: 0,
                t_s: 0.0,
                x: s,
                x_tau: s,
                ystar: s,
                alpha: p,
                y: s,
                u: [0.0; 2],
                v: 0.0,
                b: 0.0,
                event: false,
                theta: p,
                segment: 0,
            },
            have: 0,
            tracked: None,
        }
    }
}

/// Rows in tick order, each released once the sample of every topic of the
/// run's pipeline that has one at every tick is in (six topics; seven with
/// the camera: `measured` too, which the row does not show but the
/// camera's counts are made of).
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
    /// Ticks whose adaptive sample was a held output because its input had
    /// not come (real time: `FLAG_INPUT_MISSING`).
    pub inputs_missing: u64,
    /// The topics a row waits for (`bit` of each).
    awaited: u32,
    /// The newest tick seen per topic (by registry index): ticks only grow
    /// on a topic, so a sample older than its topic's newest that is still
    /// missing will never come.
    newest: [Option<u64>; TOPICS],
    /// With the camera: what the tracker made of the frames of the rows
    /// released.
    camera: Option<CameraTally>,
    /// Whether the rows have a ground truth (`drive`, `truth`); without, x
    /// and theta are NaN (not known) and the segment 0.
    truth: bool,
}

/// The topics of `pipeline` whose rows wait for them: those with a sample
/// at every tick.
fn awaited(pipeline: Pipeline) -> u32 {
    pipeline
        .topics()
        .filter(|t| anticipate_contract::with_topic!(*t, T => T::EVERY_TICK, _other => false))
        .fold(0, |m, t| m | bit(topics::index(t)))
}

impl RowAssembler {
    /// Rows of the report's pipeline at `rate_hz`; at most `capacity` ticks
    /// may be pending at once before the oldest incomplete one is given up.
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
            inputs_missing: 0,
            awaited: awaited(Pipeline::REPORT),
            newest: [None; TOPICS],
            camera: None,
            truth: true,
        }
    }

    /// Rows of `pipeline`'s topics: with the camera each row awaits its
    /// `measured` sample too, and what the tracker made of the frames is
    /// counted.
    pub fn with_pipeline(mut self, pipeline: Pipeline) -> Self {
        self.awaited = awaited(pipeline);
        self.camera = pipeline.camera.then(CameraTally::default);
        self.truth = pipeline.simulated;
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
        let missing = self.awaited & !p.have;
        (0..TOPICS).any(|i| missing & bit(i) != 0 && self.newest[i].is_none_or(|n| n <= tick))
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

    /// Whether a row waits for `topic` (a topic of the pipeline with a
    /// sample at every tick): the samples of any other are not looked at.
    pub fn awaits(&self, topic: &str) -> bool {
        topics::index(topic) < TOPICS && self.awaited & bit(topics::index(topic)) != 0
    }

    /// Adds a sample of any topic; one of a topic the rows do not wait for
    /// (`events`, whose ticks are in `detection`'s; `measured` without the
    /// camera) is no part of a row.
    pub fn add<T: Topic>(&mut self, s: T) {
        let h = *s.header();
        if self.awaited & bit(T::INDEX) == 0 || !self.believe(T::INDEX, h.tick) {
            return;
        }
        if T::INDEX == DriveSample::INDEX {
            let missed = h.flags & FLAG_DEADLINE_MISSED != 0;
            self.misses.drive(h.tick, h.origin_ns, missed);
        }
        // Without a world, a live camera's misses are in the tracker's
        // measurements (its source sent their ticks blank, flagged).
        if T::INDEX == MeasuredSample::INDEX && self.awaited & bit(DriveSample::INDEX) == 0 {
            let missed = h.flags & FLAG_DEADLINE_MISSED != 0;
            self.misses
                .frame(missed, h.flags & FLAG_INPUT_REJECTED != 0);
        }
        if T::INDEX == AdaptiveSample::INDEX && h.flags & FLAG_INPUT_REJECTED != 0 {
            match h.flags & FLAG_INPUT_MISSING != 0 {
                true => self.inputs_missing += 1,
                false => self.inputs_rejected += 1,
            }
        }
        if let Some(p) = self.slot(h.tick) {
            s.fill(&mut p.row);
            p.tracked = s.tracked().or(p.tracked);
            p.have |= bit(T::INDEX);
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
    /// (end of a run); returns how many rows were incomplete in all. A row
    /// counts as begun, and so as incomplete, once its drive or its
    /// control came (the loop's two ends).
    pub fn finish(&mut self, out: &mut Vec<TraceRow>) -> u64 {
        self.pop(out);
        let begun = bit(DriveSample::INDEX) | bit(ControlSample::INDEX);
        while let Some(front) = self.pending.pop_front() {
            match self.release(self.base, &front) {
                Some(row) => out.push(row),
                None if front.have & begun != 0 => self.incomplete += 1,
                None => {}
            }
            self.base += 1;
        }
        self.incomplete
    }

    /// The row of `tick` if it is complete, counted as released (the
    /// camera's counts take its frame).
    fn release(&mut self, tick: u64, p: &Partial) -> Option<TraceRow> {
        if p.have & self.awaited != self.awaited {
            return None;
        }
        let mut row = p.row;
        row.tick = tick;
        row.t_s = tick as f64 / self.rate_hz;
        if !self.truth {
            row.x = State::from([f64::NAN; 4]);
            row.theta = Params::from([f64::NAN; 2]);
        }
        if let (Some(tally), Some((measured, found))) = (&mut self.camera, p.tracked) {
            tally.add(&measured, &row.x, found);
        }
        Some(row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{AdaptiveSample, DetectionSample, Header, PerceptSample, TruthSample};

    fn h(tick: u64) -> Header {
        Header {
            tick,
            ..Header::default()
        }
    }

    /// Feeds every topic's sample of `tick` but `skip_control`.
    fn feed(a: &mut RowAssembler, tick: u64, skip_control: bool) {
        a.add(DriveSample {
            header: h(tick),
            ..DriveSample::default()
        });
        a.add(TruthSample {
            header: h(tick),
            ..TruthSample::default()
        });
        a.add(PerceptSample {
            header: h(tick),
            ..PerceptSample::default()
        });
        a.add(AdaptiveSample {
            header: h(tick),
            ..AdaptiveSample::default()
        });
        if !skip_control {
            a.add(ControlSample {
                header: h(tick),
                ..ControlSample::default()
            });
        }
        a.add(DetectionSample {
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
            a.add(DriveSample {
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

    /// A held adaptive output is a fault when its input was non-finite and
    /// not one when its input had not come (real time): counted apart.
    #[test]
    fn held_outputs_are_counted_by_why_they_were_held() {
        let mut a = RowAssembler::new(100.0, 1000);
        for (tick, flags) in [
            (0, 0),
            (1, FLAG_INPUT_REJECTED),
            (2, FLAG_INPUT_REJECTED | FLAG_INPUT_MISSING),
            (3, FLAG_INPUT_REJECTED | FLAG_INPUT_MISSING),
        ] {
            a.add(AdaptiveSample {
                header: Header { flags, ..h(tick) },
                ..AdaptiveSample::default()
            });
        }
        assert_eq!((a.inputs_rejected, a.inputs_missing), (1, 2));
    }

    /// At the end, complete rows still pending are written, not dropped.
    #[test]
    fn finish_keeps_the_complete_rows_behind_an_incomplete_one() {
        let mut a = RowAssembler::new(100.0, 1000);
        let mut out = Vec::new();
        feed(&mut a, 0, true);
        a.add(DriveSample {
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

    /// With the camera a row waits for its `measured` sample as well, and
    /// the tracker's finds are counted from it; without, `measured` and
    /// `events` are no part of a row.
    #[test]
    fn the_pipeline_says_which_topics_a_row_waits_for() {
        use crate::samples::{EventSample, FLAG_BALL_NOT_FOUND, MeasuredSample};
        let mut a = RowAssembler::new(100.0, 1000).with_pipeline(Pipeline::CAMERA);
        assert!(a.awaits("measured") && !a.awaits("events") && !a.awaits("frame"));
        let mut out = Vec::new();
        feed(&mut a, 0, false);
        a.pop(&mut out);
        assert!(out.is_empty(), "row 0 waits for its measured sample");
        let mut lost = h(0);
        lost.flags = FLAG_BALL_NOT_FOUND;
        a.add(MeasuredSample {
            header: lost,
            ..MeasuredSample::default()
        });
        a.pop(&mut out);
        assert_eq!(out.len(), 1);
        let counts = a.camera_counts().map(|c| (c.frames, c.ball_not_found));
        assert_eq!(counts, Some((1, 1)));
        let mut r = RowAssembler::new(100.0, 1000);
        assert!(!r.awaits("measured"));
        r.add(EventSample {
            header: h(0),
            ..EventSample::default()
        });
        feed(&mut r, 0, false);
        r.pop(&mut out);
        assert_eq!(out.len(), 2);
    }
}
