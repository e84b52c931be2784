//! The run's facts as the launcher publishes them for tools: iceoryx2
//! attributes of the `drive` topic (and MCAP metadata in recordings).

use iceoryx2::prelude::*;

/// What a tool needs to know of a run it attaches to, published by the
/// launcher as iceoryx2 attributes of the `drive` topic.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunInfo {
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Perception delay, ticks.
    pub delay_ticks: u64,
    /// Ticks in the run.
    pub ticks: u64,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// Whether the controller is fed y (true) or y* (false).
    pub anticipation: bool,
    /// The level of b above which the detector fires (b_event for `paper`).
    pub threshold: f64,
    /// The detector's method (`[detector] method`, e.g. `paper`).
    pub method: String,
}

impl RunInfo {
    /// The run's facts as key-value pairs (`anticipate.rate_hz`, ...), as
    /// iceoryx2 attributes and MCAP metadata carry them.
    pub fn pairs(&self) -> [(&'static str, String); 7] {
        [
            ("anticipate.rate_hz", format!("{:?}", self.rate_hz)),
            ("anticipate.delay_ticks", self.delay_ticks.to_string()),
            ("anticipate.ticks", self.ticks.to_string()),
            ("anticipate.mode", self.mode.clone()),
            ("anticipate.anticipation", self.anticipation.to_string()),
            ("anticipate.threshold", format!("{:?}", self.threshold)),
            ("anticipate.method", self.method.clone()),
        ]
    }

    /// Reads the pairs back.
    pub fn from_pairs(get: impl Fn(&str) -> Option<String>) -> Option<Self> {
        Some(Self {
            rate_hz: get("anticipate.rate_hz")?.parse().ok()?,
            delay_ticks: get("anticipate.delay_ticks")?.parse().ok()?,
            ticks: get("anticipate.ticks")?.parse().ok()?,
            mode: get("anticipate.mode")?,
            anticipation: get("anticipate.anticipation")?.parse().ok()?,
            threshold: get("anticipate.threshold")?.parse().ok()?,
            // Recordings made before the method was recorded used the report's rule.
            method: get("anticipate.method").unwrap_or_else(|| "paper".to_owned()),
        })
    }

    pub(super) fn from_attributes(a: &iceoryx2::service::attribute::AttributeSet) -> Option<Self> {
        use iceoryx2::service::attribute::AttributeKey;
        let get = |k: &str| -> Option<String> {
            let key = AttributeKey::new(k.as_bytes()).ok()?;
            a.key_value(&key, 0).map(|v| v.to_string())
        };
        Self::from_pairs(get)
    }

    pub(super) fn verifier(&self) -> Option<iceoryx2::service::attribute::AttributeVerifier> {
        use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
        let mut v = AttributeVerifier::new();
        for (k, val) in self.pairs() {
            v = v
                .require(
                    &AttributeKey::new(k.as_bytes()).ok()?,
                    &AttributeValue::new(val.as_bytes()).ok()?,
                )
                .ok()?;
        }
        Some(v)
    }
}
