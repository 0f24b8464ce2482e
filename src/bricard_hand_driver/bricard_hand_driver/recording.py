"""Record every topic of a run to CSV, and plot a recording.

The recorder discovers the hand's topics as they appear and subscribes to each with its own
message type; every numeric or string field becomes rows ``t_s, topic, field, value`` (long
format: one file holds any mix of message types, and pandas/numpy/a spreadsheet read it).
``plot_recording`` turns a recording into the figure the demo shows: fingertip forces, palm
height and grasp state against time.

    plot_recording out/demo/recording.csv --out out/demo/plot.png
"""

from __future__ import annotations

import argparse
import csv
import importlib
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

from bricard_hand_msgs_py import names
from bricard_hand_msgs_py import qos as hand_qos

HEADER = ("t_s", "topic", "field", "value")


def _message_class(type_name: str) -> Any:
    """``sensor_msgs/msg/JointState`` -> the generated class."""
    package, _, message = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), message)


def flatten(msg: Any, prefix: str = "") -> Iterator[tuple[str, object]]:
    """(field path, value) for every leaf of a ROS message; arrays get an index suffix."""
    if hasattr(msg, "get_fields_and_field_types"):
        for name in msg.get_fields_and_field_types():
            yield from flatten(getattr(msg, name), f"{prefix}{name}.")
        return
    key = prefix[:-1]
    if isinstance(msg, (list, tuple)) or (hasattr(msg, "__len__") and hasattr(msg, "typecode")):
        for i, item in enumerate(msg):
            yield from flatten(item, f"{key}[{i}].")
    elif isinstance(msg, (bytes, bytearray)):
        yield key, int.from_bytes(msg, "little") if len(msg) == 1 else msg.hex()
    elif hasattr(msg, "tolist"):
        for i, item in enumerate(msg.tolist()):
            yield f"{key}[{i}]", item
    else:
        yield key, msg


class TopicRecorder:
    """Subscribes to every topic under ``namespace`` (and /diagnostics) and writes CSV rows."""

    def __init__(self, node: Any, path: Path, namespace: str, t0: float | None = None) -> None:
        self._node = node
        self._namespace = namespace.rstrip("/") + "/"
        self._t0 = time.monotonic() if t0 is None else t0
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: TextIO = path.open("w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(HEADER)
        self._lock = threading.Lock()
        self._subscribed: set[str] = set()
        self.rows = 0
        self._timer = node.create_timer(0.5, self.discover)
        self.discover()

    def discover(self) -> None:
        for topic, types in self._node.get_topic_names_and_types():
            wanted = topic.startswith(self._namespace) or topic == names.DIAGNOSTICS
            if not wanted or topic in self._subscribed or not types:
                continue
            try:
                cls = _message_class(types[0])
            except (ImportError, AttributeError, ValueError):
                continue
            profile = hand_qos.LATCHED if topic.endswith(names.GRASP_STATE) else hand_qos.STATE
            self._node.create_subscription(
                cls, topic, lambda m, t=topic: self._on(t, m), profile
            )
            self._subscribed.add(topic)

    def _on(self, topic: str, msg: Any) -> None:
        t = time.monotonic() - self._t0
        with self._lock:
            if self._file.closed:
                return
            for field, value in flatten(msg):
                self._csv.writerow((f"{t:.6f}", topic, field, value))
                self.rows += 1

    def close(self) -> None:
        self._timer.cancel()
        with self._lock:
            self._file.close()


def load_series(path: Path) -> dict[tuple[str, str], list[tuple[float, str]]]:
    """(topic, field) -> [(t, value as text)] from a recording."""
    series: dict[tuple[str, str], list[tuple[float, str]]] = {}
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if tuple(header or ()) != HEADER:
            raise ValueError(f"{path} is not a Bricard hand recording (header {header})")
        for t, topic, field, value in reader:
            series.setdefault((topic, field), []).append((float(t), value))
    return series


def _find(series: dict[tuple[str, str], list[tuple[float, str]]], topic_end: str,
          field: str) -> list[tuple[float, float]]:
    for (topic, f), values in series.items():
        if topic.endswith(topic_end) and f == field:
            return [(t, float(v)) for t, v in values]
    return []


def plot_recording(path: Path, out: Path, title: str = "Bricard hand run") -> Path:
    """Forces, palm height and grasp state against time, as one PNG."""
    from .figures import pyplot, save

    plt = pyplot()
    series = load_series(path)
    fig, (ax_f, ax_h, ax_s) = plt.subplots(
        3, 1, figsize=(10, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1.4]}
    )
    for i, topic in enumerate(names.FINGER_FORCES):
        data = _find(series, topic, "wrench.force.z")
        if data:
            ax_f.plot(*zip(*data, strict=True), lw=1.2, label=f"finger {i + 1}")
    ax_f.set_ylabel("fingertip force [N]")
    ax_f.legend(loc="upper left")
    ax_f.grid(alpha=0.3)
    height = _find(series, names.PALM_STATE, "position[2]")
    if height:
        ts, hs = zip(*height, strict=True)
        ax_h.plot(ts, [1000 * h for h in hs], color="tab:purple", lw=1.4)
    ax_h.set_ylabel("palm height L3 [mm]")
    ax_h.grid(alpha=0.3)
    states = [(t, v) for (topic, f), vals in series.items()
              if topic.endswith(names.GRASP_STATE) and f == "data" for t, v in vals]
    order = list(names.GRASP_STATES)
    if states:
        ts = [t for t, _ in states]
        ys = [order.index(v) if v in order else -1 for _, v in states]
        end = max(t for vals in series.values() for t, _ in vals)
        ax_s.step(ts + [end], ys + ys[-1:], where="post", color="tab:green", lw=1.6)
    ax_s.set_yticks(range(len(order)), order, fontsize=7)
    ax_s.set_ylabel("grasp state")
    ax_s.set_xlabel("time [s]")
    ax_s.grid(alpha=0.3)
    return save(fig, out, title, dpi=110)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="plot_recording", description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="CSV written by the demo's --record")
    parser.add_argument("--out", type=Path, default=None, help="PNG path (default: beside it)")
    args = parser.parse_args(argv)
    if not args.recording.is_file():
        print(f"plot_recording: no such file {args.recording}", file=sys.stderr)
        return 2
    out = args.out or args.recording.with_suffix(".png")
    try:
        plot_recording(args.recording, out, title=args.recording.name)
    except ValueError as exc:
        print(f"plot_recording: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
