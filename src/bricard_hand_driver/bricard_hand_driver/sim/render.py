"""Pictures of the MuJoCo world, rendered offscreen in the process that wants them.

The simulator hands out a snapshot (``world_snapshot``: its MJCF and the state); this module
compiles the same model here and renders it, so the simulator's loop never waits for a
frame.  Rendering is offscreen through ``MUJOCO_GL`` (``egl`` by default: Mesa's EGL, which
the project's set-up installs; ``osmesa`` works too) and needs no display.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["contact_sheet", "render_snapshot", "save_png"]


def _mujoco() -> Any:
    os.environ.setdefault("MUJOCO_GL", "egl")  # read by mujoco when it is first imported
    import mujoco

    return mujoco


def render_snapshot(snapshot: dict[str, Any], camera: str = "side",
                    size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """An RGB image (height x width x 3, uint8) of a ``world_snapshot`` from ``camera``."""
    mujoco = _mujoco()
    model = mujoco.MjModel.from_xml_string(snapshot["xml"])
    data = mujoco.MjData(model)
    data.qpos[:] = snapshot["qpos"]
    data.mocap_pos[:] = snapshot["mocap_pos"]
    data.mocap_quat[:] = snapshot["mocap_quat"]
    mujoco.mj_forward(model, data)
    width, height = size
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        renderer.update_scene(data, camera=camera)
        return np.array(renderer.render(), copy=True)
    finally:
        renderer.close()


def save_png(image: np.ndarray, path: Path | str) -> Path:
    """Write an RGB image as PNG; returns the path."""
    from ..figures import pyplot

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pyplot().imsave(path, image)
    return path


def contact_sheet(tiles: Sequence[tuple[str, np.ndarray]], path: Path | str,
                  columns: int = 6, title: str = "") -> Path:
    """Labelled images in a grid, one PNG (``bench/table3.py``'s grasps)."""
    from ..figures import pyplot, save

    plt = pyplot()
    if not tiles:
        raise ValueError("a contact sheet needs at least one image")
    rows = (len(tiles) + columns - 1) // columns
    h, w = tiles[0][1].shape[:2]
    scale = 2.6 / w * 100
    fig, axes = plt.subplots(rows, columns, figsize=(columns * w * scale / 100,
                                                     rows * (h * scale / 100 + 0.35)),
                             squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (label, image) in zip(axes.flat, tiles, strict=False):
        ax.imshow(image)
        ax.set_title(label, fontsize=8)
    return save(fig, path, title, fontsize=10)
