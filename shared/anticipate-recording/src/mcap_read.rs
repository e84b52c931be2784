//! Reading a recording (MCAP) without believing the lengths it declares:
//! every record, chunks unpacked, is at most `record_limit` bytes long.
//! mcap 0.26's `ChunkFlattener` and `MessageStream` set no such limit, and
//! a record (or a record inside a chunk) that claims 2^64 bytes made them
//! panic with "capacity overflow", or allocate what it claimed (found by
//! the fuzz target `recording`: RELIABILITY.md). This drives mcap's own
//! sans-io reader with the limit set, and pairs messages with their
//! channels as `MessageStream` does. Compressed chunks: chunks.rs.

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{Channel, McapError, McapResult, Message, Schema};
use std::collections::HashMap;
use std::sync::Arc;

/// The longest record believed in `bytes`: the file's own length, or a
/// frame's largest message for a file shorter than that (a compressed
/// chunk can hold more than its file).
fn record_limit(bytes: &[u8]) -> usize {
    let frame = usize::try_from(anticipate_model::camera::MAX_FRAME_BYTES).unwrap_or(usize::MAX);
    bytes.len().max(frame + (1 << 20))
}

/// Every record of a file, those of its chunks in their place, read as
/// they are needed (from memory, or from a file a piece at a time).
pub struct Records<'a> {
    rest: Box<dyn std::io::Read + 'a>,
    reader: LinearReader,
    failed: bool,
    /// A decompressor mcap would not take (first thing `next` says).
    setup: Option<McapError>,
}

/// The records of `bytes` (an MCAP file, magic and all).
pub fn records(bytes: &[u8]) -> Records<'_> {
    reading(Box::new(bytes), record_limit(bytes))
}

/// The records of an MCAP file `len` bytes long read from `from` as they
/// are needed: a recording larger than memory (a rosbag2 file of a camera)
/// is never read whole.
pub fn records_from<'a>(from: impl std::io::Read + 'a, len: u64) -> Records<'a> {
    let frame = anticipate_model::camera::MAX_FRAME_BYTES;
    let limit = usize::try_from(len.max(frame + (1 << 20))).unwrap_or(usize::MAX);
    reading(Box::new(from), limit)
}

fn reading<'a>(rest: Box<dyn std::io::Read + 'a>, limit: usize) -> Records<'a> {
    let options = LinearReaderOptions::default().with_record_length_limit(limit);
    let mut reader = LinearReader::new_with_options(options);
    // Every build reads both (chunks.rs); a build with the `zstd` feature
    // keeps mcap's own zstd decoder (libzstd: a recording of 10,000 ticks
    // scored in half the time of ruzstd's, BENCHMARKS.md "Recordings").
    let registered = reader.add_decompressor(crate::chunks::WholeChunk::lz4(limit));
    #[cfg(not(feature = "zstd"))]
    let registered =
        registered.and_then(|()| reader.add_decompressor(crate::chunks::WholeChunk::zstd(limit)));
    Records {
        rest,
        reader,
        failed: false,
        setup: registered.err(),
    }
}

impl Iterator for Records<'_> {
    type Item = McapResult<Record<'static>>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(e) = self.setup.take() {
            self.failed = true;
            return Some(Err(e));
        }
        if self.failed {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            let r = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let buf = self.reader.insert(need);
                    let read = loop {
                        match self.rest.read(buf) {
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            r => break r,
                        }
                    };
                    match read {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => {
                            self.failed = true;
                            return Some(Err(McapError::Io(e)));
                        }
                    }
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    if !PARSED.contains(&opcode) {
                        continue;
                    }
                    if !lengths_fit(opcode, data) {
                        // A length inside the record passes its end.
                        Err(McapError::RecordTooLarge {
                            opcode,
                            len: data.len() as u64,
                        })
                    } else {
                        mcap::parse_record(opcode, data).map(Record::into_owned)
                    }
                }
                Err(e) => Err(e),
            };
            self.failed = r.is_err();
            return Some(r);
        }
        None
    }
}

/// The records a reader of ours needs (schema, channel, message,
/// metadata); the others are passed over unparsed.
const PARSED: [u8; 4] = [0x03, 0x04, 0x05, 0x0C];

/// Whether every length that a record of `opcode` declares inside its
/// `body` fits in what is left of it (the MCAP specification's layouts).
/// mcap's parser reserves a string's declared length before it reads it:
/// 4 GiB for a four-byte lie (the fuzz target `recording` found it).
fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    let mut w = Walk(body);
    match opcode {
        // Schema: id, name, encoding, data (u32 length).
        0x03 => w
            .skip(2)
            .and_then(|()| w.string())
            .and_then(|()| w.string())
            .and_then(|()| w.string()),
        // Channel: id, schema id, topic, message encoding, metadata.
        0x04 => w
            .skip(4)
            .and_then(|()| w.string())
            .and_then(|()| w.string())
            .and_then(|()| w.map()),
        // Metadata: name, metadata.
        0x0C => w.string().and_then(|()| w.map()),
        _ => Some(()),
    }
    .is_some()
}

/// A cursor over a record's body that refuses to pass its end.
struct Walk<'a>(&'a [u8]);

impl<'a> Walk<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let (head, rest) = self.0.split_at_checked(n)?;
        self.0 = rest;
        Some(head)
    }
    fn skip(&mut self, n: usize) -> Option<()> {
        self.take(n).map(|_| ())
    }
    fn len(&mut self) -> Option<usize> {
        let b = self.take(4)?;
        usize::try_from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])).ok()
    }
    /// A string or byte array: a u32 length, then that many bytes.
    fn string(&mut self) -> Option<()> {
        let n = self.len()?;
        self.skip(n)
    }
    /// A map of strings: a u32 length in bytes, then keys and values.
    fn map(&mut self) -> Option<()> {
        let n = self.len()?;
        let mut entries = Walk(self.take(n)?);
        while !entries.0.is_empty() {
            entries.string()?;
            entries.string()?;
        }
        Some(())
    }
}

