//! Seeds for the fuzz targets from a real run (fuzz/seeds.sh runs it):
//! `seeds recording RUN.mcap CORPUS` writes each recorded sample as the
//! link carries it (`link_sample`), each recorded frame as shared memory
//! holds it (`frame`) and the run's facts as a launcher answers them
//! (`run_facts`); `seeds checkpoints DIR CORPUS` writes each checkpoint
//! file of a `--restart` run, prefixed with the byte that picks its stage
//! in the `checkpoint` target.

use anticipate_contract::samples::FrameHeader;
use anticipate_contract::topics;
use anticipate_ipc::images::{HEADER_SUFFIX, RawImage};
use anticipate_ipc::ipc::{RunInfo, raw};
use foxglove::Decode;
use std::path::{Path, PathBuf};

type Result<T> = std::result::Result<T, String>;

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let p = dir.join(name);
    std::fs::write(&p, bytes).map_err(|e| format!("{}: {e}", p.display()))
}

/// The first `per_topic` samples of every topic, the first `frames` frames
/// and the facts of the recording `file`, into `corpus/<target>/`.
fn from_recording(file: &Path, corpus: &Path, per_topic: usize, frames: usize) -> Result<()> {
    let bytes = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    let mut picture: Option<RawImage> = None;
    let mut n_frames = 0;
    for m in mcap::MessageStream::new(&bytes).map_err(|e| e.to_string())? {
        let m = m.map_err(|e| e.to_string())?;
        let topic = m.channel.topic.rsplit('/').next().unwrap_or_default();
        if m.channel
            .topic
            .ends_with(&format!("/{}{HEADER_SUFFIX}", topics::FRAME))
        {
            let h: FrameHeader = serde_json::from_slice(&m.data).map_err(|e| e.to_string())?;
            if let Some(img) = picture.take().filter(|_| n_frames < frames) {
                // As shared memory holds it: the header, then the pixels; the
                // target's first byte 0 takes the header as it is.
                let mut seed = vec![0u8];
                seed.extend_from_slice(&raw::frame_to_bytes(&h, &img.data));
                write(
                    &corpus.join("frame"),
                    &format!("{stem}-frame-{n_frames}"),
                    &seed,
                )?;
                // And the pixels alone under the target's camera (first byte 1 or 3).
                let pick = if h.encoding == anticipate_contract::samples::ENCODING_RGB8 {
                    3
                } else {
                    1
                };
                let mut px = vec![pick];
                px.extend_from_slice(&img.data);
                write(
                    &corpus.join("frame"),
                    &format!("{stem}-pixels-{n_frames}"),
                    &px,
                )?;
                n_frames += 1;
            }
            continue;
        }
        if topic == topics::FRAME {
            picture = Some(RawImage::decode(m.data.as_ref()).map_err(|e| e.to_string())?);
            continue;
        }
        let Some(i) = topics::ALL.iter().position(|t| *t == topic) else {
            continue;
        };
        let n = counts.entry(topic.to_owned()).or_default();
        if *n >= per_topic {
            continue;
        }
        // As the link carries it: the sample's bytes (the target's first
        // byte picks the topic; this build's tag).
        let sample: Option<Vec<u8>> = anticipate_contract::with_topic!(topic, T => {
            serde_json::from_slice::<T>(&m.data).map(|s| raw::to_bytes(&s).to_vec()).map_err(|e| e.to_string())
        }, _other => Ok(Vec::new()))
        .ok();
        if let Some(s) = sample.filter(|s| !s.is_empty()) {
            let mut seed = vec![u8::try_from(i).unwrap_or(0)];
            seed.extend_from_slice(&s);
            write(
                &corpus.join("link_sample"),
                &format!("{stem}-{topic}-{n}"),
                &seed,
            )?;
            *n += 1;
        }
    }
    let meta = recording_facts(&bytes)?;
    let facts = anticipate_bridge::Facts {
        version: env!("CARGO_PKG_VERSION").to_owned(),
        run: meta.0,
        scenario: meta.1,
        lockstep: true,
        remote: vec!["adaptive-response".to_owned()],
        types: anticipate_bridge::Facts::types_here(),
    };
    let json = serde_json::to_vec(&facts).map_err(|e| e.to_string())?;
    write(
        &corpus.join("run_facts"),
        &format!("{stem}-facts.json"),
        &json,
    )?;
    write(&corpus.join("recording"), &format!("{stem}.mcap"), &bytes)?;
    println!(
        "seeds: {}: {} samples, {n_frames} frames, its facts and the file",
        file.display(),
        counts.values().sum::<usize>()
    );
    Ok(())
}

/// The recording's run facts (its metadata) and the report's scenario.
fn recording_facts(bytes: &[u8]) -> Result<(RunInfo, String)> {
    let pairs = anticipate_recording::rundata::mcap_metadata(bytes).map_err(|e| e.to_string())?;
    let info = RunInfo::from_pairs(|k| pairs.get(k).cloned()).ok_or("no run facts")?;
    let scenario = anticipate_model::Scenario::default().to_toml_string();
    Ok((info, scenario))
}

/// Every checkpoint file of `dir` (named after its service), into
/// `corpus/checkpoint/`, prefixed with its stage's pick byte.
fn from_checkpoints(dir: &Path, corpus: &Path) -> Result<()> {
    const STAGES: [&str; 6] = [
        "world-simulator",
        "ball-tracker",
        "delayed-perception",
        "adaptive-response",
        "anticipating-response",
        "event-detector",
    ];
    let mut n = 0;
    for e in std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))? {
        let p: PathBuf = e.map_err(|e| e.to_string())?.path();
        let name = p
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_owned();
        let Some(i) = STAGES.iter().position(|s| name.starts_with(s)) else {
            continue;
        };
        let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        let mut seed = vec![u8::try_from(i).unwrap_or(0)];
        seed.extend_from_slice(&bytes);
        write(&corpus.join("checkpoint"), &name, &seed)?;
        n += 1;
    }
    println!("seeds: {n} checkpoint files of {}", dir.display());
    if n == 0 {
        return Err(format!("no checkpoint file in {}", dir.display()));
    }
    Ok(())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let r = match args.get(1..).unwrap_or_default() {
        [what, src, corpus] if what == "recording" => {
            from_recording(Path::new(src), Path::new(corpus), 3, 4)
        }
        [what, src, corpus] if what == "checkpoints" => {
            from_checkpoints(Path::new(src), Path::new(corpus))
        }
        _ => Err("usage: seeds recording RUN.mcap CORPUS | seeds checkpoints DIR CORPUS".into()),
    };
    if let Err(e) = r {
        eprintln!("seeds: {e}");
        std::process::exit(2);
    }
}
