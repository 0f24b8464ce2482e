"""Input validation and return types of every public BricardPalm method."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

from bricard_hand_kinematics import BricardPalm

L = 0.12
PALM = BricardPalm(L)
HI = PALM.l1_range[1]

L1_METHODS = [
    "l2_from_l1",
    "height_from_l1",
    "beta_gamma_from_l1",
    "jacobian",
    "jacobian_paper_eq17",
    "screw_system",
    "transmission_indices",
    "joint_positions",
    "l2_other_branch_from_l1",
]


def _call(method: str, value: object) -> object:
    if method == "output_stiffness":
        return PALM.output_stiffness(value, 1000.0)
    return getattr(PALM, method)(value)


ALL_L1 = [*L1_METHODS, "output_stiffness"]


@pytest.mark.parametrize("method", ALL_L1)
@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (float("nan"), "is NaN"),
        (float("inf"), "is infinite"),
        (float("-inf"), "is infinite"),
        (-0.01, "outside the valid range"),
        (0.0, "outside the valid range"),
        (0.07, "outside the valid range"),
        (HI, "outside the valid range"),
        (1e300, "outside the valid range"),
        (10**400, "outside the valid range"),
    ],
)
def test_bad_l1_values_raise_with_the_value_and_the_range(
    method: str, value: object, expected: str
) -> None:
    with pytest.raises(ValueError) as info:
        _call(method, value)
    msg = str(info.value)
    assert expected in msg
    assert "l1 = " in msg and repr(HI) in msg
    assert "open interval (0.0, " in msg and "fully closed" in msg and " m " in msg


@pytest.mark.parametrize("method", ALL_L1)
@pytest.mark.parametrize(
    ("value", "type_name"),
    [
        ("0.03", "str"),
        (None, "NoneType"),
        (["0.03", "0.04"], "list"),
        (True, "bool"),
        (b"0.03", "bytes"),
        (1 + 2j, "complex"),
        ({"l1": 0.03}, "dict"),
        ([[0.01], [0.02, 0.03]], "list"),
        (np.array([True, False]), "ndarray"),
        (np.array(["a"]), "ndarray"),
        (object(), "object"),
    ],
)
def test_wrong_types_raise_naming_the_type(method: str, value: object, type_name: str) -> None:
    with pytest.raises(ValueError, match=rf"l1 must be a real number .* got {type_name}"):
        _call(method, value)


@pytest.mark.parametrize("method", ALL_L1)
def test_arrays_with_one_bad_entry_name_its_index_and_the_count(method: str) -> None:
    arr = np.array([[0.01, 0.02], [float("nan"), 0.08]])
    with pytest.raises(ValueError) as info:
        _call(method, arr)
    msg = str(info.value)
    assert "2 of 4 values of l1 are invalid" in msg and "l1[1, 0]" in msg and "NaN" in msg


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (float("nan"), "is NaN"),
        (float("inf"), "is infinite"),
        (-0.001, "outside"),
        (0.0, "outside"),
        (L, "outside"),
        (0.2, "outside"),
        ("0.05", "got str"),
        (None, "got NoneType"),
        (["x"], "got list"),
    ],
)
def test_bad_heights_raise(value: object, expected: str) -> None:
    with pytest.raises(ValueError, match="l3") as info:
        PALM.l1_from_height(value)
    assert expected in str(info.value)
    if "got" not in expected:
        assert f"(0.0, {L!r}) m" in str(info.value)


@pytest.mark.parametrize("k", [0.0, -5.0, float("nan"), float("inf"), "1e3", None])
def test_bad_input_stiffness_raises(k: object) -> None:
    with pytest.raises(ValueError, match="input_stiffness"):
        PALM.output_stiffness(0.03, k)


@pytest.mark.parametrize("gamma", [2 * math.pi / 3, math.pi, 1.0, float("nan"), "2.5"])
def test_bad_gamma_raises(gamma: object) -> None:
    with pytest.raises(ValueError, match="gamma"):
        PALM.l1_from_gamma(gamma)


@pytest.mark.parametrize("link", [0.0, -0.12, float("nan"), float("inf"), "0.12", None, True])
def test_bad_link_length_raises(link: object) -> None:
    with pytest.raises(ValueError, match="link_length"):
        BricardPalm(link)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "value", [0.03, np.float64(0.03), np.float32(0.03), Fraction(3, 100), np.array(0.03)]
)
def test_scalar_inputs_give_python_floats(value: object) -> None:
    for method in (
        "l2_from_l1",
        "height_from_l1",
        "jacobian",
        "jacobian_paper_eq17",
        "l2_other_branch_from_l1",
    ):
        assert type(getattr(PALM, method)(value)) is float
    assert type(PALM.output_stiffness(value, 100.0)) is float
    assert all(type(v) is float for v in PALM.beta_gamma_from_l1(value))
    assert all(type(v) is float for v in PALM.transmission_indices(value))
    assert PALM.screw_system(value).shape == (6, 6)
    assert PALM.joint_positions(value).shape == (6, 3)
    assert type(PALM.l1_from_height(0.05)) is float
    assert type(PALM.l1_from_height(np.float64(0.05))) is float
    assert type(PALM.l1_from_gamma(2.5)) is float


def test_integer_input_is_accepted_when_inside() -> None:
    big = BricardPalm(10.0)
    assert type(big.height_from_l1(1)) is float
    assert big.height_from_l1(1) == big.height_from_l1(1.0)


@pytest.mark.parametrize("shape", [(7,), (2, 3), (1, 1, 4)])
def test_array_inputs_keep_their_shape(shape: tuple[int, ...]) -> None:
    l1 = np.random.default_rng(3).uniform(0.001, 0.069, shape)
    for method in (
        "l2_from_l1",
        "height_from_l1",
        "jacobian",
        "jacobian_paper_eq17",
        "l2_other_branch_from_l1",
    ):
        out = getattr(PALM, method)(l1)
        assert isinstance(out, np.ndarray) and out.shape == shape
    assert PALM.output_stiffness(l1, 10.0).shape == shape
    assert all(v.shape == shape for v in PALM.beta_gamma_from_l1(l1))
    assert all(v.shape == shape for v in PALM.transmission_indices(l1))
    assert PALM.screw_system(l1).shape == (*shape, 6, 6)
    assert PALM.joint_positions(l1).shape == (*shape, 6, 3)
    assert PALM.l1_from_height(PALM.height_from_l1(l1)).shape == shape


def test_lists_and_int_arrays_are_accepted() -> None:
    assert np.allclose(
        PALM.height_from_l1([0.01, 0.02]), [PALM.height_from_l1(0.01), PALM.height_from_l1(0.02)]
    )
    big = BricardPalm(10.0)
    assert big.height_from_l1(np.array([1, 2, 3])).dtype == np.float64


def test_per_element_stiffness_broadcasts() -> None:
    out = PALM.output_stiffness(np.array([0.01, 0.02]), np.array([1.0, 2.0]))
    assert out[1] == pytest.approx(2.0 / PALM.jacobian(0.02) ** 2)


def test_empty_arrays_give_empty_results() -> None:
    empty = np.array([])
    assert PALM.height_from_l1(empty).shape == (0,)
    assert PALM.l1_from_height(empty).shape == (0,)
    assert PALM.screw_system(empty).shape == (0, 6, 6)


def test_inputs_are_not_modified() -> None:
    l1 = np.array([0.01, 0.05])
    h = PALM.height_from_l1(l1)
    kept = h.copy()
    PALM.l1_from_height(h)
    assert np.array_equal(h, kept) and np.array_equal(l1, [0.01, 0.05])


def test_palm_is_immutable_and_comparable() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PALM.link_length = 1.0  # type: ignore[misc]
    assert BricardPalm(0.12) == PALM and BricardPalm(0.1) != PALM
    assert repr(PALM) == "BricardPalm(link_length=0.12)"
    assert not hasattr(PALM, "__dict__")
