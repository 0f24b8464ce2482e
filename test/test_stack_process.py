"""A stack's children do not outlive a parent that was killed outright (SIGKILL)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

PARENT = """
import os, sys, threading
from pathlib import Path
from bricard_hand_driver.stack import Process
log = Path(sys.argv[1])
main = Process(["sleep", "120"], log / "main.log")
box = []
worker = threading.Thread(target=lambda: box.append(Process(["sleep", "120"], log / "w.log")))
worker.start(); worker.join()
print(main.popen.pid, box[0].popen.pid, flush=True)
sys.stdin.read()
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead too (its parent, init here, reaps it soon)
    stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return stat[0] != "Z"


def test_children_started_from_the_main_thread_get_sigterm_when_the_parent_is_killed(
    tmp_path: Path,
) -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path)], text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert parent.stdout is not None
    main_child, worker_child = (int(x) for x in parent.stdout.readline().split())
    try:
        assert _alive(main_child)
        # the worker thread has ended: its child must not have been sent anything
        assert _alive(worker_child)
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 5
        while _alive(main_child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(main_child), "the main thread's child outlived its killed parent"
        assert _alive(worker_child)  # not asked for (Linux ties it to the starting thread)
    finally:
        for pid in (main_child, worker_child):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
