//! The `frame` topic's sending side: a frame written in place into a
//! loaned sample, and in lock-step with `--restart` what the last frames
//! were made of, to render them again for a restarted reader.

use super::frames::Factory;
use super::outbox::EachSubscriber;
use super::replay::{Replay, Replays};
use super::{Ipc2, LOSSLESS_PREFIX, TransferError};
use crate::samples::{FrameHeader, HasHeader};
use anticipate_model::ScheduledWorld;
use anticipate_model::camera::{CameraConfig, Renderer};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use std::sync::{Arc, Mutex};

/// The sending side of a frame topic.
pub struct FrameOutbox {
    pub(super) service_name: String,
    pub(super) factory: Factory,
    pub(super) publisher: Publisher<Ipc2, [u8], FrameHeader>,
    pub(super) notifier: Notifier<Ipc2>,
    pub(super) seq: u64,
    pub(super) lock_step: bool,
    pub(super) lossy: Arc<Mutex<Vec<u128>>>,
    pub(super) max_bytes: usize,
    pub(super) last_tick: Option<u64>,
    pub(super) last_sent: bool,
    pub(super) camera: Option<Renderer>,
    /// Lock-step with `--restart`: what the last frames were made of, to
    /// render them again for a restarted reader (`with_replay`).
    pub(super) replay: Option<Replay<KeptFrame>>,
    /// A frame was sent since the last flush.
    pub(super) pending: bool,
    /// Real time: the next frame, rendered ahead into a loan
    /// (`prepare_view`), and what it was made of.
    pub(super) ready: Option<(FrameSample, KeptFrame)>,
}

/// A loaned frame.
pub(super) type FrameSample = SampleMut<Ipc2, [u8], FrameHeader>;

/// What one frame was made of: a frame is a pure function of the ball's
/// and the camera's positions and the tick (`Renderer::render`: the noise is
/// seeded by the tick), so a publisher keeps these 112 bytes, not the
/// pixels, for a restarted reader, and renders the frame again to the
/// byte.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct KeptFrame {
    /// The header as it was sent (its `seq`, flags and stamps).
    header: FrameHeader,
    /// The ball's position, as `render` takes it.
    ball: [f64; 2],
    /// The camera's.
    camera: [f64; 2],
}

const _: () = assert!(size_of::<KeptFrame>() == 112);

impl KeptFrame {
    /// What the camera sees of `world` under the common `header`, with the
    /// control the world applied to reach it.
    fn of(renderer: &Renderer, header: crate::samples::Header, world: &ScheduledWorld) -> Self {
        let w = &world.world;
        let (x, c) = (w.x(), w.camera());
        let u = [world.applied[0], world.applied[1]];
        Self {
            header: FrameHeader::for_camera(renderer.config(), header, u),
            ball: [x[2], x[3]],
            camera: [c[2], c[3]],
        }
    }

    /// What the pixels are a function of: the tick (the noise), the ball's
    /// and the camera's positions.
    fn pixels(&self) -> (u64, [f64; 2], [f64; 2]) {
        (self.header.header.tick, self.ball, self.camera)
    }
}

impl FrameOutbox {
    /// Publishes one frame written in place: `fill` gets the loaned
    /// shared-memory bytes (`header.bytes()` of them, zeroed by iceoryx2)
    /// and writes the pixels there. `seq` and `published_ns` (when the
    /// pixels were written) are set here;
    /// the readers are woken at once (a frame is worth a wake-up).
    pub fn send_in_place(
        &mut self,
        header: FrameHeader,
        fill: impl FnOnce(&mut [u8]),
    ) -> Result<(), TransferError> {
        let len = self.length(&header)?;
        let mut sample = self.loan_zeroed(len)?;
        fill(sample.payload_mut());
        *sample.user_header_mut() = self.stamp(header);
        sample.send().map_err(|e| self.error(format!("{e:?}")))?;
        self.sent()
    }

    /// The camera whose view `send_view` renders.
    pub fn for_camera(mut self, cfg: &CameraConfig) -> Self {
        self.camera = Some(Renderer::new(cfg));
        self
    }

    /// Keeps what the last `capacity` frames were made of, to render them
    /// again for a restarted reader (lock-step only, as
    /// `Outbox::with_replay`, whose policy this is; `marker` likewise).
    pub fn with_replay(mut self, capacity: usize, marker: std::path::PathBuf) -> Self {
        if self.lock_step {
            self.replay = Some(Replay::new(capacity, marker));
        }
        self
    }

