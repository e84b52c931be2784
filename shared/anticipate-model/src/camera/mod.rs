//! The camera of the report's title, when the scenario has `[camera]`: what
//! it sees of the ball (a frame of pixels rendered from the image position
//! x = v - c of eq. 18) and the tracker that finds the ball in it again, so
//! that the loop perceives the drive through pixels. Pure: a frame is a
//! byte slice its caller owns (the world's loaned sample, or `simulate`'s
//! one buffer), rendered and read in place.

mod config;
mod render;
mod tracker;

pub use config::{Background, CameraConfig, Encoding, MAX_FRAME_BYTES, MAX_SIDE, TrackerConfig};
pub use render::{BALL_GREY, BALL_RGB, PLAIN_GREY, Renderer, TEXTURE_GREYS, to_metres, to_pixels};
pub use tracker::{FrameClock, LATENESS_FRAMES, LOOK_PAST_NS, Track, Tracker};

/// What the tracker made of the frames, tick by tick: the counts of
/// summary.json's `camera`, summed in tick order by `simulate` and by the
/// launcher alike (so that the two agree to the bit).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CameraTally {
    frames: u64,
    not_found: u64,
    sum_sq: f64,
    max_err: f64,
    losses: u64,
    reacquisitions: u64,
    /// Frames since the ball was last found, while it is lost.
    lost_run: u64,
    longest_loss: u64,
}

impl CameraTally {
    /// One frame's measured position `measured` (pos1, pos2 of its state)
    /// against the true image position `x`, and whether the ball was found.
    /// Without ground truth (`x` NaN) only the frame and whether the ball
    /// was found count.
    pub fn add(&mut self, measured: &crate::State, x: &crate::State, found: bool) {
        self.frames += 1;
        self.not_found += u64::from(!found);
        match (found, self.lost_run) {
            (false, 0) => self.losses += 1,
            (true, n) if n > 0 => self.reacquisitions += 1,
            _ => {}
        }
        self.lost_run = if found { 0 } else { self.lost_run + 1 };
        self.longest_loss = self.longest_loss.max(self.lost_run);
        if x[2].is_nan() {
            self.max_err = f64::NAN;
            return;
        }
        let err = (measured[2] - x[2]).hypot(measured[3] - x[3]);
        self.sum_sq += err * err;
        self.max_err = self.max_err.max(err);
    }

    /// The counts so far.
    pub fn counts(&self) -> crate::output::CameraCounts {
        crate::output::CameraCounts {
            frames: self.frames,
            ball_not_found: self.not_found,
            // NaN (no truth) once a frame had none.
            position_error_rms_m: match self.max_err.is_nan() {
                true => f64::NAN,
                false => (self.sum_sq / self.frames.max(1) as f64).sqrt(),
            },
            position_error_max_m: self.max_err,
            losses: self.losses,
            reacquisitions: self.reacquisitions,
            longest_loss_frames: self.longest_loss,
        }
    }
}

/// The camera in the in-process loop: one frame buffer, rendered and
/// tracked each tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    renderer: Renderer,
    frame: Vec<u8>,
    tracker: Tracker,
    tally: CameraTally,
}

impl Camera {
    /// The camera of a validated `[camera]`, tracking every `dt` s.
    pub fn new(cfg: &CameraConfig, dt: f64) -> Self {
        Self {
            renderer: Renderer::new(cfg),
            frame: vec![0; cfg.frame_bytes()],
            tracker: Tracker::new(cfg, dt),
            tally: CameraTally::default(),
        }
    }

    /// Renders tick `tick` (the drive state `x`, the camera state `c`) and
    /// tracks it.
    pub fn see(&mut self, tick: u64, x: &crate::State, c: &crate::State) -> Track {
        self.renderer
            .render([x[2], x[3]], [c[2], c[3]], tick, &mut self.frame);
        let track = self.tracker.step(&self.frame);
        self.tally.add(&track.x, x, track.found);
        track
    }

    /// What the tracker made of the frames so far.
    pub fn counts(&self) -> crate::output::CameraCounts {
        self.tally.counts()
    }

    /// The last frame rendered.
    pub fn frame(&self) -> &[u8] {
        &self.frame
    }
}

#[cfg(test)]
mod tests;
