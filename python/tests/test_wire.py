"""The ctypes mirrors against the Rust layouts (`sm-tap layout`): every type's name, size,
alignment and fields (names, offsets, sizes), and the constants both sides use."""

import ctypes
import json
import os
import subprocess
import sys
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sensorimotor import wire  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[2]


def binary(name):
    return Path(os.environ.get("SM_BIN_DIR", REPOSITORY / "target" / "release")) / name


SCALARS = {ctypes.c_uint8: "u8", ctypes.c_uint32: "u32", ctypes.c_uint64: "u64", ctypes.c_float: "f32", ctypes.c_double: "f64"}


def element_and_shape(ctype):
    """A ctypes field type as the Rust table writes it: element name and array shape."""
    shape = []
    while issubclass(ctype, ctypes.Array):
        shape.append(ctype._length_)
        ctype = ctype._type_
    return SCALARS.get(ctype) or ctype.type_name(), shape


def rust_layouts():
    out = subprocess.run([str(binary("sm-tap")), "layout"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


class MirrorsMatchTheRustLayouts(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rust = rust_layouts()

    def test_every_type_is_mirrored_in_order(self):
        self.assertEqual([t["type_name"] for t in self.rust["types"]], [c.type_name() for c in wire.ALL])

    def test_sizes_alignments_and_fields(self):
        for t, mirror in zip(self.rust["types"], wire.ALL):
            with self.subTest(type=t["type_name"]):
                self.assertEqual(ctypes.sizeof(mirror), t["size"])
                self.assertEqual(ctypes.alignment(mirror), t["align"])
                mine = [
                    (name, getattr(mirror, name).offset, getattr(mirror, name).size, *element_and_shape(ctype))
                    for name, ctype in mirror._fields_
                ]
                theirs = [(f["name"], f["offset"], f["size"], f["element"], f["shape"]) for f in t["fields"]]
                self.assertEqual(mine, theirs)

    def test_constants(self):
        self.assertEqual(wire.constants(), self.rust["constants"])

    def test_a_drifted_mirror_is_caught(self):
        # The check itself: a mirror with one field too few differs from the Rust layout.
        class SampleRecord(ctypes.Structure):
            _fields_ = wire.SampleRecord._fields_[:-1]

        rust = next(t for t in self.rust["types"] if t["type_name"] == "sm::SampleRecord")
        self.assertNotEqual(ctypes.sizeof(SampleRecord), rust["size"])


class StatusCounters(unittest.TestCase):
    def test_names_decode_and_garbage_is_skipped(self):
        s = wire.Status()
        for i, (name, value) in enumerate([(b"samples", 5), (b"lost", 0), (b"\xff\xfe", 9)]):
            ctypes.memmove(s.counters[i].name, name, len(name))
            s.counters[i].value = value
        s.counters_used = 3
        self.assertEqual(s.counter_dict(), {"samples": 5, "lost": 0})
        s.counters_used = 1000
        self.assertEqual(s.counter_dict(), {"samples": 5, "lost": 0})


if __name__ == "__main__":
    unittest.main()
