"""Benchmark of the Bricard palm core: forward and inverse, scalar and batched, against brentq.

Run from the repository root (the package installed, or on ``PYTHONPATH``)::

    python bench/kinematics.py [--points 1000000] [--calls 20000]

It prints figures only and never fails on time.  The baseline is scipy's ``brentq``
solving the same inverse problem (``height_from_l1(l1) = h`` for ``l1``) on the same
heights, to comparable accuracy.  The last line is machine-readable.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

try:
    from bricard_hand_kinematics import BricardPalm
except ImportError:  # a plain checkout: use the source tree next to this file
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "bricard_hand_kinematics"))
    from bricard_hand_kinematics import BricardPalm


def _per_call_us(fn: Callable[[float], object], args: Sequence[float], repeats: int = 5) -> float:
    """Best-of-``repeats`` mean time of one ``fn(arg)`` call over ``args`` [us]."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in args:
            fn(a)
        best = min(best, time.perf_counter() - t0)
    return best / len(args) * 1e6


def _batch_s(fn: Callable[[np.ndarray], object], arr: np.ndarray, repeats: int = 5) -> float:
    """Best-of-``repeats`` time of one batched call [s]."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(arr)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000, help="batch size")
    parser.add_argument("--calls", type=int, default=20_000, help="scalar calls per timing")
    parser.add_argument("--brentq-calls", type=int, default=2_000, help="brentq calls")
    args = parser.parse_args(argv)

    from scipy.optimize import brentq

    palm = BricardPalm(0.12)
    lo, hi = palm.l1_range
    h_lo, h_hi = palm.height_range
    rng = np.random.default_rng(20240607)
    l1s = [float(v) for v in rng.uniform(lo, hi, args.calls) if lo < v < hi]
    hs = [float(v) for v in rng.uniform(h_lo, h_hi, args.calls) if h_lo < v < h_hi]

    fk_us = _per_call_us(palm.height_from_l1, l1s)
    ik_us = _per_call_us(palm.l1_from_height, hs)

    a, b = math.nextafter(lo, hi), math.nextafter(hi, lo)  # brentq needs a closed bracket
    eps = np.finfo(float).eps

    def brentq_inverse(h: float) -> float:
        return brentq(lambda x: palm.height_from_l1(x) - h, a, b, xtol=1e-16, rtol=4 * eps)

    brentq_hs = hs[: args.brentq_calls]
    brentq_us = _per_call_us(brentq_inverse, brentq_hs, repeats=3)
    agree = max(abs(brentq_inverse(h) - palm.l1_from_height(h)) for h in brentq_hs[:200])

    l1_batch = rng.uniform(lo, hi, args.points)
    l1_batch = l1_batch[(l1_batch > lo) & (l1_batch < hi)]
    h_batch = rng.uniform(h_lo, h_hi, args.points)
    h_batch = h_batch[(h_batch > h_lo) & (h_batch < h_hi)]
    fk_batch = _batch_s(palm.height_from_l1, l1_batch)
    ik_batch = _batch_s(palm.l1_from_height, h_batch)
    fk_batch_per_s = l1_batch.size / fk_batch
    ik_batch_per_s = h_batch.size / ik_batch
    roundtrip = float(np.max(np.abs(palm.height_from_l1(palm.l1_from_height(h_batch)) - h_batch)))

    print(f"Bricard palm kinematics, L = {palm.link_length} m, numpy {np.__version__}")
    print(f"{'':34}{'per call':>12}{'vs brentq':>12}")
    print(f"{'forward  height_from_l1 (scalar)':34}{fk_us:10.3f} us{brentq_us / fk_us:11.1f}x")
    print(f"{'inverse  l1_from_height (scalar)':34}{ik_us:10.3f} us{brentq_us / ik_us:11.1f}x")
    print(f"{'inverse  scipy brentq  (scalar)':34}{brentq_us:10.3f} us{1.0:11.1f}x")
    print(
        f"{'forward  batched':34}{fk_batch / l1_batch.size * 1e9:10.2f} ns"
        f"{brentq_us * 1e3 / (fk_batch / l1_batch.size * 1e9):11.0f}x"
        f"   {fk_batch_per_s / 1e6:.1f} M/s over {l1_batch.size} points"
    )
    print(
        f"{'inverse  batched':34}{ik_batch / h_batch.size * 1e9:10.2f} ns"
        f"{brentq_us * 1e3 / (ik_batch / h_batch.size * 1e9):11.0f}x"
        f"   {ik_batch_per_s / 1e6:.1f} M/s over {h_batch.size} points"
    )
    print(
        f"closed form vs brentq: max |dL1| = {agree:.2e} m over {min(200, len(brentq_hs))} heights"
    )
    print(
        f"round trip height -> L1 -> height: max error {roundtrip:.2e} m over {h_batch.size} points"
    )
    print(
        f"bench kinematics: fk_us={fk_us:.3f} ik_us={ik_us:.3f} brentq_us={brentq_us:.3f} "
        f"ik_speedup={brentq_us / ik_us:.1f} ik_batch_per_s={ik_batch_per_s:.4g} "
        f"max_roundtrip_error_m={roundtrip:.3e}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
