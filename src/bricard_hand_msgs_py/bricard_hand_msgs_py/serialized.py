"""Messages published as their serialized bytes, rewritten in place for each publish.

rclpy's ``Publisher.publish(msg)`` converts the Python message to its C form on every call;
``publish(bytes)`` hands the CDR bytes to the middleware as they are.  For the driver's
fixed-shape streams (three fingertip forces at up to 250 Hz each, joint_states at the bus
cycle rate) only the stamp and some float64 values change between messages, at offsets that
stay put while the rest of the message (names, frame ids, lengths) does not change: a
:class:`SerializedTemplate` is one message serialized by rclpy, with those offsets found
once, and each publish packs the new values into it (a WrenchStamped costs a third of the
CPU so: 18 us against 48 us per publish on this machine, ``CHANGELOG.md``).

The offsets are found by serializing the message with unmistakable sentinel values and
looking for them, not from a layout written here; the template then checks that rclpy reads
its bytes back as the same message with other values set the usual way, and refuses
(ValueError) otherwise, so a template is either exact or not made.  (Comparing bytes would
not do: the alignment padding after a string is whatever the serializer's buffer held.)
"""

from __future__ import annotations

import copy
import struct
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message

#: Writes ``values`` (in a fixed order) into a message's float64 fields.
Setter = Callable[[Any, Sequence[float]], None]

_STAMP = struct.Struct("<iI")
_STAMP_SENTINEL = (0x5EC0_1D5E, 0x3A9C_0B17)  # sec, nanosec: nothing else looks like it


def _sentinel(k: int) -> float:
    """The k-th sentinel double (distinct, never a real value, exact in binary)."""
    return -(2.0 ** -1000) * (1 + k / 1024)


class SerializedTemplate:
    """``msg`` serialized once; :meth:`fill` rewrites its ``header.stamp`` and the ``count``
    float64 values ``setter`` writes, and returns the bytes to publish."""

    def __init__(self, msg: Any, count: int, setter: Setter) -> None:
        probe = copy.deepcopy(msg)
        probe.header.stamp.sec, probe.header.stamp.nanosec = _STAMP_SENTINEL
        setter(probe, [_sentinel(k) for k in range(count)])
        raw = serialize_message(probe)
        self._stamp_at = self._find(raw, _STAMP.pack(*_STAMP_SENTINEL), "header.stamp")
        offsets = [self._find(raw, struct.pack("<d", _sentinel(k)), f"value {k}")
                   for k in range(count)]
        # contiguous runs of doubles (an array each) are packed with one call
        self._runs: list[tuple[int, int, struct.Struct]] = []
        start = 0
        for k in range(1, count + 1):
            if k == count or offsets[k] != offsets[k - 1] + 8:
                n = k - start
                self._runs.append((offsets[start], start, struct.Struct(f"<{n}d")))
                start = k
        self._buf = bytearray(raw)
        self._count = count
        self._check(msg, setter)

    @staticmethod
    def _find(raw: bytes, pattern: bytes, what: str) -> int:
        at = raw.find(pattern)
        if at < 0 or raw.find(pattern, at + 1) >= 0:
            raise ValueError(f"{what}: not found exactly once in the serialized message")
        return at

    def _check(self, msg: Any, setter: Setter) -> None:
        """rclpy reads the template's bytes as the message with the same values and stamp."""
        values = [0.25 + 1.5 * k for k in range(self._count)]
        reference = copy.deepcopy(msg)
        setter(reference, values)
        reference.header.stamp.sec, reference.header.stamp.nanosec = 1_700_000_000, 123_456_789
        read = deserialize_message(self.fill(1_700_000_000_123_456_789, values), type(msg))
        if read != reference:
            raise ValueError("rclpy reads the template's bytes as another message")

    @property
    def count(self) -> int:
        return self._count

    def fill(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        """The serialized message stamped ``stamp_ns`` [ns since the epoch] with ``values``."""
        if len(values) != self._count:
            raise ValueError(f"{len(values)} values for a template of {self._count}")
        buf = self._buf
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        _STAMP.pack_into(buf, self._stamp_at, sec, nanosec)
        for offset, first, run in self._runs:
            run.pack_into(buf, offset, *values[first:first + run.size // 8])
        return bytes(buf)


def set_force_z(msg: Any, values: Sequence[float]) -> None:
    """Setter of a WrenchStamped's ``wrench.force.z`` (one value)."""
    msg.wrench.force.z = float(values[0])


def set_joint_arrays(msg: Any, values: Sequence[float]) -> None:
    """Setter of a JointState's position, velocity and effort arrays, in that order (each as
    long as ``msg.name``)."""
    n = len(msg.name)
    msg.position = [float(v) for v in values[:n]]
    msg.velocity = [float(v) for v in values[n:2 * n]]
    msg.effort = [float(v) for v in values[2 * n:3 * n]]
