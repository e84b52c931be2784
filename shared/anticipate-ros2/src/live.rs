//! A live camera's frames as the run's ticks (docs/ros2.md, "A live
//! camera"). Pure: the DDS side (camera.rs) gives it each image's stamp and
//! arrival, and the clock.
//!
//! The tick is the frame. The first frame is tick 0 (after a restart, the
//! tick after the last sent); a later one is the
//! tick its stamp says, counted in periods from the last tick's nominal
//! stamp, to the nearest (at least the next tick when the last had a
//! frame: a camera slightly faster than `rate_hz` loses no tick to
//! rounding). The nominal stamp follows the camera's (an eighth of each
//! frame's offset from it), so that stamps within a quarter of a period of
//! a steady clock, and a camera clock a little off `rate_hz`, neither skip
//! nor repeat a tick. A frame whose stamp does not go forward, or that
//! comes for a tick already given up, is stale and dropped. A tick for
//! which no frame has come 1.5 periods after the last frame's arrival (plus
//! a period for each tick given up since) is a miss: the source sends it
//! blank, flagged. A stamp far from what the arrivals allow (more than
//! `STEP_PERIODS` ahead of them, or that far behind the newest stamp) is a
//! step of the camera's clock: that image is ticked by its arrival, and the
//! nominal stamp starts again from it. Nothing here grows with what the
//! camera sends.

use crate::msgs::ImageView;
use anticipate_contract::samples::FrameHeader;
use std::fmt;

/// How far (periods) an image's stamp may be ahead of what its arrival
/// allows, or behind the newest stamp, before it is taken for a step of the
/// camera's clock (NTP, a reset) rather than the image's time.
pub const STEP_PERIODS: u64 = 10;

/// How the source's ticks went, by cause (summary.json's
/// `deadline_miss_causes`, the source's report).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Ticks sent with a frame.
    pub frames: u64,
    /// Ticks missed because no frame came within 1.5 periods (the camera
    /// or the network lost or delayed it).
    pub late: u64,
    /// Ticks missed because their frame was refused (its encoding, size or
    /// layout): `refusal` says why, the first time.
    pub refused: u64,
    /// Frames dropped: a stamp that did not go forward, or a frame that came
    /// after its tick was given up.
    pub stale: u64,
    /// Messages dropped because they did not decode as an image (no tick
    /// is known for them).
    pub undecodable: u64,
    /// Images whose stamp was more than `STEP_PERIODS` off what their
    /// arrival allows: the camera's clock stepped; ticked by arrival.
    pub stamp_steps: u64,
    /// Why the first refused frame was refused.
    pub refusal: Option<String>,
}

impl fmt::Display for FrameCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} frames; missed: {} late (none within 1.5 periods), {} refused; {} stale frames dropped",
            self.frames, self.late, self.refused, self.stale
        )?;
        if self.undecodable > 0 {
            write!(f, ", {} that did not decode", self.undecodable)?;
        }
        if self.stamp_steps > 0 {
            write!(f, "; the camera's clock stepped {} times", self.stamp_steps)?;
        }
        if let Some(r) = &self.refusal {
            write!(f, "; first refusal: {r}")?;
        }
        Ok(())
    }
}

/// The last tick decided: its number, its frame's arrival (given up: the
/// arrival it would have had), the stamp of the last frame taken, the
/// tick's nominal stamp, and whether it had a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Last {
    tick: u64,
    arrival_ns: u64,
    stamp_ns: u64,
    nominal_ns: u64,
    framed: bool,
}

/// What a frame that came is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// Tick `tick`; the ticks from `missed_from` up to it had no frame
    /// (the stamps skipped them) and are missed, sent before it.
    Tick {
        /// The frame's tick.
        tick: u64,
        /// The first skipped tick (`tick` when none was skipped).
        missed_from: u64,
    },
    /// Dropped (counted in `stale`).
    Stale,
}

/// Decides each live frame's tick and each miss (module docs).
#[derive(Debug, Clone)]
pub struct Ticker {
    period_ns: u64,
    first: u64,
    last: Option<Last>,
    /// What happened so far.
    pub counts: FrameCounts,
}

