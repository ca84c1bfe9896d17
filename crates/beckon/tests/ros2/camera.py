"""A camera driver that is not Beckon: Eclipse Cyclone DDS (the `cyclonedds` wheel) publishing
sensor_msgs/Image or sensor_msgs/CompressedImage under ROS 2's DDS type names on a mangled topic
name (`rt/...`), with a camera driver's sensor-data QoS (best effort, volatile, keep last 1), or
reliable with --reliable.

Frames come from a folder the test wrote: for raw images NNNN.bgr (bgr8 pixels) with one
size.txt ("W H"), for compressed ones NNNN.jpg (sent as they are). Frame k is stamped
T0 + k / fps, where T0 is a whole second, and published at that wall time; T0 is written to
--stamps so that the test can tell which frame a stamp is. --type string publishes std_msgs/String
instead (a publisher of the wrong type), --type broken samples of the Image type's name that hold
only a header (samples that cannot be read).

Usage: camera.py --domain N --frames DIR --topic /camera/image_raw --kind raw|compressed
                 [--fps 30] [--count N] [--delay S] [--frame-id F] [--reliable] [--stamps FILE]
"""

import argparse
import os
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl._machinery import BytesMachine
from cyclonedds.idl.types import sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from std_msgs import Header, String, Time


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


@dataclass
class BrokenImage(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    """The Image type's name over a header alone: samples no reader of sensor_msgs/Image can read."""

    header: Header


# Bytes a pixel of each raw encoding takes, for the rows' step.
BYTES_PER_PIXEL = {"bgr8": 3, "rgb8": 3, "mono8": 1, "yuv422": 2, "yuv422_yuy2": 2}


def bytes_at_once(kind):
    """`data` written from a bytes object at once: the same sequence<octet> on the wire and in
    the type's description, ~70x faster than Cyclone's element-by-element packing of 1.3 MB."""
    kind.__idl__.populate()
    for machine in (kind.__idl__.v1_machine, kind.__idl__.v2_machine):
        machine.members_machines["data"] = BytesMachine()
    return kind


bytes_at_once(Image)
bytes_at_once(CompressedImage)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--frames", required=True)
    ap.add_argument("--topic", required=True)
    ap.add_argument("--kind", choices=["raw", "compressed"], default="raw")
    ap.add_argument("--type", choices=["image", "string", "broken"], default="image")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--count", type=int, default=0, help="frames to publish (0: all, once)")
    ap.add_argument("--delay", type=float, default=0.0, help="seconds before the first frame")
    ap.add_argument("--frame-id", default="camera_test_optical_frame")
    ap.add_argument("--reliable", action="store_true")
    ap.add_argument("--stamps", default=None)
    ap.add_argument("--encoding", default="bgr8", help="raw frames' encoding: NNNN.bgr holds its bytes, rows unpadded")
    args = ap.parse_args()

    ext = ".bgr" if args.kind == "raw" else ".jpg"
    files = sorted(f for f in os.listdir(args.frames) if f.endswith(ext))
    if not files:
        print(f"camera: no {ext} frames in {args.frames}", file=sys.stderr)
        return 1
    count = args.count or len(files)
    if args.kind == "raw":
        with open(os.path.join(args.frames, "size.txt")) as f:
            width, height = (int(v) for v in f.read().split())

    reliability = Policy.Reliability.Reliable(duration(seconds=1)) if args.reliable else Policy.Reliability.BestEffort
    qos = Qos(reliability, Policy.Durability.Volatile, Policy.History.KeepLast(1))
    participant = DomainParticipant(args.domain)
    if args.type == "string":
        kind = String
    elif args.type == "broken":
        kind = BrokenImage
    else:
        kind = Image if args.kind == "raw" else CompressedImage
    writer = DataWriter(participant, Topic(participant, "rt" + args.topic, kind, qos=qos), qos=qos)
    print("camera: ready", flush=True)
    time.sleep(args.delay)

    t0 = int(time.time()) + 1
    if args.stamps:
        with open(args.stamps, "w") as f:
            f.write(f"{t0}\n")
    period_ns = round(1e9 / args.fps)
    for k in range(count):
        stamp_ns = t0 * 1_000_000_000 + k * period_ns
        wait = stamp_ns / 1e9 - time.time()
        if wait > 0:
            time.sleep(wait)
        with open(os.path.join(args.frames, files[k % len(files)]), "rb") as f:
            data = f.read()
        header = Header(Time(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000), args.frame_id)
        if args.type == "string":
            writer.write(String(f"frame {k}"))
        elif args.type == "broken":
            writer.write(BrokenImage(header))
        elif args.kind == "raw":
            step = width * BYTES_PER_PIXEL[args.encoding]
            writer.write(Image(header, height, width, args.encoding, 0, step, data))
        else:
            writer.write(CompressedImage(header, "jpeg", data))
    print(f"camera: published {count} frames", flush=True)
    # Best effort has nothing to resend; a moment for the last sample to leave.
    time.sleep(0.5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
