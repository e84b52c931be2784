"""Checks the camera's frames in a recording of `anticipate record` against
Foxglove's published schema, with Foxglove's own Python package of it
(PyPI's foxglove-schemas-protobuf) and PyPI's mcap reader: nothing of ours.

    python3 foxglove_frames.py FILE.mcap EVERY WIDTH HEIGHT ENCODING

Checks that the frame topic's schema is foxglove.RawImage in protobuf and
that its message descriptor is Foxglove's, field by field; that every
message decodes with Foxglove's RawImage and says the scenario camera's
size, encoding and stride, with stride x height bytes of pixels; that each
picture has its FrameHeader (JSON, the same log time) on <topic>/header,
with ticks every EVERY from a multiple of EVERY; that the ball (grey above
200) is in every picture. Prints one JSON line; exits 1 naming what is
wrong.
"""

import json
import sys

from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader


def fields(d):
    return sorted(
        (f.name, f.number, f.type, f.label, f.type_name.lstrip(".")) for f in d.field
    )


def fail(why):
    print(f"foxglove_frames: {why}", file=sys.stderr)
    sys.exit(1)


def main():
    path, every, width, height, encoding = sys.argv[1:6]
    every, width, height = int(every), int(width), int(height)
    channels = {}
    pictures, headers = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            channels[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
            if schema.name == "foxglove.RawImage":
                if (schema.encoding, channel.message_encoding) != ("protobuf", "protobuf"):
                    fail(f"{channel.topic}: {schema.encoding}/{channel.message_encoding}")
                files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                ours = [
                    m
                    for fd in files.file
                    if fd.package == "foxglove"
                    for m in fd.message_type
                    if m.name == "RawImage"
                ]
                theirs = descriptor_pb2.DescriptorProto()
                RawImage.DESCRIPTOR.CopyToProto(theirs)
                if len(ours) != 1 or fields(ours[0]) != fields(theirs):
                    fail(f"the RawImage schema is not Foxglove's: {ours} vs {theirs}")
                img = RawImage.FromString(message.data)
                if (img.width, img.height, img.encoding, img.frame_id) != (
                    width,
                    height,
                    encoding,
                    "camera",
                ):
                    fail(f"picture {img.width}x{img.height} {img.encoding} {img.frame_id!r}")
                pixel = 3 if encoding == "rgb8" else 1
                if img.step < width * pixel or len(img.data) != img.step * height:
                    fail(f"step {img.step}, {len(img.data)} bytes for {height} rows")
                ts = img.timestamp.seconds * 10**9 + img.timestamp.nanos
                if ts != message.log_time:
                    fail(f"timestamp {ts} != log time {message.log_time}")
                if max(img.data) <= 200:
                    fail(f"no ball in the picture at {message.log_time}")
                pictures[message.log_time] = img
            elif channel.topic.endswith("/frame/header"):
                headers[message.log_time] = json.loads(message.data)
    if not pictures:
        fail(f"no foxglove.RawImage in the file; its channels: {channels}")
    if sorted(pictures) != sorted(headers):
        fail(f"{len(pictures)} pictures, {len(headers)} headers, not at the same times")
    ticks = [headers[t]["header"]["tick"] for t in sorted(headers)]
    for t in sorted(headers):
        h, img = headers[t], pictures[t]
        if (h["width"], h["height"], h["stride"]) != (img.width, img.height, img.step):
            fail(f"header {h} against its picture")
    if ticks[0] % every or any(b - a != every for a, b in zip(ticks, ticks[1:])):
        fail(f"ticks not every {every}: {ticks[:5]}...")
    print(json.dumps({"frames": len(ticks), "first_tick": ticks[0], "last_tick": ticks[-1]}))


main()
