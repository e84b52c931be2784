//! Compressed chunks, read by every build: zstd (what `record` writes with
//! the `zstd` feature, and most MCAP writers, rosbag2's presets included)
//! and lz4, decoded in pure Rust (ruzstd, lz4_flex: seconds to build, no C
//! compiler) and registered with mcap's reader under the names the MCAP
//! specification gives them. Writing zstd still takes the `zstd` feature,
//! and a build with it reads zstd with mcap's own decoder (libzstd, about
//! twice as fast: BENCHMARKS.md, "Recordings").
//!
//! A chunk is decoded whole: the reader is asked for all of its compressed
//! bytes first (at most its record limit), then the output is handed out as
//! the reader asks for it. The output of one chunk is at most `limit` bytes
//! whatever its frames claim: a chunk that decodes to more is refused.

use mcap::McapError;
use mcap::sans_io::decompressor::{DecompressResult, Decompressor};
use std::io::Read;

/// A decoder of one compression: all of `src` (whole frames) to at most
/// `limit` bytes, or why not.
type Decode = fn(src: &[u8], limit: usize) -> Result<Vec<u8>, String>;

/// A chunk decompressor that takes the chunk whole (see the module).
pub struct WholeChunk {
    name: &'static str,
    decode: Decode,
    limit: usize,
    out: Vec<u8>,
    given: usize,
    started: bool,
}

impl WholeChunk {
    /// zstd, at most `limit` bytes a chunk.
    pub fn zstd(limit: usize) -> Self {
        Self::new("zstd", decode_zstd, limit)
    }

    /// lz4 (its frame format), at most `limit` bytes a chunk.
    pub fn lz4(limit: usize) -> Self {
        Self::new("lz4", decode_lz4, limit)
    }

    fn new(name: &'static str, decode: Decode, limit: usize) -> Self {
        Self {
            name,
            decode,
            limit,
            out: Vec::new(),
            given: 0,
            started: false,
        }
    }
}

impl Decompressor for WholeChunk {
    fn next_read_size(&self) -> usize {
        // Everything the chunk has (the reader bounds it by what is left
        // of the chunk and by its record limit), then nothing more.
        if self.started { 0 } else { usize::MAX }
    }

    fn decompress(&mut self, src: &[u8], dst: &mut [u8]) -> mcap::McapResult<DecompressResult> {
        let mut consumed = 0;
        if !self.started {
            self.out = (self.decode)(src, self.limit).map_err(|e| {
                McapError::DecompressionError(format!("a {} chunk: {e}", self.name))
            })?;
            self.started = true;
            consumed = src.len();
        }
        let rest = &self.out[self.given..];
        let wrote = rest.len().min(dst.len());
        dst[..wrote].copy_from_slice(&rest[..wrote]);
        self.given += wrote;
        Ok(DecompressResult { consumed, wrote })
    }

    fn reset(&mut self) -> mcap::McapResult<()> {
        self.out = Vec::new();
        self.given = 0;
        self.started = false;
        Ok(())
    }

    fn name(&self) -> &'static str {
        self.name
    }
}

/// Reads `r` to its end, refusing more than `limit` bytes.
fn read_bounded(r: impl Read, limit: usize, out: &mut Vec<u8>) -> Result<(), String> {
    let room = limit.saturating_sub(out.len()) as u64;
    r.take(room.saturating_add(1))
        .read_to_end(out)
        .map_err(|e| e.to_string())?;
    match out.len() > limit {
        true => Err(format!("decodes to more than {limit} bytes")),
        false => Ok(()),
    }
}

