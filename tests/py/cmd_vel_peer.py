#!/usr/bin/env python3
"""A ROS 2 cmd_vel subscriber that is not ours: Eclipse Cyclone DDS (PyPI `cyclonedds`).

Subscribes to a DDS topic (e.g. rt/cmd_vel) with the IDL types ROS 2 generates for
geometry_msgs/msg/Twist (`geometry_msgs::msg::dds_::Twist_`) or TwistStamped
(`geometry_msgs::msg::dds_::TwistStamped_`, with `std_msgs::msg::dds_::Header_` and
`builtin_interfaces::msg::dds_::Time_`) and prints one JSON line per event on stdout:

  {"event": "ready"}                          the reader exists
  {"event": "matched", "count": N}            a writer matched or left (N writers now)
  {"event": "twist", "t_ns": ..., "linear": [b, b, b], "angular": [b, b, b],
   "frame_id": ..., "sec": ..., "nanosec": ...}  one sample; each float64 as the integer
                                              of its IEEE-754 bits, so values compare bit
                                              for bit; t_ns is CLOCK_MONOTONIC at reception
  {"event": "exit"}                           stdin closed, SIGTERM, or --max-seconds passed

It refuses to run unless the only network interface is loopback: DDS discovery multicasts,
and these tests must never send a packet off the machine. Run it inside `unshare -n` with
`ip link set lo up; ip link set lo multicast on`.
"""

import argparse
import json
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass


def interfaces():
    # /proc/self/net follows this process's network namespace (/sys/class/net does not).
    with open("/proc/self/net/dev") as f:
        return sorted(line.split(":")[0].strip() for line in f.readlines()[2:])


def only_loopback() -> bool:
    return interfaces() == ["lo"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topic", default="rt/cmd_vel")
    ap.add_argument("--type", choices=["Twist", "TwistStamped"], default="Twist")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--max-seconds", type=float, default=120.0)
    args = ap.parse_args()

    if not only_loopback():
        print(
            "cmd_vel_peer: refusing to run: network interfaces "
            f"{interfaces()}; run inside `unshare -n` with only lo",
            file=sys.stderr,
        )
        return 2
    # Cyclone on the loopback interface only, with multicast discovery on it.
    os.environ.setdefault(
        "CYCLONEDDS_URI",
        "<CycloneDDS><Domain><General><Interfaces>"
        '<NetworkInterface name="lo" multicast="true"/>'
        "</Interfaces></General></Domain></CycloneDDS>",
    )

    from cyclonedds.core import Listener, Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import IdlStruct
    import cyclonedds.idl.types as t
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    @dataclass
    class Vector3_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
        x: t.float64
        y: t.float64
        z: t.float64

    @dataclass
    class Twist_(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
        linear: Vector3_
        angular: Vector3_

    @dataclass
    class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: t.int32
        nanosec: t.uint32

    @dataclass
    class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time_
        frame_id: str

    @dataclass
    class TwistStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
        header: Header_
        twist: Twist_

    out_lock = threading.Lock()

    def emit(obj) -> None:
        line = json.dumps(obj)
        with out_lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def bits(x: float) -> int:
        return struct.unpack("<Q", struct.pack("<d", x))[0]

    def vec(v):
        return [bits(v.x), bits(v.y), bits(v.z)]

    stamped = args.type == "TwistStamped"

    class Peer(Listener):
        def on_data_available(self, reader):
            t_ns = time.monotonic_ns()
            for sample in reader.take(N=64):
                # A writer leaving shows up as an invalid sample (no data): skip it.
                if not hasattr(sample, "twist" if stamped else "linear"):
                    continue
                if stamped:
                    twist = sample.twist
                    extra = {
                        "frame_id": sample.header.frame_id,
                        "sec": sample.header.stamp.sec,
                        "nanosec": sample.header.stamp.nanosec,
                    }
                else:
                    twist = sample
                    extra = {}
                emit(
                    {
                        "event": "twist",
                        "t_ns": t_ns,
                        "linear": vec(twist.linear),
                        "angular": vec(twist.angular),
                        **extra,
                    }
                )

        def on_subscription_matched(self, reader, status):
            emit({"event": "matched", "count": status.current_count})

    participant = DomainParticipant(args.domain)
    topic = Topic(participant, args.topic, TwistStamped_ if stamped else Twist_)
    # What twist_mux asks for: reliable, volatile; a deep history so no sample is lost here.
    qos = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1000),
    )
    reader = DataReader(participant, topic, qos=qos, listener=Peer())
    emit({"event": "ready"})

    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())

    def watch_stdin():
        try:
            while sys.stdin.read(4096):
                pass
        except (OSError, ValueError):
            pass
        done.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    done.wait(args.max_seconds)
    emit({"event": "exit"})
    del reader
    return 0


if __name__ == "__main__":
    sys.exit(main())
