"""Kinematics of the triple-symmetric Bricard palm (pure: ``math`` + numpy, no I/O, no clock).

Geometry and conventions (``docs/kinematics.md`` has the derivations):

* Frame ``O_m``: origin at the centroid of triangle M1 M2 M3, ``z`` normal to it, ``x``
  through M1.  ``M_i = L1 (cos t_i, sin t_i, 0)`` with ``t_i = 0, 120, 240 deg``.
* ``N_i`` is the joint *opposite* ``M_i`` (as in the paper's Eq. 22, where the axis of N1
  lies in the ``x z`` plane): ``N_i = (L2 cos p_i, L2 sin p_i, L3)``, ``p_i = 180, 300, 60
  deg``.  ``M_i`` is linked to the two other N joints; the loop is M1 N2 M3 N1 M2 N3.
* All six links have length ``L``; the twist between consecutive joint axes alternates
  ``omega = 2 pi / 3`` and ``2 pi - omega`` (paper Eq. 6).

The branch is the paper's: ``beta`` in (0, pi), ``gamma`` in (2 pi/3, pi), ``L1 < L2``.  On
it two identities hold that make every formula below well conditioned over the whole open
workspace (the printed ones cancel catastrophically near the flat, fully open palm):

* ``L1 L2 = (2/3) L (L - L3)``;
* ``L1 = (4 L / 3) sqrt(L - L3) / (sqrt(3 L + L3) + sqrt(L/3 + L3))`` (the inverse).

Every public method takes a float (and returns floats) or an array (and returns arrays
of the same leading shape).  Values outside the open intervals of the paper's Table II, NaN,
infinities and non-numbers raise :class:`ValueError` naming the value and the valid range.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "JOINT_NAMES",
    "LINKS",
    "LOOP_ORDER",
    "OMEGA",
    "BricardPalm",
    "eq8_beta_branches",
]

FloatOrArray = float | NDArray[np.float64]

OMEGA = 2.0 * math.pi / 3.0
"""Twist angle between adjacent joint axes (paper Eq. 6, chosen in section III)."""

JOINT_NAMES = ("M1", "M2", "M3", "N1", "N2", "N3")
"""Row order of :meth:`BricardPalm.joint_positions` and :meth:`BricardPalm.screw_system`."""

LOOP_ORDER = (0, 4, 2, 3, 1, 5)
"""Rows of ``JOINT_NAMES`` in loop order: M1 N2 M3 N1 M2 N3 (M_i is not linked to N_i)."""

LINKS = tuple((LOOP_ORDER[i], LOOP_ORDER[(i + 1) % 6]) for i in range(6))
"""The six links as row-index pairs into ``joint_positions``: M1-N2, N2-M3, ... N3-M1."""

_SQRT3 = math.sqrt(3.0)
_HALF_SQRT3 = 0.5 * _SQRT3
_THIRD = 1.0 / 3.0
# Unit directions of the M joints (0, 120, 240 deg) and the N joints (180, 300, 60 deg).
_M_DIRS = np.array([[1.0, 0.0], [-0.5, _HALF_SQRT3], [-0.5, -_HALF_SQRT3]])
_N_DIRS = -_M_DIRS


@dataclass(frozen=True, slots=True)
class _Interval:
    """An open interval a quantity must lie in, with what its ends mean (for messages)."""

    name: str
    lo: float
    hi: float
    unit: str
    ends: str

    def message(self, value: object) -> str:
        if isinstance(value, float) and math.isnan(value):
            why = "is NaN"
        elif isinstance(value, float) and math.isinf(value):
            why = "is infinite"
        else:
            why = "is outside the valid range"
        return (
            f"{self.name} = {_show(value)} {self.unit} {why}: expected a finite number in the "
            f"open interval ({self.lo!r}, {self.hi!r}) {self.unit} ({self.ends})"
        )

    def type_message(self, value: object) -> str:
        return (
            f"{self.name} must be a real number or an array of real numbers in "
            f"({self.lo!r}, {self.hi!r}) {self.unit}, got {type(value).__name__} {_show(value)}"
        )


def _show(value: object) -> str:
    """``repr`` cut to a readable length for error messages."""
    shown = repr(value)
    return shown if len(shown) <= 60 else shown[:57] + "..."


def _coerce(value: object, iv: _Interval) -> FloatOrArray:
    """``value`` as a float (scalar input) or float64 array, checked against ``iv``.

    The fast path for plain floats lives in each method; this is the general, slower path.
    """
    if isinstance(value, bool) or value is None or isinstance(value, (str, bytes)):
        raise ValueError(iv.type_message(value))
    if isinstance(value, numbers.Real):
        try:
            v = float(value)
        except OverflowError as exc:  # a huge int or Fraction
            raise ValueError(iv.message(value)) from exc
        except (TypeError, ValueError) as exc:
            raise ValueError(iv.type_message(value)) from exc
        if iv.lo < v < iv.hi:
            return v
        raise ValueError(iv.message(v))
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise ValueError(iv.type_message(value)) from exc
    if arr.dtype.kind not in "iuf":
        raise ValueError(iv.type_message(value))
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim == 0:
        return _coerce(float(arr), iv)
    if arr.size == 0:
        return arr
    if iv.lo < arr.min() and arr.max() < iv.hi:  # NaN fails both comparisons
        return arr
    bad = ~((arr > iv.lo) & (arr < iv.hi))
    index = np.unravel_index(int(np.argmax(bad)), arr.shape)
    first = float(arr[index])
    where = ", ".join(str(int(i)) for i in index)
    raise ValueError(
        f"{int(bad.sum())} of {arr.size} values of {iv.name} are invalid; first "
        f"{iv.name}[{where}]: " + iv.message(first)
    )


def _coerce_positive(value: object, name: str) -> FloatOrArray:
    """A strictly positive, finite float or array (stiffness); same rules as :func:`_coerce`."""
    return _coerce(value, _Interval(name, 0.0, math.inf, "", "must be positive and finite"))


# --- The formulas, written once.  ``x = L1/L``, ``y = L3/L``; ``sqrt`` is math.sqrt for
# --- floats or np.sqrt for arrays, so the scalar and batched paths cannot drift apart.


def _fk(x: Any, sqrt: Callable[[Any], Any]) -> tuple[Any, Any]:
    """(L2/L, L3/L) from L1/L on the paper's branch: Eq. 12 and Eq. 13, well conditioned.

    ``L2 = 2 L L1 (4 L + s) / (4 L^2 + 9 L1^2)`` with ``s = sqrt(12 L^2 - 9 L1^2)`` is Eq. 12
    with its square root taken (the radicand is a perfect square).  ``L3`` is Eq. 13 with the
    cancellation ``L^2 - 3 L1^2 = (L - sqrt3 L1)(L + sqrt3 L1)`` factored out, so it keeps
    full relative precision as the palm goes flat.
    """
    q = x * x
    p = _SQRT3 * x
    e = (1.0 - p) * (1.0 + p)  # 1 - 3 x^2 > 0 in the workspace
    s = sqrt(9.0 + 3.0 * e)  # sqrt(12 - 9 x^2)
    d = 4.0 + 9.0 * q
    x2 = 2.0 * x * (4.0 + s) / d
    y = e * (16.0 + 24.0 * q - 27.0 * q * q) / (d * (4.0 - 3.0 * q + 3.0 * q * s))
    return x2, y


def _ik(l3: float, link: float) -> float:
    """L1 [m] from L3 [m]: the closed-form root of Eqs. 13-15 combined with Eq. 12.

    Dimensional (``L - L3`` is exact near the closed palm, ``1 - L3/L`` would not be) and in
    the same operation order as :meth:`BricardPalm._ik_batch`, so both give the same bits.
    """
    a = math.sqrt(l3 + 3.0 * link) + math.sqrt(l3 + _THIRD * link)
    return math.sqrt(link - l3) / a * ((4.0 / 3.0) * link)


def _jac(x: Any, x2: Any, y: Any, sqrt: Callable[[Any], Any]) -> Any:
    """dL3/dL1 (Eq. 17) as ``-3 L2 ab / (L ab + 1.5 L1 L2)``, ``ab = sqrt((3L+L3)(L+3L3)/3)``."""
    ab = sqrt((3.0 + y) * (_THIRD + y))
    return -3.0 * x2 * ab / (ab + 1.5 * x * x2)


def _qm(x: Any, x2: Any, y: Any, sqrt: Callable[[Any], Any]) -> Any:
    """(L2/2 - L1) / L3, the slope of the M axes, finite at both singular ends."""
    return 2.0 * sqrt(1.5 * x * x2) / (sqrt(3.0 + 9.0 * y) + sqrt(3.0 + y))


def _beta_gamma(
    x: Any, sqrt: Callable[[Any], Any], atan2: Callable[[Any, Any], Any], acos: Callable[[Any], Any]
) -> tuple[Any, Any]:
    """(beta, gamma) from L1/L: Eq. 9 for gamma, Eq. 8's selected branch for beta."""
    c = _HALF_SQRT3 * x  # cos(gamma/2)
    p = 2.0 * c
    return 2.0 * atan2((1.0 - p) * (1.0 + p), c * (2.0 * sqrt(1.0 - c * c) + _SQRT3)), 2.0 * acos(c)


