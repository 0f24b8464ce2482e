"""The grasp core's answers as data: a refusal carries the reason code it is counted under.

The ``grasp_controller`` node counts every command it refuses under a reason
(:mod:`bricard_hand_msgs_py.commands`: ``busy``, ``fault``, ``out of range``...).  The core
says which, beside the message for the caller, so that rewording a message never moves a
counter.  A request answers with a :class:`Reply`, which unpacks to ``(accepted, message)``
as callers always did; a check that only refuses answers with a :class:`Refusal` or None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Refusal", "Reply"]


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why something was refused: the counter's reason code and the message for the caller."""

    reason: str
    message: str


class Reply(tuple[bool, str]):
    """The answer to a request, ``(accepted, message)``, and ``reason``: the code a refusal is
    counted under (None when accepted).

    A tuple, so ``ok, message = reply`` and ``reply[0]`` work as before; immutable.
    """

    reason: str | None

    def __new__(cls, ok: bool, message: str, reason: str | None = None) -> Reply:
        if ok == (reason is not None):
            raise ValueError("a refused reply needs a reason, an accepted one has none")
        reply = super().__new__(cls, (ok, message))
        object.__setattr__(reply, "reason", reason)
        return reply

    @classmethod
    def accepted(cls, message: str) -> Reply:
        return cls(True, message)

    @classmethod
    def refused(cls, reason: str, message: str) -> Reply:
        return cls(False, message, reason)

    @classmethod
    def of(cls, refusal: Refusal) -> Reply:
        return cls(False, refusal.message, refusal.reason)

    @property
    def ok(self) -> bool:
        return self[0]

    @property
    def message(self) -> str:
        return self[1]

    @property
    def refusal(self) -> Refusal | None:
        """The refusal (None when accepted)."""
        return None if self.reason is None else Refusal(self.reason, self.message)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __getnewargs__(self) -> tuple[bool, str, str | None]:  # type: ignore[override]
        return self[0], self[1], self.reason

    def __repr__(self) -> str:
        return f"Reply(ok={self.ok!r}, message={self.message!r}, reason={self.reason!r})"