impl Ticker {
    /// A ticker for a camera at `rate_hz` whose first frame is tick `first`
    /// (0; after a restart, the tick after the last one sent).
    pub fn new(rate_hz: f64, first: u64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz).round().max(1.0) as u64,
            first,
            last: None,
            counts: FrameCounts::default(),
        }
    }

    /// The tick a frame stamped `stamp_ns`, which came at `now_ns`, is.
    pub fn arrive(&mut self, stamp_ns: u64, now_ns: u64) -> Arrival {
        let Some(last) = self.last else {
            let tick = self.first;
            self.last = Some(Last {
                tick,
                arrival_ns: now_ns,
                stamp_ns,
                nominal_ns: stamp_ns,
                framed: true,
            });
            return Arrival::Tick {
                tick,
                missed_from: tick,
            };
        };
        let p = i128::from(self.period_ns);
        let stamp = i128::from(stamp_ns);
        let by_stamp = (stamp - i128::from(last.nominal_ns) + p / 2).div_euclid(p);
        // The periods the arrivals allow (after a stall of ours the first
        // image queued comes late, the others at once).
        let elapsed = i128::from(now_ns.saturating_sub(last.arrival_ns));
        let by_arrival = (elapsed + p / 2).div_euclid(p);
        let step = i128::from(STEP_PERIODS) * p;
        let (periods, nominal) = if by_stamp > by_arrival + i128::from(STEP_PERIODS)
            || stamp + step < i128::from(last.stamp_ns)
        {
            // The camera's clock stepped (or its stamps lie): the tick the
            // arrivals say, the nominal stamp anchored on this one.
            self.counts.stamp_steps += 1;
            (by_arrival.max(1), stamp)
        } else {
            if stamp_ns <= last.stamp_ns || (by_stamp < 1 && !last.framed) {
                self.counts.stale += 1;
                return Arrival::Stale;
            }
            let periods = by_stamp.max(1);
            let nominal = i128::from(last.nominal_ns) + periods * p;
            (periods, nominal + (stamp - nominal) / 8)
        };
        let tick = last.tick + periods as u64;
        self.last = Some(Last {
            tick,
            arrival_ns: now_ns,
            stamp_ns,
            nominal_ns: u64::try_from(nominal).unwrap_or(stamp_ns),
            framed: true,
        });
        self.counts.late += tick - last.tick - 1;
        Arrival::Tick {
            tick,
            missed_from: last.tick + 1,
        }
    }

    /// The tick to give up at `now_ns` (no frame for it within 1.5 periods
    /// of the last), counted as late; else when the next is due to be given
    /// up. Before the first frame, nothing is given up (`Err(None)`).
    pub fn give_up(&mut self, now_ns: u64) -> Result<u64, Option<u64>> {
        let last = self.last.ok_or(None)?;
        let deadline = last.arrival_ns + self.period_ns + self.period_ns / 2;
        if now_ns < deadline {
            return Err(Some(deadline));
        }
        self.counts.late += 1;
        let tick = last.tick + 1;
        self.last = Some(Last {
            tick,
            arrival_ns: last.arrival_ns + self.period_ns,
            nominal_ns: last.nominal_ns + self.period_ns,
            framed: false,
            ..last
        });
        Ok(tick)
    }

    /// The last tick decided (sent with a frame, or missed).
    pub fn tick(&self) -> Option<u64> {
        self.last.map(|l| l.tick)
    }

    /// The image of the tick `arrive` just gave was taken, or refused
    /// (`refused`: why; its tick goes out blank, a miss).
    pub fn taken(&mut self, refused: Option<String>) {
        match refused {
            None => self.counts.frames += 1,
            Some(why) => {
                self.counts.refused += 1;
                self.counts.refusal.get_or_insert(why);
            }
        }
    }
}

