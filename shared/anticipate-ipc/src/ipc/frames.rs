//! The `frame` topic's ports: an iceoryx2 slice service of bytes with a
//! `FrameHeader` as its user header. A publisher writes a frame in place
//! into a loaned sample (no buffer of its own, no copy); a reader gets the
//! shared-memory sample itself (`Frame`), checked before it is handed on.
//!
//! Its buffers are its own: a frame is 0.3 to 64 MiB, so the topic keeps a
//! few (`FRAME_BUFFER` a reader, `FRAME_SUBSCRIBERS` readers), not a delay
//! line's worth; `frame_segment_bytes` is what one publisher's shared
//! memory then holds. The policy is the other topics' (`ipc`'s module
//! docs): real time overflows, lock-step waits for a lossless reader.

use super::frame_out::{FrameOutbox, FrameSending};
use super::payload::Pixels;
use super::{ConnectError, FrameInbox, Ipc, Ipc2, MAX_NODES, Mode, ReaderWake};
use crate::samples::FrameHeader;
use anticipate_model::camera::Encoding;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

/// Frames a reader's buffer holds.
pub const FRAME_BUFFER: usize = 2;
/// Most readers of a frame topic: its tracker, and tools (`tap`, `record`,
/// `view`, the bridge, ...).
pub const FRAME_SUBSCRIBERS: usize = 6;
/// Frames a reader may hold at once (the one it reads and the one before).
pub const FRAME_BORROWED: usize = 2;
/// Frames a publisher may have on loan at once (the one it writes).
const FRAME_LOANED: usize = 1;

/// The bytes of shared memory one publisher of `frame_bytes` frames holds:
/// iceoryx2 allocates `subscribers x (buffer + borrowed) + history +
/// loaned` chunks of a frame each (`required_amount_of_samples_per_data_segment`,
/// history 0 here). The headers' chunks and the event service add a few
/// KiB beside it.
pub fn frame_segment_bytes(frame_bytes: usize) -> usize {
    (FRAME_SUBSCRIBERS * (FRAME_BUFFER + FRAME_BORROWED) + FRAME_LOANED) * frame_bytes
}

pub(super) type Factory = PubSubFactory<Ipc2, [u8], FrameHeader>;

/// One frame as it lies in shared memory, its header checked against its
/// payload.
pub struct Frame {
    pub(super) sample: Sample<Ipc2, [u8], FrameHeader>,
    pub(super) encoding: Encoding,
}

impl Frame {
    /// The fixed-size part.
    pub fn header(&self) -> &FrameHeader {
        self.sample.user_header()
    }

    /// The pixels: `stride * height` bytes, rows top to bottom.
    pub fn pixels(&self) -> &[u8] {
        self.sample.payload()
    }

    /// Its encoding (checked).
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }
}

