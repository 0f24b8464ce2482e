"""``hand_description``: print the hand's URDF for a parameter file and a prefix, as xacro does.

    hand_description config/hand.yaml prefix:=left_ > left_hand.urdf
    hand_description config/hand.yaml --picture docs/img/hand_description.png

The file is a ROS parameter file (the ``/**`` block, then the driver's, as the driver reads
it) or a plain geometry block (``config/geometry.yaml``); ``name:=value`` pairs override
single parameters (``prefix``, ``finger.phalanx_lengths:=[0.05,0.04,0.03]``, ...).  Values
left out are the driver's defaults, so the URDF is the one the driver publishes on
``robot_description`` with the same parameters.  A full ROS install can hand it to
robot_state_publisher (``robot_description:="$(hand_description hand.yaml)"``).

``--picture`` draws the description from the URDF's own forward kinematics (its visuals as
wireframes) at the kinematics node's three palm presets, fingers half closed.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bricard_hand_kinematics.config import DEFAULT_PALM, PREFIX, geometry_from_params
from bricard_hand_kinematics.config import palm_from_params as _palm_from_params
from bricard_hand_kinematics.description import check_prefix, forward_kinematics, hand_urdf
from bricard_hand_kinematics.joint_model import HandJointModel

from .sensor.calibration import flatten

#: The driver parameters the description needs besides the palm and the geometry.
DRIVER_KEYS = ("prefix", "stall_torque", "servos.names", "servos.min_angle", "servos.max_angle")
#: Palm heights drawn by --picture: the kinematics node's presets [m].
PICTURE_HEIGHTS = {"closed": 0.110, "half": 0.070, "open": 0.030}


def driver_parameters(doc: Mapping[str, Any], node: str = "driver") -> dict[str, Any]:
    """Flat parameters of ``node`` from a ROS parameter file's mapping (``/**`` first, then
    any block naming the node), or from a plain block without ``ros__parameters``."""
    blocks = [v for v in doc.values() if isinstance(v, Mapping) and "ros__parameters" in v]
    if not blocks:
        return flatten(dict(doc))
    out: dict[str, Any] = {}
    for key, value in doc.items():
        name = str(key).rstrip("/").rsplit("/", 1)[-1]
        if isinstance(value, Mapping) and name in ("**", node):
            params = value.get("ros__parameters") or {}
            if name == "**":
                out = {**flatten(params), **out}
            else:
                out.update(flatten(params))
    return out


def driver_defaults() -> dict[str, Any]:
    """The driver's own defaults of :data:`DRIVER_KEYS` (from its parameter list)."""
    from .driver_node import DRIVER_PARAMS

    return {p.name: p.default for p in DRIVER_PARAMS if p.name in DRIVER_KEYS}


def description_from_parameters(values: Mapping[str, Any]) -> str:
    """The URDF the driver publishes with these (flat) parameters."""
    params = {**driver_defaults(), **flatten({PREFIX: DEFAULT_PALM}), **values}
    _palm_from_params(params)  # the transmission must be valid too, as the driver requires
    geometry = geometry_from_params(params)
    names = list(params["servos.names"])
    lows, highs = list(params["servos.min_angle"]), list(params["servos.max_angle"])
    if not len(names) == len(lows) == len(highs):
        raise ValueError("servos.names, servos.min_angle and servos.max_angle differ in length")
    limits = {n: (float(lo), float(hi)) for n, lo, hi in zip(names, lows, highs, strict=True)}
    return hand_urdf(geometry, limits, check_prefix(params["prefix"]),
                     servo_effort=float(params["stall_torque"]))


def _override(text: str) -> tuple[str, Any]:
    if ":=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: expected name:=value")
    name, value = text.split(":=", 1)
    return name.strip(), yaml.safe_load(value) if value.strip() else ""