/// Whether a live image can be a frame of the scenario's camera `expect`
/// (its width, height and encoding; bgr8 for rgb8): the image's layout
/// (`ImageView::layout`, `u_applied` given) and whether it is bgr8, else
/// why not.
pub fn accept(
    img: &ImageView<'_>,
    expect: &FrameHeader,
    u_applied: [f64; 2],
) -> Result<(FrameHeader, bool), String> {
    let (h, bgr) = img.layout(u_applied)?;
    if (h.width, h.height, h.encoding) != (expect.width, expect.height, expect.encoding) {
        return Err(format!(
            "a {} x {} {} image, not the scenario's camera's {} x {} {}",
            h.width,
            h.height,
            img.encoding,
            expect.width,
            expect.height,
            if expect.encoding == anticipate_contract::samples::ENCODING_MONO8 {
                "mono8"
            } else {
                "rgb8 (or bgr8)"
            }
        ));
    }
    Ok((h, bgr))
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 10_000_000;

    fn tick(t: u64, from: u64) -> Arrival {
        Arrival::Tick {
            tick: t,
            missed_from: from,
        }
    }

    #[test]
    fn frames_on_time_are_the_ticks_in_order_and_jitter_loses_none() {
        let mut t = Ticker::new(100.0, 0);
        assert_eq!(t.give_up(0), Err(None), "nothing is due before the first");
        let s0 = 1_700_000_000_000_000_000;
        assert_eq!(t.arrive(s0, 5), tick(0, 0));
        // Stamps a little early and a little late: still one tick apart.
        for (k, jitter) in [
            (1u64, -3_000_000i64),
            (2, 4_000_000),
            (3, 0),
            (4, -4_900_000),
        ] {
            let s = (s0 as i64 + (k * P) as i64 + jitter) as u64;
            assert_eq!(t.arrive(s, 5 + k * P), tick(k, k), "frame {k}");
        }
        // A camera faster than the rate (frames 0.6 periods apart) still
        // moves on a tick a frame.
        let s = s0 + 4 * P - 4_900_000 + 6 * P / 10;
        assert_eq!(t.arrive(s, 5 + 5 * P), tick(5, 5));
        assert_eq!(t.counts.late, 0);
        assert_eq!(t.give_up(5 + 5 * P + P), Err(Some(5 + 5 * P + 3 * P / 2)));
    }

    #[test]
    fn a_tick_without_a_frame_within_one_and_a_half_periods_is_given_up_and_its_late_frame_dropped()
    {
        let mut t = Ticker::new(100.0, 0);
        t.arrive(1000, 0);
        assert_eq!(t.give_up(3 * P / 2 - 1), Err(Some(3 * P / 2)));
        assert_eq!(t.give_up(3 * P / 2), Ok(1));
        // The next is due a period later.
        assert_eq!(t.give_up(2 * P), Err(Some(5 * P / 2)));
        assert_eq!(t.give_up(5 * P / 2), Ok(2));
        assert_eq!(t.counts.late, 2);
        // Tick 1's frame, come at last: its tick is gone; tick 3's is taken.
        assert_eq!(t.arrive(1000 + P, 5 * P / 2 + 1), Arrival::Stale);
        assert_eq!(t.arrive(1000 + 3 * P, 3 * P), tick(3, 3));
        assert_eq!((t.counts.late, t.counts.stale), (2, 1));
    }

    #[test]
    fn stamps_that_skip_ticks_miss_them_and_stamps_that_go_back_are_stale() {
        let mut t = Ticker::new(50.0, 0);
        let p = 20_000_000;
        t.arrive(0, 0);
        // A frame two periods on: tick 1 was lost by the camera.
        assert_eq!(t.arrive(2 * p, 2 * p), tick(2, 1));
        assert_eq!(t.counts.late, 1);
        assert_eq!(t.arrive(2 * p, 2 * p + 1), Arrival::Stale, "the same stamp");
        assert_eq!(t.arrive(p, 2 * p + 2), Arrival::Stale, "back");
        assert_eq!(t.tick(), Some(2));
        t.taken(None);
        t.taken(Some("encoding \"yuv422\"".into()));
        t.taken(Some("a 2 x 2 frame".into()));
        assert_eq!((t.counts.frames, t.counts.refused), (1, 2));
        assert_eq!(
            t.counts.to_string(),
            "1 frames; missed: 1 late (none within 1.5 periods), 2 refused; 2 stale frames dropped; first refusal: encoding \"yuv422\""
        );
    }

    #[test]
    fn a_camera_clock_off_the_rate_and_jitter_of_a_quarter_period_skip_and_repeat_no_tick() {
        // 29.97 Hz against rate_hz = 30 for 10,000 frames (a drift of 10
        // periods), each stamp off by up to a quarter of a period.
        let mut t = Ticker::new(30.0, 0);
        let real = 1e9 / 29.97;
        let mut x = 12345u64;
        for k in 0..10_000u64 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let jitter = ((x >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.5 * (1e9 / 30.0);
            let s = (1e12 + k as f64 * real + jitter) as u64;
            assert_eq!(t.arrive(s, k), tick(k, k), "frame {k}");
        }
        assert_eq!((t.counts.late, t.counts.stale), (0, 0));
    }

    #[test]
    fn an_image_of_another_size_or_encoding_than_the_cameras_is_refused_naming_both() {
        use crate::msgs::Image;
        let expect = FrameHeader {
            width: 4,
            height: 2,
            stride: 12,
            encoding: anticipate_contract::samples::ENCODING_RGB8,
            ..Default::default()
        };
        let img = |w: u32, h: u32, enc: &str, step: u32| Image {
            width: w,
            height: h,
            encoding: enc.into(),
            step,
            data: vec![7; (step * h) as usize],
            ..Default::default()
        };
        let Ok((h, bgr)) = accept(&img(4, 2, "bgr8", 16).view(), &expect, [1.0, 2.0]) else {
            panic!("bgr8 with padded rows refused")
        };
        assert!(bgr);
        assert_eq!((h.stride, h.u_applied), (16, [1.0, 2.0]));
        let Err(e) = accept(&img(4, 2, "mono8", 4).view(), &expect, [0.0; 2]) else {
            panic!("mono8 taken for rgb8")
        };
        assert_eq!(
            e,
            "a 4 x 2 mono8 image, not the scenario's camera's 4 x 2 rgb8 (or bgr8)"
        );
        let Err(e) = accept(&img(4, 2, "yuv422", 8).view(), &expect, [0.0; 2]) else {
            panic!("yuv422 taken")
        };
        assert!(e.contains("\"yuv422\" is not one we read"), "{e}");
        let mut short = img(4, 2, "rgb8", 12);
        short.data.pop();
        assert!(accept(&short.view(), &expect, [0.0; 2]).is_err());
    }

    #[test]
    fn a_camera_clock_that_steps_an_hour_either_way_is_ticked_by_arrival_and_counted() {
        let mut t = Ticker::new(100.0, 0);
        let hour = 3_600_000_000_000u64;
        let s0 = 10 * hour;
        t.arrive(s0, 0);
        assert_eq!(t.arrive(s0 + P, P), tick(1, 1));
        // An hour forward, a period later: the next tick, not 360,000 on.
        assert_eq!(t.arrive(s0 + hour + 2 * P, 2 * P), tick(2, 2));
        assert_eq!(t.arrive(s0 + hour + 3 * P, 3 * P), tick(3, 3));
        // Two hours back: the next tick again, and on from there.
        assert_eq!(t.arrive(s0 - hour, 4 * P), tick(4, 4));
        assert_eq!(t.arrive(s0 - hour + P, 5 * P), tick(5, 5));
        assert_eq!(
            (t.counts.stamp_steps, t.counts.late, t.counts.stale),
            (2, 0, 0)
        );
    }

    #[test]
    fn whatever_the_stamps_and_arrivals_every_tick_is_decided_once_in_order() {
        let mut x = 99u64;
        let mut next = |m: u64| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) % m.max(1)
        };
        for round in 0..200 {
            let mut t = Ticker::new(100.0, round);
            let (mut now, mut stamp) = (0u64, next(u64::MAX));
            let (mut decided, mut skipped, mut given_up) = (None::<u64>, 0u64, 0u64);
            for _ in 0..500 {
                now += next(3 * P);
                stamp = match next(10) {
                    0 => next(u64::MAX),
                    1 => stamp.saturating_sub(next(P)),
                    _ => stamp.saturating_add(next(2 * P)),
                };
                if next(4) == 0 {
                    if let Ok(k) = t.give_up(now) {
                        assert_eq!(Some(k), decided.map(|d| d + 1), "given up");
                        decided = Some(k);
                        given_up += 1;
                    }
                    continue;
                }
                if let Arrival::Tick { tick, missed_from } = t.arrive(stamp, now) {
                    match decided {
                        None => assert_eq!((tick, missed_from), (round, round)),
                        Some(d) => {
                            assert!(tick > d && missed_from == d + 1, "{tick} after {d}");
                            skipped += tick - missed_from;
                        }
                    }
                    decided = Some(tick);
                }
                assert_eq!(t.tick(), decided);
            }
            assert_eq!(t.counts.late, skipped + given_up, "round {round}");
        }
    }
}
