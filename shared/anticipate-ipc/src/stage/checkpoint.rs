//! A stage's checkpoints (bincode files saved every `CHECKPOINT_EVERY`
//! ticks with `--checkpoint`, read back on `--resume`) and its part in the
//! launcher's restart protocol (`RECONNECT`, `RECONNECTED`, `RESUME`).

use super::{Opened, StageArgs, StageError};
use crate::ipc::{
    self, ConnectError, Input, Ipc, Output, ReadPosition, SignalInbox, TransferError, Wakeable,
};
use crate::topics::Namespace;
use std::cell::Cell;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Ticks between two checkpoints of a stage. It bounds what a restarted
/// stage must re-read, which the publishers' history (`replay_capacity`)
/// must cover together with a reader's buffer and a batch.
pub const CHECKPOINT_EVERY: u64 = 32;

/// What a lock-step publisher keeps for a restarted reader, in samples:
/// more than the reader's buffer, the ticks since its last checkpoint and
/// the largest batch together (see `ipc::Outbox::with_replay`).
pub fn replay_capacity(delay_ticks: u64) -> usize {
    4 * ipc::buffer_for_delay(delay_ticks)
}

/// Where `anticipate launch --restart` keeps the checkpoints of a namespace's
/// services: in memory (`/dev/shm/anticipate-<domain>-<namespace>/`, private to the
/// user), since they guard against a process crash, not a machine crash,
/// and a file on disk costs ten times as much to replace (docs/benchmarks-history.md).
/// Falls back to the temporary folder where there is no /dev/shm.
pub fn checkpoint_dir(ns: &Namespace) -> PathBuf {
    let shm = Path::new("/dev/shm");
    let base = if shm.is_dir() {
        shm.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    base.join(format!(
        "anticipate-{}-{}",
        crate::ipc::domain(),
        ns.as_str()
    ))
}

/// The file, beside the checkpoints, that the launcher keeps while it
/// restarts a stage; it holds the stage's name (see `ipc::Outbox::with_replay`).
pub const RESTART_MARKER: &str = "restarting";

/// The restart marker beside the checkpoint file `checkpoint`.
pub fn restart_marker(checkpoint: &Path) -> PathBuf {
    checkpoint.with_file_name(RESTART_MARKER)
}

/// The events of a restart: the launcher fires `RECONNECT` once a
/// restarted stage's ports exist; every stage then connects to the new
/// ports, replays to a returned reader and answers on `RECONNECTED` with
/// its index in `graph::SERVICES`; when the restarted stage's readers
/// have answered, the launcher fires `RESUME` and the restarted stage goes on.
pub const RECONNECT: &str = "restart/reconnect";
/// See `RECONNECT`.
pub const RECONNECTED: &str = "restart/reconnected";
/// See `RECONNECT`.
pub const RESUME: &str = "restart/resume";

/// Why a checkpoint could not be written or read.
#[derive(Debug)]
pub struct CheckpointError {
    /// The checkpoint file.
    pub path: PathBuf,
    /// What went wrong.
    pub detail: String,
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "checkpoint {}: {}", self.path.display(), self.detail)
    }
}

/// A stage's saved state: the stage `P` and where its ports stood.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Snapshot<P> {
    /// The tick the state is at (the first field: the launcher reads it
    /// alone to report where a restart resumes).
    tick: u64,
    /// Each output's next sequence number, in the order of the graph row.
    sent: Vec<u64>,
    /// Each input's position, in the order of the graph row.
    read: Vec<ReadPosition>,
    /// What each output keeps for a restarted reader (lock-step), encoded
    /// (`Output::kept`), in the order of the graph row.
    kept: Vec<serde_bytes::ByteBuf>,
    /// The stage's own state.
    progress: P,
}

/// The most a checkpoint's decoding may allocate (a damaged file is an
/// error, not a huge allocation).
const CHECKPOINT_LIMIT: usize = 64 << 20;

/// Reads the tick of a checkpoint file without knowing its stage.
pub fn checkpoint_tick(path: &Path) -> Option<u64> {
    let bytes = std::fs::read(path).ok()?;
    bincode::serde::decode_from_slice::<u64, _>(&bytes, bincode::config::standard())
        .ok()
        .map(|(t, _)| t)
}

