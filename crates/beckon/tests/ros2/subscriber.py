"""A ROS 2 subscriber that is not Beckon: Eclipse Cyclone DDS (the `cyclonedds` wheel) with the
hri_msgs types declared by hand under ROS 2's DDS type names, reading the mangled topic names
(`rt/...`). It follows the tracked lists and subscribes to each new person's topics by name
(Cyclone's reader of the built-in discovery topics is not used: it crashed in 11.0.1).

Once the first ENGAGE_WITH intent arrives, a second, late participant subscribes to the latched
topics of the persons tracked at that moment (it must get their last values). Ends 1.5 s
after an empty tracked-bodies list (after non-empty ones) that no other list follows (Beckon's
end), or after --timeout.
Writes everything received, as JSON, to --out.

Usage: subscriber.py --domain N --out received.json [--timeout S]
Meant to run in a network namespace with only loopback (see ros2_cyclonedds.rs).
"""

import argparse
import json
import sys
import time
from dataclasses import dataclass, asdict

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, int32, sequence, uint8, uint32
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from std_msgs import Header, String, Time


@dataclass
class IdsList(IdlStruct, typename="hri_msgs::msg::dds_::IdsList_"):
    header: Header
    ids: sequence[str]


@dataclass
class NormalizedRegionOfInterest2D(IdlStruct, typename="hri_msgs::msg::dds_::NormalizedRegionOfInterest2D_"):
    header: Header
    xmin: float32
    ymin: float32
    xmax: float32
    ymax: float32
    c: float32


@dataclass
class NormalizedPointOfInterest2D(IdlStruct, typename="hri_msgs::msg::dds_::NormalizedPointOfInterest2D_"):
    x: float32
    y: float32
    c: float32


@dataclass
class Skeleton2D(IdlStruct, typename="hri_msgs::msg::dds_::Skeleton2D_"):
    header: Header
    skeleton: array[NormalizedPointOfInterest2D, 18]


@dataclass
class EngagementLevel(IdlStruct, typename="hri_msgs::msg::dds_::EngagementLevel_"):
    header: Header
    level: uint8


@dataclass
class Expression(IdlStruct, typename="hri_msgs::msg::dds_::Expression_"):
    header: Header
    expression: str
    valence: float32
    arousal: float32
    confidence: float32


@dataclass
class Intent(IdlStruct, typename="hri_actions_msgs::msg::dds_::Intent_"):
    action: str
    data: str
    source: str
    modality: str
    priority: uint8
    confidence: float32


@dataclass
class Bool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
    data: bool


@dataclass
class Float32(IdlStruct, typename="std_msgs::msg::dds_::Float32_"):
    data: float32


# What the ROS4HRI nodes' subscribers ask for: reliable; latched topics transient local.
STREAM = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile, Policy.History.KeepLast(100))
LATCHED = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal, Policy.History.KeepLast(1))

PER_BODY = {"roi": NormalizedRegionOfInterest2D, "skeleton2d": Skeleton2D}
PER_PERSON = {"engagement_status": EngagementLevel, "intent_probability": Float32}
PER_PERSON_LATCHED = {"body_id": String, "anonymous": Bool, "face_id": String}
PER_FACE = {"expression": Expression}


class Listener:
    def __init__(self, participant):
        self.participant = participant
        self.readers = {}
        self.received = {}

    def follow(self, topic, kind, qos):
        if topic in self.readers:
            return
        t = Topic(self.participant, "rt" + topic, kind, qos=qos)
        self.readers[topic] = DataReader(self.participant, t, qos=qos)
        self.received.setdefault(topic, [])

    def poll(self):
        new = []
        for topic, reader in list(self.readers.items()):
            for sample in reader.take(64):
                if not isinstance(sample, IdlStruct):
                    # A change of the instance's state (its writer gone), not data.
                    continue
                d = asdict(sample)
                d["received_s"] = time.time()
                self.received[topic].append(d)
                new.append((topic, d))
        return new


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--timeout", type=float, default=120.0)
    args = ap.parse_args()

    early = Listener(DomainParticipant(args.domain))
    for topic in ["/humans/bodies/tracked", "/humans/persons/tracked", "/humans/faces/tracked"]:
        early.follow(topic, IdsList, STREAM)
    early.follow("/intents", Intent, STREAM)
    print("subscriber: ready", flush=True)

    late = None
    late_joined_s = None
    late_persons = []
    persons_now = []
    seen_bodies = False
    ended = False
    deadline = time.time() + args.timeout
    # The end's messages travel on several topics in no order DDS promises: after the empty
    # tracked list, keep reading past Beckon's one-second END_GRACE (a retransmission comes late).
    drain_until = None
    while time.time() < deadline and (drain_until is None or time.time() < drain_until):
        for topic, d in early.poll():
            if topic == "/humans/bodies/tracked":
                seen_bodies |= bool(d["ids"])
                # The end is an empty list after which no list comes: nobody in view mid-run also
                # gives empty lists, and on a slow host the frames after one come slowly.
                if seen_bodies and not d["ids"]:
                    ended = True
                    drain_until = time.time() + 1.5
                elif d["ids"]:
                    ended, drain_until = False, None
                for b in d["ids"]:
                    for name, kind in PER_BODY.items():
                        early.follow(f"/humans/bodies/{b}/{name}", kind, STREAM)
            elif topic == "/humans/persons/tracked":
                persons_now = d["ids"]
                for p in d["ids"]:
                    for name, kind in PER_PERSON.items():
                        early.follow(f"/humans/persons/{p}/{name}", kind, STREAM)
                    for name, kind in PER_PERSON_LATCHED.items():
                        early.follow(f"/humans/persons/{p}/{name}", kind, LATCHED)
            elif topic == "/humans/faces/tracked":
                for f in d["ids"]:
                    for name, kind in PER_FACE.items():
                        early.follow(f"/humans/faces/{f}/{name}", kind, STREAM)
            elif topic == "/intents" and late is None:
                # A participant that joins now, after the persons' latched values were published.
                late = Listener(DomainParticipant(args.domain))
                late_joined_s = time.time()
                late_persons = list(persons_now)
                for p in late_persons:
                    for name, kind in PER_PERSON_LATCHED.items():
                        late.follow(f"/humans/persons/{p}/{name}", kind, LATCHED)
        if late is not None:
            late.poll()
        time.sleep(0.005)

    result = {
        "ended": ended,
        "received": early.received,
        "late": {"joined_s": late_joined_s, "persons": late_persons, "received": late.received if late else {}},
    }
    with open(args.out, "w") as f:
        json.dump(result, f)
    print(f"subscriber: {sum(len(v) for v in early.received.values())} samples on {len(early.received)} topics, ended={ended}", flush=True)
    return 0 if ended else 1


if __name__ == "__main__":
    sys.exit(main())