def _visual_lines(urdf: str, poses: Mapping[str, np.ndarray]) -> list[tuple[np.ndarray, str]]:
    """Wireframe polylines (n x 3, with a colour) of every visual at the link poses."""
    from bricard_hand_kinematics.description import _rpy_matrix

    colours = {}
    root = ET.fromstring(urdf)
    for m in root.findall("material"):
        rgba = [float(v) for v in m.find("color").get("rgba").split()]
        colours[m.get("name")] = tuple(rgba[:3])
    out: list[tuple[np.ndarray, str]] = []
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            origin = visual.find("origin")
            t = np.eye(4)
            t[:3, :3] = _rpy_matrix(*(float(v) for v in origin.get("rpy").split()))
            t[:3, 3] = [float(v) for v in origin.get("xyz").split()]
            pose = poses[link.get("name")] @ t
            material = visual.find("material")
            colour = colours.get(material.get("name") if material is not None else "",
                                 (0.5, 0.5, 0.5))
            geom = visual.find("geometry")
            box, cyl = geom.find("box"), geom.find("cylinder")
            if box is not None:
                sx, sy, sz = (float(v) / 2 for v in box.get("size").split())
                corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy)
                                    for z in (-sz, sz)])
                edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
                         (0, 4), (1, 5), (2, 6), (3, 7)]
                pts = corners @ pose[:3, :3].T + pose[:3, 3]
                out += [(pts[[a, b]], colour) for a, b in edges]
            elif cyl is not None:
                r, h = float(cyl.get("radius")), float(cyl.get("length"))
                a = np.linspace(0.0, 2 * math.pi, 25)
                for z in (-h / 2, h / 2):
                    ring = np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, z)], axis=1)
                    out.append((ring @ pose[:3, :3].T + pose[:3, 3], colour))
    return out


def draw_picture(urdf: str, model: HandJointModel, path: Path) -> None:
    """Three views of the description at the palm presets, from the URDF's own FK."""
    from .figures import pyplot, save

    fig = pyplot().figure(figsize=(13, 4.8))
    for k, (mode, height) in enumerate(PICTURE_HEIGHTS.items()):
        l1 = float(model.palm.l1_from_height(height))
        angles = {f"finger_{n}": 1.0 for n in (1, 2, 3)}
        names, values = model.passive_values(l1, angles)
        cfg = dict(zip(names, values, strict=True))
        cfg.update({model.prefix + n: a for n, a in angles.items()})
        poses = forward_kinematics(urdf, cfg)
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        for pts, colour in _visual_lines(urdf, poses):
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=colour, lw=0.8)
        for name, marker, colour in (("palm_m", "o", "tab:red"), ("palm_n", "^", "tab:green")):
            pts = np.array([poses[f"{model.prefix}{name}{i}"][:3, 3] for i in (1, 2, 3)])
            ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], marker=marker, color=colour, s=25)
        for n in (1, 2, 3):
            tip = poses[f"{model.prefix}finger_{n}_tip"]
            p, z = tip[:3, 3], tip[:3, 2] * 0.03
            ax.quiver(p[0], p[1], p[2], z[0], z[1], z[2], color="tab:blue", lw=1.5)
        ax.set_title(f"{mode}: L3 = {height * 1000:.0f} mm, L1 = {l1 * 1000:.1f} mm, "
                     "fingers at 1.0 rad", fontsize=9)
        ax.set_xlim(-0.13, 0.13)
        ax.set_ylim(-0.13, 0.13)
        ax.set_zlim(-0.03, 0.23)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=18, azim=-60)
        ax.tick_params(labelsize=6)
    save(fig, path, "hand_description: the URDF's visuals at its own forward kinematics "
         "(M joints red, N joints green, fingertip pad normals blue)", dpi=110, fontsize=10)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hand_description", description=__doc__.split("\n")[0])
    parser.add_argument("params_file", nargs="?", type=Path,
                        help="ROS parameter file (default: the driver's defaults)")
    parser.add_argument("overrides", nargs="*", type=_override, metavar="name:=value")
    parser.add_argument("-o", "--output", type=Path, help="write the URDF here, not stdout")
    parser.add_argument("--picture", type=Path, help="also draw the description to this PNG")
    args = parser.parse_args(argv)
    values: dict[str, Any] = {}
    if args.params_file is not None:
        if ":=" in str(args.params_file):
            args.overrides.insert(0, _override(str(args.params_file)))
        else:
            doc = yaml.safe_load(args.params_file.read_text()) or {}
            values = driver_parameters(doc)
    values.update(dict(args.overrides))
    try:
        urdf = description_from_parameters(values)
    except ValueError as exc:
        print(f"hand_description: {exc}", file=sys.stderr)
        return 2
    if args.output is not None:
        args.output.write_text(urdf)
    else:
        sys.stdout.write(urdf)
    if args.picture is not None:
        model = HandJointModel(geometry_from_params(
            {**flatten({PREFIX: DEFAULT_PALM}), **values}), str(values.get("prefix", "")))
        draw_picture(urdf, model, args.picture)
        print(f"hand_description: picture written to {args.picture}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
