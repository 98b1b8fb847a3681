"""The agent's wire types as ctypes structures, mirrored from the Rust `ipc::wire` module.

Each class has the field order, sizes and offsets of its Rust `#[repr(C)]` twin, and
`type_name()` returns the Rust `#[type_name]`, which iceoryx2 compares when a port opens a
service. `python/tests/test_wire.py` checks every class against `sm-tap layout` (the Rust
layouts as JSON), so a change on one side that the other misses fails a test.
"""

import ctypes

JOINTS = 6
"""Joints of the arm: a motor configuration is six angles (rad, wrapped to (-pi, pi])."""

MAX_FIELDS = 64
"""The most receptive fields a body may have; a sensation uses the first `fields` values."""

MAX_COUNTERS = 64
COUNTER_NAME = 24

PROTOCOL_VERSION = 2


class Kind:
    """`Envelope.kind`: what a message is."""

    COMMANDS = 1
    SAMPLES = 2
    TRUTH = 3
    SAMPLE_ACK = 4
    MAP_CHANGES = 5
    SNAPSHOT_REQUEST = 6
    SNAPSHOT = 7
    GOAL = 8
    PLAN_RESULT = 9
    STATUS = 10
    WORLD_CHANGE = 11


class _Wire(ctypes.Structure):
    """A wire type: its Rust name is `sm::<class name>`."""

    @classmethod
    def type_name(cls) -> str:
        return "sm::" + cls.__name__

    def as_dict(self) -> dict:
        out = {}
        for name, _ in self._fields_:
            value = getattr(self, name)
            if isinstance(value, ctypes.Structure):
                value = value.as_dict()
            elif isinstance(value, ctypes.Array):
                value = list(value)
            out[name] = value
        return out


