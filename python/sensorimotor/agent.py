"""Joining a running agent from Python and reading its live streams.

An agent's services live under the iceoryx2 prefix `sm_<name>_` (the `--agent NAME` of its
processes). `Agent` opens them with the project's iceoryx2 configuration; each stream hands out
copies of what arrived and releases the shared-memory samples at once (the services let a
subscriber borrow only two), so a reader never holds the agent back. Subscribers read with the
services' overflow: a reader that falls behind loses its own oldest samples, never the agent's.

    from sensorimotor import Agent
    agent = Agent("demo")
    samples = agent.samples()
    for header, records in samples.poll():
        print(header.executed, len(records))
"""

import ctypes
import os
from pathlib import Path

import iceoryx2 as iox2

from . import wire

REPOSITORY = Path(__file__).resolve().parents[2]

SERVICES = {
    "commands": ("sm/motor/commands", wire.MotorCommand, wire.CommandHeader),
    "samples": ("sm/body/samples", wire.SampleRecord, wire.SampleHeader),
    "truth": ("sm/body/truth", wire.TruthRecord, wire.TruthHeader),
    "changes": ("sm/map/changes", wire.MapChange, wire.MapHeader),
    "results": ("sm/plan/results", wire.PlanStep, wire.PlanResultHeader),
}
"""The slice services: name on the bus, record type, header type."""

ROLES = ("body", "mapper", "planner", "collect")


def iceoryx_config_path(path=None) -> Path:
    """The iceoryx2 configuration: `path`, else `SM_ICEORYX_CONFIG`, else the repository's."""
    if path is not None:
        return Path(path)
    if os.environ.get("SM_ICEORYX_CONFIG"):
        return Path(os.environ["SM_ICEORYX_CONFIG"])
    return REPOSITORY / "config" / "iceoryx2.toml"


class SliceStream:
    """A subscriber on a slice service: `poll()` returns `(header, records)` copies, `records` a
    ctypes array. `missed` counts the messages this reader lost (gaps in the sender's sequence
    numbers): a reader that polls too seldom loses its own oldest messages, never the agent's."""

    def __init__(self, subscriber, record, header):
        self._subscriber = subscriber
        self.record = record
        self.header = header
        self.missed = 0
        self._next = {}

    def poll(self, limit=None):
        """Everything that arrived since the last call (at most `limit` messages), copied."""
        out = []
        while limit is None or len(out) < limit:
            sample = self._subscriber.receive()
            if sample is None:
                break
            try:
                header = self.header.from_buffer_copy(sample.user_header().contents)
                # iceoryx2 0.10's Python `Slice.len()` counts bytes; the element count is in the
                # sample's own header.
                n = sample.header.number_of_elements
                raw = ctypes.string_at(sample.payload_ptr, n * ctypes.sizeof(self.record))
                records = (self.record * n).from_buffer_copy(raw)
            finally:
                sample.delete()
            envelope = header.envelope
            expected = self._next.get(envelope.incarnation)
            if expected is not None and envelope.sequence > expected:
                self.missed += envelope.sequence - expected
            self._next[envelope.incarnation] = envelope.sequence + 1
            out.append((header, records))
        return out


class SingleStream:
    """A subscriber on a single-value service (the status services): `poll()` returns copies."""

    def __init__(self, subscriber, payload):
        self._subscriber = subscriber
        self.payload = payload

    def poll(self, limit=None):
        out = []
        while limit is None or len(out) < limit:
            sample = self._subscriber.receive()
            if sample is None:
                break
            try:
                out.append(self.payload.from_buffer_copy(sample.payload().contents))
            finally:
                sample.delete()
        return out


class Agent:
    """A node that joins the agent `name` (its processes' `--agent NAME`)."""

    def __init__(self, name, iceoryx_config=None, node_name="sm-python"):
        config = iox2.config.from_file(iox2.FilePath.new(str(iceoryx_config_path(iceoryx_config))))
        config.global_cfg.prefix = iox2.FileName.new(f"sm_{name}_")
        self.name = name
        self.node = iox2.NodeBuilder.new().name(iox2.NodeName.new(node_name)).config(config).create(iox2.ServiceType.Ipc)

    def stream(self, which) -> SliceStream:
        """A subscriber on one slice service: commands, samples, truth, changes or results."""
        service, record, header = SERVICES[which]
        factory = (
            self.node.service_builder(iox2.ServiceName.new(service))
            .publish_subscribe(iox2.Slice[record])
            .user_header(header)
            .open()
        )
        return SliceStream(factory.subscriber_builder().create(), record, header)

    def samples(self) -> SliceStream:
        """The body's sample batches: what the agent felt, command batch by command batch."""
        return self.stream("samples")

    def map_changes(self) -> SliceStream:
        """The mapper's change feed: new kernel sets, members, rho entries."""
        return self.stream("changes")

    def status(self, role) -> SingleStream:
        """The status of one process (body, mapper, planner or collect)."""
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}: one of {', '.join(ROLES)}")
        factory = self.node.service_builder(iox2.ServiceName.new(f"sm/status/{role}")).publish_subscribe(wire.Status).open()
        return SingleStream(factory.subscriber_builder().create(), wire.Status)

    def wait(self, seconds):
        """Sleeps on the node (wakes early on SIGINT or SIGTERM, which raise NodeWaitFailure)."""
        self.node.wait(iox2.Duration.from_secs_f64(seconds))


def contacts_as_arrays(header, records):
    """The motor configurations (rad) and sensations of a sample batch as lists of lists."""
    fields = header.fields
    motor = [list(r.motor) for r in records]
    sensation = [list(r.sensation)[:fields] for r in records]
    return motor, sensation


__all__ = ["Agent", "SliceStream", "SingleStream", "contacts_as_arrays", "iceoryx_config_path"]