/// The messages of `bytes` with their channels, in file order.
pub fn messages(bytes: &[u8]) -> impl Iterator<Item = McapResult<Message<'static>>> + '_ {
    paired(records(bytes))
}

/// The messages of `records` with their channels, in file order.
pub fn paired<'a>(records: Records<'a>) -> impl Iterator<Item = McapResult<Message<'static>>> + 'a {
    let mut schemas: HashMap<u16, Arc<Schema<'static>>> = HashMap::new();
    let mut channels: HashMap<u16, Arc<Channel<'static>>> = HashMap::new();
    records.filter_map(move |r| match r {
        Err(e) => Some(Err(e)),
        Ok(Record::Schema { header, data }) => {
            let s = Schema {
                id: header.id,
                name: header.name,
                encoding: header.encoding,
                data,
            };
            schemas.insert(s.id, Arc::new(s));
            None
        }
        Ok(Record::Channel(c)) => {
            let schema = match c.schema_id {
                0 => None,
                id => match schemas.get(&id) {
                    Some(s) => Some(Arc::clone(s)),
                    None => return Some(Err(McapError::UnknownSchema(c.topic, id))),
                },
            };
            let channel = Channel {
                id: c.id,
                topic: c.topic,
                schema,
                message_encoding: c.message_encoding,
                metadata: c.metadata,
            };
            channels.insert(channel.id, Arc::new(channel));
            None
        }
        Ok(Record::Message { header, data }) => Some(match channels.get(&header.channel_id) {
            Some(c) => Ok(Message {
                channel: Arc::clone(c),
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data,
            }),
            None => Err(McapError::UnknownChannel(
                header.sequence,
                header.channel_id,
            )),
        }),
        Ok(_) => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file of `records` between the magics, each `(opcode, body)`.
    fn file(records: &[(u8, Vec<u8>)]) -> Vec<u8> {
        let mut f = mcap::MAGIC.to_vec();
        for (op, body) in records {
            f.push(*op);
            f.extend_from_slice(&(body.len() as u64).to_le_bytes());
            f.extend_from_slice(body);
        }
        f
    }

    #[test]
    fn a_record_longer_than_anything_is_an_error_not_an_allocation() {
        let mut f = file(&[]);
        f.push(0x04); // a Message record
        f.extend_from_slice(&u64::MAX.to_le_bytes());
        f.extend_from_slice(&[0; 32]);
        let got: Vec<_> = messages(&f).collect();
        assert!(matches!(got.as_slice(), [Err(_)]), "{got:?}");
    }

    #[test]
    fn a_string_longer_than_its_record_is_an_error_not_an_allocation() {
        // A metadata record whose name claims 4 GiB.
        let mut body = u32::MAX.to_le_bytes().to_vec();
        body.extend_from_slice(b"anticipate");
        let f = file(&[(0x0C, body)]);
        let got: Vec<_> = records(&f).collect();
        assert!(matches!(got.as_slice(), [Err(_), ..]), "{got:?}");
        let mut map = Vec::new();
        for s in ["k", "v"] {
            map.extend_from_slice(&(s.len() as u32).to_le_bytes());
            map.extend_from_slice(s.as_bytes());
        }
        let mut ok = 1u32.to_le_bytes().to_vec();
        ok.push(b'm');
        ok.extend_from_slice(&(map.len() as u32).to_le_bytes());
        ok.extend_from_slice(&map);
        assert!(lengths_fit(0x0C, &ok));
        let mut lying = ok.clone();
        let at = 1 + 4 + 4 + 4 + 1;
        lying[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(!lengths_fit(0x0C, &lying));
    }

    #[test]
    fn messages_come_with_their_channels_and_schemas() {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut w = mcap::Writer::new(&mut buf).unwrap_or_else(|e| panic!("{e}"));
        let schema = w
            .add_schema("s", "jsonschema", b"{}")
            .unwrap_or_else(|e| panic!("{e}"));
        let ch = w
            .add_channel(schema, "ns/drive", "json", &Default::default())
            .unwrap_or_else(|e| panic!("{e}"));
        for k in 0..3u64 {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32,
                log_time: k,
                publish_time: k,
            };
            w.write_to_known_channel(&header, b"{}")
                .unwrap_or_else(|e| panic!("{e}"));
        }
        w.finish().unwrap_or_else(|e| panic!("{e}"));
        drop(w);
        let bytes = buf.into_inner();
        let ours: Vec<(String, Option<String>, u64)> = messages(&bytes)
            .map(|m| m.unwrap_or_else(|e| panic!("{e}")))
            .map(|m| {
                let schema = m.channel.schema.as_ref().map(|s| s.name.clone());
                (m.channel.topic.clone(), schema, m.log_time)
            })
            .collect();
        let theirs: Vec<(String, Option<String>, u64)> = mcap::MessageStream::new(&bytes)
            .unwrap_or_else(|e| panic!("{e}"))
            .map(|m| m.unwrap_or_else(|e| panic!("{e}")))
            .map(|m| {
                let schema = m.channel.schema.as_ref().map(|s| s.name.clone());
                (m.channel.topic.clone(), schema, m.log_time)
            })
            .collect();
        assert_eq!(ours.len(), 3);
        assert_eq!(ours, theirs);
    }
}
