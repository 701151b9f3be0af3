#!/usr/bin/env python3
"""Loads a planner reference into the daemon, starts a run and waits for its end.

    python examples/load_and_start.py --prefix vservo --reference reference.json

It reads `reference.json` (`vservo plan` writes it), converts it to the wire's header and
segments with its `reference_id` (FNV-1a, ipc-schema/README.md), waits for the daemon, sends
LoadReference and Start on `<prefix>/daemon/control`, then asks for the status every `--poll-s` until the run converges,
faults or stops, or `--timeout-s` passes (then it sends Stop). A Start refused as NotReady
(no joint state or image from the plant yet) is sent again until the time-out. It prints one JSON line per
answer. Exit 0 when the run converged, 1 when it did not or a request was refused, 2 on bad
arguments.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import vservo_ipc as v  # noqa: E402

ENDED = {v.ControllerState.Converged, v.ControllerState.Fault, v.ControllerState.Stopped}


def seconds(lo, hi):
    def parse(s):
        x = float(s)
        if not lo <= x <= hi:
            raise argparse.ArgumentTypeError(f"{s}: expected seconds in [{lo}, {hi}]")
        return x

    return parse


def show(what, r):
    print(json.dumps({"request": what, **r.to_dict()}), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--prefix", help="service prefix (default: $VSERVO_PREFIX, else vservo)")
    ap.add_argument("--reference", required=True, help="the planner's reference.json")
    ap.add_argument("--timeout-s", type=seconds(0.1, 86_400), default=600.0, help="wait at most S s for the end")
    ap.add_argument("--poll-s", type=seconds(0.001, 10), default=0.05, help="status every S s")
    a = ap.parse_args()

    try:
        reference = v.load_reference_json(a.reference)
    except (OSError, ValueError, KeyError, IndexError, TypeError, v.VservoError) as e:
        print(f"load_and_start.py: {a.reference}: {e}", file=sys.stderr)
        return 1
    print(json.dumps({"reference_id": reference[0].reference_id, "segments": reference[0].n_segments}), flush=True)
    daemon = v.Client(a.prefix, "vservo-py-load").daemon_control()
    daemon.wait_for_server(a.timeout_s)
    deadline = time.monotonic() + a.timeout_s
    for what, call in (("load_reference", lambda: daemon.load_reference(reference)), ("start", daemon.start)):
        r = call()
        # NotReady: no joint state or image from the plant yet; every other refusal is final
        while r.error == v.ControlError.NotReady and time.monotonic() < deadline:
            time.sleep(a.poll_s)
            r = call()
        show(what, r)
        if not r.ok:
            print(f"load_and_start.py: {what} refused: {r.message}", file=sys.stderr)
            return 1
    while True:
        r = daemon.status()
        if r.state in ENDED:
            show("status", r)
            return 0 if r.state == v.ControllerState.Converged else 1
        if time.monotonic() > deadline:
            show("status", r)
            show("stop", daemon.stop())
            print(f"load_and_start.py: no end in {a.timeout_s} s", file=sys.stderr)
            return 1
        time.sleep(a.poll_s)


if __name__ == "__main__":
    sys.exit(main())
