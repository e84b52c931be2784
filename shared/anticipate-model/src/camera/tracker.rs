//! The ball tracker: finds the ball in a frame and estimates its image-plane
//! state, what the loop perceives when the camera is on.
//!
//! **Finding.** The pixels brighter than `threshold` (for rgb8: whose red is)
//! are the ball's; its centre is their centroid weighted by how far each is
//! above the threshold, which is sub-pixel: a rim pixel weighs by how much
//! of the disc covers it. The search looks first within `search_radius_m` of
//! the position the filter predicts, then, if the ball is not there, in the
//! whole frame. The ball is *not found* when no pixel is bright enough, or
//! when a bright pixel lies on the frame's border (the ball is leaving it,
//! and the centroid of its part in view would be biased).
//!
//! **Filtering.** An alpha-beta filter on the measured centre z(k), at the
//! sampling period T: predicted p' = p + T v; residual r = z - p';
//! p = p' + alpha r; v = v + (beta / T) r. The first detection starts it at
//! rest. A frame without the ball extrapolates: p = p', v held; it is
//! counted and the state so marked.

use super::config::CameraConfig;
use super::render::to_metres;
use crate::State;
use serde::{Deserialize, Serialize};

/// How long after a frame was due the tracker gives up looking and sleeps
/// until it is notified (a late world: a stall, a miss).
pub const LOOK_PAST_NS: u64 = 400_000;

/// How many frames back `FrameClock` remembers how late each came.
pub const LATENESS_FRAMES: usize = 16;

/// When the tracker looks for its next frame, in real time: from
/// `[camera.tracker] look_ahead_us` before the frame is due until
/// `LOOK_PAST_NS` after (docs/camera.md, "Waiting for a frame").
///
/// A frame is due a period after the last one came, less how much later
/// than the most punctual of the last `LATENESS_FRAMES` it came (each one's
/// lateness: when it came, by the tracker's clock, less its `origin_ns`).
/// Only differences of origins count, never an origin itself: the world's
/// clock may be another host's (`serve ball-tracker`) and a frame's
/// transport takes its time (the bridge), and a forged origin costs at most
/// `LATENESS_FRAMES` frames without a look.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FrameClock {
    look_ahead_ns: u64,
    period_ns: u64,
    // What the clock saw is of this process's run alone (wall-clock
    // times): no checkpoint holds it, and a restored tracker looks again
    // once it has seen a frame.
    #[serde(skip)]
    due_ns: Option<u64>,
    /// How late the last frames came (ns, of any sign), the newest at
    /// `(seen - 1) % LATENESS_FRAMES`.
    #[serde(skip)]
    lateness: [i64; LATENESS_FRAMES],
    #[serde(skip)]
    seen: usize,
}

impl FrameClock {
    /// A clock of frames `period_ns` apart that looks `look_ahead_us`
    /// ahead (0: never looks).
    pub fn new(look_ahead_us: u32, period_ns: u64) -> Self {
        Self {
            look_ahead_ns: u64::from(look_ahead_us) * 1000,
            period_ns,
            ..Self::default()
        }
    }

    /// A frame published at `origin_ns` (by the world's clock) came at
    /// `now_ns` (by ours).
    pub fn saw(&mut self, origin_ns: u64, now_ns: u64) {
        let late = now_ns.wrapping_sub(origin_ns) as i64;
        self.lateness[self.seen % LATENESS_FRAMES] = late;
        self.seen += 1;
        let known = &self.lateness[..self.seen.min(LATENESS_FRAMES)];
        let best = known.iter().copied().min().unwrap_or(late);
        // This frame against the most punctual: 0 for it, more for a frame
        // whose wake-up or transport took longer.
        let behind = i128::from(late) - i128::from(best);
        self.due_ns = u64::try_from(behind)
            .ok()
            .filter(|&b| b <= self.period_ns)
            .map(|b| now_ns.saturating_add(self.period_ns - b));
    }

