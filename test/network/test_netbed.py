"""The test bed itself: hosts reach each other on their link and nowhere else, a pulled cable
drops the carrier, and no namespace outlives its creator, however it ends."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bricard_hand_driver.netbed.namespaces import (
    PREFIX,
    NetBed,
    bed_namespaces,
    remove_leftovers,
    unavailable_reason,
)

REASON = unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"no test bed: {REASON}")
UDP_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(5.0)
s.bind(("0.0.0.0", 47018))
print("ready", flush=True)
data, peer = s.recvfrom(64)
s.sendto(data, peer)
"""
UDP_SEND = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(3.0)
try:
    s.sendto(b"bricard", (sys.argv[1], 47018))
    print(s.recvfrom(64)[0].decode())
except OSError as exc:
    print(type(exc).__name__)
"""


@pytest.fixture
def pair() -> Iterator[NetBed]:
    with NetBed(("a", "b"), subnet="10.218.18.0/24") as bed:
        yield bed


def _in(bed: NetBed, host: str, code: str, *args: str) -> list[str]:
    return ["ip", "netns", "exec", bed.namespace(host), sys.executable, "-c", code, *args]


def _echo(bed: NetBed, server: str, client: str) -> str:
    """A datagram from host ``client`` to host ``server``, echoed back."""
    echo = subprocess.Popen(_in(bed, server, UDP_ECHO), stdout=subprocess.PIPE, text=True)  # noqa: S603
    try:
        assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
        return subprocess.run(_in(bed, client, UDP_SEND, bed.address(server)),  # noqa: S603
                              capture_output=True, text=True, timeout=20, check=True,
                              ).stdout.strip()
    finally:
        echo.kill()
        echo.wait(timeout=10)


def test_hosts_reach_each_other_on_the_link(pair: NetBed) -> None:
    assert pair.address("a") != pair.address("b")
    assert _echo(pair, "b", "a") == "bricard"


def test_the_machine_s_own_namespace_is_left_alone(pair: NetBed) -> None:
    """No address, interface or route of the bed in the namespace this test runs in (and no
    datagram sent from here: it would leave by the machine's own routes)."""
    own = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True, timeout=10,  # noqa: S603
                         check=True).stdout
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True,  # noqa: S603
                           timeout=10, check=True).stdout
    routes = subprocess.run(["ip", "route"], capture_output=True, text=True, timeout=10,  # noqa: S603
                            check=True).stdout
    for host in ("a", "b"):
        assert pair.address(host) not in own
    assert "10.218.18." not in routes
    assert " p-a" not in links and " p-b" not in links and "br0" not in links


def test_a_pulled_cable_drops_the_carrier_and_the_traffic(pair: NetBed) -> None:
    assert pair.carrier("a")
    pair.set_link("a", up=False)
    assert not pair.carrier("a")
    assert _echo(pair, "b", "a") != "bricard"
    pair.set_link("a", up=True)
    deadline = time.monotonic() + 5.0
    while not pair.carrier("a") and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _echo(pair, "b", "a") == "bricard"


def test_closing_removes_every_namespace_and_what_runs_there() -> None:
    bed = NetBed(("a",), subnet="10.218.19.0/24").open()
    names = [bed.namespace("a"), bed.namespace("switch")]
    sleeper = subprocess.Popen(["ip", "netns", "exec", names[0], "sleep", "60"])  # noqa: S603
    # Close only once the sleeper runs in the namespace: on a loaded host `ip netns exec`
    # can take longer to get there than close() takes to list what runs there.
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and subprocess.run(  # noqa: S603
            ["ip", "netns", "identify", str(sleeper.pid)], capture_output=True, text=True,
            check=False).stdout.strip() != names[0]:
        time.sleep(0.02)
    bed.close()
    assert not set(names) & set(bed_namespaces())
    assert sleeper.wait(timeout=10) != 0  # stopped by the bed, not finished


def test_leftovers_of_a_dead_creator_are_removed_and_live_ones_kept() -> None:
    gone = subprocess.Popen(["true"])  # noqa: S603
    gone.wait()
    dead = f"{PREFIX}-{gone.pid}-1-hand"
    subprocess.run(["ip", "netns", "add", dead], check=True, timeout=10)  # noqa: S603
    with NetBed(("a",), subnet="10.218.20.0/24") as live:
        assert dead not in bed_namespaces()  # opening a bed cleared it
        subprocess.run(["ip", "netns", "add", dead], check=True, timeout=10)  # noqa: S603
        assert dead in remove_leftovers()
        assert live.namespace("a") in bed_namespaces()  # its creator (this process) runs


CREATOR = """
import json, subprocess, sys, time
from bricard_hand_driver.netbed.namespaces import NetBed
bed = NetBed(("a", "b"), subnet="10.218.21.0/24").open()
sleeper = subprocess.Popen(["ip", "netns", "exec", bed.namespace("a"), "sleep", "120"])
print(json.dumps({"names": [bed.namespace(h) for h in ("a", "b", "switch")],
                  "sleeper": sleeper.pid}), flush=True)
time.sleep(120)
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_creator_leaves_nothing_behind(sig: signal.Signals) -> None:
    creator = subprocess.Popen([sys.executable, "-c", CREATOR], stdout=subprocess.PIPE,  # noqa: S603
                               text=True, start_new_session=True)
    try:
        assert creator.stdout is not None
        info = json.loads(creator.stdout.readline())
        assert set(info["names"]) <= set(bed_namespaces())
        creator.send_signal(sig)
        creator.wait(timeout=20)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            left = set(info["names"]) & set(bed_namespaces())
            if not left and not Path(f"/proc/{info['sleeper']}").exists():
                break
            time.sleep(0.1)
        assert not set(info["names"]) & set(bed_namespaces()), "namespaces left behind"
        assert not Path(f"/proc/{info['sleeper']}").exists(), "a process left running"
    finally:
        if creator.poll() is None:
            os.killpg(creator.pid, signal.SIGKILL)
            creator.wait(timeout=10)
