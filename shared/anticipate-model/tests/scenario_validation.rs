//! Scenario files: each kind of bad input is rejected with an error naming the
//! origin, the key and the value.

use anticipate_model::{Scenario, ScenarioError};

fn err(text: &str) -> String {
    match Scenario::from_toml_str(text, "bad.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => {
            let s = e.to_string();
            assert!(!s.contains('\n'), "error is not one line: {s}");
            assert!(s.contains("bad.toml"), "error does not name the file: {s}");
            s
        }
    }
}

fn assert_names(text: &str, key: &str, value: &str) {
    let e = err(text);
    assert!(e.contains(key), "error does not name key {key}: {e}");
    assert!(e.contains(value), "error does not name value {value}: {e}");
}

#[test]
fn unknown_key_is_rejected_with_its_name() {
    assert_names("[time]\nrate_hz = 100.0\nrat_hz = 5\n", "time.rat_hz", "5");
}

#[test]
fn unknown_section_is_rejected_with_its_name() {
    assert_names("[tiem]\nrate_hz = 1.0\n", "tiem", "rate_hz");
}

#[test]
fn wrong_type_is_rejected_with_key_and_value() {
    assert_names("[time]\nrate_hz = \"fast\"\n", "time.rate_hz", "fast");
}

#[test]
fn non_finite_number_is_rejected() {
    assert_names(
        "[response]\ncoupling_k = nan\n",
        "response.coupling_k",
        "NaN",
    );
    assert_names("[world]\ng = inf\n", "world.g", "inf");
}

#[test]
fn delay_as_long_as_the_run_is_rejected() {
    assert_names(
        "[time]\nduration_s = 1.0\n[perception]\ndelay_ticks = 100\n",
        "perception.delay_ticks",
        "100",
    );
}

#[test]
fn zero_delay_is_rejected() {
    assert_names(
        "[perception]\ndelay_ticks = 0\n",
        "perception.delay_ticks",
        "0",
    );
}

#[test]
fn window_shorter_than_two_samples_is_rejected() {
    assert_names("[detector]\nwindow_s = 0.01\n", "detector.window_s", "0.01");
}

#[test]
fn hold_shorter_than_four_samples_is_rejected() {
    assert_names("[detector]\nhold_s = 0.02\n", "detector.hold_s", "0.02");
    assert_names("[detector]\nhold_s = -1.0\n", "detector.hold_s", "-1.0");
}

#[test]
fn non_positive_rate_is_rejected() {
    assert_names("[time]\nrate_hz = 0.0\n", "time.rate_hz", "0.0");
    assert_names("[time]\nrate_hz = -5.0\n", "time.rate_hz", "-5.0");
}

#[test]
fn scenario_without_planes_is_rejected() {
    assert_names("[world]\nsegments = []\n", "world.segments", "[]");
}

#[test]
fn middle_plane_without_an_end_is_rejected() {
    let text = "[world]\nsegments = [{ slope_deg = 10.0 }, { slope_deg = 20.0 }]\n";
    assert_names(text, "world.segments[0].duration_s", "missing");
}

#[test]
fn negative_delay_is_a_type_error_naming_the_key() {
    assert_names(
        "[perception]\ndelay_ticks = -3\n",
        "perception.delay_ticks",
        "-3",
    );
}

#[test]
fn syntax_error_names_the_line() {
    let e = err("[time]\nrate_hz = = 3\n");
    assert!(e.contains("line 2"), "{e}");
}

#[test]
fn missing_file_is_a_read_error_naming_it() {
    let e = Scenario::load(std::path::Path::new("/nonexistent/s.toml"));
    assert!(matches!(e, Err(ScenarioError::Read { .. })));
    assert!(
        e.map_err(|e| e.to_string())
            .err()
            .unwrap_or_default()
            .contains("/nonexistent/s.toml")
    );
}

#[test]
fn planes_may_end_by_length() {
    let text = "[world]\nsegments = [{ slope_deg = 10.0, length_m = 2.0 }, { slope_deg = 20.0 }]\n";
    assert!(Scenario::from_toml_str(text, "ok.toml").is_ok());
}

#[test]
fn a_source_needs_a_camera_ros_names_and_two_topics() {
    let camera = "[camera]\nwidth = 64\nheight = 48\n";
    assert_names("[source]\ncamera_topic = \"/cam\"\n", "source", "\"/cam\"");
    assert_names(
        &format!("{camera}[source]\ncamera_topic = \"cam\"\n"),
        "source.camera_topic",
        "\"cam\"",
    );
    assert_names(
        &format!("{camera}[source]\ncamera_topic = \"/cam\"\ncontrol_topic = \"/cam\"\n"),
        "source.control_topic",
        "must not be the camera's topic",
    );
    let live = format!("{camera}[source]\ncamera_topic = \"/cam\"\ncontrol_topic = \"/pan\"\n");
    let s = Scenario::from_toml_str(&live, "live.toml").unwrap_or_else(|e| panic!("{e}"));
    assert!(s.source.is_some_and(|s| s.is_live()));
}

#[test]
fn the_cameras_limits_and_its_search_must_be_positive() {
    for (key, value, shown) in [
        ("max_accel_m_s2", "0.0", "0"),
        ("max_speed_m_s", "-3.0", "-3"),
        ("search_speed_m_s", "0.0", "0"),
        ("hold_s", "-0.5", "-0.5"),
        ("max_accel_m_s2", "inf", "inf"),
    ] {
        assert_names(
            &format!("[controller]\n{key} = {value}\n"),
            &format!("controller.{key}"),
            shown,
        );
    }
    // Given, and at their defaults (none: unlimited), both are accepted.
    for text in [
        "[controller]\nmax_accel_m_s2 = 6.0\nmax_speed_m_s = 400.0\nhold_s = 0.0\nsearch_speed_m_s = 2.5\n",
        "[controller]\nkp = 1.0\n",
    ] {
        assert!(Scenario::from_toml_str(text, "ok.toml").is_ok(), "{text}");
    }
}

#[test]
fn a_camera_bounds_the_v_an_event_needs_and_the_state_does_not() {
    let plain = Scenario::from_toml_str("", "a.toml").map(|s| s.detector_params().v_min);
    assert_eq!(plain.ok(), Some(0.0));
    // A hundredth of a pixel of 0.03 m, and beta / T = 10 times that in
    // velocity: (3e-4)^2 (1 + 100), ten times over.
    let cam = Scenario::from_toml_str("[camera]\n", "b.toml").map(|s| s.detector_params().v_min);
    let v = cam.unwrap_or(0.0);
    assert!((v / 9.09e-5 - 1.0).abs() < 1e-9, "{v}");
}
