//! The evaluation's Markdown tables (EVALUATION.md): one row per detector
//! setting, and the delays paired with ours.

use super::{Ci, MethodResult, PairedDelays};

/// The detector every other one's delays are paired with.
pub(super) const PAIRED_REFERENCE: &str = "peak-ratio (ours, calibrated)";

pub(super) fn paired_table(pairs: &[PairedDelays]) -> String {
    let mut s = format!(
        "Delays paired with `{PAIRED_REFERENCE}`, on the changes both find (difference = the detector's delay - ours; positive: ours is sooner):\n\n| detector | changes both find | median difference, s [95% CI] | 5th / 95th percentile, s | ours sooner / same tick / ours later |\n|---|---|---|---|---|\n"
    );
    for p in pairs {
        let c = &p.median_difference_s;
        s.push_str(&format!(
            "| {} | {} | {:.3} [{:.3}, {:.3}] | {:.3} / {:.3} | {} / {} / {} |\n",
            p.method,
            p.changes_both_find,
            c.value,
            c.lo,
            c.hi,
            p.p5_difference_s,
            p.p95_difference_s,
            p.reference_sooner,
            p.same_tick,
            p.reference_later
        ));
    }
    s
}

pub(super) fn markdown_table(results: &[MethodResult]) -> String {
    let ci = |c: &Ci, d: usize| format!("{:.d$} [{:.d$}, {:.d$}]", c.value, c.lo, c.hi);
    let mut s = String::from(
        "| detector | threshold (ours: FA/h setting) | FA/h change-free | recall [95% CI] | FA/h in the suite [95% CI] | median delay beyond tau, s [95% CI] | p95 delay, s | F1 [95% CI] |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        s.push_str(&format!(
            "| {} | {:.3} | {:.2} | {} | {} | {} | {:.3} | {} |\n",
            r.method,
            r.threshold,
            r.false_alarms_per_hour_change_free,
            ci(&r.recall, 3),
            ci(&r.false_alarms_per_hour_suite, 1),
            ci(&r.median_delay_s, 3),
            r.p95_delay_s,
            ci(&r.f1, 3)
        ));
    }
    s
}
