//! The camera's topics (with a `[camera]` in the scenario): `frame`, what
//! the camera saw at tick k, and `measured`, what the tracker made of it.
//!
//! Unlike every other topic, a `frame` sample has no fixed size: the payload is the pixels (an
//! iceoryx2 slice of bytes, `stride * height` long, rows top to bottom) and
//! `FrameHeader` is the fixed-size part (iceoryx2's user header), which is
//! all a reader needs to interpret them. A reader believes neither: a
//! header whose sizes do not describe its payload is refused (`check`).

use super::Header;
use anticipate_model::camera::{CameraConfig, Encoding, MAX_FRAME_BYTES, MAX_SIDE};
#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// `FrameHeader::encoding`: one byte of grey a pixel.
pub const ENCODING_MONO8: u32 = 0;
/// `FrameHeader::encoding`: three bytes a pixel, red, green, blue.
pub const ENCODING_RGB8: u32 = 1;

/// The fixed-size part of a `frame` sample (its iceoryx2 user header; the
/// payload type is `[u8]`).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::FrameHeader")
)]
pub struct FrameHeader {
    /// Common header (`tick` is the tick the frame shows).
    pub header: Header,
    /// Pixels a row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from the start of one row to the next (at least `width` times
    /// the bytes of a pixel).
    pub stride: u32,
    /// `ENCODING_MONO8` or `ENCODING_RGB8`.
    pub encoding: u32,
    /// The control u(k - 1)[0..2] the world applied to reach this frame's
    /// state, as on `drive` (the camera's own motor command, not a
    /// measurement): the tracker passes it on to the perception.
    pub u_applied: [f64; 2],
}

/// Header flag (measured samples): the tracker did not find the ball in
/// this tick's frame, and `x` is its estimate extrapolated.
pub const FLAG_BALL_NOT_FOUND: u32 = 8;

/// x(k) as the tracker measured it in the frame of tick k: what the delay
/// line reads instead of `drive` when the camera is on. Published by
/// `ball-tracker` once per frame.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    bytemuck::Pod,
    bytemuck::Zeroable,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("anticipate::Measured")
)]
pub struct MeasuredSample {
    /// Common header (`FLAG_BALL_NOT_FOUND` when the ball was not found).
    pub header: Header,
    /// The tracker's estimate of x(k) = v(k) - c(k), `[vel1, vel2, pos1, pos2]`.
    pub x: [f64; 4],
    /// The frame's `u_applied`, passed on: the perception's u_tau is made of these.
    pub u_applied: [f64; 2],
}

impl super::HasHeader for MeasuredSample {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

impl super::HasHeader for FrameHeader {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

/// Why a frame's header was not believed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameError {
    /// An encoding number that is neither of ours.
    Encoding(u32),
    /// A side of 0 or more than `MAX_SIDE`.
    Side {
        /// The header's width.
        width: u32,
        /// The header's height.
        height: u32,
    },
    /// A stride shorter than a row's pixels.
    Stride {
        /// The header's stride.
        stride: u32,
        /// The bytes of a row's pixels.
        row: u64,
    },
    /// A frame over `MAX_FRAME_BYTES`.
    TooLarge(u64),
    /// A payload of another length than `stride * height`.
    Length {
        /// The payload's length.
        payload: usize,
        /// `stride * height`.
        expected: u64,
    },
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Encoding(e) => write!(f, "encoding {e} is neither mono8 (0) nor rgb8 (1)"),
            Self::Side { width, height } => {
                write!(
                    f,
                    "{width} x {height} pixels: a side must be 1 to {MAX_SIDE}"
                )
            }
            Self::Stride { stride, row } => {
                write!(f, "stride {stride} is shorter than a row of {row} bytes")
            }
            Self::TooLarge(n) => {
                write!(f, "{n} bytes is over the {MAX_FRAME_BYTES} a frame may be")
            }
            Self::Length { payload, expected } => write!(
                f,
                "a payload of {payload} bytes where the header says stride x height = {expected}"
            ),
        }
    }
}

