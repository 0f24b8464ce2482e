"""``palm_analysis``: reproduce the paper's kinematic figures and Table II from the core.

Writes PNG figures (Fig. 5(b), 7(a), 7(b), 8(a), 8(b), 9 of the paper and a drawing of the
palm at three heights) and ``report.md`` into ``--out``, then prints where they are.  All
numbers come from :class:`~bricard_hand_kinematics.bricard.BricardPalm`; this module only
samples and draws.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

from .bricard import LINKS, OMEGA, BricardPalm, eq8_beta_branches

__all__ = ["FIGURES", "main", "write_analysis"]

FIGURES = (
    "fig5b_beta_gamma.png",
    "fig7a_l1_l2.png",
    "fig7b_lengths_vs_gamma.png",
    "fig8a_jacobian.png",
    "fig8b_stiffness.png",
    "fig9_transmission.png",
    "palm_configurations.png",
)
"""File names :func:`write_analysis` produces, besides ``report.md``."""

_MM = 1e3


def _interior(lo: float, hi: float, n: int, margin: float = 1e-4) -> np.ndarray:
    """``n`` points inside the open interval (lo, hi), ``margin`` of its width from each end."""
    w = hi - lo
    return np.linspace(lo + margin * w, hi - margin * w, n)


def _fig5b(palm: BricardPalm, plt: ModuleType, path: Path) -> None:
    gamma = np.linspace(-math.pi, math.pi, 4001)[1:-1]
    b_sel, b_oth = eq8_beta_branches(gamma)
    l1 = _interior(*palm.l1_range, 800, 1e-6)
    beta_s, gamma_s = palm.beta_gamma_from_l1(l1)
    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    ax.plot(b_sel, gamma, color="0.55", lw=1.0, label="Eq. 8, branch t = 2u - sqrt(3(1+u^2))")
    ax.plot(b_oth, gamma, color="0.55", lw=1.0, ls="--", label="Eq. 8, branch t = 2u + ...")
    in_box = (gamma > OMEGA) & (b_oth > 0.0)
    ax.plot(
        b_oth[in_box],
        gamma[in_box],
        color="tab:orange",
        lw=2.5,
        label="second branch inside the paper's box",
    )
    ax.plot(beta_s, gamma_s, color="tab:red", lw=2.5, label="selected branch (palm)")
    ax.add_patch(
        plt.Rectangle(
            (0.0, OMEGA),
            math.pi,
            math.pi - OMEGA,
            fill=False,
            ls=":",
            ec="k",
            label="beta in (0, pi), gamma in (2pi/3, pi)",
        )
    )
    ax.plot([0.0], [OMEGA], "o", color="tab:red")
    ax.annotate("flat (open)", (0.0, OMEGA), (0.35, 1.6), arrowprops={"arrowstyle": "->"})
    ax.plot([math.pi], [math.pi], "s", color="tab:red")
    ax.annotate(
        "closed: bifurcation", (math.pi, math.pi), (1.2, 2.75), arrowprops={"arrowstyle": "->"}
    )
    ax.set(
        xlim=(-math.pi, math.pi),
        ylim=(-math.pi, math.pi),
        xlabel="beta [rad]",
        ylabel="gamma [rad]",
        title="Fig. 5(b): Eq. 8 with omega = 2pi/3",
    )
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig7a(palm: BricardPalm, plt: ModuleType, path: Path) -> None:
    l1 = _interior(*palm.l1_range, 600, 1e-6)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.plot(
        l1 * _MM,
        palm.l2_from_l1(l1) * _MM,
        color="tab:red",
        lw=2.2,
        label="Eq. 12 (+ root of Eq. 11): selected, L2 > L1",
    )
    ax.plot(
        l1 * _MM,
        palm.l2_other_branch_from_l1(l1) * _MM,
        color="0.4",
        ls="--",
        label="other root of Eq. 11 (mirror branch)",
    )
    ax.plot(l1 * _MM, l1 * _MM, color="0.7", ls=":", label="L2 = L1")
    ax.axvline(palm.l1_range[1] * _MM, color="k", lw=0.8, ls=":")
    ax.axhline(palm.l2_range[1] * _MM, color="k", lw=0.8, ls=":")
    ax.set(xlabel="L1 [mm]", ylabel="L2 [mm]", title="Fig. 7(a): L1 - L2 (Eqs. 10-12)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig7b(palm: BricardPalm, plt: ModuleType, path: Path) -> None:
    gamma = _interior(*palm.gamma_range, 600, 1e-6)
    l1 = palm.l1_from_gamma(gamma)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.plot(gamma, l1 * _MM, label="L1")
    ax.plot(gamma, palm.l2_from_l1(l1) * _MM, label="L2")
    ax.plot(gamma, palm.height_from_l1(l1) * _MM, label="L3 (palm height)")
    ax.set(xlabel="gamma [rad]", ylabel="length [mm]", title="Fig. 7(b): L1, L2, L3 against gamma")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _central_difference(palm: BricardPalm, l1: np.ndarray) -> np.ndarray:
    """dL3/dL1 by central differences with a step scaled to each point's distance to an end."""
    lo, hi = palm.l1_range
    h = 1e-5 * np.minimum(l1 - lo, hi - l1)
    return (palm.height_from_l1(l1 + h) - palm.height_from_l1(l1 - h)) / (2.0 * h)


