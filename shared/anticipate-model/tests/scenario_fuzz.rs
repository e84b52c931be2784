//! No input makes the scenario loader panic or hang: arbitrary bytes,
//! arbitrary TOML-looking text, and the real file with bytes flipped.

use anticipate_model::Scenario;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_is_loaded_or_refused_without_panicking(text in ".{0,400}") {
        let _ = Scenario::from_toml_str(&text, "fuzz.toml");
    }

    #[test]
    fn toml_shaped_text_is_loaded_or_refused_without_panicking(
        section in prop::sample::select(vec!["time", "world", "perception", "response", "controller", "detector", "x"]),
        key in prop::sample::select(vec!["rate_hz", "duration_s", "g", "segments", "delay_ticks", "noise_std", "seed",
            "coupling_k", "learning_rate", "kp", "kd", "anticipation", "window_s", "threshold", "zz"]),
        value in prop::sample::select(vec!["1.0", "-1", "0", "nan", "inf", "-inf", "1e308", "\"a\"", "true", "[]",
            "[{ slope_deg = 10.0 }]", "[{ slope_deg = 95.0, duration_s = 1.0 }, { slope_deg = 1.0 }]",
            "18446744073709551615", "1e-300", "{}"]),
    ) {
        let text = format!("[{section}]\n{key} = {value}\n");
        let _ = Scenario::from_toml_str(&text, "fuzz.toml");
    }

    #[test]
    fn the_paper_file_with_a_byte_changed_is_loaded_or_refused_without_panicking(
        pos in 0usize..anticipate_model::scenario::PAPER_TOML.len(), byte in any::<u8>()
    ) {
        let mut bytes = anticipate_model::scenario::PAPER_TOML.as_bytes().to_vec();
        bytes[pos] = byte;
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(s) = Scenario::from_toml_str(&text, "fuzz.toml") {
            // Whatever loads is valid: it can be run without arithmetic surprises.
            prop_assert!(s.ticks() >= 1 && s.perception.delay_ticks < s.ticks());
        }
    }
}
