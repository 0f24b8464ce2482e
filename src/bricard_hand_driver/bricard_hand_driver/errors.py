"""The driver's exception tree: one base, translated at the I/O boundary.

``serial.SerialException`` and ``OSError`` from a port become :class:`TransportError`
(``raise ... from exc``); a reply that is malformed becomes :class:`ProtocolError`; a servo
that answers with error bits set becomes :class:`ServoStatusError`; a reply that never comes
becomes :class:`HandTimeoutError`, which is also a :class:`TimeoutError`.
"""

from __future__ import annotations


class HandError(Exception):
    """Base of every error the Bricard hand driver raises on purpose."""


class TransportError(HandError):
    """The serial port could not be opened, read or written (unplugged, busy, no permission)."""


class ProtocolError(HandError):
    """Bytes arrived that do not form a valid packet or frame (checksum, length, framing)."""


class ServoStatusError(HandError):
    """A servo answered with error bits set (overload, overheat, voltage, ...)."""

    def __init__(self, servo_id: int, error_byte: int, names: tuple[str, ...]) -> None:
        self.servo_id = servo_id
        self.error_byte = error_byte
        self.names = names
        super().__init__(f"servo {servo_id} reports error 0x{error_byte:02X}: {', '.join(names)}")


class HandTimeoutError(HandError, TimeoutError):
    """An expected reply did not arrive before its deadline."""


class ConfigurationError(HandError, ValueError):
    """The hardware found does not match what the configuration expects."""
