//! The bodies of the fuzz targets: one function for each parser of input
//! from outside a process, calling the project's own parsing code as its
//! callers do and asserting what must hold of whatever it accepts. `fuzz/`
//! (cargo-fuzz, nightly) wraps each in `fuzz_target!`; `tests/corpora.rs`
//! runs every input kept in `fuzz/corpus/` and `fuzz/regressions/` through
//! them on stable, so an input that once crashed a target stays a test.
//! Depends on the crates whose parsers it drives; nothing depends on it.

use anticipate_contract::samples::FrameHeader;
use anticipate_contract::topics;
use anticipate_contract::trust::{TickGate, Verdict};
use anticipate_ipc::ipc::{Wire, raw};
use anticipate_model::camera::{CameraConfig, Encoding, Tracker};
use anticipate_model::{Control, Params, State};
use std::path::Path;

/// A target's body: one input, no result (a broken promise panics).
pub type Body = fn(&[u8]);

/// Every target: its name (the file in `fuzz/fuzz_targets/` and the
/// folders of its inputs) and its body.
pub const TARGETS: &[(&str, Body)] = &[
    ("link_sample", link_sample),
    ("frame", frame),
    ("run_facts", run_facts),
    ("scenario", scenario),
    ("sweep_set", sweep_set),
    ("recording", recording),
    ("view_client", view_client),
    ("checkpoint", checkpoint),
    ("bag", bag),
];

/// The run's last tick in the targets that need one.
const HORIZON: u64 = 9_999;

/// A link's samples of one topic, as the bridge's inbound path takes them
/// from zenoh: the first byte picks the topic (and, its top bit set, that
/// the message's type tag, its attachment, is the first line of the rest
/// rather than this build's); then samples of the topic's size follow,
/// each decoded (`raw::from_bytes`), its numbers checked and its tick put
/// to the gate (`TickGate`) as the bridge does in real time. What the gate
/// takes only grows, and never passes the run's last tick.
pub fn link_sample(data: &[u8]) {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let name = topics::ALL[usize::from(pick & 0x7f) % topics::ALL.len()];
    let _ = anticipate_contract::with_topic!(name, T => {
        stream::<T>(pick & 0x80 != 0, rest);
        Ok::<(), anticipate_contract::failure::Failure>(())
    });
}

fn stream<T: Wire>(tagged: bool, bytes: &[u8]) {
    let ours = raw::type_tag::<T>();
    let (tag, body) = match tagged {
        true => match bytes.iter().position(|b| *b == b'\n') {
            Some(i) => (&bytes[..i], &bytes[i + 1..]),
            None => (bytes, &[][..]),
        },
        false => (ours.as_bytes(), bytes),
    };
    let mut gate = TickGate::new(Some(HORIZON), Some(256), Some(0)).for_topic(T::EVERY_TICK);
    let mut last: Option<u64> = None;
    for msg in body.chunks(size_of::<T>().max(1)) {
        // A message whose tag or size is not this build's is refused.
        let Some(s) = (tag == ours.as_bytes())
            .then(|| raw::from_bytes::<T>(msg))
            .flatten()
        else {
            continue;
        };
        if !s.values_finite() {
            continue;
        }
        let h = *s.header();
        if gate.check(last, h.tick, h.seq) == Verdict::Take {
            assert!(h.tick <= HORIZON, "took tick {} beyond the run", h.tick);
            assert!(
                last.is_none_or(|l| h.tick > l),
                "took {} after {last:?}",
                h.tick
            );
            last = Some(h.tick);
            // What a tool does next with it (tap, record, view).
            assert!(serde_json::to_vec(&s).is_ok());
        }
    }
}

/// A small camera of the run, for the frames' target: 48 x 32 pixels of
/// `encoding` (the tracker and the checks are the same at every size).
fn small_camera(encoding: Encoding) -> CameraConfig {
    CameraConfig {
        width: 48,
        height: 32,
        encoding,
        metres_per_pixel: 0.1,
        ..CameraConfig::default()
    }
}

