"""GraspParams: every field has a range; a bad value is refused naming field, value, range."""

from __future__ import annotations

import math
from dataclasses import fields

import pytest

from bricard_hand_driver.grasp import PARAM_SPECS, GraspParams, GraspParamsError
from bricard_hand_msgs_py import commands as reasons

P = GraspParams()
VECTORS = ("open_angles_rad", "closed_angles_rad")
SCALARS = [s for s in PARAM_SPECS.values() if s.name not in VECTORS]


def test_defaults_are_valid_and_every_field_has_a_spec() -> None:
    P.validate()
    names = {f.name for f in fields(GraspParams)}
    assert names - set(PARAM_SPECS) == {"palm_mode"}  # a choice, not a range
    assert set(PARAM_SPECS) <= names


@pytest.mark.parametrize("spec", SCALARS, ids=lambda s: s.name)
def test_out_of_range_value_is_refused_naming_field_value_and_range(spec) -> None:  # noqa: ANN001
    bad = spec.high + (1 if spec.integer else 1.5)
    with pytest.raises(ValueError) as err:
        P.with_changes(**{spec.name: bad})
    message = str(err.value)
    assert spec.name in message
    assert repr(bad) in message
    assert f"[{spec.low:g}, {spec.high:g}]" in message


@pytest.mark.parametrize("value", [math.nan, math.inf, "2.0", True, None])
def test_non_numbers_are_refused(value: object) -> None:
    with pytest.raises(ValueError, match="target_force_n"):
        P.with_changes(target_force_n=value)


def test_integer_fields_refuse_fractions() -> None:
    with pytest.raises(ValueError, match=r"contact_samples=2\.5 must be an integer"):
        P.with_changes(contact_samples=2.5)


def test_angle_vectors_are_checked_per_finger() -> None:
    with pytest.raises(ValueError, match=r"closed_angles_rad\[1\]=9\.0 is outside"):
        P.with_changes(closed_angles_rad=(2.6, 9.0, 2.6))
    with pytest.raises(ValueError, match="three angles"):
        P.with_changes(open_angles_rad=(0.0, 0.0))
    with pytest.raises(ValueError, match=r"closed_angles_rad\[2\].*0\.1 rad away"):
        P.with_changes(closed_angles_rad=(2.6, 2.6, 0.05))


@pytest.mark.parametrize(
    ("changes", "names"),
    [
        ({"contact_threshold_n": 2.5}, ("contact_threshold_n", "target_force_n")),
        ({"max_force_n": 1.0}, ("max_force_n", "target_force_n")),
        ({"lost_force_n": 0.4}, ("lost_force_n", "contact_threshold_n")),
        ({"hold_band_n": 0.05}, ("hold_band_n", "hold_tolerance_n")),
        ({"auto_half_max_size_m": 0.05}, ("auto_half_max_size_m", "auto_closed_max_size_m")),
        ({"preshape_timeout_s": 0.4}, ("preshape_timeout_s", "palm_settle_s")),
        ({"closing_timeout_s": 1.0}, ("closing_timeout_s", "closing_speed_rad_s")),
    ],
)
def test_inconsistent_combinations_are_refused_naming_both_fields(
    changes: dict[str, float], names: tuple[str, str]
) -> None:
    with pytest.raises(ValueError) as err:
        P.with_changes(**changes)
    assert all(n in str(err.value) for n in names)


def test_palm_mode_must_be_a_known_choice() -> None:
    with pytest.raises(ValueError, match="palm_mode='wide' must be one of closed, half, open"):
        P.with_changes(palm_mode="wide")


def test_from_mapping_takes_ros_values() -> None:
    p = GraspParams.from_mapping(
        {"open_angles_rad": [0, 0, 0], "closed_angles_rad": [2.0, 2.0, 2.0],
         "target_force_n": 3, "contact_samples": 4}
    )
    assert p.open_angles_rad == (0, 0, 0) and p.target_force_n == 3.0
    assert isinstance(p.target_force_n, float) and p.contact_samples == 4
    with pytest.raises(ValueError, match="unknown grasp parameter.*target_force"):
        GraspParams.from_mapping({"target_force": 2.0})


@pytest.mark.parametrize(
    ("size", "mode"),
    [(0.0, "open"), (0.03, "closed"), (0.07, "closed"), (0.0701, "half"), (0.14, "half"),
     (0.16, "open")],
)
def test_auto_palm_mode_by_object_size(size: float, mode: str) -> None:
    assert P.with_changes(object_size_m=size).resolved_palm_mode() == mode


def test_explicit_palm_mode_wins_over_size() -> None:
    assert P.with_changes(palm_mode="half", object_size_m=0.03).resolved_palm_mode() == "half"


def test_closing_direction_follows_the_limits() -> None:
    p = P.with_changes(open_angles_rad=(3.0, 0.0, 1.0), closed_angles_rad=(0.5, 2.0, 3.0))
    assert p.closing_signs == (-1, 1, 1)
    assert p.travels_rad == pytest.approx((2.5, 2.0, 2.0))


@pytest.mark.parametrize(
    ("changes", "code"),
    [
        ({"target_force_n": 40.0}, reasons.OUT_OF_RANGE),
        ({"target_force_n": math.nan}, reasons.NOT_FINITE),
        ({"target_force_n": -math.inf}, reasons.NOT_FINITE),
        ({"target_force_n": "2.0"}, reasons.WRONG_TYPE),
        ({"contact_samples": 2.5}, reasons.WRONG_TYPE),
        ({"open_angles_rad": (math.nan, 0.0, 0.0)}, reasons.NOT_FINITE),
        ({"open_angles_rad": (0.0, 0.0)}, reasons.WRONG_LENGTH),
        ({"open_angles_rad": 0.0}, reasons.WRONG_TYPE),
        ({"palm_mode": "sideways"}, reasons.INVALID),
        ({"contact_threshold_n": 2.5}, reasons.INVALID),
        ({"closed_angles_rad": (2.6, 2.6, 0.05)}, reasons.INVALID),
    ],
)
def test_each_refusal_carries_the_reason_a_parameter_set_is_counted_under(
    changes: dict[str, object], code: str
) -> None:
    """The node counts a refused set under ``.reason``, whatever the message's words."""
    with pytest.raises(GraspParamsError) as err:
        P.with_changes(**changes)
    assert err.value.reason == code, str(err.value)
    assert isinstance(err.value, ValueError)


def test_unknown_names_are_refused_as_unknown() -> None:
    with pytest.raises(GraspParamsError, match="unknown grasp parameter") as err:
        GraspParams.from_mapping({"grip": 1.0})
    assert err.value.reason == reasons.UNKNOWN_NAME
