use super::*;
use crate::{Scenario, State};

fn cfg(noise: f64) -> CameraConfig {
    CameraConfig {
        noise,
        ..CameraConfig::default()
    }
}

fn frame_of(c: &CameraConfig, ball: [f64; 2], camera: [f64; 2], tick: u64) -> Vec<u8> {
    let mut f = vec![0; c.frame_bytes()];
    Renderer::new(c).render(ball, camera, tick, &mut f);
    f
}

/// Contract: the tracker finds a still ball to a small fraction of a pixel,
/// wherever it lies between pixel centres, with and without noise, in
/// mono8 and rgb8.
#[test]
fn the_tracker_finds_the_ball_to_a_fraction_of_a_pixel() {
    for encoding in [Encoding::Mono8, Encoding::Rgb8] {
        for noise in [0.0, 2.0] {
            let c = CameraConfig {
                encoding,
                ..cfg(noise)
            };
            let mpp = c.metres_per_pixel;
            for (n, f) in [0.0, 0.13, 0.37, 0.5, 0.81].iter().enumerate() {
                let ball = [(40.0 + f) * mpp, (-25.0 + f / 2.0) * mpp];
                let mut t = Tracker::new(&c, 0.01);
                let seen = t.step(&frame_of(&c, ball, [0.0, 0.0], n as u64));
                let err = ((seen.x[2] - ball[0]).hypot(seen.x[3] - ball[1])) / mpp;
                assert!(seen.found, "{encoding:?} noise {noise}: not found");
                assert!(
                    err < 0.05,
                    "{encoding:?} noise {noise} offset {f}: {err} px off"
                );
            }
        }
    }
}

/// Contract: a ball moving at constant velocity is tracked with that
/// velocity (the alpha-beta filter settles on it).
#[test]
fn a_ball_at_constant_velocity_is_tracked_with_its_velocity() {
    let c = cfg(2.0);
    let (dt, vel) = (0.01, [1.2, -0.7]);
    let mut t = Tracker::new(&c, dt);
    let mut last = None;
    for k in 0..300 {
        let p = [-3.0 + vel[0] * dt * k as f64, 2.0 + vel[1] * dt * k as f64];
        last = Some(t.step(&frame_of(&c, p, [0.0, 0.0], k)));
    }
    let x = last.map(|s| s.x).unwrap_or_else(State::zeros);
    assert!((x[0] - vel[0]).abs() < 0.02, "vel1 {}", x[0]);
    assert!((x[1] - vel[1]).abs() < 0.02, "vel2 {}", x[1]);
    assert_eq!(t.lost(), 0);
}

/// Contract: a ball out of the frame (or on its border) is not found; the
/// tracker extrapolates and counts it, and finds the ball again when it
/// is back.
#[test]
fn a_ball_that_leaves_the_frame_is_extrapolated_and_counted() {
    let c = cfg(0.0);
    let mut t = Tracker::new(&c, 0.01);
    let half_width = f64::from(c.width) / 2.0 * c.metres_per_pixel;
    assert!(
        t.step(&frame_of(&c, [half_width - 1.0, 0.0], [0.0; 2], 0))
            .found
    );
    for (k, pos) in [(1, half_width), (2, half_width + 1.0)] {
        let s = t.step(&frame_of(&c, [pos, 0.0], [0.0; 2], k));
        assert!(!s.found, "the ball at {pos} m was found at {}", s.x[2]);
    }
    assert_eq!(t.lost(), 2);
    let s = t.step(&frame_of(&c, [1.0, 1.0], [0.0; 2], 3));
    assert!(s.found && (s.x[2] - 1.0).abs() < 0.1, "{:?}", s.x);
}