/// A frame as it comes from shared memory or a link: a `FrameHeader`'s
/// bytes and then its pixels (`raw::frame_from_bytes`), checked against
/// its payload (`FrameHeader::check`) and, if it is the run's camera's, fed
/// to the tracker as `ball-tracker` does. The first byte picks how: even,
/// the header is the input's own; odd, it is the camera's (mono8 or rgb8
/// by its next bit) and the rest are pixels, so that the tracker sees
/// frames of every content. A frame the checks let through is tracked to
/// a finite state.
pub fn frame(data: &[u8]) {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let enc = match pick & 2 {
        0 => Encoding::Mono8,
        _ => Encoding::Rgb8,
    };
    let cam = small_camera(enc);
    let expected = FrameHeader::for_camera(&cam, Default::default(), [0.0; 2]);
    let (h, pixels) = match pick & 1 {
        0 => match raw::frame_from_bytes(rest) {
            Some(f) => f,
            None => return,
        },
        _ => (expected, rest),
    };
    if h.check(pixels.len()).is_err() {
        return;
    }
    assert!(h.bytes() <= anticipate_model::camera::MAX_FRAME_BYTES);
    let ours = (h.width, h.height, h.stride, h.encoding)
        == (
            expected.width,
            expected.height,
            expected.stride,
            expected.encoding,
        );
    if !ours {
        return;
    }
    let mut tracker = Tracker::new(&cam, 0.01);
    for _ in 0..3 {
        let t = tracker.step(pixels);
        assert!(t.x.iter().all(|v| v.is_finite()), "tracked to {:?}", t.x);
    }
}

/// The run's facts as a launcher answers them to a serving host or a
/// remote tool (`meta/run`, JSON): decoded as `fetch_facts` does
/// (`Facts::from_json`), then
/// what `serve` asks of them (the build's types, the camera, the mode and
/// the readers' buffer). Facts that decode describe a run that can be
/// served: its buffer is bounded.
pub fn run_facts(data: &[u8]) {
    let Ok(facts) = anticipate_bridge::Facts::from_json(data) else {
        return;
    };
    let _ = facts.mismatch();
    let _ = facts.camera();
    let (_, buffer) = facts.mode();
    assert!(buffer <= 1 << 24, "a buffer of {buffer} samples");
}

/// A scenario file (TOML), as every command and service reads it: a
/// scenario it accepts is valid, and written back and read again it is
/// the same scenario.
pub fn scenario(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(s) = anticipate_model::Scenario::from_toml_str(text, "fuzz.toml") else {
        return;
    };
    let again = anticipate_model::Scenario::from_toml_str(&s.to_toml_string(), "again.toml")
        .unwrap_or_else(|e| panic!("an accepted scenario does not read back: {e}"));
    assert_eq!(
        again.to_toml_string(),
        s.to_toml_string(),
        "not the same scenario once written"
    );
    assert!(s.ticks() >= 1);
}

/// `sweep --set KEY=FROM:TO:STEP`: the range parsed, and its first value
/// set in the report's scenario as the sweep does. What it accepts is a
/// bounded number of finite values.
pub fn sweep_set(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok((key, values)) = anticipate_research::sweep::parse_range(text) else {
        return;
    };
    assert!(!values.is_empty() && values.len() <= 100_000);
    assert!(values.iter().all(|v| v.is_finite()));
    let base = anticipate_model::Scenario::default();
    let _ = anticipate_research::sweep::with_value(&base, &key, values[0]);
}

/// A recording (MCAP) as `replay` checks it before it publishes anything,
/// and as `plot --from` and `score --from` load it.
pub fn recording(data: &[u8]) {
    let file = Path::new("fuzz.mcap");
    let _ = anticipate_recording::replay::check_recording(file, &[], data);
    let all: Vec<String> = topics::ALL
        .iter()
        .map(|t| (*t).to_owned())
        .chain([topics::FRAME.to_owned()])
        .collect();
    let _ = anticipate_recording::replay::check_recording(file, &all, data);
    if let Ok(run) = anticipate_recording::rundata::from_mcap(file, data) {
        assert!(!run.rows.is_empty());
    }
}

