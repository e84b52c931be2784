"""Writes a rosbag2 MCAP (CDR, with PyPI's mcap-ros2-support, as `ros2 bag
record -s mcap` writes it) from a lossless recording of a camera run of
ours (`anticipate record --lossless`): each frame as sensor_msgs/msg/Image
on /camera/image_raw and each control u(k) as
geometry_msgs/msg/Vector3Stamped on /pan_tilt/cmd, both stamped at the
tick's time after BASE_S (tests/ros2.rs). With --break KIND it writes a
bag with one fault instead (the fourth frame's, index 3), for the
refusals: `encoding` (yuv422), `stamp` (a stamp that goes back),
`garbage` (bytes that are no CDR Image; mcap-ros2-support encodes only
good messages, so these go through its plain mcap writer).

Usage: ros2_bag.py RECORDING NS OUT [--compression zstd|lz4|none] [--break KIND] [--frames N]
"""

import argparse
import json
import sys

from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
SEP = "=" * 80 + "\n"
IMAGE = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
    + SEP + "MSG: std_msgs/Header\n" + HEADER
    + SEP + "MSG: builtin_interfaces/Time\n" + TIME
)
VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
VECTOR3_STAMPED = (
    "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n"
    + SEP + "MSG: std_msgs/Header\n" + HEADER
    + SEP + "MSG: builtin_interfaces/Time\n" + TIME
    + SEP + "MSG: geometry_msgs/Vector3\n" + VECTOR3
)
BASE_S = 1_700_000_000
PERIOD_NS = 10_000_000
CAMERA = "/camera/image_raw"
CONTROL = "/pan_tilt/cmd"


def stamp(tick):
    ns = BASE_S * 1_000_000_000 + tick * PERIOD_NS
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, ns


def main():
    p = argparse.ArgumentParser()
    p.add_argument("recording")
    p.add_argument("ns")
    p.add_argument("out")
    p.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    p.add_argument("--break", dest="fault", choices=["encoding", "stamp", "garbage"])
    p.add_argument("--frames", type=int, default=None, help="only the first N ticks")
    a = p.parse_args()
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    with open(a.recording, "rb") as f_in, open(a.out, "wb") as f_out:
        w = Writer(f_out, compression=comp[a.compression])
        image = w.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        vector = w.register_msgdef("geometry_msgs/msg/Vector3Stamped", VECTOR3_STAMPED)
        frames = controls = 0
        for _, channel, message in make_reader(f_in).iter_messages():
            if a.frames is not None and frames >= a.frames and controls >= a.frames:
                break
            if channel.topic == f"{a.ns}/frame":
                if a.frames is not None and frames >= a.frames:
                    continue
                img = RawImage.FromString(message.data)
                tick = frames
                frames += 1
                st, ns = stamp(tick)
                if a.fault == "stamp" and tick == 3:
                    st, ns = stamp(1)
                msg = {
                    "header": {"stamp": st, "frame_id": "camera"},
                    "height": img.height,
                    "width": img.width,
                    "encoding": "yuv422" if a.fault == "encoding" and tick == 3 else img.encoding,
                    "is_bigendian": 0,
                    "step": img.step,
                    "data": img.data,
                }
                if a.fault == "garbage" and tick == 3:
                    # On the image's channel, bytes that are no Image.
                    cid = w._channel_ids[CAMERA]
                    w._writer.add_message(channel_id=cid, log_time=ns, data=b"\x00\x01\x00\x00\x07\x07\x07", publish_time=ns)
                    continue
                w.write_message(CAMERA, image, msg, ns, ns)
            elif channel.topic == f"{a.ns}/control":
                if a.frames is not None and controls >= a.frames:
                    continue
                c = json.loads(message.data)
                tick = c["header"]["tick"]
                controls += 1
                st, ns = stamp(tick)
                w.write_message(CONTROL, vector, control_msg(st, c["u"]), ns, ns)
        w.finish()
    print(f"bag: {frames} frames, {controls} controls", flush=True)


def control_msg(st, u):
    return {"header": {"stamp": st, "frame_id": "pan_tilt"}, "vector": {"x": u[0], "y": u[1], "z": 0.0}}


if __name__ == "__main__":
    sys.exit(main())