    /// Publishes what the camera (`for_camera`) sees of the world at its
    /// tick (the ball at x's image position, the texture placed by the
    /// camera's c), rendered in place (`Renderer::render`), under the common
    /// `header` and with the control the world applied to reach it. Without
    /// a camera it publishes nothing.
    pub fn send_view(
        &mut self,
        header: crate::samples::Header,
        world: &ScheduledWorld,
    ) -> Result<(), TransferError> {
        Replays::replay_restored(self)?;
        let Some(renderer) = self.camera.take() else {
            return Ok(());
        };
        let view = KeptFrame::of(&renderer, header, world);
        // Rendered ahead, if of the same pixels (the header is this one's).
        let ahead = self
            .ready
            .take()
            .filter(|(_, v)| v.pixels() == view.pixels());
        let sample = match ahead {
            Some((s, _)) => Ok(s),
            None => self.loan_rendered(&renderer, &view),
        };
        let sent = sample.and_then(|s| self.send_sample(s, view, true));
        self.camera = Some(renderer);
        sent
    }

    /// Real time: renders ahead, into a loan it holds, the frame that
    /// `send_view` of the same `header` and `world` sends next, so that
    /// the rendering is off the control loop's path (the world calls it
    /// once it has x(k + 1), while it waits for tick k + 1's deadline: a
    /// camera whose frame is read out the moment it is exposed). A
    /// `send_view` of another view renders its own.
    pub fn prepare_view(
        &mut self,
        header: crate::samples::Header,
        world: &ScheduledWorld,
    ) -> Result<(), TransferError> {
        self.ready = None;
        let Some(renderer) = self.camera.take() else {
            return Ok(());
        };
        let view = KeptFrame::of(&renderer, header, world);
        let sample = self.loan_rendered(&renderer, &view);
        self.camera = Some(renderer);
        self.ready = Some((sample?, view));
        Ok(())
    }

    /// A loaned sample with `view` rendered into it.
    fn loan_rendered(
        &self,
        renderer: &Renderer,
        view: &KeptFrame,
    ) -> Result<FrameSample, TransferError> {
        let len = self.length(&view.header)?;
        let mut sample = self.loan_zeroed(len)?;
        let tick = view.header.header.tick;
        renderer.render(view.ball, view.camera, tick, sample.payload_mut());
        Ok(sample)
    }

    /// Sends a rendered frame: a new one (`fresh`: stamped, kept, its
    /// sequence number taken) or one sent before, again as it was.
    fn send_sample(
        &mut self,
        mut sample: FrameSample,
        mut view: KeptFrame,
        fresh: bool,
    ) -> Result<(), TransferError> {
        if fresh {
            view.header = self.stamp(view.header);
        }
        *sample.user_header_mut() = view.header;
        sample.send().map_err(|e| self.error(format!("{e:?}")))?;
        if !fresh {
            return self.notify();
        }
        if let Some(r) = &mut self.replay {
            r.keep(view);
        }
        self.sent()
    }

    /// With `with_replay`: waits while a pipeline reader is missing and
    /// renders the kept frames again when one has come back
    /// (`Outbox::check_readers`).
    pub fn check_readers(&mut self) -> Result<(), TransferError> {
        Replays::check_readers(self)
    }

    /// Publishes one frame from the caller's own bytes, copied into the
    /// loaned sample (what a transport without loans costs: one copy);
    /// `published_ns` is when the copy began.
    pub fn send_copy(&mut self, header: FrameHeader, pixels: &[u8]) -> Result<(), TransferError> {
        // Stamped before the copy: the copy is this transport's cost.
        let header = self.stamp(header);
        self.copy(header, pixels)?;
        self.sent()
    }

    /// Publishes a frame that another publisher made, header and all (a
    /// bridge's copy of a frame from another host), copied in: its `seq`
    /// goes on, so that the readers here count what the link lost.
    pub fn forward(&mut self, header: FrameHeader, pixels: &[u8]) -> Result<(), TransferError> {
        self.copy(header, pixels)?;
        self.pending = true;
        self.notify()?;
        if self.lock_step {
            self.refresh_lossy();
        }
        Ok(())
    }

