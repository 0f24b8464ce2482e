"""A servo's protection trip, in one place for the driver, its diagnostics and the grasp
controller (pure: no I/O, no serial import).

A Feetech servo cuts its own torque when a fault bit of its status byte is also in its
*unload condition* (register 19; 0x2C from the factory: overheat, over-current,
overload).  The servo still answers, so its readings go on; but it is limp until torque is
enabled again, and enabling it only holds while the cause is gone (a servo still too hot
trips again at once).
"""

from __future__ import annotations

#: Status byte bits (register 65, and the ERROR byte of every reply) and their names.
BIT_NAMES: dict[int, str] = {
    0x01: "input voltage",
    0x02: "angle sensor",
    0x04: "overheat",
    0x08: "over-current",
    0x20: "overload",
}
#: The unload condition Feetech servos leave the factory with: these bits cut torque.
FACTORY_UNLOAD_CONDITION = 0x2C
#: What to do about each tripping bit before torque_enable: ``{}`` is the servo ("it").
_REMEDIES: dict[int, str] = {
    0x01: "bring its supply voltage back into range",
    0x02: "check its position sensor",
    0x04: "let {} cool",
    0x08: "free {}",
    0x20: "free {}",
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