def _fig8a(palm: BricardPalm, plt: ModuleType, path: Path) -> None:
    l1 = _interior(*palm.l1_range, 300, 1e-3)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10.0, 4.2))
    ax.plot(l1 * _MM, palm.jacobian(l1), color="k", lw=1.5, label="closed form (code)")
    every = slice(None, None, 12)
    ax.plot(
        l1[every] * _MM,
        palm.jacobian_paper_eq17(l1[every]),
        "o",
        mfc="none",
        color="tab:blue",
        label="Eq. 17 as printed",
    )
    ax.plot(
        l1[every] * _MM,
        _central_difference(palm, l1[every]),
        "x",
        color="tab:red",
        label="central differences of L3(L1)",
    )
    ax.set(xlabel="L1 [mm]", ylabel="J = dL3/dL1", title="Fig. 8(a): Jacobian")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    # Right: how far each formula is from the closed form as the palm goes flat.
    hi = palm.l1_range[1]
    gap = np.logspace(-12, -1, 60)
    near = hi * (1.0 - gap)
    ref = palm.jacobian(near)
    with np.errstate(invalid="ignore", divide="ignore"):
        err17 = np.abs(palm.jacobian_paper_eq17(near) / ref - 1.0)
        errfd = np.abs(_central_difference(palm, near) / ref - 1.0)
    ax2.loglog(gap, np.maximum(err17, 1e-17), "o-", ms=3, label="Eq. 17 as printed")
    ax2.loglog(gap, np.maximum(errfd, 1e-17), "x-", ms=3, label="central differences")
    ax2.set(
        xlabel="1 - L1 / (L/sqrt 3)  (distance to the flat palm)",
        ylabel="relative difference to the closed form",
        title="Eq. 17 cancels as the palm goes flat",
    )
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig8b(palm: BricardPalm, plt: ModuleType, path: Path, k_in: float) -> None:
    l1 = _interior(*palm.l1_range, 600, 1e-3)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.semilogy(l1 * _MM, palm.output_stiffness(l1, k_in), color="tab:green")
    ax.axhline(k_in / 3.0, color="0.5", ls=":", label="K_L1 / 3 (flat-palm limit)")
    ax.set(
        xlabel="L1 [mm]",
        ylabel="K_L3 [N/m]",
        title=f"Fig. 8(b): K_L3 = K_L1 / J^2, K_L1 = {k_in:g} N/m",
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig9(palm: BricardPalm, plt: ModuleType, path: Path) -> None:
    l1 = _interior(*palm.l1_range, 600, 1e-6)
    zeta, sigma, kappa = palm.transmission_indices(l1)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.plot(l1 * _MM, zeta, label="zeta (input, branch M1N2)")
    ax.plot(l1 * _MM, sigma, label="sigma (output, branch M1N2)")
    ax.plot(l1 * _MM, kappa, "k--", lw=1.2, label="kappa = min")
    ax.set(
        xlabel="L1 [mm]",
        ylabel="index",
        ylim=(0.0, 1.05),
        title="Fig. 9: motion/force transmission (Eqs. 19-20)",
    )
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _palm_heights(palm: BricardPalm) -> dict[str, float]:
    link = palm.link_length
    return {"closed": 0.95 * link, "half": 0.5 * link, "open": 0.05 * link}


def _fig_palm(palm: BricardPalm, plt: ModuleType, path: Path) -> None:
    heights = _palm_heights(palm)
    fig = plt.figure(figsize=(12.0, 4.4))
    link = palm.link_length * _MM
    for k, (name, h) in enumerate(heights.items()):
        l1 = palm.l1_from_height(h)
        pts = palm.joint_positions(l1) * _MM
        axes = palm.screw_system(l1)[:, :3]
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        for tri in (pts[:3], pts[3:]):
            loop = np.vstack([tri, tri[:1]])
            ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], color="tab:green", lw=1.0)
        for a, b in LINKS:
            seg = pts[[a, b]]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="tab:blue", lw=3.0)
        ax.scatter(pts[:3, 0], pts[:3, 1], pts[:3, 2], color="tab:red", s=25)
        ax.scatter(pts[3:, 0], pts[3:, 1], pts[3:, 2], color="tab:orange", s=25)
        for p, s in zip(pts, axes, strict=True):
            seg = np.vstack([p - 0.15 * link * s, p + 0.15 * link * s])
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="0.4", lw=0.8)
        for i, label in enumerate(("M1", "M2", "M3", "N1", "N2", "N3")):
            ax.text(*pts[i], f" {label}", fontsize=7)
        ax.set(
            xlim=(-link, link),
            ylim=(-link, link),
            zlim=(0.0, link),
            xlabel="x [mm]",
            ylabel="y [mm]",
            zlabel="z [mm]",
        )
        ax.set_box_aspect((2.0, 2.0, 1.0))
        ax.set_title(f"{name}: L1 = {l1 * _MM:.1f} mm, L3 = {h * _MM:.1f} mm", fontsize=9)
    fig.suptitle("Bricard palm: triangles (green), links (blue), joint axes (grey)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _report(palm: BricardPalm, k_in: float) -> str:
    link = palm.link_length
    l1 = _interior(*palm.l1_range, 20001, 1e-9)
    j = palm.jacobian(l1)
    i_j = int(np.argmin(j))
    zeta, sigma, kappa = palm.transmission_indices(l1)
    i_k = int(np.argmax(kappa))
    k_out = palm.output_stiffness(l1, k_in)
    l1_near_closed = 0.01 * palm.l1_range[1]
    k_near_closed = palm.output_stiffness(l1_near_closed, k_in)
    (b_lo, g_lo), (b_hi, g_hi) = (
        palm.beta_gamma_from_l1(float(l1[0])),
        palm.beta_gamma_from_l1(float(l1[-1])),
    )
    mm = _MM

    def rng(r: tuple[float, float]) -> str:
        return f"({r[0] * mm:.3f}, {r[1] * mm:.3f})"

    rows = [
        ("L / mm", "120", f"{link * mm:.3f}", "link length (input)"),
        ("L1 / mm", "(0, 70)", rng(palm.l1_range), "exact: (0, L/sqrt 3); the paper rounds up"),
        ("L2 / mm", "(0, 140)", rng(palm.l2_range), "exact: (0, 2L/sqrt 3); rounded up"),
        ("L3 / mm", "(0, 120)", rng(palm.height_range), "exact: (0, L)"),
        ("omega / rad", "2pi/3", f"{OMEGA:.6f}", "twist checked against the joint axes"),
        ("beta / rad", "(0, pi)", f"({b_hi:.2e} .. {b_lo:.6f})", "sampled, selected branch"),
        ("gamma / rad", "(2pi/3, pi)", f"({g_hi:.6f} .. {g_lo:.6f})", "sampled"),
    ]
    lines = [
        "# Bricard palm analysis",
        "",
        f"Link length L = {link * mm:g} mm. Generated by `palm_analysis` from",
        "`bricard_hand_kinematics.BricardPalm`; see `docs/kinematics.md` for the equations.",
        "",
        "## Table II: paper against computed",
        "",
        "| parameter | paper | computed | note |",
        "|---|---|---|---|",
        *(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows),
        "",
        "## Key values over the workspace",
        "",
        f"- Jacobian J = dL3/dL1: -> 0 at the closed palm, -> -sqrt(3) = {-math.sqrt(3):.6f} "
        f"at the flat palm; largest |J| = {-j[i_j]:.6f} at L1 = {l1[i_j] * mm:.3f} mm.",
        f"- Output stiffness for K_L1 = {k_in:g} N/m: {k_near_closed:.4g} N/m at L1 = "
        f"{l1_near_closed * mm:.3f} mm (1 % of the stroke; K_L3 diverges as L1 -> 0), minimum "
        f"{k_out.min():.4g} N/m at L1 = {l1[int(np.argmin(k_out))] * mm:.3f} mm, -> K_L1/3 = "
        f"{k_in / 3:.4g} N/m at the flat palm; positive everywhere.",
        f"- Transmission (branch M1N2): kappa max = {kappa[i_k]:.4f} at L1 = "
        f"{l1[i_k] * mm:.3f} mm; kappa -> 0 at both ends; sigma = L3/L.",
        "",
        "## Where the paper and the geometry disagree (the code follows the geometry)",
        "",
        "- Eq. 23: m1 prints `-3 L L2^3`; the unit-screw norm needs `-3 L1 L2^3`. As printed",
        "  S_M1 is not a unit vector, and m1^2 < 0 for L1 > 0.2256 L.",
        "- Section III: the box beta in (0, pi), gamma in (2pi/3, pi) does not remove the",
        "  bifurcation; Eq. 8's second branch (the L1 <-> L2 mirror, orange in Fig. 5(b)) lies",
        "  inside it for beta in (2 atan(4 sqrt 3), pi). The code picks the branch L2 > L1.",
        "- Section IV-D: the input/output twists `(L1 0 0; 0 0 0)`, `(0 0 L3; 0 0 0)` in Eq. 21's",
        "  [s; r x s] order are rotations; read literally zeta = 0 everywhere. The code uses",
        "  the linear velocities (0; x), (0; z) the text describes.",
        "- Table II rounds the L1 and L2 bounds up (70, 140 mm) past the true workspace.",
        "",
        "## Figures",
        "",
        *(f"- `{name}`" for name in FIGURES),
        "",
    ]
    return "\n".join(lines)


def write_analysis(
    out: Path, link_length: float = 0.12, input_stiffness: float = 1.0e4
) -> list[Path]:
    """Write every figure and ``report.md`` into ``out`` (created); return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    palm = BricardPalm(link_length)
    palm.output_stiffness(0.5 * palm.l1_range[1], input_stiffness)  # validate before drawing
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in FIGURES]
    _fig5b(palm, plt, paths[0])
    _fig7a(palm, plt, paths[1])
    _fig7b(palm, plt, paths[2])
    _fig8a(palm, plt, paths[3])
    _fig8b(palm, plt, paths[4], input_stiffness)
    _fig9(palm, plt, paths[5])
    _fig_palm(palm, plt, paths[6])
    report = out / "report.md"
    report.write_text(_report(palm, input_stiffness), encoding="utf-8")
    return [*paths, report]


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``palm_analysis``."""
    parser = argparse.ArgumentParser(
        prog="palm_analysis",
        description="Reproduce the Bricard palm figures (paper Figs. 5b, 7, 8, 9) and Table II.",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("palm_analysis"),
        help="output directory (created; default: ./palm_analysis)",
    )
    parser.add_argument(
        "--link-length",
        type=float,
        default=0.12,
        help="palm link length L [m] (default: 0.12, the prototype)",
    )
    parser.add_argument(
        "--input-stiffness",
        type=float,
        default=1.0e4,
        help="input stiffness K_L1 for Fig. 8(b) [N/m] (default: 1e4)",
    )
    args = parser.parse_args(argv)
    try:
        paths = write_analysis(args.out, args.link_length, args.input_stiffness)
    except ValueError as exc:
        parser.error(str(exc))
    for p in paths:
        print(f"wrote {p}")
    print(f"palm analysis: {len(paths)} files in {args.out.resolve()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