/// Contract: a frame is a pure function of the scenario, the tick and the
/// positions: the same bytes twice, other noise at another tick, and the
/// texture moves through the image with the camera.
#[test]
fn frames_are_deterministic_and_the_texture_is_fixed_to_the_world() {
    let c = cfg(2.0);
    let a = frame_of(&c, [1.0, 1.0], [0.0, 0.0], 7);
    assert_eq!(a, frame_of(&c, [1.0, 1.0], [0.0, 0.0], 7));
    assert_ne!(a, frame_of(&c, [1.0, 1.0], [0.0, 0.0], 8));
    let tex = CameraConfig {
        background: Background::Texture,
        ..cfg(0.0)
    };
    let mpp = tex.metres_per_pixel;
    let here = frame_of(&tex, [20.0, 20.0], [0.0, 0.0], 0);
    // The camera 16 pixels to the right: the texture 16 pixels to the left.
    let there = frame_of(&tex, [20.0, 20.0], [16.0 * mpp, 0.0], 0);
    let w = tex.width as usize;
    let row = |f: &[u8], j: usize| f[j * w..(j + 1) * w].to_vec();
    assert_eq!(row(&here, 100)[16..400], row(&there, 100)[0..384]);
    assert_ne!(row(&here, 100), row(&there, 100));
    let greys = here
        .iter()
        .filter(|&&g| g < TEXTURE_GREYS.0 || g >= TEXTURE_GREYS.1);
    assert_eq!(greys.count(), 0, "the texture's greys and no ball in view");
}

fn camera_error(toml: &str) -> String {
    Scenario::from_toml_str(toml, "c.toml")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default()
}

/// Contract: `[camera]` with no keys appended to the paper's scenario is a
/// valid camera run with the defaults, and it round-trips through TOML.
#[test]
fn an_empty_camera_section_is_the_default_camera() {
    let text = format!("{}\n[camera]\n", crate::scenario::PAPER_TOML);
    let s = Scenario::from_toml_str(&text, "x").map_err(|e| e.to_string());
    assert_eq!(
        s.as_ref().ok().and_then(|s| s.camera.clone()),
        Some(CameraConfig::default())
    );
    let s = s.unwrap_or_default();
    assert_eq!(
        Scenario::from_toml_str(&s.to_toml_string(), "x").ok(),
        Some(s)
    );
    assert!(!Scenario::default().to_toml_string().contains("camera"));
}

/// Contract: every wrong camera value is named with its key.
#[test]
fn bad_camera_values_are_named() {
    for (text, key, says) in [
        ("width = 0", "camera.width", "1 to 8192"),
        ("height = 9000", "camera.height", "1 to 8192"),
        (
            "width = 8192\nheight = 8192\nencoding = \"rgb8\"",
            "camera.width",
            "at most 64 MiB",
        ),
        (
            "ball_radius_m = 0.01",
            "camera.ball_radius_m",
            "smaller than a pixel",
        ),
        (
            "metres_per_pixel = -1.0",
            "camera.metres_per_pixel",
            "greater than 0",
        ),
        ("noise = 100.0", "camera.noise", "0 to 64"),
        ("encoding = \"yuv\"", "camera.encoding", "unknown variant"),
        (
            "[camera.tracker]\nthreshold = 0",
            "camera.tracker.threshold",
            "1 to 254",
        ),
        (
            "[camera.tracker]\nbeta = 2.0",
            "camera.tracker.beta",
            "less than 2",
        ),
        (
            "[camera.tracker]\nlook_ahead_us = 1001",
            "camera.tracker.look_ahead_us",
            "0 to 1000 microseconds",
        ),
    ] {
        let e = camera_error(&format!("[camera]\n{text}\n"));
        assert!(
            e.contains(&format!("`{key}`")) && e.contains(says),
            "{text}: {e}"
        );
    }
}

