"""The bag test's independent side: the `rosbags` package and the MCAP format's authors' Python
reader with its ROS 2 decoder (`mcap`, `mcap-ros2-support`; Foxglove's libraries), from PyPI.

write OUT --frames DIR --size WxH --times NS0,NS1,...
    A rosbag2 bag (MCAP storage, zstd-compressed chunks) with /camera/image_raw
    (sensor_msgs/msg/Image, bgr8, rows padded by 4 bytes) from DIR/NNNN.rgb (raw RGB),
    /camera/image_raw/compressed (sensor_msgs/msg/CompressedImage) from DIR/NNNN.jpg, and
    /chatter (std_msgs/msg/String); stamps at the given Unix times (nanoseconds), the recorder's log
    time 0.5 s later.
write-odd OUT --encoding ENC --size WxH --count N
    A bag of N mid-grey ENC images (yuv422 / yuv422_yuy2, 2 bytes a pixel, rows exactly
    2 W bytes) on /camera/image_raw, 0.1 s apart: odd widths, down to 1 pixel, end a row on half a
    YUV pair.
mcap FILE
    The file's profile, and every message decoded by `mcap-ros2-support` from the file's own
    schemas, counted by schema, as JSON on standard output.
read BAG
    With rosbags: every connection (topic, type, message count, offered QoS durability) and every message
    deserialised with the types the bag itself declares, as JSON on standard output; images
    as their format, length and first two bytes.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore


def write(args):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image = ts.types["sensor_msgs/msg/Image"]
    Compressed = ts.types["sensor_msgs/msg/CompressedImage"]
    String = ts.types["std_msgs/msg/String"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    width, height = (int(v) for v in args.size.split("x"))
    times = [int(t) for t in args.times.split(",")]
    writer = Writer(Path(args.out), version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        raw = writer.add_connection("/camera/image_raw", Image.__msgtype__, typestore=ts)
        jpeg = writer.add_connection("/camera/image_raw/compressed", Compressed.__msgtype__, typestore=ts)
        chatter = writer.add_connection("/chatter", String.__msgtype__, typestore=ts)
        for i, ns in enumerate(times):
            header = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="camera_optical")
            rgb = np.fromfile(Path(args.frames) / f"{i:04}.rgb", dtype=np.uint8).reshape(height, width, 3)
            step = width * 3 + 4
            rows = np.zeros((height, step), dtype=np.uint8)
            rows[:, : width * 3] = rgb[:, :, ::-1].reshape(height, width * 3)
            log = ns + 500_000_000
            msg = Image(header=header, height=height, width=width, encoding="bgr8", is_bigendian=0, step=step, data=rows.reshape(-1))
            writer.write(raw, log, ts.serialize_cdr(msg, Image.__msgtype__))
            data = np.frombuffer((Path(args.frames) / f"{i:04}.jpg").read_bytes(), dtype=np.uint8)
            msg = Compressed(header=header, format="rgb8; jpeg compressed bgr8", data=data)
            writer.write(jpeg, log, ts.serialize_cdr(msg, Compressed.__msgtype__))
            writer.write(chatter, log, ts.serialize_cdr(String(data=f"frame {i}"), String.__msgtype__))


def write_odd(args):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image = ts.types["sensor_msgs/msg/Image"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    width, height = (int(v) for v in args.size.split("x"))
    writer = Writer(Path(args.out), version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        raw = writer.add_connection("/camera/image_raw", Image.__msgtype__, typestore=ts)
        for i in range(args.count):
            ns = 1_765_000_000_000_000_000 + i * 100_000_000
            header = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="camera_optical")
            data = np.full(height * width * 2, 128, dtype=np.uint8)
            msg = Image(header=header, height=height, width=width, encoding=args.encoding, is_bigendian=0, step=width * 2, data=data)
            writer.write(raw, ns, ts.serialize_cdr(msg, Image.__msgtype__))


def plain(value):
    """A deserialised message as JSON values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "__dataclass_fields__"):
        if getattr(value, "__msgtype__", "").endswith("CompressedImage"):
            data = bytes(value.data)
            return {"header": plain(value.header), "format": value.format, "length": len(data), "head": data[:2].hex()}
        return {k: plain(getattr(value, k)) for k in value.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    return value


def read(args):
    out = {"connections": {}, "messages": {}}
    with AnyReader([Path(args.bag)]) as reader:
        for c in reader.connections:
            qos = [q.durability.name.lower() for q in (c.ext.offered_qos_profiles or [])]
            out["connections"][c.topic] = {"type": c.msgtype, "count": c.msgcount, "durability": qos}
        for c, log_time, raw in reader.messages():
            msg = plain(reader.deserialize(raw, c.msgtype))
            out["messages"].setdefault(c.topic, []).append({"log_time": log_time, "msg": msg})
    json.dump(out, sys.stdout)


def mcap_counts(args):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts = {}
    with open(args.file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        profile = reader.get_header().profile
        for schema, _channel, _message, _decoded in reader.iter_decoded_messages():
            counts[schema.name] = counts.get(schema.name, 0) + 1
    json.dump({"profile": profile, "counts": counts}, sys.stdout)


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write")
    w.add_argument("out")
    w.add_argument("--frames", required=True)
    w.add_argument("--size", required=True)
    w.add_argument("--times", required=True)
    o = sub.add_parser("write-odd")
    o.add_argument("out")
    o.add_argument("--encoding", required=True)
    o.add_argument("--size", required=True)
    o.add_argument("--count", type=int, required=True)
    r = sub.add_parser("read")
    r.add_argument("bag")
    m = sub.add_parser("mcap")
    m.add_argument("file")
    args = p.parse_args()
    {"write": write, "write-odd": write_odd, "read": read, "mcap": mcap_counts}[args.cmd](args)


if __name__ == "__main__":
    main()