/// A checkpoint file's bytes as a stage `P` saved them, or why not (at
/// most `CHECKPOINT_LIMIT` allocated, whatever the bytes say).
fn decode<P: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<Snapshot<P>, String> {
    let (snap, _): (Snapshot<P>, usize) = bincode::serde::decode_from_slice(
        bytes,
        bincode::config::standard().with_limit::<CHECKPOINT_LIMIT>(),
    )
    .map_err(|e| format!("cannot decode: {e}"))?;
    Ok(snap)
}

/// What a restarted stage `S` would resume from, given a checkpoint file's
/// `bytes`: its tick and state, or why the file is refused. The fuzz
/// target `checkpoint` (fuzz/) runs it on every stage's type.
pub fn decode_checkpoint<S: super::Stage>(bytes: &[u8]) -> Result<(u64, S), String> {
    decode::<S>(bytes).map(|s| (s.tick, s.progress))
}

/// A stage's outputs, one after the other (`Outputs::each` on its ports).
pub(super) type EachOutput<'a> = &'a mut dyn FnMut(
    &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
) -> Result<(), TransferError>;

/// A stage's checkpoints and its part in a restart.
pub(super) struct Checkpoints {
    process: &'static str,
    path: Option<PathBuf>,
    resume: bool,
    crash_at: Option<u64>,
    next_due: Cell<u64>,
    index: usize,
    reconnect: Option<SignalInbox>,
    resume_signal: Option<SignalInbox>,
}

impl Checkpoints {
    /// The checkpoints of the stage `process` as its arguments ask. Made
    /// before the stage's publishers (the launcher's restart events may
    /// follow right after).
    pub(super) fn new(
        args: &StageArgs,
        node: &Opened,
        process: &'static str,
    ) -> Result<Self, StageError> {
        let reconnect = match args.checkpoint {
            Some(_) => Some(node.ipc.signal_listener(RECONNECT)?),
            None => None,
        };
        let resume_signal = match args.resume {
            true => Some(node.ipc.signal_listener(RESUME)?),
            false => None,
        };
        Ok(Self {
            process,
            path: args.checkpoint.clone(),
            resume: args.resume,
            crash_at: args.crash_at_tick,
            next_due: Cell::new(0),
            index: crate::graph::index_of(process).unwrap_or(0),
            reconnect,
            resume_signal,
        })
    }

    /// On `--resume`: the saved state, with the positions of the inputs
    /// and, for each output, its next sequence number and what it kept
    /// (`Output::kept`) restored. None if the stage crashed before
    /// its first checkpoint: it then starts from the beginning.
    pub(super) fn resume<P: serde::de::DeserializeOwned>(
        &self,
        inputs: &[&dyn Input],
        outputs: EachOutput<'_>,
    ) -> Result<Option<P>, StageError> {
        let Some(snap) = self.load::<P>()? else {
            return Ok(None);
        };
        eprintln!(
            "{}: resuming from the checkpoint of tick {}",
            self.process, snap.tick
        );
        for (i, pos) in inputs.iter().zip(&snap.read) {
            i.resume_at(*pos);
        }
        let mut saved = snap.sent.into_iter().zip(snap.kept);
        let mut bad = None;
        outputs(&mut |o| {
            if let Some((seq, kept)) = saved.next() {
                o.resume_seq(seq);
                if let Err(e) = o.restore_kept(&kept) {
                    bad.get_or_insert(e);
                }
            }
            Ok(())
        })?;
        match bad {
            Some(detail) => Err(self.error(detail).into()),
            None => Ok(Some(snap.progress)),
        }
    }

    /// Whether a checkpoint is due at `tick` (and the crash test point).
    pub(super) fn due(&self, tick: u64) -> bool {
        self.crash_point(tick);
        self.path.is_some() && tick >= self.next_due.get()
    }