    fn copy(&mut self, header: FrameHeader, pixels: &[u8]) -> Result<(), TransferError> {
        let len = self.length(&header)?;
        if pixels.len() != len {
            return Err(self.error(format!(
                "{} bytes of pixels for a frame of {len}",
                pixels.len()
            )));
        }
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.error(format!("{e:?}")))?;
        let mut sample = sample.write_from_slice(pixels);
        *sample.user_header_mut() = header;
        sample.send().map_err(|e| self.error(format!("{e:?}")))?;
        Ok(())
    }

    /// A loaned frame of `len` bytes, zeroed in one `memset`. iceoryx2's
    /// `loan_slice` initialises a slice element by element through a
    /// closure: at opt-level 0 (the tests' build) a loop over every pixel
    /// that took a tenth of the tests' CPU.
    fn loan_zeroed(&self, len: usize) -> Result<FrameSample, TransferError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.error(format!("{e:?}")))?;
        let payload = sample.payload_mut();
        // SAFETY: the pointer and length are those of the loaned payload,
        // which this sample borrows exclusively.
        unsafe { std::ptr::write_bytes(payload.as_mut_ptr(), 0, payload.len()) };
        // SAFETY: every byte of the payload was written just above, and
        // every bit pattern is a valid `u8`.
        Ok(unsafe { sample.assume_init() })
    }

    /// The payload length of a frame with `header`, if it is within this
    /// publisher's bound.
    fn length(&self, header: &FrameHeader) -> Result<usize, TransferError> {
        let len = usize::try_from(header.bytes()).unwrap_or(usize::MAX);
        if len > self.max_bytes {
            return Err(self.error(format!(
                "a frame of {len} bytes on a topic of at most {}",
                self.max_bytes
            )));
        }
        Ok(len)
    }

    pub(super) fn stamp(&mut self, mut header: FrameHeader) -> FrameHeader {
        let h = header.header_mut();
        h.seq = self.seq;
        if self.last_tick == Some(h.tick) {
            h.flags |= crate::samples::FLAG_LAST_TICK;
            self.last_sent = true;
        }
        h.published_ns = crate::clock::now_ns();
        header
    }

    /// Marks the frame of `tick` with `FLAG_LAST_TICK` when it is sent.
    pub fn with_last_tick(mut self, tick: u64) -> Self {
        self.last_tick = Some(tick);
        self
    }

    /// How many lossless readers (the pipeline's own) read frames now.
    pub fn lossless_subscribers(&self) -> usize {
        let mut n = 0;
        self.factory.dynamic_config().list_subscribers(|d| {
            n += usize::from(d.subscriber_name.as_str().starts_with(LOSSLESS_PREFIX));
            CallbackProgression::Continue
        });
        n
    }

    pub(super) fn sent(&mut self) -> Result<(), TransferError> {
        self.seq += 1;
        self.pending = true;
        self.notify()?;
        if self.lock_step {
            self.refresh_lossy();
        }
        Ok(())
    }

    fn notify(&self) -> Result<(), TransferError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| self.error(format!("{e:?}")))
    }

    fn error(&self, detail: String) -> TransferError {
        TransferError::Send {
            service: self.service_name.clone(),
            detail,
        }
    }

    /// Re-reads which readers may be dropped from under backpressure (all
    /// but the lossless ones).
    pub(super) fn refresh_lossy(&mut self) {
        super::outbox::refresh_lossy(&self.lossy, |f| {
            self.factory.dynamic_config().list_subscribers(f)
        });
    }

    /// The sequence number the next frame gets.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Readers of the topic now.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// The service name.
    pub fn service_name(&self) -> &str {
        &self.service_name
    }
}

impl Replays for FrameOutbox {
    type Kept = KeptFrame;
    fn replay_mut(&mut self) -> &mut Option<Replay<KeptFrame>> {
        &mut self.replay
    }
    fn list_subscribers(&self, f: EachSubscriber<'_>) {
        self.factory.dynamic_config().list_subscribers(f);
    }
    fn finished(&self) -> bool {
        self.last_sent
    }
    fn service(&self) -> &str {
        &self.service_name
    }
    /// Renders the kept frames again, in order, as they were sent.
    fn resend(&mut self, r: &Replay<KeptFrame>) -> Result<(), TransferError> {
        let Some(renderer) = self.camera.take() else {
            return Ok(());
        };
        let sent = r.ring.iter().try_for_each(|v| {
            let sample = self.loan_rendered(&renderer, v)?;
            self.send_sample(sample, *v, false)
        });
        self.camera = Some(renderer);
        sent
    }
}

/// The frame topic as a stage's runner sees its output: every frame wakes
/// its readers when it is sent, so a flush only looks for a restarted
/// reader (lock-step with `with_replay`).
impl super::Output for FrameOutbox {
    fn guard(&mut self) -> Result<(), TransferError> {
        self.check_readers()
    }
    fn flush(&mut self) -> Result<(), TransferError> {
        if std::mem::take(&mut self.pending) && self.lock_step {
            self.check_readers()?;
        }
        Ok(())
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn resume_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn finish(&mut self) {
        self.last_sent = true;
    }
    fn sent_last(&self) -> bool {
        self.last_sent
    }
    fn lossless_readers(&self) -> usize {
        self.lossless_subscribers()
    }
    fn kept(&self) -> Vec<u8> {
        self.replay.as_ref().map(Replay::bytes).unwrap_or_default()
    }
    fn restore_kept(&mut self, bytes: &[u8]) -> Result<(), String> {
        match &mut self.replay {
            Some(r) => r.restore(bytes, &self.service_name),
            None => Ok(()),
        }
    }
}
