"""A servo's protection trip, in one place for the driver, its diagnostics and the grasp
controller (pure: no I/O, no serial import).

A Feetech servo cuts its own torque when a fault bit of its status byte is also in its
*unload condition* (register 19; 0x2C from the factory: overheat, overcurrent,
overload).  The servo still answers, so its readings go on; but it is limp until torque is
enabled again, and enabling it only holds while the cause is gone (a servo still too hot
trips again at once).
"""

from __future__ import annotations

from .feetech.control_table import FACTORY_UNLOAD_CONDITION, ErrorBit

__all__ = ["BIT_NAMES", "FACTORY_UNLOAD_CONDITION", "bit_names", "remedy"]

#: Status byte bits (register 65, and the ERROR byte of every reply) and their names in
#: prose: the control table's, spaced ("input voltage" for ``input_voltage``).
BIT_NAMES: dict[int, str] = {int(b): str(b.name).lower().replace("_", " ") for b in ErrorBit}
#: What to do about each tripping bit before torque_enable: ``{}`` is the servo ("it").
_REMEDIES: dict[int, str] = {
    ErrorBit.INPUT_VOLTAGE: "bring its supply voltage back into range",
    ErrorBit.ANGLE_SENSOR: "check its position sensor",
    ErrorBit.OVERHEAT: "let {} cool",
    ErrorBit.OVERCURRENT: "free {}",
    ErrorBit.OVERLOAD: "free {}",
}


def bit_names(bits: int) -> str:
    """``"overheat, overload"``; bits without a name as ``"bits 0x10"``."""
    names = [n for b, n in BIT_NAMES.items() if bits & b]
    other = bits & ~sum(BIT_NAMES)
    if other:
        names.append(f"bits 0x{other:02X}")
    return ", ".join(names)


def remedy(bits: int, *, plural: bool = False) -> str:
    """What clears a trip on ``bits``: ``"free it, then call torque_enable"``."""
    who = "them" if plural else "it"
    steps: list[str] = []
    for bit, text in _REMEDIES.items():
        step = text.format(who)
        if bits & bit and step not in steps:
            steps.append(step)
    return ", ".join(steps) + ", then call torque_enable" if steps else "call torque_enable"
