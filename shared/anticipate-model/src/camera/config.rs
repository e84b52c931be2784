//! `[camera]` of the scenario: the frame, what is in it, and the tracker's
//! parameters. Absent, nothing is rendered and the loop perceives the
//! drive's state itself (the report's experiment as printed).

use crate::scenario::{Check, ScenarioError};
use serde::{Deserialize, Serialize};

/// The largest side of a frame, pixels.
pub const MAX_SIDE: u32 = 8192;
/// The largest frame, bytes (64 MiB).
pub const MAX_FRAME_BYTES: u64 = 64 << 20;

/// How a pixel is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// One byte of grey a pixel (default).
    #[default]
    Mono8,
    /// Three bytes a pixel, red, green, blue.
    Rgb8,
}

impl Encoding {
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        match self {
            Self::Mono8 => 1,
            Self::Rgb8 => 3,
        }
    }

    /// The name in the scenario and in the ROS/Foxglove convention.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mono8 => "mono8",
            Self::Rgb8 => "rgb8",
        }
    }
}

/// What lies behind the ball.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    /// One grey (default).
    #[default]
    Plain,
    /// Squares of seeded greys fixed to the world: they move through the
    /// image as the camera pans.
    Texture,
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Frame width, pixels, 1 to 8192 (default 640).
    pub width: u32,
    /// Frame height, pixels, 1 to 8192 (default 480).
    pub height: u32,
    /// `mono8` (default) or `rgb8`.
    pub encoding: Encoding,
    /// Image-plane metres a pixel spans, > 0 (default 0.03: a 640 x 480
    /// frame spans 19.2 m x 14.4 m, and the report's run, whose ball
    /// reaches 5.93 m from the centre, stays in it).
    pub metres_per_pixel: f64,
    /// The ball's radius, m, at least one pixel (default 0.15: 5 pixels).
    pub ball_radius_m: f64,
    /// `plain` (default) or `texture`.
    pub background: Background,
    /// Standard deviation of the sensor noise added to every pixel, grey
    /// levels, 0 to 64 (default 2).
    pub noise: f64,
    /// Seed of the noise and of the texture (default 1).
    pub seed: u64,
    /// `[camera.tracker]`.
    pub tracker: TrackerConfig,
}

/// `[camera.tracker]`: the ball tracker (`camera::Tracker`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Grey level above which a pixel belongs to the ball, 1 to 254
    /// (default 160: the backgrounds are at most 96, the ball 224).
    pub threshold: u8,
    /// The alpha-beta filter's position gain, in (0, 1] (default 0.5).
    pub alpha: f64,
    /// The alpha-beta filter's velocity gain, in (0, 2) (default 0.1).
    pub beta: f64,
    /// How far from the predicted position the ball is looked for first,
    /// m, > 0 (default 1); the whole frame when it is not found there.
    pub search_radius_m: f64,
    /// Real time only: how long before a frame is due the tracker starts
    /// looking for it without sleeping, µs, 0 to 1000 (default 100: a
    /// wake-up on this VM takes 45 to 75 µs, docs/benchmarks-history.md); 0:
    /// it sleeps until the frame's notification wakes it (a wake-up more on
    /// the control loop's path, no look).
    pub look_ahead_us: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            encoding: Encoding::Mono8,
            metres_per_pixel: 0.03,
            ball_radius_m: 0.15,
            background: Background::Plain,
            noise: 2.0,
            seed: 1,
            tracker: TrackerConfig::default(),
        }
    }
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            threshold: 160,
            alpha: 0.5,
            beta: 0.1,
            search_radius_m: 1.0,
            look_ahead_us: 100,
        }
    }
}

/// The tracker's resolution, pixels, below which its error says nothing of
/// the drive: on noise-free frames the centroid's error from the pixels'
/// edges stays within a sixth of this (the largest V of a 450 s
/// change-free run at noise 0 is 1.5e-7, the V of this resolution 9.1e-6
/// at the defaults), and at 2 grey levels of noise its RMS is twice this.
pub const RESOLUTION_PX: f64 = 0.01;

impl CameraConfig {
    /// The prediction error V of a tracker off by `RESOLUTION_PX` in
    /// position on each axis and, through its filter's velocity gain beta
    /// at the period `dt`, by beta / dt times that in velocity:
    /// (r m/px)^2 (1 + (beta / dt)^2).
    pub fn resolution_v(&self, dt: f64) -> f64 {
        let r = RESOLUTION_PX * self.metres_per_pixel;
        r * r * (1.0 + (self.tracker.beta / dt).powi(2))
    }