impl Ipc {
    pub(super) fn frame_service(&self, topic: &str, create: bool) -> Result<Factory, ConnectError> {
        let (s, name) = self.service_name(topic)?;
        let builder = || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<[u8]>()
                .user_header::<FrameHeader>()
        };
        let err = |detail: String| ConnectError::Service {
            service: s.clone(),
            detail,
        };
        if create {
            builder()
                .max_subscribers(FRAME_SUBSCRIBERS)
                .max_publishers(super::MAX_PUBLISHERS)
                .max_nodes(MAX_NODES)
                .subscriber_max_buffer_size(FRAME_BUFFER)
                .subscriber_max_borrowed_samples(FRAME_BORROWED)
                .history_size(0)
                .enable_safe_overflow(self.mode == Mode::RealTime)
                .open_or_create()
                .map_err(|e| err(super::domain::explain(e)))
        } else {
            builder().open().map_err(|e| {
                use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
                match e {
                    PublishSubscribeOpenError::DoesNotExist => {
                        ConnectError::NotRunning { service: s.clone() }
                    }
                    e => err(format!("{e:?}")),
                }
            })
        }
    }

    /// The publisher of frames of at most `max_bytes` on `<namespace>/<topic>`,
    /// creating the topic if needed.
    pub fn publish_frames(
        &self,
        topic: &str,
        max_bytes: usize,
    ) -> Result<FrameOutbox, ConnectError> {
        let own = FrameSending {
            max_bytes,
            camera: None,
            ready: None,
        };
        self.publisher::<Pixels>(
            topic,
            |b| {
                b.initial_max_slice_len(max_bytes.max(1))
                    .max_loaned_samples(FRAME_LOANED)
            },
            own,
        )
    }

    /// A reader of `<namespace>/<topic>`'s frames as `role` (`lossless`:
    /// never dropped from in lock-step; `create`: a stage's, which makes
    /// the topic if needed, where a tool fails with `NotRunning`), woken
    /// at every frame whatever `Ipc::set_reader_wake` says. Its ticks'
    /// window is the other topics' (a delay line's), not the frames'
    /// buffer: in real time a reader that falls behind by more than two
    /// frames (the bridge putting one on a slow link) jumps further, and a
    /// window of two refused the frame after such a jump, the last tick's
    /// too, for good.
    pub fn subscribe_frames(
        &self,
        topic: &str,
        role: &str,
        lossless: bool,
        create: bool,
    ) -> Result<FrameInbox, ConnectError> {
        self.subscriber::<Pixels>(topic, role, lossless, create, ReaderWake::PerBatch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::TransferError;
    use crate::samples::FrameError;
    use crate::samples::Header;
    use crate::topics::Namespace;
    use anticipate_model::camera::CameraConfig;

    fn ipc(tag: &str, mode: Mode) -> Ipc {
        let ns = Namespace::new(&format!("ut-frames-{tag}-{}", std::process::id()));
        let ns = ns.unwrap_or_else(|e| panic!("{e}"));
        Ipc::new(&ns, "test", mode, 64).unwrap_or_else(|e| panic!("{e}"))
    }

    fn header(cfg: &CameraConfig, tick: u64) -> FrameHeader {
        let h = Header {
            tick,
            ..Header::default()
        };
        FrameHeader::for_camera(cfg, h, [0.5, -0.5])
    }

    /// Frames written in place and copied arrive whole, in order, as the
    /// shared-memory sample itself; a frame over the publisher's bound is
    /// refused at the sender, naming both sizes.
    #[test]
    fn frames_arrive_whole_and_in_order_and_an_oversized_one_is_refused() {
        let ipc = ipc("whole", Mode::LockStep);
        let cfg = CameraConfig::default();
        let bytes = cfg.frame_bytes();
        let mut out = ipc
            .publish_frames("frame", bytes)
            .unwrap_or_else(|e| panic!("{e}"));
        let inbox = ipc
            .subscribe_frames("frame", "tracker", true, true)
            .unwrap_or_else(|e| panic!("{e}"));
        inbox.connect().unwrap_or_else(|e| panic!("{e}"));
        let mut got = Vec::new();
        let mut take = |inbox: &FrameInbox| {
            inbox
                .drain(|f| {
                    let p = f.pixels();
                    got.push((f.header().header.tick, p.len(), p[0], p[bytes - 1]));
                    Ok::<_, TransferError>(())
                })
                .unwrap_or_else(|e| panic!("{e}"))
        };
        out.send_in_place(header(&cfg, 0), |p| p.fill(7))
            .unwrap_or_else(|e| panic!("{e}"));
        take(&inbox);
        let own = vec![9u8; bytes];
        out.send_copy(header(&cfg, 1), &own)
            .unwrap_or_else(|e| panic!("{e}"));
        take(&inbox);
        assert_eq!(got, [(0, bytes, 7, 7), (1, bytes, 9, 9)]);
        assert_eq!((inbox.lost(), inbox.refused()), (0, [0; 3]));

        let mut big = header(&cfg, 2);
        big.height += 1;
        let err = out.send_in_place(big, |_| {}).err().map(|e| e.to_string());
        let err = err.unwrap_or_default();
        assert!(err.contains(&format!("at most {bytes}")), "{err}");
        assert_eq!(frame_segment_bytes(bytes), 25 * bytes);
    }

    /// A frame whose header lies about its size (a buggy or hostile
    /// publisher: this one writes raw headers) is counted and not handed
    /// on, nor is one whose tick lies beyond what the stream can be; the
    /// frames after them are.
    #[test]
    fn a_frame_that_lies_about_its_size_or_tick_is_refused_and_counted() {
        let mut ipc = ipc("lies", Mode::RealTime);
        // A run of 10^10 ticks read from its start: 10^9 is within the run,
        // but not within a frame buffer's jump of tick 0.
        ipc.limit_ticks(10_000_000_000, true);
        let cfg = CameraConfig {
            width: 64,
            height: 48,
            ..CameraConfig::default()
        };
        let bytes = cfg.frame_bytes();
        let mut out = ipc
            .publish_frames("frame", 2 * bytes)
            .unwrap_or_else(|e| panic!("{e}"));
        let inbox = ipc
            .subscribe_frames("frame", "tracker", true, true)
            .unwrap_or_else(|e| panic!("{e}"));
        inbox.connect().unwrap_or_else(|e| panic!("{e}"));
        let mut ticks = Vec::new();
        let mut send = |h: FrameHeader, len: usize| {
            // Raw: a header may say one size on a payload of another.
            let mut sample = out
                .publisher
                .loan_slice(len)
                .unwrap_or_else(|e| panic!("{e:?}"));
            *sample.user_header_mut() = out.stamp(h);
            sample.send().unwrap_or_else(|e| panic!("{e:?}"));
            out.sent().unwrap_or_else(|e| panic!("{e}"));
            inbox
                .drain(|f| {
                    ticks.push(f.header().header.tick);
                    Ok::<_, TransferError>(())
                })
                .unwrap_or_else(|e| panic!("{e}"));
        };
        send(header(&cfg, 0), bytes);
        send(header(&cfg, 1), bytes / 2);
        send(header(&cfg, 1_000_000_000), bytes);
        send(header(&cfg, 1), bytes);
        assert_eq!(ticks, [0, 1]);
        let (n, last) = inbox.malformed();
        assert_eq!(n, 1);
        assert!(matches!(last, Some(FrameError::Length { .. })), "{last:?}");
        // What a stage's runner says of it at the end.
        assert_eq!(crate::ipc::Input::malformed(&inbox), 1);
        assert_eq!(inbox.refused()[1], 1, "{:?}", inbox.refused());
    }
}
