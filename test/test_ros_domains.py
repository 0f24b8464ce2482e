"""Stacks started from this workspace never share a ROS domain on one machine."""

from __future__ import annotations

import os
import subprocess
import sys

CLAIM = (
    "import sys, time; from bricard_hand_driver.stack import isolate_ros_domain; "
    "print(isolate_ros_domain(), flush=True); sys.stdin.read()"
)


def _claimant() -> tuple[subprocess.Popen[str], int]:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    proc = subprocess.Popen([sys.executable, "-c", CLAIM], env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert proc.stdout is not None
    return proc, int(proc.stdout.readline())


def test_two_live_processes_get_different_domains_and_a_set_one_is_kept() -> None:
    first, a = _claimant()
    second, b = _claimant()
    try:
        assert a != b
        assert 1 <= a <= 101 and 1 <= b <= 101
        assert os.environ["ROS_DOMAIN_ID"] not in (str(a), str(b))  # this session holds its own
    finally:
        for proc in (first, second):
            proc.communicate("")
    again, c = _claimant()  # a domain is free again once its holder has exited
    again.communicate("")
    assert 1 <= c <= 101
