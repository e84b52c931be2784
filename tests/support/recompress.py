"""Writes a recording again with another MCAP writer, PyPI's mcap (not
ours), its chunks compressed as asked: every schema, channel, message and
metadata record as it was, in the same order.

    python3 recompress.py IN.mcap OUT.mcap none|lz4|zstd [CHUNK_BYTES]

Prints one JSON line: the messages written and the chunks' compression.
"""

import json
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


def main():
    src, dst, how = sys.argv[1:4]
    chunk = int(sys.argv[4]) if len(sys.argv) > 4 else 1 << 20
    compression = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                   "zstd": CompressionType.ZSTD}[how]
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        header = reader.get_header()
        w = Writer(out, chunk_size=chunk, compression=compression)
        w.start(profile=header.profile, library="recompress.py")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        schemas, channels, n = {}, {}, 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), channel.metadata)
            w.add_message(channels[channel.id], message.log_time, message.data,
                          message.publish_time, message.sequence)
            n += 1
        w.finish()
    print(json.dumps({"messages": n, "compression": how}))


main()
