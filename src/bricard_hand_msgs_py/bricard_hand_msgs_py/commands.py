"""How many commands from outside a node took, and why it refused the others (pure).

Every node that takes commands from other stacks (topics, services, parameter sets) counts
each one exactly once: ``accepted``, or refused with a short reason.  A refusal is either
``refused: <reason>`` (the command was wrong or could not be carried out when it arrived:
nothing was written) or ``dropped: <reason>`` (it was accepted, but what it asked for could
not be written any more, e.g. the servo bus went away before the write).  The counts are
published on ``/diagnostics`` as a status whose name ends in ``commands``
(:meth:`bricard_hand_msgs_py.diagnostics.DiagnosticsPublisher.add_command_counter`), with
integer values ``accepted``, ``refused`` (every refusal and drop) and one per reason, so that
an operator (or a test) sees that a bad command was turned away and why, not only that
nothing moved.

A refusal raised by a core carries its reason as :class:`CommandRefusedError`; it is a
``ValueError``, so callers that only log keep working.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

# -- reasons (the part after "refused: " / "dropped: ") ------------------------------------------
NOT_FINITE = "not finite"
OUT_OF_RANGE = "out of range"
WRONG_LENGTH = "wrong length"
UNKNOWN_NAME = "unknown name"
REPEATED_NAME = "repeated name"
EMPTY = "empty"
NOT_A_NUMBER = "not a number"
TORQUE_OFF = "torque off"
NOT_ACTIVE = "not active"
LINK_DOWN = "link down"
FEEDBACK_LOST = "feedback lost"
TRIPPED = "tripped"  # a servo's protection turned its torque off; its group is held
STOPPED = "stopped"
BUSY = "busy"
FAULT = "fault"
INVALID = "invalid"
READ_ONLY = "read-only"
WRONG_TYPE = "wrong type"
NOT_READY = "not ready"
NO_LISTENER = "no listener"

REFUSED = "refused"
DROPPED = "dropped"


class CommandRefusedError(ValueError):
    """A command that is not carried out, with the reason it is counted under.

    ``dropped`` says the command had been accepted and was given up later (counted as
    ``dropped: <reason>``); otherwise it was refused when it arrived (``refused: <reason>``).
    """

    def __init__(self, message: str, reason: str = INVALID, *, dropped: bool = False) -> None:
        super().__init__(message)
        self.reason = reason
        self.dropped = dropped

    @property
    def key(self) -> str:
        return f"{DROPPED if self.dropped else REFUSED}: {self.reason}"


def refusal_key(exc: BaseException) -> str:
    """The counter key of a refusal: its own for a :class:`CommandRefusedError`, else
    ``refused: invalid`` (a ValueError from a parser that does not classify)."""
    return exc.key if isinstance(exc, CommandRefusedError) else f"{REFUSED}: {INVALID}"


class CommandCounter:
    """Thread-safe counts of accepted and refused commands, by reason.

    ``reasons`` are shown (at 0) from the start, so a reader can tell "none refused" from
    "not counted"; others appear when first counted.
    """

    def __init__(self, refused: tuple[str, ...] = (), dropped: tuple[str, ...] = ()) -> None:
        self._lock = threading.Lock()
        self._accepted = 0
        self._by_key: dict[str, int] = {f"{REFUSED}: {r}": 0 for r in refused}
        self._by_key.update({f"{DROPPED}: {r}": 0 for r in dropped})
        self._last = ""

    def accept(self, n: int = 1) -> None:
        with self._lock:
            self._accepted += n

    def refuse(self, reason: str, n: int = 1) -> None:
        self._count(f"{REFUSED}: {reason}", n)

    def drop(self, reason: str, n: int = 1) -> None:
        self._count(f"{DROPPED}: {reason}", n)

    def count_refusal(self, exc: BaseException) -> str:
        """Count ``exc`` under its key (:func:`refusal_key`); returns the key."""
        key = refusal_key(exc)
        self._count(key, 1)
        return key

    def _count(self, key: str, n: int) -> None:
        if n <= 0:
            return
        with self._lock:
            self._by_key[key] = self._by_key.get(key, 0) + n
            self._last = key

    @property
    def accepted(self) -> int:
        with self._lock:
            return self._accepted

    @property
    def refused(self) -> int:
        """Every refusal and drop."""
        with self._lock:
            return sum(self._by_key.values())

    def get(self, key: str) -> int:
        with self._lock:
            return self._by_key.get(key, 0)

    def items(self) -> Iterator[tuple[str, int]]:
        """``accepted``, ``refused`` (the total), then each reason key in a stable order."""
        with self._lock:
            by_key = dict(self._by_key)
            accepted = self._accepted
        yield "accepted", accepted
        yield REFUSED, sum(by_key.values())
        yield from sorted(by_key.items())

    def summary(self) -> str:
        """One line for the status message."""
        values = dict(self.items())
        with self._lock:
            last = self._last
        text = f"{values['accepted']} accepted, {values[REFUSED]} refused"
        return text + (f" (last: {last})" if last else "")