/// zstd frames (skippable ones passed over), one after another.
fn decode_zstd(mut src: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    use ruzstd::decoding::errors::{FrameDecoderError, ReadFrameHeaderError};
    let mut out = Vec::new();
    while !src.is_empty() {
        match ruzstd::decoding::StreamingDecoder::new(&mut src) {
            Ok(frame) => read_bounded(frame, limit, &mut out)?,
            Err(FrameDecoderError::ReadFrameHeaderError(ReadFrameHeaderError::SkipFrame {
                length,
                ..
            })) => {
                src = usize::try_from(length)
                    .ok()
                    .and_then(|n| src.get(n..))
                    .ok_or("a skippable frame passes the chunk's end")?;
            }
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(out)
}

/// lz4 frames, one after another.
fn decode_lz4(src: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    read_bounded(lz4_flex::frame::FrameDecoder::new(src), limit, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &[u8] = b"a recording's chunk, a recording's chunk, a recording's chunk";

    fn lz4(data: &[u8]) -> Vec<u8> {
        let mut e = lz4_flex::frame::FrameEncoder::new(Vec::new());
        std::io::Write::write_all(&mut e, data).unwrap_or_default();
        e.finish().unwrap_or_default()
    }

    /// A zstd frame of one raw block holding `data` (the format's simplest
    /// frame: ruzstd decodes, this crate does not encode).
    fn zstd_raw(data: &[u8]) -> Vec<u8> {
        let mut f = vec![0x28, 0xB5, 0x2F, 0xFD];
        // Single segment, a one-byte content size.
        f.extend([0x20, data.len() as u8]);
        let header = ((data.len() as u32) << 3) | 1; // raw block, last
        f.extend(&header.to_le_bytes()[..3]);
        f.extend(data);
        f
    }

    /// Contract: an lz4 and a zstd chunk (two frames, a skippable one
    /// between) decode to what was put in.
    #[test]
    fn both_compressions_decode() {
        assert_eq!(decode_lz4(&lz4(TEXT), 1 << 20), Ok(TEXT.to_vec()));
        let mut z = zstd_raw(TEXT);
        z.extend([0x50, 0x2A, 0x4D, 0x18, 2, 0, 0, 0, 9, 9]);
        z.extend(zstd_raw(b"!"));
        let mut want = TEXT.to_vec();
        want.push(b'!');
        assert_eq!(decode_zstd(&z, 1 << 20), Ok(want));
    }

    /// Contract: a chunk decodes to at most its limit, and garbage is an
    /// error, not a panic.
    #[test]
    fn bounded_and_refusing() {
        assert!(decode_lz4(&lz4(TEXT), 10).is_err_and(|e| e.contains("more than 10")));
        assert!(decode_zstd(&zstd_raw(TEXT), 10).is_err_and(|e| e.contains("more than 10")));
        assert!(decode_zstd(b"not zstd", 100).is_err());
        assert!(decode_lz4(b"not lz4", 100).is_err());
        let mut truncated = zstd_raw(TEXT);
        truncated.truncate(20);
        assert!(decode_zstd(&truncated, 100).is_err());
    }

    /// Contract: the decompressor hands the output out in pieces as small
    /// as the reader asks, and starts again after `reset`.
    #[test]
    fn the_output_is_handed_out_in_pieces() {
        let mut d = WholeChunk::lz4(1 << 20);
        let src = lz4(TEXT);
        let mut got: Vec<u8> = Vec::new();
        let mut buf = [0u8; 7];
        let r = d.decompress(&src, &mut buf).unwrap_or(DecompressResult {
            consumed: 0,
            wrote: 0,
        });
        assert_eq!(r.consumed, src.len());
        got.extend(&buf[..r.wrote]);
        while got.len() < TEXT.len() {
            let r = d.decompress(&[], &mut buf).unwrap_or(DecompressResult {
                consumed: 0,
                wrote: 0,
            });
            assert!(r.wrote > 0);
            got.extend(&buf[..r.wrote]);
        }
        assert_eq!(got, TEXT);
        assert_eq!(d.next_read_size(), 0);
        assert!(d.reset().is_ok());
        assert_eq!(d.next_read_size(), usize::MAX);
    }
}
