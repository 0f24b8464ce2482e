"""``calibrate_fsr``: fit a fingertip's ``F = c * G**d`` from bench readings, print the config.

Input is a CSV of readings taken on the bench (``docs/sensors.md`` says how), one row per
ADC reading::

    force_n,adc[,branch][,sensor]
    0.50,131,load,finger_1

``branch`` is ``load`` or ``unload``; without it, rows up to the largest force are taken as
loading and the rest as unloading.  ``sensor`` names the finger; without it, ``--sensor``
does (default ``finger_1``).  The fit uses the loading branch (the grasp controller closes
onto objects, i.e. loads) and reports the unloading branch's offset as the hysteresis band.
The output is a YAML block in the ROS-parameter layout of ``config/sensors.yaml``.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration import PowerLawFit, SensorParams, adc_to_conductance, fit_power_law
from .protocol import ADC_BITS, ADC_SAT_COUNTS, R_FIXED_OHM, VREF_MV

FORCE_COLUMNS = ("force_n", "force", "force_N")


class CalibrationInputError(ValueError):
    """The CSV cannot be fitted (missing columns, too few usable points)."""


@dataclass(frozen=True, slots=True)
class SensorReport:
    name: str
    params: SensorParams
    fit: PowerLawFit
    n_unload: int
    hysteresis: float | None  # mean relative over-read of the unloading branch


def read_rows(text: str) -> list[dict[str, str]]:
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        raise CalibrationInputError("empty CSV")
    fields = {f.strip() for f in reader.fieldnames}
    if "adc" not in fields or not fields.intersection(FORCE_COLUMNS):
        raise CalibrationInputError(
            f"CSV needs columns 'force_n' and 'adc' (got {sorted(fields)})"
        )
    return [{k.strip(): (v or "").strip() for k, v in row.items() if k} for row in reader]


def _branches(forces: np.ndarray, given: list[str]) -> np.ndarray:
    if all(given):
        bad = sorted({b for b in given if b not in ("load", "unload")})
        if bad:
            raise CalibrationInputError(f"branch must be 'load' or 'unload', got {bad}")
        return np.array([b == "load" for b in given])
    peak = int(np.argmax(forces))
    return np.arange(forces.size) <= peak


def calibrate_sensor(
    rows: list[dict[str, str]],
    base: SensorParams,
    *,
    min_force_n: float = 0.2,
    max_adc: int = ADC_SAT_COUNTS - 1,
) -> SensorReport:
    """Fit one sensor's rows; raise :class:`CalibrationInputError` if they cannot be fitted."""
    force_key = next(k for k in FORCE_COLUMNS if k in rows[0])
    try:
        forces = np.array([float(r[force_key]) for r in rows])
        adc = np.array([float(r["adc"]) for r in rows])
    except ValueError as exc:
        raise CalibrationInputError(f"{base.name}: non-numeric force or adc: {exc}") from exc
    loading = _branches(forces, [r.get("branch", "") for r in rows])
    usable = (forces >= min_force_n) & (adc > 0) & (adc <= max_adc)
    fit_mask = loading & usable
    if fit_mask.sum() < 3 or np.ptp(adc[fit_mask]) == 0:
        raise CalibrationInputError(
            f"{base.name}: {int(fit_mask.sum())} usable loading points (force >= {min_force_n} N, "
            f"0 < adc <= {max_adc}); need at least 3 with different readings"
        )
    fit = fit_power_law(forces[fit_mask], adc[fit_mask], base)
    unload = ~loading & usable
    hysteresis = None
    if unload.any():
        g = np.array([adc_to_conductance(x, base) for x in adc[unload]])
        hysteresis = float(np.mean(fit.c * g**fit.d / forces[unload] - 1.0))
    params = SensorParams(
        name=base.name,
        c=fit.c,
        d=fit.d,
        divider_resistor_ohm=base.divider_resistor_ohm,
        vref_v=base.vref_v,
        supply_v=base.supply_v,
        adc_bits=base.adc_bits,
        f_max_n=base.f_max_n,
    )
    return SensorReport(base.name, params, fit, int(unload.sum()), hysteresis)


def format_yaml(reports: Sequence[SensorReport], source: str) -> str:
    """The block to merge into ``config/sensors.yaml`` (comments carry the fit quality)."""
    lines = [f"# calibrate_fsr: F = c * G^d (F in N, G in uS) fitted from {source}"]
    for r in reports:
        lo, hi = r.fit.force_range_n
        lines.append(
            f"# {r.name}: {r.fit.n_points} loading points, {lo:.2f}..{hi:.2f} N; fit error "
            f"mean {100 * r.fit.mean_error:.1f} %, max {100 * r.fit.max_error:.1f} %"
        )
        if r.hysteresis is not None:
            lines.append(
                f"#   unloading branch ({r.n_unload} points) reads {100 * r.hysteresis:+.1f} % "
                "on average (hysteresis band)"
            )
    lines += ["/**:", "  ros__parameters:", "    sensor:"]
    for r in reports:
        s = r.params
        lines += [
            f"      {r.name}:",
            f"        divider_resistor_ohm: {s.divider_resistor_ohm:.1f}",
            f"        vref_v: {s.vref_v:.3f}",
            f"        supply_v: {s.supply_v:.3f}",
            f"        c: {s.c:.6g}",
            f"        d: {s.d:.5g}",
            f"        f_max_n: {s.f_max_n:.2f}",
        ]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="calibrate_fsr",
        description="Fit F = c*G^d per fingertip FSR from bench (force, ADC) readings and "
        "print the YAML block for config/sensors.yaml.",
    )
    parser.add_argument("csv", help="CSV with force_n, adc[, branch][, sensor]; '-' = stdin")
    parser.add_argument(
        "--sensor", default="finger_1", help="name when the CSV has no sensor column"
    )
    parser.add_argument("--divider-ohm", type=float, default=float(R_FIXED_OHM))
    parser.add_argument("--vref", type=float, default=VREF_MV / 1000.0, help="ADC reference [V]")
    parser.add_argument("--supply", type=float, default=VREF_MV / 1000.0, help="divider supply [V]")
    parser.add_argument("--adc-bits", type=int, default=ADC_BITS)
    parser.add_argument("--min-force", type=float, default=0.2, help="ignore points below [N]")
    parser.add_argument("--max-adc", type=int, default=ADC_SAT_COUNTS - 1, help="ignore above")
    parser.add_argument("--f-max", type=float, default=15.0, help="saturation force for config")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        text = sys.stdin.read() if args.csv == "-" else Path(args.csv).read_text()
        rows = read_rows(text)
        if not rows:
            raise CalibrationInputError("no data rows")
        names = sorted({r.get("sensor", "") or args.sensor for r in rows})
        reports = []
        for name in names:
            base = SensorParams(
                name=name, c=1.0, d=1.0, divider_resistor_ohm=args.divider_ohm,
                vref_v=args.vref, supply_v=args.supply, adc_bits=args.adc_bits,
                f_max_n=args.f_max,
            )
            own = [r for r in rows if (r.get("sensor", "") or args.sensor) == name]
            reports.append(
                calibrate_sensor(own, base, min_force_n=args.min_force, max_adc=args.max_adc)
            )
    except (OSError, ValueError) as exc:  # CalibrationInputError, ConfigurationError
        print(f"calibrate_fsr: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(format_yaml(reports, "stdin" if args.csv == "-" else Path(args.csv).name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
