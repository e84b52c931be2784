//! A sample as the bytes of its `#[repr(C)]` layout, for links that carry
//! samples outside shared memory (the zenoh bridge): the same bytes iceoryx2
//! shares, so a sample crosses a host unchanged.

use super::{PayloadName, Wire};
use crate::samples::FrameHeader;

/// The bytes of `sample`, in its `#[repr(C)]` layout (`size_of::<T>()` of them).
pub fn to_bytes<T: Wire>(sample: &T) -> &[u8] {
    // SAFETY: `T` is a `#[repr(C)]` struct without implicit padding (the
    // header's `reserved` field fills it; `headers` checks every layout in
    // its test `every_layout_matches_the_rust_types`), so every byte of it
    // is initialised; the slice borrows `sample` and lives no longer.
    unsafe { std::slice::from_raw_parts((sample as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The sample whose layout `bytes` hold, if they are exactly one `T`.
pub fn from_bytes<T: Wire>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != size_of::<T>() {
        return None;
    }
    // SAFETY: the length is that of `T`, the read is unaligned, and every
    // field of every sample type is a u32, u64 or f64 (or an array of them:
    // `headers` refuses any other field type and its tests generate every
    // sample type), for which every bit pattern is a valid value.
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// What a link says of a sample's type: its iceoryx2 payload type name and
/// its size, e.g. `anticipate::DriveState/88`; the receiver compares it with
/// its own before it takes the bytes.
pub fn type_tag<T: Wire>() -> String {
    format!("{}/{}", T::payload_name(), size_of::<T>())
}

/// What a link says of a frame's type: its header's iceoryx2 type name and
/// size, and that the pixels follow (`frame_to_bytes`).
pub fn frame_tag() -> String {
    format!(
        "anticipate::FrameHeader/{}+pixels",
        size_of::<FrameHeader>()
    )
}

/// A frame as a link carries it: its header's bytes, then its pixels.
pub fn frame_to_bytes(header: &FrameHeader, pixels: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(size_of::<FrameHeader>() + pixels.len());
    bytes.extend_from_slice(bytemuck::bytes_of(header));
    bytes.extend_from_slice(pixels);
    bytes
}

/// The header and the pixels of a frame that `frame_to_bytes` made, if
/// `bytes` hold at least a header (the pixels are not checked here:
/// `FrameHeader::check` is the reader's).
pub fn frame_from_bytes(bytes: &[u8]) -> Option<(FrameHeader, &[u8])> {
    let (h, pixels) = bytes.split_at_checked(size_of::<FrameHeader>())?;
    Some((bytemuck::pod_read_unaligned(h), pixels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{DriveSample, EventSample};

    #[test]
    fn samples_round_trip_through_their_bytes() {
        let mut d = DriveSample::default();
        d.header.tick = 7;
        d.header.flags = 4;
        d.x = [1.5, -2.0, f64::MIN_POSITIVE, 3.25];
        d.u_applied = [0.1, -0.2];
        let back: Option<DriveSample> = from_bytes(to_bytes(&d));
        assert_eq!(back, Some(d));
        assert_eq!(from_bytes::<DriveSample>(&to_bytes(&d)[1..]), None);
        assert_eq!(
            to_bytes(&EventSample::default()).len(),
            size_of::<EventSample>()
        );
        assert!(type_tag::<DriveSample>().starts_with("anticipate::DriveState/"));
    }

    #[test]
    fn frames_round_trip_through_their_bytes() {
        let mut h = FrameHeader::default();
        h.header.tick = 9;
        h.width = 2;
        let b = frame_to_bytes(&h, &[1, 2, 3]);
        assert_eq!(frame_from_bytes(&b), Some((h, &[1u8, 2, 3][..])));
        assert_eq!(frame_from_bytes(&b[..size_of::<FrameHeader>() - 1]), None);
    }
}
