//! The camera's frames as Foxglove's `foxglove.RawImage` (the Foxglove
//! SDK's protobuf schema), one definition for `record` and `view` (feature
//! `foxglove`): a frame is shown as its picture on `<ns>/frame` and its
//! `FrameHeader` as JSON on `<ns>/frame/header`, at the same log time
//! (docs/camera.md, "Frames in the tools").

use crate::ipc::Frame;
pub use foxglove::messages::RawImage;
use foxglove::messages::Timestamp;

/// The topic of the frames' headers, after the frame topic's service name.
pub const HEADER_SUFFIX: &str = "/header";

/// The frame id of every picture.
pub const FRAME_ID: &str = "camera";

/// The schema's name, its encoding and the schema itself (a protobuf
/// FileDescriptorSet).
pub fn schema() -> (String, String, Vec<u8>) {
    use foxglove::Encode;
    let s = RawImage::get_schema().unwrap_or_else(|| unreachable!("RawImage has a schema"));
    (s.name, s.encoding, s.data.into_owned())
}

/// The picture of `f`, stamped `log_time` (Unix-epoch ns): `encoding` mono8
/// or rgb8, `step` the stride, the pixels copied.
pub fn raw_image(f: &Frame, log_time: u64) -> RawImage {
    let h = f.header();
    RawImage {
        timestamp: Some(Timestamp::new(
            u32::try_from(log_time / 1_000_000_000).unwrap_or(u32::MAX),
            (log_time % 1_000_000_000) as u32,
        )),
        frame_id: FRAME_ID.to_owned(),
        width: h.width,
        height: h.height,
        encoding: f.encoding().name().to_owned(),
        step: h.stride,
        data: f.pixels().to_vec().into(),
    }
}

/// `img` encoded (protobuf) into `buf`, which is cleared first.
pub fn encode(img: &RawImage, buf: &mut Vec<u8>) {
    use foxglove::Encode;
    buf.clear();
    // A Vec grows as it needs: encoding into it does not fail.
    let _ = img.encode(buf);
}
