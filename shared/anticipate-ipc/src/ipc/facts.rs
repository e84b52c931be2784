//! The run's facts (`RunInfo`, defined with the output files) as iceoryx2
//! attributes of the `drive` topic, where the launcher publishes them for
//! tools; and whether a run's topic is there yet.

use super::ConnectError;
use anticipate_model::output::RunInfo;
use iceoryx2::prelude::*;

/// The facts attached to a topic, if any.
pub(super) fn from_attributes(a: &iceoryx2::service::attribute::AttributeSet) -> Option<RunInfo> {
    use iceoryx2::service::attribute::AttributeKey;
    let get = |k: &str| -> Option<String> {
        let key = AttributeKey::new(k.as_bytes()).ok()?;
        a.key_value(&key, 0).map(|v| v.to_string())
    };
    // Facts no run could have are none (a tool then waits or says no run).
    RunInfo::from_pairs(get).filter(|i| i.check().is_ok())
}

/// What a topic created with these facts requires of its attributes.
pub(super) fn verifier(info: &RunInfo) -> Option<iceoryx2::service::attribute::AttributeVerifier> {
    use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
    let mut v = AttributeVerifier::new();
    for (k, val) in info.pairs() {
        v = v
            .require(
                &AttributeKey::new(k.as_bytes()).ok()?,
                &AttributeValue::new(val.as_bytes()).ok()?,
            )
            .ok()?;
    }
    Some(v)
}

impl super::Ipc {
    /// Whether `topic`'s service exists yet (a stage that writes it has
    /// started), without opening it.
    pub fn has_topic(&self, topic: &str) -> Result<bool, ConnectError> {
        let (s, name) = self.service_name(topic)?;
        <super::Ipc2 as iceoryx2::service::Service>::does_exist(
            &name,
            &super::config(),
            iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe,
        )
        .map_err(|e| ConnectError::Service {
            service: s,
            detail: format!("{e:?}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anticipate_model::output::RunMode;

    /// Every fact fits in a service's attributes (iceoryx2 keeps
    /// `MAX_ATTRIBUTES` of them; one more and the verifier would be None,
    /// the topics made without facts), and they read back as they were.
    #[test]
    fn the_facts_fit_in_the_attributes_and_read_back() {
        for (camera, m) in [(false, None), (true, Some(0.03))] {
            let info = RunInfo {
                rate_hz: 100.0,
                delay_ticks: 65,
                ticks: 10_000,
                mode: RunMode::LockStep,
                anticipation: true,
                threshold: 3.0,
                method: "paper".to_owned(),
                camera,
                metres_per_pixel: m,
                ground_truth: true,
            };
            assert!(info.pairs().len() <= iceoryx2::constants::MAX_ATTRIBUTES);
            assert!(verifier(&info).is_some());
            let pairs = info.pairs();
            let back = RunInfo::from_pairs(|k| {
                pairs.iter().find(|(p, _)| *p == k).map(|(_, v)| v.clone())
            });
            assert_eq!(back.as_ref(), Some(&info));
        }
        // A recording made before the camera's scale was written.
        let old = RunInfo::from_pairs(|k| match k {
            "anticipate.camera" | "anticipate.anticipation" => Some("true".to_owned()),
            "anticipate.mode" => Some("lockstep".to_owned()),
            "anticipate.method" => None,
            _ => Some("1".to_owned()),
        });
        assert!(old.is_some_and(|i| i.camera && i.metres_per_pixel.is_none()));
    }
}
