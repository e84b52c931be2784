//! The scenario schema (TOML): a public contract, documented in docs/guide.md.
//! Loading validates every value and names the file, the key and the value of
//! the first one that is wrong. Depends on nothing but serde and toml.

use crate::{Ramp, Segment, SegmentEnd};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// The report's experiment as docs/report.md fixes it (`deploy/scenarios/paper.toml`).
pub const PAPER_TOML: &str = include_str!("../../../deploy/scenarios/paper.toml");

/// The longest perception delay, in ticks (1,000 s at 100 Hz): every
/// reader's buffer grows with it (`reference::lockstep_window`), so a delay
/// from a file or a peer is bounded before any buffer is made of it.
pub const MAX_DELAY_TICKS: u64 = 100_000;

/// A whole scenario. Every key is optional; an absent key takes the default
/// shown, which together make the report's experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
#[derive(Default)]
pub struct Scenario {
    /// `[time]`.
    pub time: TimeConfig,
    /// `[world]`.
    pub world: WorldConfig,
    /// `[perception]`.
    pub perception: PerceptionConfig,
    /// `[response]`.
    pub response: ResponseConfig,
    /// `[controller]`.
    pub controller: ControllerConfig,
    /// `[detector]`.
    pub detector: DetectorConfig,
    /// `[camera]`: absent (default), the loop perceives the drive's state;
    /// present, it sees the ball through a camera's frames and a tracker.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<crate::camera::CameraConfig>,
    /// `[source]`: absent (default), `world-simulator` simulates the
    /// world and renders the camera's frames; present, the frames come from
    /// outside (a rosbag2 recording, or a live ROS 2 camera) and the run has
    /// no ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<SourceConfig>,
}

mod controller;
mod source;
pub use controller::ControllerConfig;
pub use source::{ROS_NAME_RULE, SourceConfig, is_ros_name};

/// `[time]`: the sampling clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeConfig {
    /// Sampling rate, Hz, > 0 (default 100).
    pub rate_hz: f64,
    /// Length of the run, s, > 0 (default 100); ticks = round(duration_s * rate_hz).
    pub duration_s: f64,
}

/// `[world]`: the drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Gravity, m/s^2, > 0 (default 9.81).
    pub g: f64,
    /// The planes in the order the ball meets them (at least one).
    pub segments: Vec<SegmentConfig>,
}

/// One plane. Every plane but the last needs exactly one of `duration_s` and
/// `length_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    /// Slope, degrees, in (-90, 90).
    pub slope_deg: f64,
    /// Time on this plane, s, > 0 (rounded to whole ticks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Horizontal distance travelled on this plane, m, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_m: Option<f64>,
}

/// `[perception]`: the sensing channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionConfig {
    /// Perception delay d, ticks, 1 <= d < ticks (default 65, tau = 0.65 s).
    pub delay_ticks: u64,
    /// Std of Gaussian noise added to every perceived component, m or m/s, >= 0 (default 0).
    pub noise_std: f64,
    /// Seed of the noise (default 1).
    pub seed: u64,
}

/// `[response]`: the two responses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResponseConfig {
    /// Anticipating coupling gain k, 1/s, finite (default 1).
    pub coupling_k: f64,
    /// Learning rate gamma of Chen's rule, > 0 (default 1).
    pub learning_rate: f64,
}

/// `[detector]`: the event detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// Window of past V values, s; at least 2 samples (default 10).
    pub window_s: f64,
    /// Threshold (default 3), > 0: b_event on |b| for `paper`; h for
    /// `cusum`; lambda for `page-hinkley`; -log10(1 - P) for `bocpd`;
    /// unused by `chi2`.
    pub threshold: f64,
    /// Which detector: `paper` (default), `peak-ratio`, `smooth-peak-ratio`,
    /// `chi2`, `cusum`, `page-hinkley` or `bocpd`.
    pub method: crate::detect::Method,
    /// False alarms per hour `peak-ratio` and `chi2` keep to, > 0 (default 1);
    /// `smooth-peak-ratio`'s setting, to be calibrated (docs/detection.md).
    pub false_alarms_per_hour: f64,
    /// s after an event in which no other is reported, >= 0 (default 1; not for `paper`).
    pub refractory_s: f64,
    /// The peak-ratios: s of past V whose maximum V is compared with, ending
    /// 0.3 s before the tick; at least 4 samples (default 4). Keep it longer than the
    /// learning transient's half-period pi / sqrt(learning_rate - 1/4)
    /// (3.6 s at the default learning rate).
    pub hold_s: f64,
}

