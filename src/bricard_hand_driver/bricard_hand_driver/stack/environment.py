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

from bricard_hand_msgs_py.dds_network import PROFILE_FILES

from .processes import WS_ENV

#: Fast DDS on 127.0.0.1 over UDP, no shared memory (:func:`prepare_environment`).
LOOPBACK_PROFILE = Path(__file__).with_name("fastdds_loopback.xml")
#: Held for the life of the process: the domain claim (and its lock file, below).
_HELD: list[Any] = []


def prepare_environment(root: Path | None = None, *, isolate: bool = True) -> int | None:
    """Set up this process (and what it starts) to run a simulated hand; returns the ROS
    domain (None without ``isolate``).  Variables already set are kept.

    - ``BRICARD_WS``: the workspace whose ``install/`` and ``config/`` are used (``root``);
    - Fast DDS on the loopback over UDP, without shared memory: the profile
      :data:`LOOPBACK_PROFILE` (``FASTRTPS_DEFAULT_PROFILES_FILE``) and the discovery range
      ``SUBNET``, confined to 127.0.0.1 by the profile.  Fast DDS's shared-memory transport
      leaves its segments in /dev/shm when a process is killed, and a later participant that
      reuses the port can then fail to discover (or hear) another (eProsima/Fast-DDS#5053,
      ros2/rmw_fastrtps#699; seen here: a grasp node restarted after a SIGKILL that nobody
      heard); the stacks kill and restart nodes on purpose.  ``LOCALHOST`` would bring shared
      memory back: under it rmw_fastrtps installs its transports itself and reads neither the
      profile nor ``FASTDDS_BUILTIN_TRANSPORTS``.  A profile of the user's own is kept, and
      with it the range (``LOCALHOST`` unless set);
    - ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` for a process started without the profile (a
      network test bed's hosts);
    - ``RCUTILS_COLORIZED_OUTPUT=0`` (plain logs);
    - ``ROS_DOMAIN_ID``: one no other stack started from here holds (:func:`isolate_ros_domain`).
    """
    if root is not None:
        os.environ.setdefault(WS_ENV, str(Path(root).resolve()))
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    if any(os.environ.get(name) for name in PROFILE_FILES):
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    else:
        os.environ[PROFILE_FILES[0]] = str(LOOPBACK_PROFILE)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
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