class Envelope(_Wire):
    _fields_ = [
        ("protocol", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("fingerprint", ctypes.c_uint64),
        ("incarnation", ctypes.c_uint64),
        ("sequence", ctypes.c_uint64),
        ("sent_unix_ns", ctypes.c_uint64),
    ]


class MotorCommand(_Wire):
    _fields_ = [("q", ctypes.c_double * JOINTS)]


class CommandHeader(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("origin", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("request_id", ctypes.c_uint64),
        ("walk", ctypes.c_uint64),
        ("first_step", ctypes.c_uint64),
        ("count", ctypes.c_uint64),
    ]


class SampleRecord(_Wire):
    """One contact: the index of its command in the batch, the motor configuration (rad) and
    the sensation (the first `SampleHeader.fields` values)."""

    _fields_ = [
        ("index", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("motor", ctypes.c_float * JOINTS),
        ("sensation", ctypes.c_float * MAX_FIELDS),
    ]


class SampleHeader(_Wire):
    """One per executed command batch: `executed` commands (samples), `contacts` records."""

    _fields_ = [
        ("envelope", Envelope),
        ("command_incarnation", ctypes.c_uint64),
        ("command_sequence", ctypes.c_uint64),
        ("origin", ctypes.c_uint32),
        ("fields", ctypes.c_uint32),
        ("request_id", ctypes.c_uint64),
        ("walk", ctypes.c_uint64),
        ("first_step", ctypes.c_uint64),
        ("executed", ctypes.c_uint64),
        ("contacts", ctypes.c_uint64),
        ("command_sent_unix_ns", ctypes.c_uint64),
    ]


class TruthRecord(_Wire):
    _fields_ = [
        ("index", ctypes.c_uint32),
        ("tips", ctypes.c_uint32),
        ("tip_mm", (ctypes.c_double * 3) * 2),
    ]


class TruthHeader(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("command_sequence", ctypes.c_uint64),
        ("origin", ctypes.c_uint32),
        ("tips", ctypes.c_uint32),
        ("request_id", ctypes.c_uint64),
        ("first_step", ctypes.c_uint64),
        ("executed", ctypes.c_uint64),
    ]


class SampleAck(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("body_incarnation", ctypes.c_uint64),
        ("next_expected", ctypes.c_uint64),
        ("durable", ctypes.c_uint64),
        ("window", ctypes.c_uint64),
        ("pending", ctypes.c_uint64),
    ]


class MapChange(_Wire):
    """One change of the map (see `ChangeKind`)."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("set", ctypes.c_uint32),
        ("other", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("value", ctypes.c_double),
        ("data", ctypes.c_float * 6),
    ]


class MapHeader(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("ingested_batches", ctypes.c_uint64),
        ("samples", ctypes.c_uint64),
        ("contacts", ctypes.c_uint64),
        ("members", ctypes.c_uint64),
        ("kernel_sets", ctypes.c_uint32),
        ("fields", ctypes.c_uint32),
        ("delta", ctypes.c_double),
    ]


class SnapshotRequest(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("request_id", ctypes.c_uint64),
        ("first_part", ctypes.c_uint32),
        ("parts_wanted", ctypes.c_uint32),
        ("requester_pid", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]


class SnapshotHeader(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("request_id", ctypes.c_uint64),
        ("part", ctypes.c_uint32),
        ("parts", ctypes.c_uint32),
        ("as_of_feed_sequence", ctypes.c_uint64),
        ("ingested_batches", ctypes.c_uint64),
        ("samples", ctypes.c_uint64),
        ("contacts", ctypes.c_uint64),
        ("members", ctypes.c_uint64),
        ("kernel_sets", ctypes.c_uint32),
        ("fields", ctypes.c_uint32),
        ("delta", ctypes.c_double),
        ("records", ctypes.c_uint64),
        ("exploration_complete", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]


class Goal(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("request_id", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("start_set", ctypes.c_uint32),
        ("goal_set", ctypes.c_uint32),
        ("fields", ctypes.c_uint32),
        ("sensation", ctypes.c_float * MAX_FIELDS),
    ]


class PlanStep(_Wire):
    _fields_ = [
        ("kernel", ctypes.c_uint32),
        ("contact", ctypes.c_uint32),
        ("goal_distance", ctypes.c_float),
        ("_reserved", ctypes.c_uint32),
        ("q", ctypes.c_double * JOINTS),
    ]


class PlanResultHeader(_Wire):
    _fields_ = [
        ("envelope", Envelope),
        ("request_id", ctypes.c_uint64),
        ("status", ctypes.c_uint32),
        ("start_set", ctypes.c_uint32),
        ("goal_set", ctypes.c_uint32),
        ("variant", ctypes.c_uint32),
        ("neighbors", ctypes.c_uint32),
        ("route_sets", ctypes.c_uint32),
        ("route_rho", ctypes.c_double),
        ("max_motor_jump", ctypes.c_double),
        ("contact_fraction", ctypes.c_double),
        ("final_sensation_distance", ctypes.c_double),
        ("map_kernel_sets", ctypes.c_uint32),
        ("recoveries", ctypes.c_uint32),
        ("map_members", ctypes.c_uint64),
        ("plan_ns", ctypes.c_uint64),
        ("first_command_ns", ctypes.c_uint64),
        ("execute_ns", ctypes.c_uint64),
        ("command_incarnation", ctypes.c_uint64),
        ("command_sequence", ctypes.c_uint64),
    ]


WORLD_CHANGE_TEXT = 1024


class WorldChange(_Wire):
    """A change of the world asked for at run time: `len` bytes of `text`, TOML of the keys."""

    _fields_ = [
        ("envelope", Envelope),
        ("request_id", ctypes.c_uint64),
        ("len", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * WORLD_CHANGE_TEXT),
    ]


class Counter(_Wire):
    _fields_ = [("name", ctypes.c_uint8 * COUNTER_NAME), ("value", ctypes.c_uint64)]


class Status(_Wire):
    """A process's status: its state and named counters."""

    _fields_ = [
        ("envelope", Envelope),
        ("pid", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("counters_used", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("started_unix_ns", ctypes.c_uint64),
        ("counters", Counter * MAX_COUNTERS),
    ]

    def counter_dict(self) -> dict:
        """The counters in use, by name (empty names and names that are not UTF-8 are skipped)."""
        out = {}
        for c in self.counters[: min(self.counters_used, MAX_COUNTERS)]:
            raw = bytes(c.name).split(b"\0", 1)[0]
            try:
                name = raw.decode("utf-8")
            except UnicodeDecodeError:
                continue
            if name:
                out[name] = c.value
        return out


ALL = [
    Envelope,
    MotorCommand,
    CommandHeader,
    SampleRecord,
    SampleHeader,
    TruthRecord,
    TruthHeader,
    SampleAck,
    MapChange,
    MapHeader,
    SnapshotRequest,
    SnapshotHeader,
    Goal,
    PlanStep,
    PlanResultHeader,
    Counter,
    Status,
    WorldChange,
]
"""Every wire type, in the order `sm-tap layout` lists them."""


class ChangeKind:
    """`MapChange.kind`."""

    TARGET = 1
    """A new kernel set: `set`, `count` = S, `value` = delta; its sensation follows."""
    TARGET_SENSATION = 2
    """Part of a target sensation: `set`, `other` = offset of the first value, `count` values."""
    MEMBER = 3
    """A member joined `set` (`other`: the slot it replaced, or 2**32 - 1); `data`: its motor."""
    RHO = 4
    """rho(set, other) = value."""
    RHO_ROW = 5
    """rho(set, other + k) = data[k] for k < count (snapshots, and runs of a row in the feed)."""
    REMOVE_MEMBER = 6
    """The member in slot `other` of `set` left it; the set's last member takes that slot."""


class State:
    """`Status.state`."""

    STARTING = 1
    READY = 2
    RUNNING = 3
    WAITING = 4
    DONE = 5
    STOPPING = 6

    @staticmethod
    def name(state: int) -> str:
        for key, value in vars(State).items():
            if value == state and key.isupper():
                return key.lower()
        return "unknown"


def constants() -> dict:
    """The constants `sm-tap layout` lists, by their Rust names."""
    out = {
        "PROTOCOL_VERSION": PROTOCOL_VERSION,
        "JOINTS": JOINTS,
        "MAX_FIELDS": MAX_FIELDS,
        "MAX_COUNTERS": MAX_COUNTERS,
        "COUNTER_NAME": COUNTER_NAME,
        "WORLD_CHANGE_TEXT": WORLD_CHANGE_TEXT,
    }
    for prefix, cls in (("kind", Kind), ("change", ChangeKind), ("state", State)):
        for key, value in vars(cls).items():
            if key.isupper():
                out[f"{prefix}::{key}"] = value
    return out
