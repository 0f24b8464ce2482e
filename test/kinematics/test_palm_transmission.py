"""Palm cable transmission: L1 <-> three servo angles, config loading and its refusals."""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bricard_hand_kinematics import SERVO_ANGLE_RANGE, BricardPalm, PalmTransmission

CONFIG_FILE = Path(__file__).resolve().parents[2] / "config" / "palm.yaml"


def _config(**changes: Any) -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "link_length": 0.12,
        "spool_radius": 0.01,
        "l1_at_zero": 0.035,
        "l1_min": 0.004,
        "l1_max": 0.065,
        "servos": {
            "palm_1": {"zero_offset": 0.0, "direction": 1, "min_angle": -3.1, "max_angle": 3.1},
            "palm_2": {"zero_offset": -0.03, "direction": -1, "min_angle": -3.1, "max_angle": 3.1},
            "palm_3": {"zero_offset": 0.02, "direction": 1, "min_angle": -3.12, "max_angle": 3.05},
        },
    }
    cfg.update(changes)
    return cfg


T = PalmTransmission.from_dict(_config())


def test_the_shipped_config_file_loads_and_fits_the_workspace() -> None:
    yaml = pytest.importorskip("yaml")
    raw = yaml.safe_load(CONFIG_FILE.read_text())
    assert list(raw) == ["palm"]  # only the palm block, under one key
    t = PalmTransmission.from_dict(raw["palm"])
    assert PalmTransmission.from_dict(raw) == t  # the whole file is accepted too
    assert t.servo_names == ("palm_1", "palm_2", "palm_3")
    lo, hi = BricardPalm(t.link_length).l1_range
    assert lo < t.l1_min < t.l1_max < hi
    for s in t.servos:
        assert isinstance(s.zero_offset, float) and isinstance(s.min_angle, float)
    # ROS types parameters by their YAML literal: floats must be written as floats.
    for key in ("link_length", "spool_radius", "l1_at_zero", "l1_min", "l1_max"):
        assert isinstance(raw["palm"][key], float), key
    for servo in raw["palm"]["servos"].values():
        assert all(isinstance(servo[k], float) for k in ("zero_offset", "min_angle", "max_angle"))
        assert isinstance(servo["direction"], int)


def test_model_is_linear_with_offset_direction_and_radius() -> None:
    a1, a2, a3 = T.servo_angles_from_l1(0.045)
    assert a1 == pytest.approx(0.0 + (0.045 - 0.035) / 0.01)
    assert a2 == pytest.approx(-0.03 - (0.045 - 0.035) / 0.01)
    assert a3 == pytest.approx(0.02 + (0.045 - 0.035) / 0.01)
    assert T.servo_angles_from_l1(0.035) == pytest.approx((0.0, -0.03, 0.02))


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=0.004, max_value=0.065))
def test_round_trip_l1_angles_l1(l1: float) -> None:
    angles = T.servo_angles_from_l1(l1)
    assert len(angles) == 3 and all(type(a) is float for a in angles)
    est, spread = T.l1_from_servo_angles(angles)
    assert est == pytest.approx(l1, abs=1e-15)
    assert spread <= 1e-15


def test_round_trip_at_both_limits() -> None:
    for l1 in T.l1_limits:
        est, spread = T.l1_from_servo_angles(T.servo_angles_from_l1(l1))
        assert est == pytest.approx(l1, abs=1e-16) and spread < 1e-16


def test_spread_reports_disagreeing_servos() -> None:
    a1, a2, a3 = T.servo_angles_from_l1(0.03)
    est, spread = T.l1_from_servo_angles((a1 + 0.1, a2, a3))  # palm_1 wound 0.1 rad further
    assert spread == pytest.approx(0.1 * 0.01)
    assert est == pytest.approx(0.03 + 0.1 * 0.01 / 3)


def test_angles_by_servo_name() -> None:
    angles = dict(zip(T.servo_names, T.servo_angles_from_l1(0.05), strict=True))
    assert T.l1_from_servo_angles(angles)[0] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="missing for \\['palm_3'\\]"):
        T.l1_from_servo_angles({"palm_1": 0.0, "palm_2": 0.0})


@pytest.mark.parametrize("l1", [0.0039, 0.0651, 0.07, -0.01, float("nan"), float("inf")])
def test_l1_outside_the_transmission_limits_is_refused(l1: float) -> None:
    with pytest.raises(
        ValueError, match=r"outside the palm transmission limits \[0.004, 0.065\] m"
    ):
        T.servo_angles_from_l1(l1)


@pytest.mark.parametrize("l1", ["0.03", None, [0.03], True])
def test_l1_of_the_wrong_type_is_refused(l1: object) -> None:
    with pytest.raises(ValueError, match=r"l1 must be a number in \[0.004, 0.065\] m, got"):
        T.servo_angles_from_l1(l1)  # type: ignore[arg-type]


def test_measured_angles_outside_a_servo_limit_are_refused() -> None:
    with pytest.raises(
        ValueError, match=r"palm servo 'palm_2' angle 3.15 rad is outside its limits \[-3.1, 3.1\]"
    ):
        T.l1_from_servo_angles((0.0, 3.15, 0.0))