    /// Fault injection (hidden --crash-at-tick): at `tick` or later, die as
    /// a crash would. The runner calls it for every input sample, before the
    /// stage handles it (so that the crash comes with output still to send),
    /// and at every checkpoint check.
    pub(super) fn crash_point(&self, tick: u64) {
        if self.crash_at.is_some_and(|c| tick >= c) {
            let _ = rustix::process::kill_process(
                rustix::process::getpid(),
                rustix::process::Signal::KILL,
            );
        }
    }

    /// Saves `progress` at `tick` with where the ports stand: each
    /// output's next sequence number and what it kept (atomically: a crash
    /// while saving leaves the previous checkpoint).
    pub(super) fn save<P: serde::Serialize>(
        &self,
        tick: u64,
        outputs: EachOutput<'_>,
        inputs: &[&dyn Input],
        progress: &P,
    ) -> Result<(), StageError> {
        let Some(path) = &self.path else {
            return Ok(());
        };
        let err = |detail: String| CheckpointError {
            path: path.clone(),
            detail,
        };
        let (mut sent, mut kept) = (Vec::new(), Vec::new());
        outputs(&mut |o| {
            sent.push(o.seq());
            kept.push(serde_bytes::ByteBuf::from(o.kept()));
            Ok(())
        })?;
        let snap = Snapshot {
            tick,
            sent,
            kept,
            read: inputs.iter().map(|i| i.position()).collect(),
            progress,
        };
        let bytes = bincode::serde::encode_to_vec(&snap, bincode::config::standard())
            .map_err(|e| err(format!("cannot encode: {e}")))?;
        anticipate_model::output::write_atomic(path, &bytes).map_err(|e| err(e.to_string()))?;
        self.next_due.set(tick + CHECKPOINT_EVERY);
        Ok(())
    }

    fn error(&self, detail: String) -> CheckpointError {
        CheckpointError {
            path: self.path.clone().unwrap_or_default(),
            detail,
        }
    }

    fn load<P: serde::de::DeserializeOwned>(&self) -> Result<Option<Snapshot<P>>, StageError> {
        let Some(path) = self.path.as_ref().filter(|_| self.resume) else {
            return Ok(None);
        };
        let err = |detail: String| CheckpointError {
            path: path.clone(),
            detail,
        };
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(err(e.to_string()).into()),
        };
        let snap = decode::<P>(&bytes).map_err(err)?;
        self.next_due
            .set(snap.tick.saturating_add(CHECKPOINT_EVERY));
        Ok(Some(snap))
    }

    /// Whether the launcher announced a restart of another stage since the
    /// last call (`RECONNECT`).
    pub(super) fn restart_announced(&self) -> bool {
        self.reconnect.as_ref().is_some_and(|r| r.fired())
    }

    /// Answers the launcher (`RECONNECTED`): this stage is ready.
    pub(super) fn answer(&self, ipc: &Ipc) -> Result<(), ConnectError> {
        ipc.signal_id(RECONNECTED, self.index)
    }

    /// The restart event, for the stage's wait set.
    pub(super) fn wakeable(&self) -> Option<&dyn Wakeable> {
        self.reconnect.as_ref().map(|r| r as &dyn Wakeable)
    }

    /// After a resume: waits (at most `STARTUP`) until the launcher says
    /// that the readers of this stage's outputs are connected.
    pub(super) fn await_resume(&self, ipc: &Ipc) -> Result<(), StageError> {
        let Some(go) = &self.resume_signal else {
            return Ok(());
        };
        // Tell the launcher that this stage's ports are up.
        self.answer(ipc)?;
        let startup = super::STARTUP;
        let until = Instant::now() + startup;
        while !go.fired() {
            if Instant::now() >= until || ipc::pending_signal().is_some() {
                return Err(ConnectError::Port {
                    service: ipc.namespace().service(RESUME),
                    detail: format!(
                        "the launcher did not say to resume within {} s",
                        startup.as_secs()
                    ),
                }
                .into());
            }
            // Once per restart: iceoryx2's blocking wait needs a waitset.
            std::thread::sleep(Duration::from_millis(1));
        }
        // The launcher's RECONNECT of this restart was for the others.
        let _ = self.restart_announced();
        Ok(())
    }
}