impl Default for TimeConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            duration_s: 100.0,
        }
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        let plane = |slope_deg, duration_s| SegmentConfig {
            slope_deg,
            duration_s,
            length_m: None,
        };
        Self {
            g: 9.81,
            segments: vec![
                plane(15.0, Some(33.0)),
                plane(30.0, Some(33.0)),
                plane(15.0, None),
            ],
        }
    }
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        Self {
            delay_ticks: 65,
            noise_std: 0.0,
            seed: 1,
        }
    }
}

impl Default for ResponseConfig {
    fn default() -> Self {
        Self {
            coupling_k: 1.0,
            learning_rate: 1.0,
        }
    }
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            window_s: 10.0,
            threshold: 3.0,
            method: crate::detect::Method::Paper,
            false_alarms_per_hour: 1.0,
            refractory_s: 1.0,
            hold_s: 4.0,
        }
    }
}

/// Why a scenario could not be loaded.
#[derive(Debug)]
pub enum ScenarioError {
    /// The file could not be read.
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The text is not TOML.
    Syntax {
        /// Where the text came from.
        origin: String,
        /// 1-based line of the error.
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// A key is unknown, or its value has the wrong type.
    Schema {
        /// Where the text came from.
        origin: String,
        /// Dotted path of the key, e.g. `time.rate_hz`.
        key: String,
        /// The offending value as written, when there is one.
        value: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// A value has the right type but makes no sense.
    Invalid {
        /// Where the text came from.
        origin: String,
        /// Dotted path of the key.
        key: String,
        /// The offending value.
        value: String,
        /// What it must be instead.
        message: String,
    },
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Read { path, source } => {
                write!(f, "cannot read scenario {}: {source}", path.display())
            }
            Self::Syntax {
                origin,
                line,
                message,
            } => {
                write!(
                    f,
                    "scenario {origin}: line {line}: not valid TOML: {message}"
                )
            }
            Self::Schema {
                origin,
                key,
                value: Some(v),
                message,
            } => {
                write!(f, "scenario {origin}: key `{key}` = {v}: {message}")
            }
            Self::Schema {
                origin,
                key,
                value: None,
                message,
            } => write!(f, "scenario {origin}: key `{key}`: {message}"),
            Self::Invalid {
                origin,
                key,
                value,
                message,
            } => {
                write!(f, "scenario {origin}: key `{key}` = {value}: {message}")
            }
        }
    }
}

/// No `source()`: `Display` already says the operating system's reason,
/// and a chain printed whole (`{:#}`) would say it twice.
impl std::error::Error for ScenarioError {}

/// The checks of `Scenario::validate`, each naming the key and the value
/// of the scenario called `origin`.
pub(crate) struct Check<'a> {
    origin: &'a str,
}

impl Check<'_> {
    pub(crate) fn bad(&self, key: &str, value: String, message: &str) -> ScenarioError {
        ScenarioError::Invalid {
            origin: self.origin.to_owned(),
            key: key.to_owned(),
            value,
            message: message.to_owned(),
        }
    }

    pub(crate) fn positive(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if !v.is_finite() {
            Err(self.bad(key, fmt_f64(v), "must be a finite number"))
        } else if v <= 0.0 {
            Err(self.bad(key, fmt_f64(v), "must be greater than 0"))
        } else {
            Ok(())
        }
    }

    pub(crate) fn finite(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(self.bad(key, fmt_f64(v), "must be a finite number"))
        }
    }
}

impl Scenario {
    /// The built-in default: the report's experiment.
    pub fn paper() -> Self {
        // The embedded file is tested to parse (`the_built_in_paper_scenario_is_the_default`).
        Self::from_toml_str(PAPER_TOML, "built-in paper.toml").unwrap_or_default()
    }