impl std::error::Error for FrameError {}

impl FrameHeader {
    /// The header of tick `tick`'s frame for a camera (`seq` and
    /// `published_ns` are set when it is sent).
    pub fn for_camera(cfg: &CameraConfig, header: Header, u_applied: [f64; 2]) -> Self {
        Self {
            header,
            width: cfg.width,
            height: cfg.height,
            stride: u32::try_from(cfg.stride()).unwrap_or(u32::MAX),
            encoding: match cfg.encoding {
                Encoding::Mono8 => ENCODING_MONO8,
                Encoding::Rgb8 => ENCODING_RGB8,
            },
            u_applied,
        }
    }

    /// Whether `other` has this header's layout (sides, stride, encoding).
    pub fn same_layout(&self, other: &FrameHeader) -> bool {
        (self.width, self.height, self.stride, self.encoding)
            == (other.width, other.height, other.stride, other.encoding)
    }

    /// The encoding, if it is one of ours.
    pub fn encoding(&self) -> Option<Encoding> {
        match self.encoding {
            ENCODING_MONO8 => Some(Encoding::Mono8),
            ENCODING_RGB8 => Some(Encoding::Rgb8),
            _ => None,
        }
    }

    /// The payload's length this header describes: `stride * height`.
    pub fn bytes(&self) -> u64 {
        u64::from(self.stride) * u64::from(self.height)
    }

    /// Whether this header describes a payload of `payload` bytes that a
    /// reader can interpret without reading past it: a known encoding,
    /// sides within bounds, rows that fit their stride, the whole within
    /// `MAX_FRAME_BYTES`, and exactly `stride * height` bytes.
    pub fn check(&self, payload: usize) -> Result<Encoding, FrameError> {
        let enc = self.encoding().ok_or(FrameError::Encoding(self.encoding))?;
        let side_ok = |s: u32| (1..=MAX_SIDE).contains(&s);
        if !side_ok(self.width) || !side_ok(self.height) {
            return Err(FrameError::Side {
                width: self.width,
                height: self.height,
            });
        }
        let row = u64::from(self.width) * enc.channels() as u64;
        if u64::from(self.stride) < row {
            return Err(FrameError::Stride {
                stride: self.stride,
                row,
            });
        }
        if self.bytes() > MAX_FRAME_BYTES {
            return Err(FrameError::TooLarge(self.bytes()));
        }
        if payload as u64 != self.bytes() {
            return Err(FrameError::Length {
                payload,
                expected: self.bytes(),
            });
        }
        Ok(enc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_s_header_describes_its_frame_and_a_lying_one_is_refused() {
        let cfg = CameraConfig::default();
        let h = FrameHeader::for_camera(&cfg, Header::default(), [0.0; 2]);
        assert_eq!(h.bytes(), cfg.frame_bytes() as u64);
        assert_eq!(h.check(cfg.frame_bytes()), Ok(Encoding::Mono8));
        let short = h.check(cfg.frame_bytes() - 1);
        assert!(matches!(short, Err(FrameError::Length { .. })), "{short:?}");
        let bad = |f: fn(&mut FrameHeader)| {
            let mut x = h;
            f(&mut x);
            x.check(x.bytes() as usize).map_err(|e| e.to_string())
        };
        assert!(bad(|x| x.encoding = 7).is_err_and(|e| e.contains("encoding 7")));
        assert!(bad(|x| x.width = 0).is_err_and(|e| e.contains("a side")));
        assert!(bad(|x| x.width = 9000).is_err_and(|e| e.contains("a side")));
        assert!(bad(|x| x.stride = 10).is_err_and(|e| e.contains("stride 10")));
        assert!(
            bad(|x| {
                x.width = 8192;
                x.height = 8192;
                x.stride = 8192 * 3;
                x.encoding = ENCODING_RGB8;
            })
            .is_err_and(|e| e.contains("over the"))
        );
        assert_eq!(std::mem::size_of::<FrameHeader>(), 80);
    }
}
