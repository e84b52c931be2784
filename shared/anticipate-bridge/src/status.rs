//! What the threads of one side of the link know of the other, shared
//! between them under one lock.

use anticipate_model::output::LinkCounts;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex, MutexGuard};

/// What each side knows of the other.
#[derive(Debug, Default)]
pub(crate) struct Status {
    /// Services whose `serve` token is up (launcher).
    pub(crate) served: BTreeSet<String>,
    /// Services connected on their host (launcher).
    pub(crate) ready: BTreeSet<String>,
    /// A served service whose token went away (launcher).
    pub(crate) gone: Option<String>,
    /// How served services ended, as their hosts said (launcher).
    pub(crate) reasons: BTreeMap<String, String>,
    /// The launcher's token went away (serve, mirror).
    pub(crate) launcher_gone: bool,
    /// Samples from the link that did not enter the domain, per reason
    /// (`arrive::Refused::name`).
    pub(crate) refused: BTreeMap<&'static str, u64>,
    /// Topics whose last tick the out side put on the link.
    pub(crate) last_ticks: BTreeSet<&'static str>,
    /// What went each way: put on the link, puts that failed, dropped here
    /// because `RT_WINDOW` were on the way (real time), taken from the link
    /// and published here, lost on the way (gaps in the sequence numbers).
    pub(crate) counts: LinkCounts,
    /// A thread that could not go on.
    pub(crate) fatal: Option<String>,
}

pub(crate) type Shared = Arc<Mutex<Status>>;

pub(crate) fn lock(s: &Shared) -> MutexGuard<'_, Status> {
    s.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}
