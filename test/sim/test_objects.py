"""The object catalogue: the paper's Table III objects with plausible, validated values."""

from __future__ import annotations

import pytest

from bricard_hand_driver.sim.objects import OBJECTS, Shape, SimObject, get_object, list_objects

TABLE_III = (
    "sphere_160", "sphere_120", "sphere_80", "sphere_40", "mouse", "plate", "cylinder",
    "plush_toy", "handle", "banana", "apple", "jujube", "orange", "bottle_small",
    "bottle_medium", "bottle_large",
)


def test_every_table_iii_object_is_catalogued_in_order() -> None:
    assert list_objects() == TABLE_III


@pytest.mark.parametrize(("name", "size"), [("sphere_160", 0.16), ("sphere_120", 0.12),
                                            ("sphere_80", 0.08), ("sphere_40", 0.04)])
def test_sphere_sizes_are_the_papers(name: str, size: float) -> None:
    obj = get_object(name)
    assert obj.shape is Shape.SPHERE and obj.size_m == size and obj.radius_m == size / 2
    assert "Table III" in obj.notes


@pytest.mark.parametrize("name", TABLE_III)
def test_values_are_plausible_and_estimates_are_marked(name: str) -> None:
    obj = OBJECTS[name]
    assert name.isidentifier() and name == name.lower()
    assert 0.017 <= obj.size_m <= 0.18  # the paper's tested range, 17-180 mm
    assert 0.005 <= obj.mass_kg <= 2.0
    assert 100 <= obj.stiffness_n_per_m <= 50_000
    assert 0.2 <= obj.friction <= 1.2
    assert "estimated" in obj.notes


def test_the_plush_toy_is_the_softest_and_hard_objects_are_stiff() -> None:
    soft = min(OBJECTS.values(), key=lambda o: o.stiffness_n_per_m)
    assert soft.name == "plush_toy"
    assert get_object("plate").stiffness_n_per_m > 10 * soft.stiffness_n_per_m
    bottles = [get_object(f"bottle_{s}").mass_kg for s in ("small", "medium", "large")]
    assert bottles == sorted(bottles)


def test_lookup_is_forgiving_about_case_and_explicit_about_unknown_names() -> None:
    assert get_object(" Mouse ") is OBJECTS["mouse"]
    with pytest.raises(KeyError, match="unknown object 'teapot'.*sphere_160"):
        get_object("teapot")


@pytest.mark.parametrize(
    ("field", "value"),
    [("size_m", 0.0), ("mass_kg", -1.0), ("stiffness_n_per_m", float("nan")), ("friction", 5.0)],
)
def test_invalid_values_are_refused_naming_the_field(field: str, value: float) -> None:
    kwargs = {"name": "thing", "shape": Shape.BOX, "size_m": 0.05, "mass_kg": 0.1,
              "stiffness_n_per_m": 1000.0, "friction": 0.5}
    kwargs[field] = value
    with pytest.raises(ValueError, match=f"thing: {field}="):
        SimObject(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="lowercase identifier"):
        SimObject("Big Box", Shape.BOX, 0.05, 0.1, 1000.0, 0.5)