    /// When to start and stop looking for the next frame (CLOCK_MONOTONIC
    /// ns): none before a frame was seen, after one that came more than a
    /// period behind the most punctual (a stall, a forged origin), or with
    /// a look-ahead of 0.
    pub fn look(&self) -> Option<(u64, u64)> {
        let due = self.due_ns.filter(|_| self.look_ahead_ns > 0)?;
        Some((
            due.saturating_sub(self.look_ahead_ns),
            due.saturating_add(LOOK_PAST_NS),
        ))
    }
}

/// What the tracker makes of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// The estimated image-plane state `[vel1, vel2, pos1, pos2]` (m/s, m).
    pub x: State,
    /// Whether the ball was found in this frame (else `x` is extrapolated).
    pub found: bool,
}

/// The tracker's state between frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tracker {
    cfg: CameraConfig,
    dt: f64,
    /// Position and velocity (m, m/s) once the ball was seen.
    estimate: Option<([f64; 2], [f64; 2])>,
    lost: u64,
    /// When to look for the next frame, in real time.
    clock: FrameClock,
}

impl Tracker {
    /// A tracker of frames made with `cfg` (validated), every `dt` s.
    pub fn new(cfg: &CameraConfig, dt: f64) -> Self {
        Self {
            cfg: cfg.clone(),
            dt,
            estimate: None,
            lost: 0,
            clock: FrameClock::new(cfg.tracker.look_ahead_us, (dt * 1e9).round() as u64),
        }
    }

    /// When to look for the next frame (`FrameClock`), once one was seen.
    pub fn clock(&mut self) -> &mut FrameClock {
        &mut self.clock
    }

    /// Frames in which the ball was not found so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Tracks one frame (`cfg.frame_bytes()` long: a shorter one is read as
    /// far as it goes).
    pub fn step(&mut self, frame: &[u8]) -> Track {
        let t = &self.cfg.tracker;
        let predicted = self
            .estimate
            .map(|(p, v)| [p[0] + self.dt * v[0], p[1] + self.dt * v[1]]);
        let near = predicted.map(|p| {
            let c = super::render::to_pixels(&self.cfg, p);
            let r = t.search_radius_m / self.cfg.metres_per_pixel + self.cfg.ball_radius_px();
            [c[0] - r, c[0] + r, c[1] - r, c[1] + r]
        });
        let whole = [
            0.0,
            f64::from(self.cfg.width),
            0.0,
            f64::from(self.cfg.height),
        ];
        // A ball cut by the window's edge is looked for in the whole frame.
        let seen = near
            .and_then(|w| self.centroid(frame, w))
            .filter(|c| !c.cut)
            .or_else(|| self.centroid(frame, whole))
            .and_then(|c| c.inside.then_some(c.centre));
        let (a, b, dt) = (t.alpha, t.beta, self.dt);
        // A ball found far from the prediction (after a loss) restarts the
        // filter there, at rest.
        let near_prediction =
            |z: [f64; 2], pp: [f64; 2]| (z[0] - pp[0]).hypot(z[1] - pp[1]) <= t.search_radius_m;
        let (p, v, found) = match (seen, self.estimate, predicted) {
            (Some(z), Some((_, v)), Some(pp)) if near_prediction(z, pp) => {
                let r = [z[0] - pp[0], z[1] - pp[1]];
                let p = [pp[0] + a * r[0], pp[1] + a * r[1]];
                let v = [v[0] + b / dt * r[0], v[1] + b / dt * r[1]];
                (p, v, true)
            }
            (Some(z), _, _) => (z, [0.0, 0.0], true),
            (None, Some((_, v)), Some(pp)) => (pp, v, false),
            (None, _, _) => ([0.0, 0.0], [0.0, 0.0], false),
        };
        if found || self.estimate.is_some() {
            self.estimate = Some((p, v));
        }
        if !found {
            self.lost += 1;
        }
        Track {
            x: State::new(v[0], v[1], p[0], p[1]),
            found,
        }
    }

