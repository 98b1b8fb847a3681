"""Watches a running agent from Python: once a second, what the body felt (sample batches,
motor samples, contacts, the latency from command to sample), what the mapper changed (new
kernel sets, members, rho entries) and every process's state and main counters.

    python python/examples/watch_agent.py --agent demo --seconds 10

Start an agent first (README, "The agent as a set of processes"), with the same `--agent`.
"""

import argparse
import math
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sensorimotor import Agent, wire  # noqa: E402

MAIN_COUNTERS = {
    "body": ("samples", "contacts"),
    "mapper": ("samples_ingested", "members", "kernel_sets"),
    "planner": ("babble_samples", "plans", "reached"),
    "collect": (),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agent", required=True, help="the agent's name (its processes' --agent)")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to watch")
    parser.add_argument("--iceoryx-config", default=None, help="default: config/iceoryx2.toml")
    args = parser.parse_args()

    agent = Agent(args.agent, args.iceoryx_config, node_name="sm-python-watch")
    samples = agent.samples()
    changes = agent.map_changes()
    statuses = {role: agent.status(role) for role in ("body", "mapper", "planner")}
    last_status = {}
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        batches = executed = contacts = bad = 0
        latency_ms, kinds = [], Counter()
        missed_before = samples.missed
        second = time.monotonic() + 1.0
        # Read often (every 5 ms): a subscriber's queue holds a few dozen batches, and the body
        # sends hundreds a second.
        while time.monotonic() < second:
            agent.wait(0.005)
            for header, records in samples.poll():
                batches += 1
                executed += header.executed
                contacts += len(records)
                latency_ms.append((time.time_ns() - header.command_sent_unix_ns) / 1e6)
                for r in records:
                    if not all(math.isfinite(v) and abs(v) <= math.pi + 1e-6 for v in r.motor):
                        bad += 1
            kinds.update(c.kind for _, records in changes.poll() for c in records)
        for role, stream in statuses.items():
            for status in stream.poll():
                last_status[role] = status
        latency = f"{sorted(latency_ms)[len(latency_ms) // 2]:.1f} ms" if latency_ms else "-"
        print(
            f"samples: {batches} batches, {executed} motor samples, {contacts} contacts, "
            f"latency p50 {latency}, {samples.missed - missed_before} missed, {bad} malformed | map: {kinds.get(wire.ChangeKind.TARGET, 0)} "
            f"new sets, {kinds.get(wire.ChangeKind.MEMBER, 0)} members, {kinds.get(wire.ChangeKind.RHO, 0) + kinds.get(wire.ChangeKind.RHO_ROW, 0)} rho records"
        )
        for role, status in last_status.items():
            counters = status.counter_dict()
            shown = ", ".join(f"{k} {counters[k]}" for k in MAIN_COUNTERS[role] if k in counters)
            print(f"  {role}: {wire.State.name(status.state)}, pid {status.pid}; {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