    /// Bytes a row of pixels takes (no padding).
    pub fn stride(&self) -> usize {
        self.width as usize * self.encoding.channels()
    }

    /// Bytes a frame takes.
    pub fn frame_bytes(&self) -> usize {
        self.stride() * self.height as usize
    }

    /// The ball's radius in pixels.
    pub fn ball_radius_px(&self) -> f64 {
        self.ball_radius_m / self.metres_per_pixel
    }

    /// Checks every value, naming the first wrong one.
    pub(crate) fn validate(&self, c: &Check<'_>) -> Result<(), ScenarioError> {
        for (key, v) in [("camera.width", self.width), ("camera.height", self.height)] {
            if v == 0 || v > MAX_SIDE {
                return Err(c.bad(key, v.to_string(), "must be 1 to 8192 pixels"));
            }
        }
        let bytes = self.frame_bytes() as u64;
        if bytes > MAX_FRAME_BYTES {
            return Err(c.bad(
                "camera.width",
                self.width.to_string(),
                &format!(
                    "makes a frame of {bytes} bytes with camera.height = {} and camera.encoding = \"{}\": at most 64 MiB",
                    self.height,
                    self.encoding.name()
                ),
            ));
        }
        c.positive("camera.metres_per_pixel", self.metres_per_pixel)?;
        c.positive("camera.ball_radius_m", self.ball_radius_m)?;
        if self.ball_radius_px() < 1.0 {
            return Err(c.bad(
                "camera.ball_radius_m",
                format!("{:?}", self.ball_radius_m),
                &format!(
                    "is smaller than a pixel (camera.metres_per_pixel = {:?})",
                    self.metres_per_pixel
                ),
            ));
        }
        c.finite("camera.noise", self.noise)?;
        if !(0.0..=64.0).contains(&self.noise) {
            return Err(c.bad(
                "camera.noise",
                format!("{:?}", self.noise),
                "must be 0 to 64 grey levels",
            ));
        }
        self.tracker.validate(c)
    }
}

impl TrackerConfig {
    /// How many frames the alpha-beta filter takes, restarted at rest on a
    /// ball found again, to bring its error down a thousandfold: ln 1e-3
    /// over the log of its error dynamics' largest root (z^2 - (2 - alpha -
    /// beta) z + (1 - alpha)), at least 1 (20 at the defaults). After a loss
    /// longer than this, the loop does not take what it says for a
    /// measurement until then (`CheckedPerception::settling`).
    pub fn settle_ticks(&self) -> u64 {
        let (a, b) = (self.alpha, self.beta);
        let (p, q) = (2.0 - a - b, 1.0 - a);
        let disc = p * p - 4.0 * q;
        let rho = match disc < 0.0 {
            true => q.sqrt(),
            false => (p.abs() + disc.sqrt()) / 2.0,
        };
        match rho > 0.0 && rho < 1.0 {
            true => ((1e-3f64).ln() / rho.ln()).ceil().clamp(1.0, 1000.0) as u64,
            false => 1,
        }
    }

    fn validate(&self, c: &Check<'_>) -> Result<(), ScenarioError> {
        if self.threshold == 0 || self.threshold == 255 {
            return Err(c.bad(
                "camera.tracker.threshold",
                self.threshold.to_string(),
                "must be 1 to 254",
            ));
        }
        c.positive("camera.tracker.alpha", self.alpha)?;
        if self.alpha > 1.0 {
            return Err(c.bad(
                "camera.tracker.alpha",
                format!("{:?}", self.alpha),
                "must be at most 1",
            ));
        }
        c.positive("camera.tracker.beta", self.beta)?;
        if self.beta >= 2.0 {
            return Err(c.bad(
                "camera.tracker.beta",
                format!("{:?}", self.beta),
                "must be less than 2 (the filter is unstable beyond)",
            ));
        }
        if self.look_ahead_us > 1000 {
            return Err(c.bad(
                "camera.tracker.look_ahead_us",
                self.look_ahead_us.to_string(),
                "must be 0 to 1000 microseconds",
            ));
        }
        c.positive("camera.tracker.search_radius_m", self.search_radius_m)
    }
}
