//! The report's claims (docs/report.md, "What a faithful run shows") checked on the
//! default scenario with the in-process reference run.

use anticipate_model::Scenario;
use anticipate_model::output::{Summary, TraceRow};
use anticipate_model::reference::simulate;

fn run(anticipation: bool) -> Vec<TraceRow> {
    let mut s = Scenario::paper();
    s.controller.anticipation = anticipation;
    simulate(&s)
}

fn max_image_pos(rows: &[TraceRow], from_s: f64, to_s: f64) -> f64 {
    rows.iter()
        .filter(|r| r.t_s >= from_s && r.t_s < to_s)
        .map(|r| r.x[2].abs().max(r.x[3].abs()))
        .fold(0.0, f64::max)
}

#[test]
fn paper_scenario_reports_exactly_two_events_one_perception_delay_after_each_change() {
    let rows = run(true);
    let s = Summary::from_rows(
        anticipate_model::output::RunMode::InProcess,
        &Scenario::paper(),
        &rows,
    );
    let changes: Vec<u64> = s.truth_changes.iter().map(|c| c.tick).collect();
    assert_eq!(changes, vec![3300, 6600]);
    let events: Vec<u64> = s.events.iter().map(|e| e.tick).collect();
    assert_eq!(events.len(), 2, "events at {events:?}");
    for (e, c) in events.iter().zip(&changes) {
        let late = e - c - 65;
        assert!(
            late <= 5,
            "event at {e} for the change at {c}: {late} ticks beyond the delay"
        );
    }
}

#[test]
fn alpha_converges_to_theta_within_twenty_seconds_of_each_change() {
    let rows = run(true);
    for (start, end) in [(0usize, 3300usize), (3300, 6600), (6600, 10_000)] {
        let worst = rows[start + 2000..end]
            .iter()
            .map(|r| (r.alpha - r.theta).abs().max())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-3,
            "plane from tick {start}: max |alpha - theta| = {worst}"
        );
    }
}

#[test]
fn anticipation_holds_the_ball_at_the_image_centre_and_without_it_the_delay_spoils_control() {
    let with = max_image_pos(&run(true), 20.0, 33.0);
    assert!(with < 0.01, "with anticipation: max |x_pos| = {with}");
    let without = max_image_pos(&run(false), 20.0, 33.0);
    assert!(
        without > 0.5,
        "without anticipation: max |x_pos| = {without}"
    );
}

#[test]
fn prediction_error_goes_to_zero_as_drive_and_response_synchronise() {
    let rows = run(true);
    let early = rows[100..200].iter().map(|r| r.v).fold(0.0, f64::max);
    let late = rows[3000..3300].iter().map(|r| r.v).fold(0.0, f64::max);
    assert!(
        late < 1e-9 && late < early * 1e-6,
        "V early {early}, before the first change {late}"
    );
}

#[test]
fn the_reference_run_is_a_pure_function_of_the_scenario() {
    // Contract: two runs of the same scenario give the same rows, bit for bit.
    let a = run(true);
    let b = run(true);
    assert!(a == b);
}
