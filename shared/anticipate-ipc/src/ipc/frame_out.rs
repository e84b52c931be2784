//! The `frame` topic's sending side: a frame written in place into a
//! loaned sample, and in lock-step with `--restart` what the last frames
//! were made of, to render them again for a restarted reader.

use super::outbox::Outbox;
use super::payload::Pixels;
use super::replay::{Replay, Resend};
use super::{Ipc2, TransferError};
use crate::samples::{FrameHeader, HasHeader};
use anticipate_model::ScheduledWorld;
use anticipate_model::camera::{CameraConfig, Renderer};
use iceoryx2::sample_mut::SampleMut;

/// The sending side of the camera's frames.
pub type FrameOutbox = Outbox<Pixels>;

/// A frame publisher's own state (`Payload::Sending` of `Pixels`).
pub struct FrameSending {
    /// The largest frame this publisher's shared memory takes.
    pub(super) max_bytes: usize,
    /// The camera whose view `send_view` renders.
    pub(super) camera: Option<Renderer>,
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
pub struct KeptFrame {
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

impl Outbox<Pixels> {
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
        self.own.camera = Some(Renderer::new(cfg));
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
        self.replay_restored()?;
        let Some(renderer) = self.own.camera.take() else {
            return Ok(());
        };
        let view = KeptFrame::of(&renderer, header, world);
        // Rendered ahead, if of the same pixels (the header is this one's).
        let ahead = self
            .own
            .ready
            .take()
            .filter(|(_, v)| v.pixels() == view.pixels());
        let sample = match ahead {
            Some((s, _)) => Ok(s),
            None => self.loan_rendered(&renderer, &view),
        };
        let sent = sample.and_then(|s| self.send_sample(s, view, true));
        self.own.camera = Some(renderer);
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
        self.own.ready = None;
        let Some(renderer) = self.own.camera.take() else {
            return Ok(());
        };
        let view = KeptFrame::of(&renderer, header, world);
        let sample = self.loan_rendered(&renderer, &view);
        self.own.camera = Some(renderer);
        self.own.ready = Some((sample?, view));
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
        if len > self.own.max_bytes {
            return Err(self.error(format!(
                "a frame of {len} bytes on a topic of at most {}",
                self.own.max_bytes
            )));
        }
        Ok(len)
    }

    /// `header` stamped as a new frame's (`Outbox::stamp_header`).
    pub(super) fn stamp(&mut self, mut header: FrameHeader) -> FrameHeader {
        self.stamp_header(header.header_mut());
        header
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
}

impl Resend<KeptFrame> for FrameOutbox {
    /// Renders the kept frames again, in order, as they were sent.
    fn resend(&mut self, r: &Replay<KeptFrame>) -> Result<(), TransferError> {
        let Some(renderer) = self.own.camera.take() else {
            return Ok(());
        };
        let sent = r.ring.iter().try_for_each(|v| {
            let sample = self.loan_rendered(&renderer, v)?;
            self.send_sample(sample, *v, false)
        });
        self.own.camera = Some(renderer);
        sent
    }
    /// Every frame wakes its readers when it is sent, so a batch's end only
    /// looks for a restarted reader (lock-step with `with_replay`).
    fn end_batch(&mut self) -> Result<(), TransferError> {
        if std::mem::take(&mut self.pending) && self.lock_step {
            self.check_readers()?;
        }
        Ok(())
    }
}
