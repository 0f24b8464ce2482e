"""Figures written to PNG files: matplotlib on its file-only backend, loaded on first use.

The tools that draw (``plot_recording``, ``hand_description --picture``, the contact sheets,
``trial_trace``) import matplotlib only when they draw, so the driver on a robot never loads
it, and never needs a display.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (PNG files, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Any, path: Path | str, title: str = "", dpi: int = 100, **title_kw: Any) -> Path:
    """Title ``fig``, lay it out, write it to ``path`` (its folder made) and close it."""
    if title:
        fig.suptitle(title, **title_kw)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