def _positions(x: Any, x2: Any, y: Any, link: float) -> NDArray[np.float64]:
    """Joint centres (..., 6, 3) [m] from the normalised L1, L2, L3."""
    x, x2, y = (np.asarray(a, dtype=np.float64)[..., None, None] * link for a in (x, x2, y))
    out = np.empty(np.shape(x)[:-2] + (6, 3))
    out[..., :3, :2] = x * _M_DIRS
    out[..., :3, 2] = 0.0
    out[..., 3:, :2] = x2 * _N_DIRS
    out[..., 3:, 2] = y[..., 0]
    return out


def eq8_beta_branches(gamma: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Both solutions ``beta`` of Eq. 8 for each ``gamma`` in (-pi, pi), wrapped to (-pi, pi].

    With ``t = tan(beta/2)``, ``u = tan(gamma/2)`` Eq. 8 is the hyperbola
    ``t^2 - 4 t u + u^2 = 3``, so ``t = 2 u -/+ sqrt(3 (1 + u^2))``.  The first array is the
    branch the paper selects (for gamma in (2 pi/3, pi)); the second is the other one.  For
    figures and conformance tests; no validation beyond numpy's.
    """
    u = np.tan(0.5 * np.asarray(gamma, dtype=np.float64))
    r = np.sqrt(3.0 * (1.0 + u * u))
    return 2.0 * np.arctan(2.0 * u - r), 2.0 * np.arctan(2.0 * u + r)


@dataclass(frozen=True, slots=True)
class BricardPalm:
    """The palm linkage of link length ``link_length`` [m]: L1 in, L2 and height L3 out.

    Pure and immutable, so one instance can be shared by nodes, the simulator and tests.
    """

    link_length: float = 0.12
    _l1_iv: _Interval = field(init=False, repr=False, compare=False)
    _l3_iv: _Interval = field(init=False, repr=False, compare=False)
    _gamma_iv: _Interval = field(init=False, repr=False, compare=False)
    _l1_hi: float = field(init=False, repr=False, compare=False)
    _l1_below_hi: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        link = self.link_length
        if isinstance(link, bool) or not isinstance(link, numbers.Real):
            raise ValueError(f"link_length must be a positive number [m], got {link!r}")
        link = float(link)
        if not (math.isfinite(link) and link > 0.0):
            raise ValueError(f"link_length must be positive and finite [m], got {link!r}")
        object.__setattr__(self, "link_length", link)
        # Largest float below which 1 - 3 (L1/L)^2 stays positive *as computed*.
        hi = link / _SQRT3
        while not _SQRT3 * (math.nextafter(hi, 0.0) / link) < 1.0:
            hi = math.nextafter(hi, 0.0)
        object.__setattr__(self, "_l1_hi", hi)
        object.__setattr__(self, "_l1_below_hi", math.nextafter(hi, 0.0))
        ends = "0 is the fully closed palm, L/sqrt(3) the flat, fully open one; both singular"
        object.__setattr__(self, "_l1_iv", _Interval("l1", 0.0, hi, "m", ends))
        object.__setattr__(
            self,
            "_l3_iv",
            _Interval("l3", 0.0, link, "m", "0 is the flat, fully open palm, L the closed one"),
        )
        object.__setattr__(
            self,
            "_gamma_iv",
            _Interval("gamma", OMEGA, math.pi, "rad", "the paper's admissible range"),
        )

    # --- workspace -----------------------------------------------------------------------

    @property
    def l1_range(self) -> tuple[float, float]:
        """Open interval of the input L1 [m]: (0, L/sqrt(3)) (Table II says (0, 70) mm)."""
        return (self._l1_iv.lo, self._l1_iv.hi)

    @property
    def l2_range(self) -> tuple[float, float]:
        """Open interval of L2 [m]: (0, 2 L/sqrt(3)) (Table II says (0, 140) mm)."""
        return (0.0, 2.0 * self.link_length / _SQRT3)

    @property
    def height_range(self) -> tuple[float, float]:
        """Open interval of the palm height L3 [m]: (0, L)."""
        return (self._l3_iv.lo, self._l3_iv.hi)

    @property
    def beta_range(self) -> tuple[float, float]:
        """Open interval of the M joint angle beta [rad] on the selected branch."""
        return (0.0, math.pi)

    @property
    def gamma_range(self) -> tuple[float, float]:
        """Open interval of the N joint angle gamma [rad] on the selected branch."""
        return (OMEGA, math.pi)

    def _l1(self, l1: object) -> FloatOrArray:
        return _coerce(l1, self._l1_iv)

    # --- forward and inverse ---------------------------------------------------------------

    def l2_from_l1(self, l1: ArrayLike) -> FloatOrArray:
        """Circumradius L2 [m] of the N triangle (Eq. 12, the ``+`` root, so L2 > L1)."""
        link = self.link_length
        if type(l1) is float and 0.0 < l1 < self._l1_hi:
            return _fk(l1 / link, math.sqrt)[0] * link
        v = self._l1(l1)
        if isinstance(v, float):
            return _fk(v / link, math.sqrt)[0] * link
        return _fk(v / link, np.sqrt)[0] * link

    def height_from_l1(self, l1: ArrayLike) -> FloatOrArray:
        """Palm height L3 [m] (Eq. 13 after Eq. 12): the forward solution."""
        link = self.link_length
        if type(l1) is float and 0.0 < l1 < self._l1_hi:
            return _fk(l1 / link, math.sqrt)[1] * link
        v = self._l1(l1)
        if isinstance(v, float):
            return _fk(v / link, math.sqrt)[1] * link
        return _fk(v / link, np.sqrt)[1] * link

    def l1_from_height(self, l3: ArrayLike) -> FloatOrArray:
        """Input L1 [m] that gives palm height ``l3`` [m]: the inverse solution, closed form.

        Exact to rounding over the whole open interval; no iteration.  The result is kept
        strictly inside :attr:`l1_range` (heights within an ulp of 0 round to its top).
        """
        link = self.link_length
        if type(l3) is float and 0.0 < l3 < link:
            l1 = _ik(l3, link)
            return l1 if l1 < self._l1_hi else self._l1_below_hi
        v = _coerce(l3, self._l3_iv)
        if isinstance(v, float):
            return self.l1_from_height(v)
        return self._ik_batch(v)

    def _ik_batch(self, l3: NDArray[np.float64]) -> NDArray[np.float64]:
        """Vectorised inverse, in place on as few temporaries as possible (it is benchmarked).

        Dimensional form of :func:`_ik`: ``L1 = (4L/3) sqrt(L - L3) / (sqrt(3L + L3) +
        sqrt(L/3 + L3))``.
        """
        link = self.link_length
        a = np.add(l3, 3.0 * link)
        np.sqrt(a, out=a)
        b = np.add(l3, _THIRD * link)
        np.sqrt(b, out=b)
        a += b
        np.subtract(link, l3, out=b)
        np.sqrt(b, out=b)
        b /= a
        b *= (4.0 / 3.0) * link
        np.minimum(b, self._l1_below_hi, out=b)
        return b

    def beta_gamma_from_l1(self, l1: ArrayLike) -> tuple[FloatOrArray, FloatOrArray]:
        """Joint angles (beta at the M joints, gamma at the N joints) [rad] (Eqs. 8 and 9).

        ``gamma = 2 acos(sqrt3 L1 / 2L)`` from Eq. 9; ``beta`` from Eq. 8's selected branch,
        written as ``tan(beta/2) = (1 - 4c^2) / (c (2 sqrt(1 - c^2) + sqrt3))`` with
        ``c = cos(gamma/2)``, which stays accurate as beta -> 0 (flat palm).
        """
        v = self._l1(l1)
        x = v / self.link_length
        if isinstance(v, float):
            return _beta_gamma(x, math.sqrt, math.atan2, math.acos)
        return _beta_gamma(x, np.sqrt, np.arctan2, np.arccos)

    def l1_from_gamma(self, gamma: ArrayLike) -> FloatOrArray:
        """L1 [m] for the N joint angle ``gamma`` in (2 pi/3, pi) (Eq. 9); for Fig. 7(b)."""
        v = _coerce(gamma, self._gamma_iv)
        scale = 2.0 * self.link_length / _SQRT3
        if isinstance(v, float):
            return min(scale * math.cos(0.5 * v), self._l1_below_hi)
        return np.minimum(scale * np.cos(0.5 * v), self._l1_below_hi)

    def l2_other_branch_from_l1(self, l1: ArrayLike) -> FloatOrArray:
        """The discarded root of Eq. 11: ``L2 = 2 L L1 (4L - s)/(4L^2 + 9 L1^2)`` < L1 [m].

        It is a genuine second assembly (the L1 <-> L2 mirror of the selected branch, with
        beta in (2 atan(4 sqrt3), pi) and gamma in (2 pi/3, pi)) that lies inside the
        paper's admissible box.  Only for figures and conformance tests.
        """
        v = self._l1(l1)
        sqrt: Callable[[Any], Any] = math.sqrt if isinstance(v, float) else np.sqrt
        x = v / self.link_length
        p = _SQRT3 * x
        s = sqrt(9.0 + 3.0 * (1.0 - p) * (1.0 + p))
        # 4 - s = (16 - s^2)/(4 + s) = (4 + 9 x^2)/(4 + s): no cancellation as x -> 0.
        return 2.0 * x / (4.0 + s) * self.link_length

    # --- differential kinematics ---------------------------------------------------------------

    def jacobian(self, l1: ArrayLike) -> FloatOrArray:
        """J = dL3/dL1 (Eq. 17), dimensionless, in a form well conditioned at both ends.

        J -> 0 as L1 -> 0 (closed: the output is locked to first order) and J -> -sqrt(3)
        as L1 -> L/sqrt(3) (flat), where Eq. 17 as printed is 0/0.
        """
        link = self.link_length
        if type(l1) is float and 0.0 < l1 < self._l1_hi:
            x = l1 / link
            x2, y = _fk(x, math.sqrt)
            return _jac(x, x2, y, math.sqrt)
        v = self._l1(l1)
        sqrt: Callable[[Any], Any] = math.sqrt if isinstance(v, float) else np.sqrt
        x = v / link
        x2, y = _fk(x, sqrt)
        return _jac(x, x2, y, sqrt)

    def jacobian_paper_eq17(self, l1: ArrayLike) -> FloatOrArray:
        """Eq. 17 exactly as printed (N1/D1 with S1, S2), for Fig. 8(a) and conformance.

        Correct, but it cancels catastrophically as the palm goes flat: about 1e-4 relative
        error at L1 = (1 - 1e-6) L/sqrt(3), off by orders of magnitude at (1 - 1e-10), and NaN
        once S2 rounds to 0 (about 1 - 1e-14).
        """
        v = self._l1(l1)
        link = self.link_length
        l1a = np.asarray(v, dtype=np.float64)
        x2, y = _fk(l1a / link, np.sqrt)
        l2, l3 = x2 * link, y * link
        ll = link * link
        with np.errstate(divide="ignore", invalid="ignore"):
            s1 = np.sqrt(1.0 - 3.0 * l1a**2 / (4.0 * ll))
            s2 = np.sqrt(1.0 - 3.0 * l2**2 / (4.0 * ll))
            n1 = (
                90 * l1a * l2**2
                - 24 * ll * l1a
                + 48 * ll * l2 * s1 * s2
                - 36 * l1a**2 * l2 * s2 / s1
            )
            d1 = (
                90 * l2 * l1a**2
                - 24 * ll * l2
                + 48 * ll * l1a * s1 * s2
                - 36 * l2**2 * l1a * s1 / s2
            )
            j = (-2 * l1a + l2) / (2 * l3) - (-2 * l2 + l1a) / (2 * l3) * n1 / d1
        return float(j) if isinstance(v, float) else j

    def output_stiffness(self, l1: ArrayLike, input_stiffness: ArrayLike) -> FloatOrArray:
        """K_L3 = K_L1 / J^2 (Eq. 18) [N/m] for input stiffness ``K_L1`` [N/m] (> 0).

        Grows like 1/L1^2 towards the closed palm and is ``inf`` where J^2 underflows
        (L1 below ~1e-150 m); tends to K_L1 / 3 at the flat palm.
        """
        j = self.jacobian(l1)
        k = _coerce_positive(input_stiffness, "input_stiffness")
        if isinstance(j, float) and isinstance(k, float):
            jj = j * j
            return k / jj if jj > 0.0 else math.inf
        with np.errstate(divide="ignore"):
            return np.asarray(k) / np.square(j)

    # --- geometry and screws ----------------------------------------------------------------

    def _state(self, l1: object) -> tuple[FloatOrArray, Any, Any, Any, Callable[[Any], Any]]:
        """(validated L1, L1/L, L2/L, L3/L, sqrt to use), shared by the geometric methods."""
        v = self._l1(l1)
        sqrt: Callable[[Any], Any] = math.sqrt if isinstance(v, float) else np.sqrt
        x = v / self.link_length
        x2, y = _fk(x, sqrt)
        return v, x, x2, y, sqrt

    def joint_positions(self, l1: ArrayLike) -> NDArray[np.float64]:
        """Joint centres M1, M2, M3, N1, N2, N3 [m] in frame O_m, shape (..., 6, 3)."""
        _, x, x2, y, _ = self._state(l1)
        return _positions(x, x2, y, self.link_length)

    def screw_system(self, l1: ArrayLike) -> NDArray[np.float64]:
        """Unit joint screws [s; r x s] of M1, M2, M3, N1, N2, N3 in O_m (Eq. 22), (..., 6, 6).

        Directions follow Eq. 22's orientation: the M axes point outwards and down, the N
        axes inwards and up.  Each axis is normal to its two links (the links are the common
        normals).  Written with the slope ``(L2/2 - L1)/L3`` of the M axes, so the screws
        have finite limits at both singular ends where Eq. 22's m1 -> 0 (0/0).
        """
        _, x, x2, y, sqrt = self._state(l1)
        qm = np.asarray(_qm(x, x2, y, sqrt), dtype=np.float64)
        x, x2, y = (np.asarray(a, dtype=np.float64) for a in (x, x2, y))
        hn = x2 - 0.5 * x
        nm = np.sqrt(1.0 + qm * qm)
        nn = np.sqrt(y * y + hn * hn)
        pts = _positions(x, x2, y, self.link_length)
        dirs = np.empty_like(pts)
        # M axes: radial outward component 1/nm, vertical -qm/nm; N axes: radially inward.
        dirs[..., :3, :2] = (1.0 / nm)[..., None, None] * _M_DIRS
        dirs[..., :3, 2] = (-qm / nm)[..., None]
        dirs[..., 3:, :2] = (y / nn)[..., None, None] * _M_DIRS
        dirs[..., 3:, 2] = (hn / nn)[..., None]
        return np.concatenate([dirs, np.cross(pts, dirs)], axis=-1)

    def transmission_indices(
        self, l1: ArrayLike
    ) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
        """(zeta, sigma, kappa) of branch M1N2 (Eqs. 19-20), each in [0, 1].

        Adopted definitions (the paper defers the denominators to a reference):

        * transmission wrench S_T: the unit pure force along link M1 -> N2 (it meets the axes
          of M1 and N2, so it is reciprocal to both joints of the branch);
        * input twist S_I = (0; x): the radial slide of M1 (the paper's "(L1 0 0; 0 0 0)"
          read as a linear velocity); output twist S_O = (0; z): the palm rising;
        * |S_T o S|_max = |f| |v| = 1 for a pure force against a pure translation.

        So zeta = |x . u| = (L2/2 - L1)/L and sigma = |z . u| = L3/L with u the link's unit
        vector, and kappa = min(zeta, sigma).  zeta -> 0 at both ends (closed: links
        vertical; flat: link M1N2 perpendicular to the rail), sigma -> 0 at the flat end.
        """
        v, x, x2, y, sqrt = self._state(l1)
        zeta = y * _qm(x, x2, y, sqrt)
        if isinstance(v, float):
            return zeta, y, min(zeta, y)
        return zeta, y, np.minimum(zeta, y)
