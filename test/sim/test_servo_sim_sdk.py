"""A third-party Feetech client (PyPI feetech-servo-sdk, import scservo_sdk) against the sim.

The simulator runs as the ``hardware_sim --no-sensor`` process, as a driver would meet it; the
SDK busy-polls, so sharing a process (and the GIL) with it would only measure contention.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import pytest

from bricard_hand_driver.sim.core import send_control

sdk = pytest.importorskip("scservo_sdk")

IDS = (1, 2, 3, 4, 5, 6)
STARTS = {i: 1000 + 100 * i for i in IDS}


@pytest.fixture(scope="module")
def hardware_sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    directory = tmp_path_factory.mktemp("sdk-sim")
    starts = ",".join(f"{i}={t}" for i, t in STARTS.items())
    proc = subprocess.Popen(
        [sys.executable, "-m", "bricard_hand_driver.sim.hardware_sim", "--no-sensor",
         "--dir", str(directory), "--initial-positions", starts],
        stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line, "hardware_sim did not start"
        yield json.loads(line)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture
def sdk_port(hardware_sim: dict[str, str]) -> Iterator[tuple[Any, Any]]:
    port = sdk.PortHandler(hardware_sim["servo_port"])
    assert port.openPort()
    assert port.setBaudRate(1_000_000)
    try:
        yield port, sdk.PacketHandler(0)
    finally:
        port.closePort()


def test_sdk_ping_read_write(sdk_port: tuple[Any, Any], hardware_sim: dict[str, str]) -> None:
    port, ph = sdk_port
    model, result, error = ph.ping(port, 1)
    assert (model, result, error) == (777, sdk.COMM_SUCCESS, 0)
    _, result, _ = ph.ping(port, 9)
    assert result == sdk.COMM_RX_TIMEOUT
    position, result, error = ph.read2ByteTxRx(port, 3, 56)
    assert (position, result, error) == (STARTS[3], sdk.COMM_SUCCESS, 0)
    result, error = ph.write1ByteTxRx(port, 3, 41, 77)
    assert (result, error) == (sdk.COMM_SUCCESS, 0)
    value, result, _ = ph.read1ByteTxRx(port, 3, 41)
    assert (value, result) == (77, sdk.COMM_SUCCESS)
    control = hardware_sim["control"]
    assert send_control(control, {"cmd": "servo_get_register", "id": 3, "address": 41}) == 77


def test_sdk_group_sync_write_and_read(sdk_port: tuple[Any, Any],
                                       hardware_sim: dict[str, str]) -> None:
    port, ph = sdk_port
    send_control(hardware_sim["control"], {"cmd": "servo_goal_log", "clear": True})
    for sid in IDS:
        assert ph.write1ByteTxRx(port, sid, 40, 1) == (sdk.COMM_SUCCESS, 0)
    writer = sdk.GroupSyncWrite(port, ph, 42, 2)
    goals = {sid: 2000 + 10 * sid for sid in IDS}
    for sid, goal in goals.items():
        assert writer.addParam(sid, [goal & 0xFF, goal >> 8])
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupSyncRead(port, ph, 56, 8)
    for sid in IDS:
        assert reader.addParam(sid)
    deadline = time.monotonic() + 5.0
    while True:
        assert reader.txRxPacket() == sdk.COMM_SUCCESS
        positions = {sid: reader.getData(sid, 56, 2) for sid in IDS}
        if positions == goals or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert positions == goals
    assert all(reader.getData(sid, 62, 1) == 74 for sid in IDS)  # voltage 7.4 V
    log = send_control(hardware_sim["control"], {"cmd": "servo_goal_log"})
    assert [tuple(row[1:]) for row in log] == list(goals.items())
