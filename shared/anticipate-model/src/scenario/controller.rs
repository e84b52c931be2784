//! `[controller]`: the camera's PD controller, the camera's limits and what
//! it does when the ball is lost (docs/camera.md, "Losing the ball").

use super::{Check, ScenarioError};
use serde::{Deserialize, Serialize};

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Proportional gain kp, 1/s^2, finite (default 1).
    pub kp: f64,
    /// Derivative gain kd, 1/s, finite (default 2).
    pub kd: f64,
    /// Feed the controller the anticipated y (true, default) or the adaptive y* (false).
    pub anticipation: bool,
    /// The camera's largest acceleration on each axis, m/s^2, > 0 (default:
    /// none). The controller never commands more.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_accel_m_s2: Option<f64>,
    /// The camera's largest speed on each axis, m/s, > 0 (default: none).
    /// The controller never commands more, by its own account of the
    /// velocity its commands gave the camera.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_speed_m_s: Option<f64>,
    /// With a camera: how long the controller holds the camera once it knows
    /// the ball is lost, before it searches, s, >= 0 (default 0.3).
    pub hold_s: f64,
    /// With a camera: how fast the search's aim point moves along its
    /// spiral around where the ball is believed to be, m/s, > 0 (default: a
    /// quarter of the frame's smaller side in the time the loop takes to
    /// know that it found the ball, the perception delay and the tracker's
    /// settling, so that the frame is still on the ball then).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub search_speed_m_s: Option<f64>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kp: 1.0,
            kd: 2.0,
            anticipation: true,
            max_accel_m_s2: None,
            max_speed_m_s: None,
            hold_s: 0.3,
            search_speed_m_s: None,
        }
    }
}

impl ControllerConfig {
    pub(super) fn validate(&self, c: &Check<'_>) -> Result<(), ScenarioError> {
        c.finite("controller.kp", self.kp)?;
        c.finite("controller.kd", self.kd)?;
        if let Some(a) = self.max_accel_m_s2 {
            c.positive("controller.max_accel_m_s2", a)?;
        }
        if let Some(v) = self.max_speed_m_s {
            c.positive("controller.max_speed_m_s", v)?;
        }
        c.finite("controller.hold_s", self.hold_s)?;
        if self.hold_s < 0.0 {
            return Err(c.bad(
                "controller.hold_s",
                super::fmt_f64(self.hold_s),
                "must be 0 or more",
            ));
        }
        match self.search_speed_m_s {
            Some(v) => c.positive("controller.search_speed_m_s", v),
            None => Ok(()),
        }
    }
}
