#!/usr/bin/env python3
"""Subscribes to the plant's joint state and camera features and prints what it received.

    python examples/subscribe.py --prefix vservo --ticks 2000 --every 500

It opens (or creates, with vservo's attribute and QoS) `<prefix>/plant/joint_state` and
`<prefix>/plant/features`, prints `{"ready": true}` once both are open, and then reads until it
has seen `--ticks` distinct plant ticks of the joint state or `--timeout-s` passed. The last
line is one JSON summary: messages and distinct ticks per topic, the first and last tick, the
receive rate (Hz), and every `--every`-th tick's joints (rad) and features (px). Exit 0 when
`--ticks` were seen, 1 on a timeout, 2 on bad arguments.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import vservo_ipc as v  # noqa: E402


def positive(kind):
    def parse(s):
        x = kind(s)
        if not x > 0 or x != x or x == float("inf"):
            raise argparse.ArgumentTypeError(f"{s}: expected a finite number > 0")
        return x

    return parse


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--prefix", help="service prefix (default: $VSERVO_PREFIX, else vservo)")
    ap.add_argument("--ticks", type=positive(int), default=1000, help="distinct ticks to read")
    ap.add_argument("--every", type=positive(int), default=100, help="keep every N-th tick")
    ap.add_argument("--timeout-s", type=positive(float), default=60.0, help="give up after S s")
    a = ap.parse_args()
    if a.ticks > 10_000_000 or a.timeout_s > 86_400:
        ap.error("--ticks is at most 1e7 and --timeout-s at most 86400")

    client = v.Client(a.prefix, "vservo-py-subscribe")
    topics = {"joint_state": client.subscriber(v.JointState), "features": client.subscriber(v.CameraFeatures)}
    print(json.dumps({"ready": True}), flush=True)

    stats = {k: {"messages": 0, "ticks": set()} for k in topics}
    kept = {}
    t0 = time.monotonic()
    deadline = t0 + a.timeout_s
    while len(stats["joint_state"]["ticks"]) < a.ticks and time.monotonic() < deadline:
        idle = True
        for name, sub in topics.items():
            m = sub.receive()
            if m is None:
                continue
            idle = False
            tick = m.header.tick
            stats[name]["messages"] += 1
            stats[name]["ticks"].add(tick)
            if tick % a.every == 0:
                k = kept.setdefault(str(tick), {})
                if name == "joint_state":
                    k["q"] = list(m.q)
                else:
                    k["s_px"] = [[m.features[j].u, m.features[j].v] for j in range(min(m.n, v.MAX_FEATURES))]
                    states = [v.FeatureState.parse(m.features[j].state) for j in range(min(m.n, v.MAX_FEATURES))]
                    k["states"] = [v.enum_name(x) if x is not None else "unknown" for x in states]
        if idle:
            time.sleep(0.0002)
    elapsed = time.monotonic() - t0
    out = {
        name: {
            "messages": s["messages"],
            "distinct_ticks": len(s["ticks"]),
            "first_tick": min(s["ticks"], default=None),
            "last_tick": max(s["ticks"], default=None),
            "rate_hz": s["messages"] / elapsed if elapsed > 0 else 0.0,
        }
        for name, s in stats.items()
    }
    out["kept"] = kept
    print(json.dumps(out), flush=True)
    return 0 if len(stats["joint_state"]["ticks"]) >= a.ticks else 1


if __name__ == "__main__":
    sys.exit(main())
