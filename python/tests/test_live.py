"""A Python subscriber on a live agent: real sm-body, sm-mapper and sm-planner processes on an
agent of this test's own, read through the published iceoryx2 package."""

import math
import os
import signal
import subprocess
import sys
import time
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sensorimotor import Agent, contacts_as_arrays, wire  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[2]
SMALL = ["explore.walks=4", "explore.steps=50000", "map.targets=200"]


def binary(name):
    return str(Path(os.environ.get("SM_BIN_DIR", REPOSITORY / "target" / "release")) / name)


class LiveAgent(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.agent_name = f"py-live-{os.getpid()}"
        common = ["--config", str(REPOSITORY / "config" / "sphere-one-finger.toml")]
        for s in SMALL:
            common += ["--set", s]
        common += ["--agent", cls.agent_name, "--iceoryx-config", str(REPOSITORY / "config" / "iceoryx2.toml")]
        cls.procs = []
        cls.procs.append(subprocess.Popen([binary("sm-body")] + common, stderr=subprocess.DEVNULL))
        cls.procs.append(subprocess.Popen([binary("sm-mapper")] + common, stderr=subprocess.DEVNULL))
        ready = [binary("sm-tap"), "--agent", cls.agent_name, "wait-ready", "--roles", "body,mapper", "--timeout", "30"]
        subprocess.run(ready, check=True)
        # Subscribe before the babbling starts, so the stream is read from its first batch.
        cls.agent = Agent(cls.agent_name, node_name="sm-python-test")
        cls.samples = cls.agent.samples()
        cls.changes = cls.agent.map_changes()
        cls.body_status = cls.agent.status("body")
        cls.procs.append(subprocess.Popen([binary("sm-planner")] + common, stderr=subprocess.DEVNULL))
        cls.batches, cls.records, cls.map_headers, cls.map_records = [], [], [], []
        deadline = time.monotonic() + 30
        executed = 0
        while time.monotonic() < deadline and executed < 4 * 50_000:
            for header, records in cls.samples.poll():
                cls.batches.append(header)
                cls.records.append(records)
                executed += header.executed
            cls.read_changes()
            time.sleep(0.001)
        # The mapper chooses its targets when the exploration ends: read its feed until it has
        # been quiet for a second.
        quiet_since, deadline = time.monotonic(), time.monotonic() + 30
        while time.monotonic() - quiet_since < 1.0 and time.monotonic() < deadline:
            if cls.read_changes():
                quiet_since = time.monotonic()
            time.sleep(0.005)
        cls.statuses = cls.body_status.poll()

    @classmethod
    def read_changes(cls):
        batches = cls.changes.poll()
        for header, records in batches:
            cls.map_headers.append(header)
            cls.map_records.extend(records)
        return len(batches)

    @classmethod
    def tearDownClass(cls):
        for p in cls.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in cls.procs:
            p.wait(timeout=30)
        del cls.samples, cls.changes, cls.body_status, cls.agent
        subprocess.run([binary("sm-tap"), "--agent", cls.agent_name, "cleanup"], check=False)

    def test_samples_decode(self):
        self.assertGreater(len(self.batches), 0)
        fields = {h.fields for h in self.batches}
        self.assertEqual(fields, {20})
        for header, records in zip(self.batches, self.records):
            self.assertEqual(header.envelope.protocol, wire.PROTOCOL_VERSION)
            self.assertEqual(header.envelope.kind, wire.Kind.SAMPLES)
            self.assertEqual(header.contacts, len(records))
            motor, sensation = contacts_as_arrays(header, records)
            for q, s, r in zip(motor, sensation, records):
                self.assertEqual(len(q), wire.JOINTS)
                self.assertTrue(all(math.isfinite(v) and -math.pi <= v <= math.pi for v in q), q)
                self.assertTrue(any(v > 0 for v in s), "a contact feels something")
                self.assertTrue(all(v == 0 for v in list(r.sensation)[header.fields :]))
                self.assertLess(r.index, header.executed)

    def test_the_stream_is_whole_in_order(self):
        # Batches arrive in order without gaps: this reader kept up with the babbling, so every
        # motor sample of the exploration went past it.
        sequences = [h.envelope.sequence for h in self.batches]
        self.assertEqual(sequences, list(range(sequences[0], sequences[0] + len(sequences))))
        self.assertEqual(sum(h.executed for h in self.batches), 4 * 50_000)
        self.assertEqual(self.samples.missed, 0)

    def test_the_map_feed_and_the_status_decode(self):
        kinds = {c.kind for c in self.map_records}
        self.assertIn(wire.ChangeKind.TARGET, kinds)
        self.assertIn(wire.ChangeKind.MEMBER, kinds)
        targets = [c for c in self.map_records if c.kind == wire.ChangeKind.TARGET]
        members = [c for c in self.map_records if c.kind == wire.ChangeKind.MEMBER]
        self.assertEqual(len({c.set for c in targets}), len(targets))
        # The feed was read whole: its records add up to the totals the mapper's headers carry.
        sequences = [h.envelope.sequence for h in self.map_headers]
        self.assertEqual(sequences, list(range(sequences[0], sequences[0] + len(sequences))))
        self.assertEqual(len(targets), self.map_headers[-1].kernel_sets)
        self.assertEqual(len(members), self.map_headers[-1].members)
        self.assertLessEqual(len(targets), 200)
        self.assertGreater(len(self.statuses), 0)
        counters = self.statuses[-1].counter_dict()
        self.assertEqual(self.statuses[-1].pid, self.procs[0].pid)
        self.assertGreaterEqual(counters["samples"], 4 * 50_000)
        self.assertEqual(counters["contacts"], sum(len(r) for r in self.records))


if __name__ == "__main__":
    unittest.main()