    /// The scenario of a `--scenario FILE` option: the file's, or the built-in one.
    pub fn load_or_paper(path: Option<&Path>) -> Result<Self, ScenarioError> {
        path.map_or_else(|| Ok(Self::paper()), Self::load)
    }

    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let value: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ScenarioError::Syntax {
                    origin: origin.to_owned(),
                    line: e.span().map_or(1, |s| {
                        1 + text[..s.start.min(text.len())].matches('\n').count()
                    }),
                    message: e.message().trim().replace('\n', " "),
                })?;
        let root = toml::Value::Table(value);
        let scenario: Scenario = serde_path_to_error::deserialize(root.clone()).map_err(|e| {
            let key = e.path().to_string();
            let message = e.inner().to_string().trim().replace('\n', " ");
            let value = lookup(&root, &key).map(|v| v.to_string());
            ScenarioError::Schema {
                origin: origin.to_owned(),
                key,
                value,
                message,
            }
        })?;
        scenario.validate(origin)?;
        Ok(scenario)
    }

    /// Checks every value; the first wrong one is returned.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let c = Check { origin };
        c.positive("time.rate_hz", self.time.rate_hz)?;
        c.positive("time.duration_s", self.time.duration_s)?;
        let ticks = self.time.duration_s * self.time.rate_hz;
        if ticks.round() < 1.0 || ticks > 1e12 {
            return Err(c.bad(
                "time.duration_s",
                fmt_f64(self.time.duration_s),
                "must make between 1 and 1e12 ticks",
            ));
        }
        self.validate_world(&c)?;
        let d = self.perception.delay_ticks;
        if d < 1 || d >= self.ticks() || d > MAX_DELAY_TICKS {
            return Err(c.bad(
                "perception.delay_ticks",
                d.to_string(),
                &format!(
                    "must be at least 1, less than the {} ticks of the run and at most {MAX_DELAY_TICKS}",
                    self.ticks()
                ),
            ));
        }
        c.finite("perception.noise_std", self.perception.noise_std)?;
        if self.perception.noise_std < 0.0 {
            return Err(c.bad(
                "perception.noise_std",
                fmt_f64(self.perception.noise_std),
                "must be 0 or more",
            ));
        }
        c.finite("response.coupling_k", self.response.coupling_k)?;
        c.positive("response.learning_rate", self.response.learning_rate)?;
        self.controller.validate(&c)?;
        c.positive("detector.window_s", self.detector.window_s)?;
        if (self.detector.window_s * self.time.rate_hz).round() < 2.0 {
            return Err(c.bad(
                "detector.window_s",
                fmt_f64(self.detector.window_s),
                "must span at least 2 samples",
            ));
        }
        c.positive("detector.threshold", self.detector.threshold)?;
        c.positive(
            "detector.false_alarms_per_hour",
            self.detector.false_alarms_per_hour,
        )?;
        c.finite("detector.refractory_s", self.detector.refractory_s)?;
        if self.detector.refractory_s < 0.0 {
            return Err(c.bad(
                "detector.refractory_s",
                fmt_f64(self.detector.refractory_s),
                "must be 0 or more",
            ));
        }
        c.positive("detector.hold_s", self.detector.hold_s)?;
        if (self.detector.hold_s * self.time.rate_hz).round()
            < crate::detect::peak_ratio::MIN_HOLD as f64
        {
            return Err(c.bad(
                "detector.hold_s",
                fmt_f64(self.detector.hold_s),
                "must span at least 4 samples",
            ));
        }
        match &self.camera {
            Some(cam) => cam.validate(&c)?,
            None => {
                if let Some(src) = &self.source {
                    return Err(c.bad(
                        "source",
                        format!("{:?}", src.camera_topic),
                        "needs a [camera] (its metres a pixel and its tracker)",
                    ));
                }
            }
        }
        if let Some(src) = &self.source {
            for (key, t) in [
                ("source.camera_topic", Some(&src.camera_topic)),
                ("source.control_topic", src.control_topic.as_ref()),
            ] {
                if let Some(t) = t
                    && !is_ros_name(t)
                {
                    return Err(c.bad(key, format!("{t:?}"), ROS_NAME_RULE));
                }
            }
            if src.control_topic.as_ref() == Some(&src.camera_topic) {
                return Err(c.bad(
                    "source.control_topic",
                    format!("{:?}", src.camera_topic),
                    "must not be the camera's topic (an image topic and a control topic are of two types)",
                ));
            }
        }
        Ok(())
    }

    /// The world's values: gravity and every plane.
    fn validate_world(&self, c: &Check<'_>) -> Result<(), ScenarioError> {
        c.positive("world.g", self.world.g)?;
        if self.world.segments.is_empty() {
            return Err(c.bad("world.segments", "[]".into(), "needs at least one plane"));
        }
        let last = self.world.segments.len() - 1;
        for (i, s) in self.world.segments.iter().enumerate() {
            let key = |k: &str| format!("world.segments[{i}].{k}");
            c.finite(&key("slope_deg"), s.slope_deg)?;
            if s.slope_deg.abs() >= 90.0 {
                return Err(c.bad(
                    &key("slope_deg"),
                    fmt_f64(s.slope_deg),
                    "must be strictly between -90 and 90",
                ));
            }
            match (s.duration_s, s.length_m) {
                (Some(_), Some(_)) => {
                    return Err(c.bad(
                        &key("length_m"),
                        "both duration_s and length_m".into(),
                        "give only one of them",
                    ));
                }
                (None, None) if i < last => {
                    return Err(c.bad(
                        &key("duration_s"),
                        "missing".into(),
                        "every plane but the last needs duration_s or length_m",
                    ));
                }
                (Some(d), None) => {
                    c.positive(&key("duration_s"), d)?;
                    if (d * self.time.rate_hz).round() < 1.0 {
                        return Err(c.bad(
                            &key("duration_s"),
                            fmt_f64(d),
                            "must last at least one tick",
                        ));
                    }
                }
                (None, Some(l)) => c.positive(&key("length_m"), l)?,
                (None, None) => {}
            }
        }
        Ok(())
    }

    /// The sampling period T, s.
    pub fn dt(&self) -> f64 {
        1.0 / self.time.rate_hz
    }

    /// The sampling period in whole nanoseconds (the real-time schedule's step).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.time.rate_hz).round() as u64
    }

    /// The number of ticks of the run, round(duration_s * rate_hz).
    pub fn ticks(&self) -> u64 {
        // Validated to lie in [1, 1e12], so the cast is exact.
        (self.time.duration_s * self.time.rate_hz).round() as u64
    }

    /// The detector's window W in samples.
    pub fn window_samples(&self) -> usize {
        (self.detector.window_s * self.time.rate_hz).round() as usize
    }

    /// The detector's parameters.
    pub fn detector_params(&self) -> crate::detect::DetectorParams {
        crate::detect::DetectorParams {
            method: self.detector.method,
            window: self.window_samples(),
            threshold: self.detector.threshold,
            false_alarms_per_hour: self.detector.false_alarms_per_hour,
            refractory_ticks: (self.detector.refractory_s * self.time.rate_hz).round() as u64,
            rate_hz: self.time.rate_hz,
            hold: (self.detector.hold_s * self.time.rate_hz).round() as usize,
            v_min: self
                .camera
                .as_ref()
                .map_or(0.0, |c| 10.0 * c.resolution_v(1.0 / self.time.rate_hz)),
        }
    }

    /// The planes with theta precomputed, for the world.
    pub fn segments(&self) -> Vec<Segment> {
        let last = self.world.segments.len().saturating_sub(1);
        self.world
            .segments
            .iter()
            .enumerate()
            .map(|(i, s)| Segment {
                theta: Ramp::theta(self.world.g, s.slope_deg.to_radians()),
                end: match (s.duration_s, s.length_m) {
                    _ if i == last => SegmentEnd::Never,
                    (Some(d), _) => SegmentEnd::Ticks((d * self.time.rate_hz).round() as u64),
                    (None, Some(l)) => SegmentEnd::Length(l),
                    (None, None) => SegmentEnd::Never,
                },
            })
            .collect()
    }

    /// The scenario as TOML text (every key explicit), e.g. for services that
    /// receive it from the launcher.
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers, bools and arrays cannot fail.
        toml::to_string(self).unwrap_or_default()
    }
}

fn lookup<'a>(root: &'a toml::Value, dotted: &str) -> Option<&'a toml::Value> {
    let mut v = root;
    for part in dotted.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        v = v.get(name)?;
        if let Some(i) = index {
            v = v.get(i)?;
        }
    }
    Some(v)
}

fn fmt_f64(v: f64) -> String {
    format!("{v:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_paper_scenario_is_the_default() {
        let s = Scenario::from_toml_str(PAPER_TOML, "paper.toml").map_err(|e| e.to_string());
        assert_eq!(s, Ok(Scenario::default()));
        assert_eq!(Scenario::default().ticks(), 10_000);
        assert_eq!(Scenario::default().window_samples(), 1000);
    }

    #[test]
    fn an_empty_file_is_the_paper_scenario() {
        assert_eq!(
            Scenario::from_toml_str("", "x").ok(),
            Some(Scenario::default())
        );
    }

    #[test]
    fn scenario_roundtrips_through_its_toml_text() {
        let s = Scenario::default();
        assert_eq!(
            Scenario::from_toml_str(&s.to_toml_string(), "x").ok(),
            Some(s)
        );
    }
}
