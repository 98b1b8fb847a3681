"""A recording read with the published `mcap` package: scripts/run.sh --record on an agent of this
test's own, then every raw sample message decoded with the ctypes mirrors and checked against
the run folder's counters, the schemas against the mirrors, and the JSON channels parsed."""

import ctypes
import json
import os
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sensorimotor import wire  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[2]
SMALL = ["explore.walks=4", "explore.steps=50000", "map.targets=200"]


class RecordedRun(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.out = Path(cls.tmp.name) / "run"
        cmd = [str(REPOSITORY / "scripts" / "run.sh"), str(REPOSITORY / "config" / "sphere-one-finger.toml")]
        cmd += ["--out", str(cls.out), "--agent", f"py-rec-{os.getpid()}", "--no-build", "--quiet", "--record"]
        for s in SMALL:
            cmd += ["--set", s]
        subprocess.run(cmd, check=True, env=dict(os.environ), capture_output=True)
        cls.metrics = json.loads((cls.out / "metrics.json").read_text())
        with open(cls.out / "recording.mcap", "rb") as f:
            reader = make_reader(f)
            cls.summary = reader.get_summary()
            cls.messages = [(ch.topic, ch.message_encoding, schema, msg.data) for schema, ch, msg in reader.iter_messages()]

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def topic_counts(self):
        by_id = {c.id: c.topic for c in self.summary.channels.values()}
        return {by_id[i]: n for i, n in self.summary.statistics.channel_message_counts.items()}

    def test_message_counts_equal_the_run_counters(self):
        counts = self.topic_counts()
        body = self.metrics["processes"]["body"]
        self.assertEqual(counts["sm/body/samples"], body["sample_batches"])
        self.assertEqual(counts["sm/body/truth"], body["sample_batches"])
        self.assertEqual(counts["sm/plan/results"], 1)
        self.assertGreater(counts["json/sm/status/body"], 0)

    def test_raw_samples_decode_with_the_mirrors(self):
        hsize, rsize = ctypes.sizeof(wire.SampleHeader), ctypes.sizeof(wire.SampleRecord)
        contacts = babbled = 0
        sequences = []
        for topic, encoding, schema, data in self.messages:
            if topic != "sm/body/samples":
                continue
            self.assertEqual(encoding, "sm-wire")
            layout = json.loads(schema.data)
            self.assertEqual(layout["header"]["type_name"], wire.SampleHeader.type_name())
            self.assertEqual(layout["header"]["size"], hsize)
            self.assertEqual(layout["record"]["size"], rsize)
            header = wire.SampleHeader.from_buffer_copy(data[:hsize])
            n, rest = divmod(len(data) - hsize, rsize)
            self.assertEqual(rest, 0)
            self.assertEqual(n, header.contacts)
            records = (wire.SampleRecord * n).from_buffer_copy(data[hsize:])
            self.assertTrue(all(r.index < header.executed for r in records))
            contacts += n
            sequences.append(header.envelope.sequence)
            if header.origin == 1:
                babbled += header.executed
        self.assertEqual(sequences, list(range(len(sequences))))
        self.assertEqual(contacts, self.metrics["processes"]["body"]["contacts"])
        self.assertEqual(babbled, 4 * 50_000)

    def test_the_export_loads_with_numpy(self):
        import numpy as np

        arrays = Path(self.tmp.name) / "arrays"
        bin_dir = Path(os.environ.get("SM_BIN_DIR", REPOSITORY / "target" / "release"))
        subprocess.run([str(bin_dir / "sm-export"), "--from", str(self.out), "--out", str(arrays)], check=True, capture_output=True)
        motor = np.load(arrays / "motor.npy")
        sensation = np.load(arrays / "sensation.npy")
        tips = np.load(arrays / "truth_tip_mm.npy")
        contacts = self.metrics["processes"]["body"]["contacts"]
        self.assertEqual(motor.shape, (contacts, 6))
        self.assertEqual(sensation.shape, (contacts, 20))
        self.assertTrue((sensation.max(axis=1) > 0).all())
        # Every contact's fingertip lies in the sphere's skin: radius 50 mm, skin 3 mm.
        radius = np.linalg.norm(tips[:, 0, :] - np.array([30.0, 50.0, 100.0]), axis=1)
        self.assertTrue(((radius > 46.9) & (radius < 50.1)).all(), (radius.min(), radius.max()))
        sizes = np.load(arrays / "map_size.npy")
        self.assertEqual(len(sizes), self.metrics["kernel_sets"])
        self.assertEqual(int(sizes.sum()), self.metrics["members"])

    def test_json_channels_parse(self):
        statuses = [json.loads(d) for t, e, _, d in self.messages if t == "json/sm/status/mapper"]
        self.assertTrue(statuses)
        last = {c["name"]: c["value"] for c in statuses[-1]["counters"] if c["name"]}
        self.assertEqual(last["kernel_sets"], self.metrics["kernel_sets"])
        sets = [json.loads(d) for t, e, _, d in self.messages if t == "json/sm/map/changes"]
        new = sum(len(s["new_kernel_sets"]) for s in sets)
        self.assertEqual(new, self.metrics["kernel_sets"])
        results = [json.loads(d) for t, e, _, d in self.messages if t == "json/sm/plan/results"]
        self.assertEqual(len(results), 1)
        self.assertEqual(len(results[0]["steps"]), self.metrics["plan"]["steps"])


if __name__ == "__main__":
    unittest.main()