/// A rosbag2 file as `launch --bag` checks it and `camera-source` then
/// reads it (the first byte picks whether a control topic is asked for):
/// a bag that passes the check gives exactly its frames, each of the
/// checked size, packed.
pub fn bag(data: &[u8]) {
    use anticipate_recording::bag::{BagSpec, Frames, check_bytes};
    let Some((&pick, file)) = data.split_first() else {
        return;
    };
    let spec = BagSpec {
        file: "fuzz.mcap".into(),
        camera: "/camera/image_raw".into(),
        control: (pick & 1 == 1).then(|| "/pan_tilt/cmd".to_owned()),
    };
    let bytes: std::sync::Arc<[u8]> = std::sync::Arc::from(file);
    let Ok(c) = check_bytes(&spec, std::sync::Arc::clone(&bytes)) else {
        return;
    };
    assert!(c.frames() >= 1);
    let channels = if c.encoding == "mono8" { 1 } else { 3 };
    let frames =
        Frames::open_bytes(&spec, &c, bytes).unwrap_or_else(|e| panic!("checked, then: {e}"));
    let mut n = 0;
    for f in frames {
        let f = f.unwrap_or_else(|e| panic!("a checked frame: {e}"));
        assert_eq!(f.pixels.len(), (c.width * c.height) as usize * channels);
        n += 1;
    }
    assert_eq!(n, c.frames());
}

/// A live view's client messages (the Foxglove protocol's JSON, one a
/// line): a client cannot grow the view's state beyond its channels.
pub fn view_client(data: &[u8]) {
    anticipate_view::fuzz_client_messages(data);
}

/// A restarted stage's checkpoint file: the first byte picks the stage,
/// the rest is the file, decoded as the stage would resume from it
/// (`stage::decode_checkpoint`); the delay lines a checkpoint restores
/// are then used as the stages use them.
pub fn checkpoint(data: &[u8]) {
    use anticipate_ipc::stage::decode_checkpoint;
    let Some((&pick, file)) = data.split_first() else {
        return;
    };
    match pick % 8 {
        0 => drop(decode_checkpoint::<world_simulator::Drive>(file)),
        1 => drop(decode_checkpoint::<ball_tracker::Tracking>(file)),
        2 => drop(decode_checkpoint::<delayed_perception::Perception>(file)),
        3 => drop(decode_checkpoint::<adaptive_response::Adaptive>(file)),
        4 => drop(decode_checkpoint::<anticipating_response::Anticipate>(file)),
        5 => drop(decode_checkpoint::<event_detector::Detect>(file)),
        6 => perception_line(file),
        _ => anticipation_line(file),
    }
}

/// The perception's delay line as a checkpoint restores it, then used.
fn perception_line(bytes: &[u8]) {
    let cfg = bincode::config::standard().with_limit::<{ 1 << 20 }>();
    let Ok((mut line, _)) =
        bincode::serde::decode_from_slice::<anticipate_model::CheckedPerception, _>(bytes, cfg)
    else {
        return;
    };
    for k in 0..4u64 {
        line.record(k, State::zeros(), Control::zeros(), k != 2);
        let _ = line.percept(k);
    }
}

/// The anticipating response's history as a checkpoint restores it, then used.
fn anticipation_line(bytes: &[u8]) {
    let cfg = bincode::config::standard().with_limit::<{ 1 << 20 }>();
    let Ok((mut a, _)) =
        bincode::serde::decode_from_slice::<anticipate_model::AnticipatingResponse, _>(bytes, cfg)
    else {
        return;
    };
    for _ in 0..4 {
        a.step(&State::zeros(), &Params::zeros(), &Control::zeros());
    }
}