    /// The ball within the window `[u0, u1, v0, v1]` (pixel coordinates,
    /// clipped to the frame), or `None` when no pixel there is bright.
    /// The bright pixels give its box and a rough centre (their mean); the
    /// centre is the centroid of the pixels within a radius and a pixel of
    /// the rough centre, each weighed by its grey above the local
    /// background (the mean of the outer ring of the box grown by two
    /// pixels): a rim pixel by how much of it the ball covers.
    fn centroid(&self, frame: &[u8], w: [f64; 4]) -> Option<Centroid> {
        let (width, height) = (self.cfg.width as usize, self.cfg.height as usize);
        let clip = |lo: f64, hi: f64, n: usize| {
            let lo = lo.floor().clamp(0.0, n as f64) as usize;
            (lo, (hi.ceil().clamp(0.0, n as f64) as usize).max(lo))
        };
        let (i0, i1) = clip(w[0], w[1], width);
        let (j0, j1) = clip(w[2], w[3], height);
        let grey = |i: usize, j: usize| {
            let at = j * self.cfg.stride() + i * self.cfg.encoding.channels();
            f64::from(frame.get(at).copied().unwrap_or(0))
        };
        let threshold = f64::from(self.cfg.tracker.threshold);
        // The bright pixels' box and their mean position.
        let mut bx: Option<[usize; 4]> = None;
        let (mut n_bright, mut mu, mut mv) = (0.0, 0.0, 0.0);
        for j in j0..j1 {
            for i in i0..i1 {
                if grey(i, j) > threshold {
                    let b = bx.get_or_insert([i, i, j, j]);
                    *b = [b[0].min(i), b[1].max(i), b[2].min(j), b[3].max(j)];
                    n_bright += 1.0;
                    mu += i as f64 + 0.5;
                    mv += j as f64 + 0.5;
                }
            }
        }
        let [bi0, bi1, bj0, bj1] = bx?;
        let rough = [mu / n_bright, mv / n_bright];
        let inside = bi0 > 0 && bj0 > 0 && bi1 + 1 < width && bj1 + 1 < height;
        let cut = bi0 == i0 || bj0 == j0 || bi1 + 1 == i1 || bj1 + 1 == j1;
        let (gi0, gi1) = (bi0.saturating_sub(2), (bi1 + 3).min(width));
        let (gj0, gj1) = (bj0.saturating_sub(2), (bj1 + 3).min(height));
        let ring = |i: usize, j: usize| i == gi0 || j == gj0 || i + 1 == gi1 || j + 1 == gj1;
        let (mut sum, mut n) = (0.0, 0.0);
        for j in gj0..gj1 {
            for i in (gi0..gi1).filter(|&i| ring(i, j)) {
                sum += grey(i, j);
                n += 1.0;
            }
        }
        let background = sum / n;
        // Only the pixels the disc may cover (around the bright pixels'
        // mean) weigh: the background beyond it would pull the centre.
        let reach = self.cfg.ball_radius_px() + 1.0;
        let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
        for j in gj0..gj1 {
            let dv = j as f64 + 0.5 - rough[1];
            for i in gi0..gi1 {
                let du = i as f64 + 0.5 - rough[0];
                if du * du + dv * dv > reach * reach {
                    continue;
                }
                let wgt = grey(i, j) - background;
                sw += wgt;
                su += wgt * (i as f64 + 0.5);
                sv += wgt * (j as f64 + 0.5);
            }
        }
        (sw > 0.0).then(|| Centroid {
            centre: to_metres(&self.cfg, [su / sw, sv / sw]),
            inside,
            cut,
        })
    }
}

struct Centroid {
    /// The centre, m.
    centre: [f64; 2],
    /// No bright pixel on the frame's border.
    inside: bool,
    /// A bright pixel on the window's border.
    cut: bool,
}
