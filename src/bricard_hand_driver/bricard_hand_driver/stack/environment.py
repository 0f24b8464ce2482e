"""What a stack started from this workspace needs in its environment, set by one call.

:func:`prepare_environment` is called once by a test session, a bench or the demo before it
starts anything: it names the workspace, keeps DDS on the loopback over UDP, and gives the
process a ROS domain of its own.  Nothing here runs at import.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path
from typing import Any

from .processes import WS_ENV

#: Held for the life of the process: the domain claim (and its lock file, below).
_HELD: list[Any] = []


def prepare_environment(root: Path | None = None, *, isolate: bool = True) -> int | None:
    """Set up this process (and what it starts) to run a simulated hand; returns the ROS
    domain (None without ``isolate``).  Variables already set are kept.

    - ``BRICARD_WS``: the workspace whose ``install/`` and ``config/`` are used (``root``);
    - ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: nothing leaves the computer.  Under it
      Jazzy's rmw_fastrtps installs shared memory and a loopback UDPv4 transport itself, so the
      stacks' data goes through shared memory (``/dev/shm/fastrtps_*`` in every node's maps);
    - ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: read only where the range is not ``LOCALHOST`` (a
      network test bed's hosts set their own), where it keeps Fast DDS off shared memory, whose
      segments a killed process leaves in /dev/shm (eProsima/Fast-DDS#5053).  The stacks do
      not use UDP alone on one computer: under the fault suite on a loaded host the loopback
      sockets' receive buffers overflow, and a dropped reliable sample waits for its resend
      (CHANGELOG.md has the run);
    - ``RCUTILS_COLORIZED_OUTPUT=0`` (plain logs);
    - ``ROS_DOMAIN_ID``: one no other stack started from here holds (:func:`isolate_ros_domain`).
    """
    if root is not None:
        os.environ.setdefault(WS_ENV, str(Path(root).resolve()))
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return isolate_ros_domain() if isolate else None


class _Selector:
    """domain_coordinator's candidates 1..100, from a place that depends on the process id,
    so that runs started together do not all try domain 1 first."""

    def __init__(self) -> None:
        self._next = os.getpid()

    def __call__(self) -> int:
        self._next += 1
        return self._next % 100 + 1


def isolate_ros_domain() -> int:
    """Give this process (and what it starts) a ROS domain no other stack on this machine
    holds, unless ``ROS_DOMAIN_ID`` is set already; returns the domain.

    Tests, benches and the demo run whole stacks in the same namespace; two of them in one
    domain would talk to each other's nodes.  ``domain_coordinator`` (what ament's tests use)
    reserves a domain by binding a local port for it, which the kernel gives to one process
    at a time, released when the process exits, however it exits.
    """
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"])
    import domain_coordinator

    selector = _Selector()
    for _ in range(100):
        claim = domain_coordinator.domain_id(selector)
        domain = claim.__enter__()  # held (the port stays bound) until this process exits
        lock = _legacy_lock(domain)
        if lock is None:  # held by a stack of an older checkout: try the next one
            with contextlib.suppress(Exception):
                claim.__exit__(None, None, None)
            continue
        _HELD.extend([claim, lock])
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        return domain
    raise RuntimeError("every ROS domain 1..100 is held by another stack on this machine")


def _legacy_lock(domain: int) -> Any | None:
    """The per-domain lock file older checkouts of this workspace claim domains with, taken
    too, so that a run of an older checkout on the same machine never shares a domain with
    this one; None when such a run holds it.  (Remove once no older checkout runs here.)"""
    path = Path(tempfile.gettempdir()) / f"bricard-ros-domain-{domain}.lock"
    lock = path.open("w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        return None
    return lock