@pytest.mark.parametrize(
    ("angles", "match"),
    [
        ((0.0, 0.0), "expected 3 palm servo angles, got 2"),
        ((0.0, 0.0, 0.0, 0.0), "expected 3 palm servo angles, got 4"),
        ((0.0, float("nan"), 0.0), "angle of palm servo 'palm_2'.*finite"),
        ((0.0, 0.0, float("inf")), "angle of palm servo 'palm_3'.*finite"),
        ((0.0, "1", 0.0), "angle of palm servo 'palm_2'.*got str"),
        ("000", "sequence of 3 numbers"),
        (None, "sequence of 3 numbers"),
        (1.0, "sequence of 3 numbers"),
    ],
)
def test_malformed_measured_angles_are_refused(angles: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        T.l1_from_servo_angles(angles)  # type: ignore[arg-type]


def test_every_in_limit_angle_maps_inside_the_workspace() -> None:
    lo, hi = T.palm.l1_range
    for s in T.servos:
        for a in (s.min_angle, s.max_angle):
            angles = [T.servo_angles_from_l1(0.035)[i] for i in range(3)]
            angles[T.servo_names.index(s.name)] = a
            est, _ = T.l1_from_servo_angles(angles)
            assert lo < est < hi
            T.palm.height_from_l1(est)


# --- loading and validation ---------------------------------------------------------------------


def test_dotted_ros_style_keys_load_like_the_nested_mapping() -> None:
    flat: dict[str, Any] = {k: v for k, v in _config().items() if k != "servos"}
    for name, cfg in _config()["servos"].items():
        for key, value in cfg.items():
            flat[f"servos.{name}.{key}"] = value
    assert PalmTransmission.from_dict(flat) == T
    assert PalmTransmission.from_dict({f"palm.{k}": v for k, v in flat.items()}) == T


def test_to_dict_round_trips() -> None:
    assert PalmTransmission.from_dict(T.to_dict()) == T
    assert T.to_dict() == _config()


def _broken(path: tuple[str, ...], value: Any) -> dict[str, Any]:
    cfg = copy.deepcopy(_config())
    node = cfg
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return cfg


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("spool_radius",), _DELETE, r"missing palm\.spool_radius"),
        (("servos", "palm_2", "direction"), _DELETE, r"missing palm\.servos\.palm_2\.direction"),
        (("spool_radus",), 0.01, r"unknown palm\.spool_radus"),
        (("servos", "palm_1", "zero"), 0.0, r"unknown palm\.servos\.palm_1\.zero"),
        (("spool_radius",), 0.0, "spool_radius must be positive"),
        (("spool_radius",), -0.01, "spool_radius must be positive"),
        (("spool_radius",), "0.01", r"palm\.spool_radius \[m\] must be a finite number, got str"),
        (("l1_at_zero",), float("nan"), r"palm\.l1_at_zero \[m\] must be a finite number"),
        (("link_length",), 0.0, "link_length"),
        (("l1_min",), 0.0, "l1_min < l1_max"),
        (("l1_max",), 0.07, "l1_min < l1_max"),
        (("l1_max",), 0.003, "l1_min < l1_max"),
        (("servos", "palm_2", "direction"), 0, "'palm_2': direction must be \\+1 or -1, got 0"),
        (("servos", "palm_2", "direction"), 2, "direction must be \\+1 or -1"),
        (("servos", "palm_2", "direction"), True, "direction must be \\+1 or -1"),
        (("servos", "palm_1", "min_angle"), 3.11, "min_angle < max_angle"),
        (("servos", "palm_1", "max_angle"), 3.1 + math.pi, "max_angle <= "),
        (("servos", "palm_1", "min_angle"), -4.0, "min_angle < max_angle"),
        (("servos", "palm_1", "max_angle"), 2.0, r"L1 = 0.065 m needs angle 3.000000 rad, outside"),
        (
            ("servos", "palm_1", "zero_offset"),
            float("inf"),
            "zero_offset \\[rad\\] must be a finite",
        ),
        (("servos", "palm_1"), [0, 1], r"palm\.servos\.palm_1 must be a mapping"),
        (("servos",), {"palm_1": {}}, "exactly 3 servo names"),
    ],
)
def test_invalid_configs_are_refused_with_a_clear_message(
    path: tuple[str, ...], value: Any, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        PalmTransmission.from_dict(_broken(path, value))


def test_angle_limits_that_reach_outside_the_workspace_are_refused() -> None:
    cfg = _broken(("spool_radius",), 0.012)  # -3.1 rad now reaches L1 = -2.2 mm
    with pytest.raises(
        ValueError,
        match=r"'palm_1': angle limit -3.1 rad maps to L1 = -0.002200 m, outside the palm work",
    ):
        PalmTransmission.from_dict(cfg)


def test_config_must_be_a_mapping() -> None:
    with pytest.raises(ValueError, match="mapping"):
        PalmTransmission.from_dict([("link_length", 0.12)])  # type: ignore[arg-type]


def test_transmission_is_frozen_with_slots() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        T.spool_radius = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        T.servos[0].direction = -1  # type: ignore[misc]
    assert not hasattr(T, "__dict__") and not hasattr(T.servos[0], "__dict__")


def test_servo_range_is_one_turn_of_ticks_around_2048() -> None:
    lo, hi = SERVO_ANGLE_RANGE
    assert lo == pytest.approx((0 - 2048) * 2 * math.pi / 4096)
    assert hi == pytest.approx((4095 - 2048) * 2 * math.pi / 4096)