/// Contract: the sensor noise has the standard deviation the scenario asks
/// for, is fresh at every tick (uncorrelated with the last frame's) and in
/// every row (no row's noise that of the row below).
#[test]
fn the_noise_has_its_spread_and_is_fresh_in_every_frame_and_row() {
    let c = CameraConfig {
        ball_radius_m: 0.03,
        ..cfg(8.0)
    };
    let noise = |tick| -> Vec<f64> {
        // The ball far outside: the plain background and its noise.
        let f = frame_of(&c, [50.0, 50.0], [0.0, 0.0], tick);
        f.iter()
            .map(|&g| f64::from(g) - f64::from(PLAIN_GREY))
            .collect()
    };
    let (a, b) = (noise(5), noise(6));
    let n = a.len() as f64;
    let std = (a.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
    assert!((std - 8.0).abs() < 0.2, "std {std}");
    let corr = |x: &[f64], y: &[f64]| {
        let xy: f64 = x.iter().zip(y).map(|(p, q)| p * q).sum();
        xy / (x.len() as f64 * std * std)
    };
    assert!(corr(&a, &b).abs() < 0.01, "ticks 5 and 6: {}", corr(&a, &b));
    let w = c.width as usize;
    for j in 0..c.height as usize - 1 {
        let (r, s) = (&a[j * w..(j + 1) * w], &a[(j + 1) * w..(j + 2) * w]);
        assert!(
            corr(r, s).abs() < 0.25,
            "rows {j} and {}: {}",
            j + 1,
            corr(r, s)
        );
    }
}

/// Contract: the next frame is looked for from the look-ahead before it is
/// due until `LOOK_PAST_NS` after; it is due a period after the last one
/// came, less how much later than the most punctual of the recent frames
/// it came, whatever the world's clock reads (another host's, a bridge's
/// delay); a frame far behind the others (a stall, a forged origin) is
/// followed by no look, and a look-ahead of 0 never looks.
#[test]
fn the_next_frame_is_looked_for_a_period_after_the_punctual_ones() {
    let (p, ahead) = (10_000_000u64, 100_000u64);
    let window = |due: u64| Some((due - ahead, due + LOOK_PAST_NS));
    for offset in [
        0u64,
        700_000,
        5_000_000_000_000,
        u64::MAX - 1_000_000_000_000,
    ] {
        // The world publishes at k p by its clock, `offset` from ours.
        let mut c = FrameClock::new(100, p);
        assert_eq!(c.look(), None, "nothing seen yet");
        let t = |k: u64| 1_000_000_000 + k * p;
        let origin = |k: u64| t(k).wrapping_sub(offset);
        // Punctual frames (5 us after publication): due a period on.
        for k in 0..3 {
            c.saw(origin(k), t(k) + 5_000);
            assert_eq!(
                c.look(),
                window(t(k) + 5_000 + p),
                "offset {offset}, frame {k}"
            );
        }
        // One seen 60 us late (woken, not looked for): due as if punctual.
        c.saw(origin(3), t(3) + 65_000);
        assert_eq!(c.look(), window(t(4) + 5_000), "offset {offset}");
        // One after a stall of 30 ms: no look, then as before.
        c.saw(origin(4), t(4) + 30_000_000);
        assert_eq!(c.look(), None, "offset {offset}");
        c.saw(origin(5), t(5) + 5_000);
        assert_eq!(c.look(), window(t(6) + 5_000), "offset {offset}");
    }
    // A forged origin far ahead: no look at the next genuine frames until
    // it is forgotten, then looks again.
    let mut c = FrameClock::new(100, p);
    c.saw(0, 1_000_000);
    c.saw(u64::MAX / 2, 2_000_000);
    c.saw(0, 3_000_000);
    assert_eq!(c.look(), None);
    for k in 0..LATENESS_FRAMES as u64 {
        c.saw(k, 4_000_000 + k);
    }
    assert_eq!(c.look(), window(4_000_000 + 15 + p));
    let mut off = FrameClock::new(0, p);
    off.saw(0, 5_000);
    assert_eq!(off.look(), None, "a look-ahead of 0");
}
