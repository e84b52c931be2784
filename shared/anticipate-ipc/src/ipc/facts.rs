//! The run's facts (`RunInfo`, defined with the output files) as iceoryx2
//! attributes of the `drive` topic, where the launcher publishes them for tools.

use anticipate_model::output::RunInfo;
use iceoryx2::prelude::*;

/// The facts attached to a topic, if any.
pub(super) fn from_attributes(a: &iceoryx2::service::attribute::AttributeSet) -> Option<RunInfo> {
    use iceoryx2::service::attribute::AttributeKey;
    let get = |k: &str| -> Option<String> {
        let key = AttributeKey::new(k.as_bytes()).ok()?;
        a.key_value(&key, 0).map(|v| v.to_string())
    };
    RunInfo::from_pairs(get)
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
