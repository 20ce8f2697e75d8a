"""Explicit Runge–Kutta methods as data; stability and accuracy regions; step advice.

This module implements paper 2 (Nei, CIAM 2022: "Features of modelling GTE
controllers on digital computers"; docs: "The source papers"):

* the integration methods of the paper's table (Euler, RK2 = modified Euler,
  its trapezoid variant Heun, classic RK4, Kutta–Merson) as validated
  :class:`ButcherTableau` objects in the registry :data:`METHODS`;
* **one** generic explicit stepper, :func:`explicit_step`, that works on numpy
  arrays and on CasADi ``SX``/``MX`` expressions alike (the simulation and
  code-generation modules use it);
* the stability function ``R(z)``, the *distorted* eigenvalue
  ``h·λ_D = ln R(hλ)``, and the paper's stability and accuracy regions in the
  ``hλ`` plane (optionally the equal-cost plane ``hλ/N_f``);
* :func:`step_advice`: the largest stable and accurate fixed step for a set of
  Jacobian eigenvalues, :func:`stiffness` and :func:`rounding_limit`.

Conventions
-----------
``z`` always denotes ``hλ`` (or ``hλ/w`` in a cost-normalised plane, where the
method is evaluated at ``z = w·u``).  The regions are symmetric about the real
axis because every tableau has real coefficients.

Accuracy criteria (paper 2, "Accuracy region"), with ``w = ln R(z) = hλ_D``:

* *real* ``z`` (``Im z == 0`` exactly): time constant ``T = -1/λ`` against the
  distorted ``T_D = -1/Re λ_D``; accurate iff ``|T_D/T - 1| <= tol`` **and**
  ``R(z) > 0`` (a sign-alternating discrete solution is never accurate);
* *complex* ``z``: natural frequency ``|λ_D|`` within ``tol`` (relative) of
  ``|λ|`` and damping ratio ``ζ_D = -Re λ_D/|λ_D|`` within ``damping_tol``
  (absolute) of ``ζ = -Re λ/|λ|``, **and** ``λ_D`` on the same side of the
  real axis as ``λ`` (a discrete mode that turns the other way has the right
  frequency in each component but the phase between components reversed).

``z = 0`` is accurate and (marginally) stable.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple, Optional, Tuple

import numpy as np

from .errors import SpecError
from .errors import check_int

__all__ = [
    "ButcherTableau",
    "METHODS",
    "method",
    "method_names",
    "runge_kutta_names",
    "explicit_step",
    "StepResult",
    "stability_region",
    "accuracy_region",
    "boundary_along_ray",
    "intervals_along_ray",
    "StepAdvice",
    "StepCheck",
    "step_advice",
    "stiffness",
    "rounding_limit",
    "methods_table",
    "ORDER_CONDITIONS",
    "ROUNDING_ERROR",
]

_EPS = np.finfo(float).eps

#: Relative rounding error δ the paper uses for single and double precision.
ROUNDING_ERROR = {"single": 1e-6, "double": 1e-15}


# --------------------------------------------------------------------------
# order conditions (rooted trees up to order 4)
# --------------------------------------------------------------------------

def _oc(order, label, fun, value):
    return (order, label, fun, value)


#: The order conditions for all rooted trees up to order 4, as
#: ``(order, label, f(A, b, c) -> float, exact value)``.
ORDER_CONDITIONS = (
    _oc(1, "b·1 = 1", lambda A, b, c: b.sum(), 1.0),
    _oc(2, "b·c = 1/2", lambda A, b, c: b @ c, 1.0 / 2.0),
    _oc(3, "b·c² = 1/3", lambda A, b, c: b @ c**2, 1.0 / 3.0),
    _oc(3, "b·Ac = 1/6", lambda A, b, c: b @ (A @ c), 1.0 / 6.0),
    _oc(4, "b·c³ = 1/4", lambda A, b, c: b @ c**3, 1.0 / 4.0),
    _oc(4, "b·(c∘Ac) = 1/8", lambda A, b, c: b @ (c * (A @ c)), 1.0 / 8.0),
    _oc(4, "b·Ac² = 1/12", lambda A, b, c: b @ (A @ c**2), 1.0 / 12.0),
    _oc(4, "b·A²c = 1/24", lambda A, b, c: b @ (A @ (A @ c)), 1.0 / 24.0),
)
_MAX_CHECKED_ORDER = 4
_COND_TOL = 1e-12


def _frozen_array(values, what, name, ndim):
    try:
        arr = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"tableau {name!r}: `{what}` must be numeric ({exc})") from None
    if arr.ndim != ndim:
        raise SpecError(
            f"tableau {name!r}: `{what}` must be {ndim}-dimensional; got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"tableau {name!r}: all entries of `{what}` must be finite")
    arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------------
# the tableau type
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ButcherTableau:
    """An explicit Runge–Kutta method as data, validated when built.

    Parameters
    ----------
    name : str
        Registry name (lower case by convention).
    A : array_like, shape (s, s)
        Stage coefficients; must be strictly lower triangular (explicit).
    b : array_like, shape (s,)
        Weights of the advancing solution.
    c : array_like, shape (s,), optional
        Nodes; default ``A @ 1``.  When given, the row sums of ``A`` must equal it.
    order : int, optional
        Stated order.  Default: the achieved order (derived from the order
        conditions, at most 4).  A stated order above the achieved one, or
        above 4 (not verifiable here), is rejected.
    b_hat : array_like, shape (s,), optional
        Weights of an embedded lower-order solution.
    error_weights : array_like, shape (s,), optional
        ``e`` with local error estimate ``E = h·Σ e_i F_i`` (``e = b - b_hat``).
        Either of ``b_hat`` / ``error_weights`` determines the other; both
        given must agree.
    description : str
        One line for tables and plots.
    cost_weight : float, optional
        The paper's cost weight for the equal-cost comparison; default the
        number of stages ``N_f``.
    operations, memory : str
        The paper's table entries (operation count ``N_y``, memory) as quoted.
    label : str
        Display name for plots and tables; default ``name``.

    Raises
    ------
    SpecError
        If the tableau is malformed: shapes, non-finite entries, row sums of
        ``A`` not equal to ``c``, entries on or above the diagonal, the order
        conditions of the stated order violated, or an inconsistent embedded
        estimate.  The message names the tableau and the failing condition.

    Examples
    --------
    >>> from lpre_sym.methods import ButcherTableau
    >>> mid = ButcherTableau("mid", A=[[0, 0], [0.5, 0]], b=[0, 1])
    >>> mid.order, mid.stages, mid.stability_polynomial.tolist()
    (2, 2, [1.0, 1.0, 0.5])
    """

    name: str
    A: Any
    b: Any
    c: Any = None
    order: Optional[int] = None
    b_hat: Any = None
    error_weights: Any = None
    description: str = ""
    cost_weight: Optional[float] = None
    operations: str = ""
    memory: str = ""
    label: str = ""
    _poly: Any = field(default=None, init=False, repr=False)
    _roots: Any = field(default=None, init=False, repr=False)
    _achieved: int = field(default=0, init=False, repr=False)

    # ---- validation -----------------------------------------------------
    def __post_init__(self):
        name = self.name
        if not isinstance(name, str) or not name:
            raise SpecError("a tableau needs a non-empty string `name`")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        b = _frozen_array(self.b, "b", name, 1)
        s = b.size
        if s == 0:
            raise SpecError(f"tableau {name!r}: `b` is empty; a method needs at least one stage")
        A = _frozen_array(self.A, "A", name, 2)
        if A.shape != (s, s):
            raise SpecError(
                f"tableau {name!r}: `A` has the wrong shape; expected {(s, s)} "
                f"(from len(b) = {s}) instead of {A.shape}"
            )
        upper = np.triu(A)
        if np.any(upper != 0.0):
            i, j = map(int, np.argwhere(upper != 0.0)[0])
            raise SpecError(
                f"tableau {name!r} is not explicit: A[{i}][{j}] = {A[i, j]:g} lies on or above "
                "the diagonal (only explicit methods, strictly lower-triangular A, are supported)"
            )
        rows = A.sum(axis=1)
        if self.c is None:
            c = rows.copy()
            c.setflags(write=False)
        else:
            c = _frozen_array(self.c, "c", name, 1)
            if c.size != s:
                raise SpecError(
                    f"tableau {name!r}: `c` has {c.size} entries; expected {s} (len(b))"
                )
            bad = np.flatnonzero(np.abs(rows - c) > _COND_TOL * max(1.0, np.abs(c).max()))
            if bad.size:
                i = int(bad[0])
                raise SpecError(
                    f"tableau {name!r}: row sum of A in row {i} is {rows[i]:.15g} but "
                    f"c[{i}] = {c[i]:.15g}; every row of A must sum to its node c"
                )
        set_("A", A)
        set_("b", b)
        set_("c", c)

        achieved = 0
        first_fail = None
        for p in range(1, _MAX_CHECKED_ORDER + 1):
            fails = [
                (label, float(f(A, b, c)), v)
                for (o, label, f, v) in ORDER_CONDITIONS
                if o == p and abs(f(A, b, c) - v) > _COND_TOL * max(1.0, np.abs(b).sum())
            ]
            if fails:
                first_fail = (p, fails[0])
                break
            achieved = p
        set_("_achieved", achieved)
        if achieved < 1:
            (_, (label, got, want)) = first_fail
            raise SpecError(
                f"tableau {name!r} is not consistent: {label} fails (b·1 = {got:.15g})"
            )
        order = self.order
        if order is None:
            order = achieved
        else:
            if isinstance(order, bool) or not isinstance(order, numbers.Integral) or order < 1:
                raise SpecError(f"tableau {name!r}: `order` must be a positive integer; got {order!r}")
            order = int(order)
            if order > _MAX_CHECKED_ORDER:
                raise SpecError(
                    f"tableau {name!r}: stated order {order} cannot be verified "
                    f"(order conditions are checked up to order {_MAX_CHECKED_ORDER})"
                )
            if order > achieved:
                (p, (label, got, want)) = first_fail
                raise SpecError(
                    f"tableau {name!r}: stated order {order} but the order-{p} condition "
                    f"{label} fails (got {got:.15g}, expected {want:.15g}); achieved order "
                    f"is {achieved}"
                )
        set_("order", order)

        b_hat, err = self.b_hat, self.error_weights
        if b_hat is not None:
            b_hat = _frozen_array(b_hat, "b_hat", name, 1)
            if b_hat.size != s:
                raise SpecError(f"tableau {name!r}: `b_hat` has {b_hat.size} entries; expected {s}")
        if err is not None:
            err = _frozen_array(err, "error_weights", name, 1)
            if err.size != s:
                raise SpecError(
                    f"tableau {name!r}: `error_weights` has {err.size} entries; expected {s}"
                )
        if b_hat is not None and err is not None:
            if np.any(np.abs((b - b_hat) - err) > _COND_TOL):
                raise SpecError(
                    f"tableau {name!r}: `error_weights` must equal b - b_hat; "
                    f"got {err.tolist()} against {(b - b_hat).tolist()}"
                )
        elif b_hat is not None:
            err = b - b_hat
            err.setflags(write=False)
        elif err is not None:
            b_hat = b - err
            b_hat.setflags(write=False)
        if err is not None and abs(err.sum()) > _COND_TOL:
            raise SpecError(
                f"tableau {name!r}: the error weights must sum to 0 (the embedded solution "
                f"must be consistent); they sum to {err.sum():.3g}"
            )
        set_("b_hat", b_hat)
        set_("error_weights", err)

        cw = self.cost_weight
        if cw is None:
            cw = float(s)
        else:
            try:
                cw = float(cw)
            except (TypeError, ValueError):
                raise SpecError(f"tableau {name!r}: `cost_weight` must be a number; got {cw!r}") from None
            if not (math.isfinite(cw) and cw > 0):
                raise SpecError(f"tableau {name!r}: `cost_weight` must be positive and finite; got {cw!r}")
        set_("cost_weight", cw)
        if not self.label:
            set_("label", name)

        # stability polynomial: R(z) = 1 + Σ_k (b^T A^{k-1} 1) z^k
        coeffs = [1.0]
        v = np.ones(s)
        for _ in range(s):
            coeffs.append(float(b @ v))
            v = A @ v
        coeffs = np.array(coeffs)
        while coeffs.size > 2 and coeffs[-1] == 0.0:
            coeffs = coeffs[:-1]
        coeffs.setflags(write=False)
        set_("_poly", coeffs)
        roots = np.roots(coeffs[::-1]).astype(complex)
        roots.setflags(write=False)
        set_("_roots", roots)

    # ---- derived properties ---------------------------------------------
    @property
    def stages(self) -> int:
        """Number of right-hand-side evaluations per step, ``N_f``."""
        return int(self.b.size)

    @property
    def achieved_order(self) -> int:
        """The order the coefficients satisfy (checked up to 4)."""
        return self._achieved

    @property
    def has_error_estimate(self) -> bool:
        """True iff the tableau carries an embedded error estimate."""
        return self.error_weights is not None

    @property
    def stability_polynomial(self) -> np.ndarray:
        """Ascending coefficients of ``R(z)``: ``[1, b·1, b·A1, b·A²1, …]``.

        Trailing exact zeros are dropped (the degree is at most ``N_f``).
        """
        return self._poly

    @property
    def stability_zeros(self) -> np.ndarray:
        """The zeros of ``R(z)`` (complex)."""
        return self._roots

    def order_residuals(self):
        """Residuals of the order conditions up to order 4.

        Returns
        -------
        list of (order, label, value, expected)

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> [round(v, 12) for (_, _, v, _) in method("rk4").order_residuals()][:2]
        [1.0, 0.5]
        """
        return [(o, label, float(f(self.A, self.b, self.c)), v)
                for (o, label, f, v) in ORDER_CONDITIONS]

    def cost(self, weight="stages") -> float:
        """Normalisation weight for equal-cost comparisons (paper 2, Fig. 3).

        Parameters
        ----------
        weight : {"stages", "paper"} or float
            ``"stages"``: the plain ``N_f``; ``"paper"``: the paper's cost
            weight including the method's own overhead (1 Euler, 2 RK2/Heun,
            5 RK4, 6 Merson); a positive float is returned as given.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> method("rk4").cost(), method("rk4").cost("paper")
        (4.0, 5.0)
        """
        return _weight(self, weight)

    # ---- stability function and distortion ------------------------------
    def stability(self, z):
        """The stability function ``R(z)``, vectorised over (complex) arrays.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> complex(method("euler").stability(-2.0 + 0j))
        (-1+0j)
        """
        return np.polynomial.polynomial.polyval(np.asarray(z), self._poly)

    def _stability_excess(self, z):
        """``(|R(z)|² - 1, Σ_n |p_n| |z|^n)``: the first as ``Σ_n p_n(θ) |z|^n``, ``z = |z| e^{iθ}``.

        ``p_n(θ) = Σ_{j+k=n} a_j a_k cos((j-k)θ)``; the cancellations between
        equal powers of ``|z|`` happen in the coefficients, where rounding-level
        values are set to zero.  So the sign near the origin is right: Euler
        and RK2 on the imaginary axis are unstable for every ``h > 0``, RK4 is
        stable there up to ``2√2``.
        """
        z = np.asarray(z, dtype=complex)
        r = np.abs(z)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(r > 0, z / np.where(r > 0, r, 1.0), 1.0)
        a = self._poly
        deg = a.size - 1
        # Re(d^m) for m = 0..deg, built by repeated multiplication (exact for ±1, ±i)
        powers = [np.ones_like(d)]
        for _ in range(deg):
            powers.append(powers[-1] * d)
        cosm = [p.real for p in powers]
        total = np.zeros(r.shape)
        size = np.zeros(r.shape)
        for n in range(1, 2 * deg + 1):
            pn = np.zeros(r.shape)
            scale = 0.0
            for j in range(max(0, n - deg), min(n, deg) + 1):
                k = n - j
                pn = pn + (a[j] * a[k]) * cosm[abs(j - k)]
                scale += abs(a[j] * a[k])
            pn = np.where(np.abs(pn) <= 16.0 * _EPS * scale, 0.0, pn)
            total = total + pn * r**n
            size = size + np.abs(pn) * r**n
        return total, size

    def stable(self, z):
        """Boolean mask ``|R(z)| <= 1`` (the closed stability region).

        ``|R|² - 1`` is evaluated as a polynomial in ``|z|`` whose coefficients
        depend on the direction of ``z`` (see the source), so that points near
        the origin are classified correctly: Euler and RK2 on the imaginary
        axis are unstable for every ``h > 0``.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> bool(method("euler").stable(-2.0)), bool(method("euler").stable(0.5j))
        (True, False)
        """
        excess, size = self._stability_excess(z)
        return excess <= 16.0 * _EPS * size  # points on the boundary count as inside

    def distorted(self, hlam):
        """The distorted eigenvalue times h: ``h·λ_D = ln R(hλ)``.

        The branch of the logarithm is the one continuous along the ray from
        0 to ``hλ`` (``ln R(0) = 0``): with ``R(z) = Π_k (1 - z/r_k)`` over its
        zeros ``r_k``, ``ln R(z) = Σ_k Log(1 - z/r_k)`` with principal logs,
        which is exactly that continuous branch because each ``1 - t z/r_k``
        moves on a straight line from 1.  When the ray passes exactly through
        a zero of ``R`` (e.g. Euler on the real axis beyond -1) the branch is
        taken as the limit from the upper half-plane for zeros on the negative
        real axis: each such zero contributes ``+iπ``; so Euler at ``hλ = -2``
        gives ``iπ`` (the paper's eq. (15)).  At a zero of ``R`` itself the
        real part is ``-inf``.

        Parameters
        ----------
        hlam : complex or array_like

        Returns
        -------
        complex or ndarray of complex

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> w = method("euler").distorted(-2.0)
        >>> abs(w.real) < 1e-15, round(w.imag, 12)
        (True, 3.14159265359)
        """
        z = np.asarray(hlam, dtype=complex)
        out = np.zeros(z.shape, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            for r in self._roots:
                u = -z / r
                a, bb = u.real, u.imag + 0.0  # +0.0 turns -0.0 into +0.0: limit from above
                re = 0.5 * np.log1p(2.0 * a + a * a + bb * bb)
                im = np.arctan2(bb, 1.0 + a)
                out = out + (re + 1j * im)
        if out.ndim == 0:
            return complex(out)
        return out

    def accuracy_margin(self, z, tol=0.10, damping_tol=0.01):
        """Normalised distortion: ``<= 1`` inside the accuracy region.

        Real ``z``: ``|T_D/T - 1| / tol`` (``inf`` where ``R(z) <= 0``);
        complex ``z``: ``max(|ω_D/ω - 1| / tol, |ζ_D - ζ| / damping_tol)``.
        A smooth function for contour plots; see the module docstring.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> float(method("euler").accuracy_margin(-0.1)) < 1 < float(method("euler").accuracy_margin(-0.3))
        True
        """
        z = np.asarray(z, dtype=complex)
        with np.errstate(invalid="ignore"):
            positive = np.asarray(self.stability(z.real)).real > 0
        return _accuracy_margin(z, self.distorted(z), positive, tol, damping_tol)

    def accurate(self, z, tol=0.10, damping_tol=0.01):
        """Boolean mask of the accuracy region (paper 2's criteria).

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> bool(method("euler").accurate(-0.15)), bool(method("euler").accurate(-0.25))
        (True, False)
        """
        return np.asarray(self.accuracy_margin(z, tol, damping_tol)) <= 1.0

    def __repr__(self):
        emb = ", embedded error estimate" if self.has_error_estimate else ""
        return (f"ButcherTableau({self.name!r}, order={self.order}, stages={self.stages}, "
                f"cost_weight={self.cost_weight:g}{emb})")


def _accuracy_margin(z, w, positive, tol, damping_tol):
    """Paper 2's accuracy criteria for the points ``z`` with distorted ``w = h·λ_D``; ``positive``
    marks the real points whose discrete solution does not alternate in sign."""
    tol, damping_tol = _check_tols(tol, damping_tol)
    z = np.asarray(z, dtype=complex)
    w = np.asarray(w, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        absz = np.abs(z)
        absw = np.abs(w)
        # complex points
        e1 = np.abs(absw / absz - 1.0) / tol
        e2 = np.abs((-w.real / absw) - (-z.real / absz)) / damping_tol
        cplx = np.where(w.imag * z.imag > 0, np.maximum(e1, e2), np.inf)
        # real points
        ratio = z.real / w.real
        real = np.where(positive, np.abs(ratio - 1.0) / tol, np.inf)
    out = np.where(z.imag == 0, real, cplx)
    out = np.where(np.isfinite(out), out, np.inf)
    out = np.where(absz == 0, 0.0, out)
    if out.ndim == 0:
        return float(out)
    return out


# --------------------------------------------------------------------------
# the registry
# --------------------------------------------------------------------------

def _build_registry():
    t = 1.0 / 3.0
    tabs = [
        ButcherTableau(
            "euler", A=[[0.0]], b=[1.0], order=1, cost_weight=1,
            description="explicit Euler: y+ = y + h f(y, t)",
            operations="2", memory="2n", label="Euler",
        ),
        ButcherTableau(
            "rk2", A=[[0, 0], [0.5, 0]], b=[0, 1], order=2, cost_weight=2,
            description="RK2, modified Euler (explicit midpoint): F2 = f(y + h F1/2, t + h/2)",
            operations="5…6", memory="(2+3)n", label="RK2",
        ),
        ButcherTableau(
            "heun", A=[[0, 0], [1, 0]], b=[0.5, 0.5], order=2, cost_weight=2,
            description="RK2, trapezoid variant (Heun): F2 = f(y + h F1, t + h)",
            operations="5…6", memory="(2+3)n", label="Heun",
        ),
        ButcherTableau(
            "rk4",
            A=[[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
            b=[1 / 6, 1 / 3, 1 / 3, 1 / 6], order=4, cost_weight=5,
            description="classic RK4: y+ = y + h (F1 + 2F2 + 2F3 + F4)/6",
            operations="15…30", memory="(3+7)n", label="RK4",
        ),
        ButcherTableau(
            "merson",
            A=[[0, 0, 0, 0, 0],
               [t, 0, 0, 0, 0],
               [1 / 6, 1 / 6, 0, 0, 0],
               [1 / 8, 0, 3 / 8, 0, 0],
               [1 / 2, 0, -3 / 2, 2, 0]],
            b=[1 / 6, 0, 0, 2 / 3, 1 / 6],
            c=[0, t, t, 0.5, 1],
            error_weights=[2 / 30, 0, -9 / 30, 8 / 30, -1 / 30],
            order=4, cost_weight=6,
            description="Kutta–Merson, 5 stages, error estimate E = h(2F1 - 9F3 + 8F4 - F5)/30",
            operations="18…42", memory="(4+7)n", label="Merson",
        ),
        ButcherTableau(
            "bs32",
            A=[[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.75, 0, 0], [2 / 9, 1 / 3, 4 / 9, 0]],
            b=[2 / 9, 1 / 3, 4 / 9, 0],
            b_hat=[7 / 24, 1 / 4, 1 / 3, 1 / 8],
            order=3,
            description="Bogacki–Shampine 3(2), FSAL (F4 = f at the new point); error from the embedded "
                        "2nd-order solution; continuous extension: cubic Hermite on (y, F1, y+, F4)",
            label="BS3(2)",
        ),
    ]
    return {tab.name: tab for tab in tabs}


#: The registry of methods by name (``euler``, ``rk2``, ``heun``, ``rk4``, ``merson``, ``bs32``).
METHODS = _build_registry()
_PAPER_ROWS = ("euler", "rk2", "rk4", "merson")


def runge_kutta_names():
    """The registered Runge–Kutta (one-step, explicit) method names.

    Examples
    --------
    >>> from lpre_sym.methods import runge_kutta_names
    >>> runge_kutta_names()
    ('euler', 'rk2', 'heun', 'rk4', 'merson', 'bs32', 'rk2-pc')
    """
    return tuple(n for n, m in METHODS.items() if isinstance(m, ButcherTableau))


def method_names():
    """The registered method names, in registry order.

    Examples
    --------
    >>> from lpre_sym.methods import method_names
    >>> method_names()[:5]
    ('euler', 'rk2', 'heun', 'rk4', 'merson')
    """
    return tuple(METHODS)


def method(name):
    """Return a registered method (case-insensitive), or pass a tableau through.

    Parameters
    ----------
    name : str or ButcherTableau

    Raises
    ------
    SpecError
        Unknown name; the message repeats it and lists the valid names.

    Examples
    --------
    >>> import lpre_sym.methods as lm
    >>> lm.method("RK4").stages
    4
    """
    if isinstance(name, (ButcherTableau, LinearMultistep)):
        return name
    if not isinstance(name, str):
        raise SpecError(
            f"method must be a name, a ButcherTableau or a LinearMultistep; got {type(name).__name__} "
            f"(valid names: {', '.join(METHODS)})"
        )
    key = name.strip().lower()
    try:
        return METHODS[key]
    except KeyError:
        raise SpecError(
            f"unknown integration method {name!r}; valid names: {', '.join(METHODS)}"
        ) from None


_lookup = method


# --------------------------------------------------------------------------
# option checks
# --------------------------------------------------------------------------

def _positive(value, what):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SpecError(f"`{what}` must be a number; got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise SpecError(f"`{what}` must be positive and finite; got {value!r}")
    return v


def _check_tols(tol, damping_tol):
    return _positive(tol, "tol"), _positive(damping_tol, "damping_tol")


def _weight(tab, normalize):
    """Cost weight w of the plane hλ/w; None -> 1."""
    if normalize is None:
        return 1.0
    if isinstance(normalize, str):
        key = normalize.lower()
        if key == "stages":
            return float(tab.stages)
        if key == "paper":
            return float(tab.cost_weight)
        raise SpecError(
            f"unknown normalisation {normalize!r}; use None, 'stages', 'paper' or a positive number"
        )
    if isinstance(normalize, bool):
        raise SpecError(
            f"unknown normalisation {normalize!r}; use None, 'stages', 'paper' or a positive number"
        )
    return _positive(normalize, "normalize")


def _check_kind(kind):
    if kind not in ("stability", "accuracy"):
        raise SpecError(f"unknown region kind {kind!r}; use 'stability' or 'accuracy'")
    return kind


# --------------------------------------------------------------------------
# the one explicit stepper
# --------------------------------------------------------------------------

class StepResult(NamedTuple):
    """What :func:`explicit_step` returns with ``return_stages=True``."""

    x_next: Any
    stages: Tuple[Any, ...]
    error: Any  # h·Σ e_i F_i, or None without an embedded estimate


def explicit_step(tableau, rhs: Callable, t, x, h, *, return_stages=False):
    """One step of an explicit Runge–Kutta method, numerically or symbolically.

    Only arithmetic is used (``+``, ``*`` with Python floats), so ``x``, ``t``
    and ``h`` may be numpy arrays/floats or CasADi ``SX``/``MX`` expressions;
    zero tableau entries are skipped, which keeps symbolic graphs small.

    Parameters
    ----------
    tableau : ButcherTableau or str
    rhs : callable
        ``rhs(t, x)`` returning ``dx/dt`` of the same shape/type as ``x``.
    t, x, h
        Time, state and step.
    return_stages : bool, keyword-only
        Also return the stage derivatives ``F_i`` and, for tableaux with an
        embedded estimate (Merson), the local error estimate
        ``E = h·Σ e_i F_i`` (``None`` otherwise).

    Returns
    -------
    x_next, or StepResult(x_next, stages, error)

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym.methods import explicit_step
    >>> float(explicit_step("euler", lambda t, x: -x, 0.0, np.array(1.0), 0.1))
    0.9
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> x1 = explicit_step("rk2", lambda t, x: -x, 0, x, 0.5)   # SX expression
    >>> float(ca.Function("f", [x], [x1])(1.0))                  # R(-0.5)
    0.625
    """
    tab = method(tableau)
    if not isinstance(tab, ButcherTableau):
        raise SpecError(f"explicit_step takes a Runge–Kutta method; {tab.name!r} is a multistep method "
                        "(lpre_sym.simulate runs it with its starting procedure)")
    if isinstance(x, (list, tuple)):
        x = np.asarray(x, dtype=float)
    A, b, c = tab.A, tab.b, tab.c
    stages = []
    for i in range(tab.stages):
        xi = x
        for j in range(i):
            aij = float(A[i, j])
            if aij != 0.0:
                xi = xi + (aij * h) * stages[j]
        ci = float(c[i])
        ti = t if ci == 0.0 else t + ci * h
        stages.append(rhs(ti, xi))
    x_next = x + h * _combine(b, stages)
    if not return_stages:
        return x_next
    err = None
    if tab.error_weights is not None:
        err = h * _combine(tab.error_weights, stages)
    return StepResult(x_next, tuple(stages), err)


def _combine(weights, stages):
    acc = None
    for wi, fi in zip(weights, stages):
        wi = float(wi)
        if wi == 0.0:
            continue
        term = fi if wi == 1.0 else wi * fi
        acc = term if acc is None else acc + term
    return 0.0 * stages[0] if acc is None else acc


# --------------------------------------------------------------------------
# regions on grids
# --------------------------------------------------------------------------

def _grid(re, im):
    re = np.asarray(re, dtype=float)
    im = np.asarray(im, dtype=float)
    if re.ndim == 1 and im.ndim == 1:
        RE, IM = np.meshgrid(re, im)
    else:
        RE, IM = np.broadcast_arrays(re, im)
    return RE + 1j * IM


def stability_region(method, re, im, *, normalize=None):
    """Boolean grid of the stability region ``|R(z)| <= 1``.

    Parameters
    ----------
    method : str or ButcherTableau
    re, im : array_like
        1-D axes (a ``(len(im), len(re))`` meshgrid is built, rows = imaginary
        part, as ``matplotlib.contour`` expects) or broadcastable arrays of
        points.
    normalize : None, "stages", "paper" or float, keyword-only
        Interpret the plane as ``hλ/w`` (``w = N_f``, the paper's cost weight,
        or the float): the method is evaluated at ``z = w·(re + i·im)``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym.methods import stability_region
    >>> m = stability_region("euler", np.array([-1.5, 0.5]), np.array([0.0]))
    >>> m.tolist()
    [[True, False]]
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    return tab.stable(w * _grid(re, im))


def accuracy_region(method, re, im, tol=0.10, damping_tol=0.01, *, normalize=None):
    """Boolean grid of the accuracy region (paper 2's criteria).

    Real points (``im == 0``): ``|T_D/T - 1| <= tol`` and ``R > 0``; complex
    points: natural frequency within ``tol`` (relative) and damping ratio
    within ``damping_tol`` (absolute).  Grid and ``normalize`` as in
    :func:`stability_region`.

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym.methods import accuracy_region
    >>> accuracy_region("euler", np.array([-0.3, -0.1]), np.array([0.0])).tolist()
    [[False, True]]
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    return tab.accurate(w * _grid(re, im), tol, damping_tol)


# --------------------------------------------------------------------------
# rays
# --------------------------------------------------------------------------

def _default_rmax(tab):
    """A radius beyond which |R(z)| > 1 (Cauchy bound for R(z) = e^{iφ})."""
    if hasattr(tab, "scan_radius"):  # multistep methods: the boundary locus
        return tab.scan_radius()
    a = np.abs(tab.stability_polynomial)
    lead = a[-1]
    lower = a[:-1].copy()
    lower[0] += 1.0
    return float(1.0 + lower.max() / lead)


def _direction(direction):
    try:
        d = complex(direction)
    except (TypeError, ValueError):
        raise SpecError(f"`direction` must be a complex number; got {direction!r}") from None
    if not (math.isfinite(d.real) and math.isfinite(d.imag)) or d == 0:
        raise SpecError(f"`direction` must be a finite non-zero complex number; got {direction!r}")
    if d.imag == 0:
        return complex(math.copysign(1.0, d.real), 0.0)
    if d.real == 0:
        return complex(0.0, math.copysign(1.0, d.imag))
    return d / abs(d)


def _inside_fun(tab, kind, tol, damping_tol, w, d):
    if kind == "stability":
        return lambda r: tab.stable(w * r * d)
    return lambda r: tab.accurate(w * r * d, tol, damping_tol)


def _scan(tab, d, kind, tol, damping_tol, w, r_max, n_scan):
    kind = _check_kind(kind)
    tol, damping_tol = _check_tols(tol, damping_tol)
    if r_max is None:
        r_max = _default_rmax(tab) / w
    else:
        r_max = _positive(r_max, "r_max")
    n = check_int(n_scan, "n_scan", minimum=16)
    r = np.union1d(np.geomspace(r_max * 1e-15, r_max, n), np.linspace(0.0, r_max, n)[1:])
    inside = _inside_fun(tab, kind, tol, damping_tol, w, d)
    mask = np.asarray(inside(r), dtype=bool)
    return r, mask, inside


def _bisect(inside, lo, hi, lo_in):
    """Boundary between lo (inside == lo_in) and hi (inside != lo_in).

    Vectorised multisection: 64 interior points per round, so a handful of
    rounds reaches rounding level.
    """
    for _ in range(40):
        if hi - lo <= 4 * _EPS * hi:
            break
        r = np.linspace(lo, hi, 66)[1:-1]
        m = np.asarray(inside(r), dtype=bool) != lo_in
        k = int(np.argmax(m)) if m.any() else r.size
        new_lo = r[k - 1] if k > 0 else lo
        new_hi = r[k] if k < r.size else hi
        if new_lo == lo and new_hi == hi:
            break
        lo, hi = new_lo, new_hi
    return lo if lo_in else hi


def boundary_along_ray(method, direction, kind="stability", *, tol=0.10, damping_tol=0.01,
                       normalize=None, r_max=None, n_scan=2000):
    """First ``|z|`` along the ray ``z = r·direction`` where the region is left.

    A fine scan (geometric near 0 plus uniform, ``2·n_scan`` points up to
    ``r_max``) finds the first point outside; bisection refines it to rounding.

    Parameters
    ----------
    method : str or ButcherTableau
    direction : complex
        Direction of the ray (only its argument matters), e.g. ``-1`` for the
        negative real axis or ``λ`` itself.
    kind : {"stability", "accuracy"}
    tol, damping_tol : float, keyword-only
        Accuracy criteria (``kind="accuracy"``).
    normalize : None, "stages", "paper" or float, keyword-only
        Return ``|hλ|/w`` in the cost-normalised plane.
    r_max : float, optional
        Scan limit (in the returned units); default a bound beyond which
        ``|R| > 1``.
    n_scan : int

    Returns
    -------
    float
        The boundary radius.  ``0.0`` when the ray leaves the region at once,
        i.e. no segment ``(0, r)`` of it is inside: this is the case for the
        stability region along directions with ``Re > 0`` (for small ``h``,
        ``|R(hλ)| ≈ e^{h Re λ} > 1``) and for Euler/RK2 on the imaginary axis,
        even when the region (RK4, Merson) contains points of that ray farther
        out — use :func:`intervals_along_ray` for those.  ``inf`` if the ray is
        still inside at ``r_max``.

    Examples
    --------
    >>> from lpre_sym.methods import boundary_along_ray
    >>> round(boundary_along_ray("euler", -1), 12), round(boundary_along_ray("rk4", 1j), 6)
    (2.0, 2.828427)
    >>> boundary_along_ray("euler", 1j)
    0.0
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    d = _direction(direction)
    r, mask, inside = _scan(tab, d, kind, tol, damping_tol, w, r_max, n_scan)
    if not mask[0]:
        return 0.0
    out = np.flatnonzero(~mask)
    if out.size == 0:
        return math.inf
    k = int(out[0])
    return float(_bisect(inside, r[k - 1], r[k], True))


def intervals_along_ray(method, direction, kind="stability", *, tol=0.10, damping_tol=0.01,
                        normalize=None, r_max=None, n_scan=2000):
    """All intervals ``[r_lo, r_hi]`` of the ray ``z = r·direction`` inside a region.

    Same scan and units as :func:`boundary_along_ray`; each transition is
    refined by bisection.  An interval starting at the origin has
    ``r_lo = 0.0``; an interval still open at ``r_max`` ends with ``inf``.

    Examples
    --------
    >>> from lpre_sym.methods import intervals_along_ray
    >>> [(round(a, 3), round(b, 3)) for a, b in intervals_along_ray("rk4", 0.1 + 2.5j)]
    [(1.499, 2.722)]
    >>> intervals_along_ray("euler", 0.1 + 2.5j)
    []
    """
    tab = _lookup(method)
    w = _weight(tab, normalize)
    d = _direction(direction)
    r, mask, inside = _scan(tab, d, kind, tol, damping_tol, w, r_max, n_scan)
    edges = np.flatnonzero(mask[1:] != mask[:-1])
    intervals = []
    start = 0.0 if mask[0] else None
    for k in edges:
        k = int(k)
        if mask[k]:  # leaving
            intervals.append((start, float(_bisect(inside, r[k], r[k + 1], True))))
            start = None
        else:  # entering
            start = float(_bisect(inside, r[k], r[k + 1], False))
    if start is not None:
        intervals.append((start, math.inf))
    return intervals


# --------------------------------------------------------------------------
# eigenvalues, step advice
# --------------------------------------------------------------------------

def _eigs(eigenvalues, what="eigenvalues"):
    try:
        lam = np.asarray(eigenvalues, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise SpecError(f"`{what}` must be an array of (complex) numbers") from None
    if not np.all(np.isfinite(lam)):
        bad = lam[~np.isfinite(lam)][0]
        raise SpecError(f"all `{what}` must be finite; got {bad}")
    return lam


def _dedup_pairs(lam, rtol=1e-9):
    """Map to the closed upper half-plane and drop (near-)duplicates."""
    up = np.where(lam.imag < 0, lam.conj(), lam)
    up = up[np.lexsort((up.imag, up.real))]
    keep = []
    for v in up:
        if keep and abs(v - keep[-1]) <= rtol * max(abs(v), abs(keep[-1])):
            continue
        keep.append(complex(v))
    return keep


def stiffness(eigenvalues, *, atol=0.0):
    """Stiffness ratio ``ρ = max|λ| / min|λ|`` ignoring zero eigenvalues.

    Parameters
    ----------
    eigenvalues : array_like
    atol : float, keyword-only
        Eigenvalues with ``|λ| <= atol`` count as zero (default: exact zeros).

    Examples
    --------
    >>> from lpre_sym.methods import stiffness
    >>> round(stiffness([-17, -0.9, 0.0]), 3)
    18.889
    """
    lam = _eigs(eigenvalues)
    mag = np.abs(lam)
    mag = mag[mag > float(atol)]
    if mag.size == 0:
        raise SpecError("stiffness needs at least one non-zero eigenvalue")
    return float(mag.max() / mag.min())


def _fmt_eig(v):
    if v.imag == 0:
        return f"{v.real:.6g}"
    return f"{v.real:.6g}±{abs(v.imag):.6g}j"


def _fmt_h(h):
    return "inf" if math.isinf(h) else f"{h:.4g}"


@dataclass(frozen=True)
class StepCheck:
    """Where the ``hλ_j`` of a given step fall (see :meth:`StepAdvice.check`)."""

    h: float
    outside_stability: Tuple[complex, ...]  # stable eigenvalues made unstable by the method
    hidden_unstable: Tuple[complex, ...]    # unstable eigenvalues that look stable at this h
    inaccurate: Tuple[complex, ...]

    @property
    def ok(self) -> bool:
        """True iff nothing is outside, hidden or inaccurate."""
        return not (self.outside_stability or self.hidden_unstable or self.inaccurate)


@dataclass(frozen=True)
class StepAdvice:
    """Largest fixed steps for a set of eigenvalues; see :func:`step_advice`.

    Attributes
    ----------
    method : ButcherTableau
    h_stable : float
        Largest h with every ``hλ`` (``Re λ <= 0``) in the stability region
        (``inf`` if no such eigenvalue).
    h_accurate : float
        Largest h with every ``hλ`` in the accuracy region (unstable
        eigenvalues included: their growth rate should be right too).
    limiting, limiting_stable : complex or None
        The eigenvalues that set ``h_accurate`` and ``h_stable``.
    table : tuple of (eigenvalue, h_stable_j, h_accurate_j)
        One row per eigenvalue (conjugate pairs once, ``Im >= 0``), fastest
        first; ``h_stable_j`` is ``nan`` for unstable eigenvalues.
    unstable : tuple of complex
        Eigenvalues with ``Re λ > 0``.
    unstable_covered : tuple of (eigenvalue, intervals)
        The unstable eigenvalues the method's stability region covers for some
        h, with the h-intervals ``[(h_lo, h_hi), …]`` where ``|R(hλ)| <= 1``
        (the numerical solution would hide the instability).
    notes : tuple of str
    weight : float
        Normalisation weight; with ``normalize`` all h values are divided by
        it (step per unit cost).
    """

    method: ButcherTableau
    h_stable: float
    h_accurate: float
    limiting: Optional[complex]
    limiting_stable: Optional[complex]
    table: Tuple[Tuple[complex, float, float], ...]
    unstable: Tuple[complex, ...]
    unstable_covered: Tuple[Tuple[complex, Tuple[Tuple[float, float], ...]], ...]
    tol: float
    damping_tol: float
    normalize: Any = None
    weight: float = 1.0
    notes: Tuple[str, ...] = ()

    @property
    def h_recommended(self) -> float:
        """``min(h_stable, h_accurate)``."""
        return min(self.h_stable, self.h_accurate)

    def check(self, h) -> StepCheck:
        """Classify the eigenvalues for a chosen step ``h`` (same units as the advice).

        Examples
        --------
        >>> from lpre_sym.methods import step_advice
        >>> step_advice([-17.0]).check(0.2).outside_stability
        (-17.0,)
        """
        h = _positive(h, "h")
        tab, w = self.method, self.weight
        lam = np.array([row[0] for row in self.table], dtype=complex)
        if lam.size == 0:
            return StepCheck(h, (), (), ())
        z = h * w * lam
        st = np.asarray(tab.stable(z))
        acc = np.asarray(tab.accurate(z, self.tol, self.damping_tol))
        unst = lam.real > 0
        pick = lambda m: tuple(_py(v) for v in lam[m])  # noqa: E731
        return StepCheck(h, pick(~unst & ~st), pick(unst & st), pick(~acc))

    def rounding(self, h, precision="single") -> "RoundingCheck":
        """Paper 2's rounding limit at a chosen step: is the stiffness within ``ρ*``, and does the
        slowest root's ``|hλ|`` stay above the rounding error δ?

        ``ρ*`` is :func:`rounding_limit` along the direction of the fastest
        eigenvalue; ``ρ`` the ratio of the largest to the smallest ``|λ|``
        (zero eigenvalues ignored).

        Examples
        --------
        >>> from lpre_sym.methods import step_advice
        >>> r = step_advice([-2e4, -0.01], method="euler").rounding(1e-5, "single")
        >>> r.ok, r.h_lambda_min < r.delta
        (False, True)
        """
        h = _positive(h, "h")
        lam = np.array([row[0] for row in self.table], dtype=complex)
        lam = lam[np.abs(lam) > 0]
        if isinstance(precision, str):
            if precision.lower() not in ROUNDING_ERROR:
                raise SpecError(f"unknown precision {precision!r}; use 'single', 'double' or a positive float")
            delta = ROUNDING_ERROR[precision.lower()]
        else:
            delta = _positive(precision, "precision")
        if lam.size == 0:
            return RoundingCheck(h, delta, 1.0, math.inf, math.inf, True)
        mags = np.abs(lam)
        fast = complex(lam[int(np.argmax(mags))])
        rho_star = rounding_limit(self.method, fast, delta, tol=self.tol, damping_tol=self.damping_tol)
        rho = float(mags.max() / mags.min())
        hmin = float(h * self.weight * mags.min())
        return RoundingCheck(h, delta, rho, float(rho_star), hmin, bool(rho <= rho_star and hmin >= delta))

    def __str__(self):
        tab = self.method
        unit = "" if self.weight == 1.0 else f" (h/{self.weight:g}: step per unit cost)"
        lines = [
            f"step advice: {tab.label} (order {tab.order}, N_f = {tab.stages}){unit}; "
            f"accuracy: {100 * self.tol:g} % time constant / natural frequency, "
            f"±{self.damping_tol:g} damping ratio",
            f"  {'eigenvalue':>24}  {'|λ|':>10}  {'h_stable':>10}  {'h_accurate':>10}",
        ]
        for lam, hs, ha in self.table:
            mark = []
            if self.limiting_stable is not None and lam == self.limiting_stable:
                mark.append("sets h_stable")
            if self.limiting is not None and lam == self.limiting:
                mark.append("sets h_accurate")
            if lam.real > 0:
                mark.append("UNSTABLE")
            hs_s = "-" if math.isnan(hs) else _fmt_h(hs)
            lines.append(f"  {_fmt_eig(lam):>24}  {abs(lam):10.4g}  {hs_s:>10}  {_fmt_h(ha):>10}"
                         + (f"  <- {', '.join(mark)}" if mark else ""))
        lines.append(f"h_stable   = {_fmt_h(self.h_stable)}"
                     + (f"  (set by {_fmt_eig(self.limiting_stable)})" if self.limiting_stable is not None else ""))
        lines.append(f"h_accurate = {_fmt_h(self.h_accurate)}"
                     + (f"  (set by {_fmt_eig(self.limiting)})" if self.limiting is not None else ""))
        if self.unstable:
            lines.append("unstable eigenvalues (Re > 0, not limiting h_stable): "
                         + ", ".join(_fmt_eig(v) for v in self.unstable))
            for lam, iv in self.unstable_covered:
                spans = ", ".join(f"{_fmt_h(a)} <= h <= {_fmt_h(b)}" for a, b in iv)
                lines.append(f"  WARNING: {_fmt_eig(lam)} looks stable with {tab.label} for {spans}")
        for note in self.notes:
            lines.append(f"note: {note}")
        return "\n".join(lines)


@dataclass(frozen=True)
class RoundingCheck:
    """Result of :meth:`StepAdvice.rounding` (paper 2, "Rounding limit")."""

    h: float
    delta: float          # relative rounding error δ
    rho: float            # stiffness ratio max|λ| / min|λ|
    rho_star: float       # rounding limit ρ* of the method along the fastest root
    h_lambda_min: float   # |hλ| of the slowest root
    ok: bool              # rho <= rho_star and h_lambda_min >= delta

    def __str__(self):
        verdict = "OK" if self.ok else "VIOLATED"
        return (f"rounding limit (δ = {self.delta:g}): stiffness ρ = {self.rho:.3g}, ρ* = {self.rho_star:.3g}; "
                f"slowest root |hλ| = {self.h_lambda_min:.3g} at h = {self.h:g} -> {verdict}"
                + ("" if self.ok else " (the slowest root's change per step drowns in rounding, or the roots "
                   "span more than the precision resolves)"))


def _py(v):
    v = complex(v)
    return v.real if v.imag == 0 else v


def _directions(lam):
    """Unit directions of the rays of ``lam`` (exactly ±1, ±1j on the axes, as :func:`_direction`)."""
    lam = np.asarray(lam, dtype=complex)
    with np.errstate(invalid="ignore", divide="ignore"):
        gen = lam / np.abs(lam)
    return np.where(lam.imag == 0, np.copysign(1.0, lam.real) + 0j,
                    np.where(lam.real == 0, 1j * np.copysign(1.0, lam.imag), gen))


_ROWS_PER_BLOCK = 64  # rays scanned at once (bounds the scan's memory: rows x _SCAN_BLOCK points)
_SCAN_BLOCK = 256     # scan points per evaluation


def _boundaries(tab, dirs, kind, tol, damping_tol, w, n_scan):
    """:func:`boundary_along_ray` for many rays at once: the same scan and multisection, vectorised
    over the rays (one numpy evaluation per scan block and per multisection round)."""
    dirs = np.asarray(dirs, dtype=complex).ravel()
    out = np.zeros(dirs.size)
    if dirs.size == 0:
        return out
    r, _, _ = _scan(tab, complex(dirs[0]), kind, tol, damping_tol, w, None, n_scan)
    test = tab.stable if kind == "stability" else (lambda z: tab.accurate(z, tol, damping_tol))
    frac = np.arange(1, 65, dtype=float)
    for b0 in range(0, dirs.size, _ROWS_PER_BLOCK):
        d = dirs[b0:b0 + _ROWS_PER_BLOCK]
        res = np.zeros(d.size)
        # the scan in blocks of increasing r, each only for the rays still inside: the first exit is
        # the same as that of the whole scan, and most rays leave halfway (the grid reaches far out)
        first_out = np.full(d.size, -1)
        live = np.arange(d.size)
        for c0 in range(0, r.size, _SCAN_BLOCK):
            if live.size == 0:
                break
            rb = r[c0:c0 + _SCAN_BLOCK]
            out_b = ~np.asarray(test(w * rb[None, :] * d[live, None]), dtype=bool)
            hit = out_b.any(axis=1)
            first_out[live[hit]] = c0 + np.argmax(out_b[hit], axis=1)
            live = live[~hit]
        mask0 = first_out != 0
        res[first_out < 0] = math.inf
        todo = np.flatnonzero(mask0 & (first_out > 0))
        if todo.size:
            k = first_out[todo]
            lo, hi, dd = r[k - 1].copy(), r[k].copy(), d[todo]
            active = np.ones(todo.size, dtype=bool)
            for _ in range(40):
                active &= ~(hi - lo <= 4 * _EPS * hi)
                if not active.any():
                    break
                a = np.flatnonzero(active)
                step = (hi[a] - lo[a]) / 65.0
                pts = lo[a, None] + frac[None, :] * step[:, None]
                m = ~np.asarray(test(w * pts * dd[a, None]), dtype=bool)
                anym = m.any(axis=1)
                kk = np.where(anym, np.argmax(m, axis=1), pts.shape[1])
                rows = np.arange(a.size)
                new_lo = np.where(kk > 0, pts[rows, np.maximum(kk - 1, 0)], lo[a])
                new_hi = np.where(kk < pts.shape[1], pts[rows, np.minimum(kk, pts.shape[1] - 1)], hi[a])
                same = (new_lo == lo[a]) & (new_hi == hi[a])
                lo[a], hi[a] = new_lo, new_hi
                active[a[same]] = False
            res[todo] = lo
        out[b0:b0 + d.size] = res
    return out


def step_advice(eigenvalues, method="euler", tol=0.10, damping_tol=0.01, *, normalize=None,
                ignore_zero=True, n_scan=2000):
    """Largest stable and accurate fixed steps for the eigenvalues ``λ_j``.

    For each eigenvalue the boundaries of the method's stability and accuracy
    regions along the ray of ``λ_j`` give ``h_j = |z|_boundary / |λ_j|``; the
    advice is the minimum over eigenvalues (paper 2, Fig. 4).

    Parameters
    ----------
    eigenvalues : array_like of complex
        Jacobian eigenvalues; conjugate pairs are counted once.
    method : str or ButcherTableau
    tol : float
        Relative tolerance on time constants (real λ) and natural frequencies.
    damping_tol : float
        Absolute tolerance on the damping ratio (complex λ).
    normalize : None, "stages", "paper" or float, keyword-only
        Report h divided by the cost weight (the equal-cost plane ``hλ/N_f``).
    ignore_zero : bool, keyword-only
        Skip exact zero eigenvalues (integrators) with a note; with ``False``
        they are listed with ``h = inf`` (``hλ = 0`` never limits h).
    n_scan : int, keyword-only
        Resolution of the ray scans.

    Returns
    -------
    StepAdvice
        ``h_stable`` ignores unstable eigenvalues (``Re λ > 0``): they are
        physically unstable, and are listed in ``unstable``; those the region
        covers for some h (RK4, Merson reach into the right half-plane) are in
        ``unstable_covered`` with the h-intervals.  An eigenvalue with
        ``Re λ == 0`` (undamped) counts as stable and gives ``h_stable_j = 0``
        for Euler and RK2, which amplify every undamped oscillation.

    Examples
    --------
    >>> from lpre_sym.methods import step_advice
    >>> adv = step_advice([-17.0, -0.9], method="euler")
    >>> round(adv.h_accurate, 4), adv.limiting, round(adv.h_stable, 4)
    (0.0114, -17.0, 0.1176)
    """
    tab = _lookup(method)
    tol, damping_tol = _check_tols(tol, damping_tol)
    w = _weight(tab, normalize)
    lam = _eigs(eigenvalues)
    notes = []
    zero = lam == 0
    if ignore_zero and zero.any():
        notes.append(f"{int(zero.sum())} zero eigenvalue(s) ignored")
        lam = lam[~zero]
    uniq = _dedup_pairs(lam)
    uniq.sort(key=lambda v: (-abs(v), v.real))
    rows, unstable, covered = [], [], []
    kw = dict(tol=tol, damping_tol=damping_tol, normalize=normalize, n_scan=n_scan)
    lam_u = np.array(uniq, dtype=complex)
    mags = np.abs(lam_u)
    nz_ = mags > 0
    dirs = _directions(lam_u[nz_])
    r_acc = np.full(lam_u.size, math.inf)
    r_acc[nz_] = _boundaries(tab, dirs, "accuracy", tol, damping_tol, w, n_scan)
    stab = nz_ & (lam_u.real <= 0)
    r_st = np.full(lam_u.size, math.nan)
    r_st[stab] = _boundaries(tab, _directions(lam_u[stab]), "stability", tol, damping_tol, w, n_scan)
    for j, v in enumerate(uniq):
        mag = float(mags[j])
        if mag == 0:
            rows.append((_py(v), math.inf, math.inf))
            continue
        ha = float(r_acc[j]) / mag
        if v.real > 0:
            hs = math.nan
            unstable.append(_py(v))
            iv = intervals_along_ray(tab, v, "stability", **kw)  # few: only the unstable eigenvalues
            if iv:
                covered.append((_py(v), tuple((a / mag, b / mag) for a, b in iv)))
        else:
            hs = float(r_st[j]) / mag
        rows.append((_py(v), hs, ha))

    def argmin(col, allow):
        best, who = math.inf, None
        for row in rows:
            if allow(row) and row[col] < best:
                best, who = row[col], row[0]
        return best, who

    h_stable, lim_s = argmin(1, lambda row: not math.isnan(row[1]))
    h_acc, lim_a = argmin(2, lambda row: True)
    if unstable:
        notes.append(f"{len(unstable)} unstable eigenvalue(s) (Re > 0) do not limit h_stable")
    if not rows:
        notes.append("no eigenvalues to limit the step")
    return StepAdvice(
        method=tab, h_stable=float(h_stable), h_accurate=float(h_acc), limiting=lim_a,
        limiting_stable=lim_s, table=tuple(rows), unstable=tuple(unstable),
        unstable_covered=tuple(covered), tol=tol, damping_tol=damping_tol,
        normalize=normalize, weight=w, notes=tuple(notes),
    )


def rounding_limit(method, direction=-1, precision="single", *, tol=0.10, damping_tol=0.01):
    """Largest admissible stiffness ``ρ* = |hλ|_accuracy boundary / δ``.

    ``|hλ_j|`` of the slowest root must stay above the relative rounding
    error δ, and the fastest one inside the accuracy region, so the stiffness
    ratio must satisfy ``ρ <= ρ*`` (paper 2, "Rounding limit").

    Parameters
    ----------
    method : str or ButcherTableau
    direction : complex
        Direction of the limiting root in the ``hλ`` plane (default: real, -1).
    precision : {"single", "double"} or float
        δ = 1e-6, 1e-15 (the paper's values), or δ itself.

    Examples
    --------
    >>> from lpre_sym.methods import rounding_limit
    >>> f"{rounding_limit('euler'):.2e}", f"{rounding_limit('euler', 1j):.1e}"
    ('1.93e+05', '2.0e+04')
    """
    if isinstance(precision, str):
        try:
            delta = ROUNDING_ERROR[precision.lower()]
        except KeyError:
            raise SpecError(
                f"unknown precision {precision!r}; use 'single', 'double' or a positive float"
            ) from None
    else:
        delta = _positive(precision, "precision")
    r = boundary_along_ray(method, direction, "accuracy", tol=tol, damping_tol=damping_tol)
    return float(r / delta)


def methods_table(names=None):
    """Rows reproducing paper 2's table of integration methods.

    Parameters
    ----------
    names : sequence of str, optional
        Default: the paper's rows ``euler, rk2, rk4, merson`` (``heun`` is the
        trapezoid variant of the RK2 row).

    Returns
    -------
    list of dict
        Keys ``name, label, order, stages (N_f), operations (N_y, as quoted),
        memory (as quoted), cost_weight, description``.

    Examples
    --------
    >>> from lpre_sym.methods import methods_table
    >>> [(r["name"], r["order"], r["stages"], r["operations"]) for r in methods_table()][-1]
    ('merson', 4, 5, '18…42')
    """
    names = _PAPER_ROWS if names is None else names
    rows = []
    for n in names:
        tab = method(n)
        rows.append({
            "name": tab.name, "label": tab.label, "order": tab.order, "stages": tab.stages,
            "operations": tab.operations, "memory": tab.memory,
            "cost_weight": tab.cost_weight, "description": tab.description,
        })
    return rows
# --------------------------------------------------------------------------
# linear multistep methods: Adams, implicit Euler, trapezoid, BDF2
# --------------------------------------------------------------------------

def _fraction_array(values, what, name):
    from fractions import Fraction

    try:
        exact = tuple(Fraction(v) if not isinstance(v, float) else Fraction(v).limit_denominator(10**12)
                      for v in values)
    except (TypeError, ValueError):
        raise SpecError(f"method {name!r}: `{what}` must be a sequence of numbers; got {values!r}") from None
    return exact


@dataclass(frozen=True, eq=False)
class LinearMultistep:
    """A linear k-step method ``Σ_j α_j y_{n+j} = h Σ_j β_j f_{n+j}`` (j = 0 … k), as data.

    Paper 2 (Nei, 2022) argues against two families besides Runge–Kutta:
    explicit multistep (Adams–Bashforth) methods, whose parasitic roots
    shrink the stability region as the order grows and which need a starting
    procedure at every start from a steady state; and implicit methods, whose
    stability region covers the left half-plane and much of the right, so
    that a physically unstable root can look stable.  This type carries such
    a method: the order conditions are checked in exact rational arithmetic
    when it is built, and the same region, ray and step-advice functions as
    for :class:`ButcherTableau` apply to it.

    Parameters
    ----------
    name : str
    alpha, beta : sequence of numbers (fractions recommended)
        Ascending in j; ``alpha[k] == 1``.  ``beta[k] != 0`` makes the method
        implicit.
    order : int
        The claimed order; checked: ``C_q = Σ α_j j^q − q Σ β_j j^{q−1}``
        vanishes for ``q <= order`` and not for ``q = order + 1``.
    cost_weight : float
        The weight of the equal-cost plane (``normalize="paper"``).
    starter : str
        The one-step method that provides the first ``k − 1`` points (and
        restarts after a limit switches).

    Notes
    -----
    For a multistep method the stability "function" is the set of roots
    ``ζ_i(z)`` of ``ρ(ζ) − z σ(ζ)`` (``ρ(ζ) = Σ α_j ζ^j``, ``σ(ζ) = Σ β_j ζ^j``):

    * :meth:`stable` is the root condition: every ``|ζ_i| <= 1``, those on
      the unit circle simple;
    * :meth:`stability` is the principal root (the one that approximates
      ``e^z``; chosen as the root nearest to ``e^z`` in ``|ln ζ − z|``);
      :meth:`parasitic` the others;
    * :meth:`distorted` is ``ln`` of the principal root (``h·λ_D``).

    Examples
    --------
    >>> from lpre_sym.methods import method
    >>> ab2 = method("ab2")
    >>> ab2.steps, ab2.order, ab2.implicit
    (2, 2, False)
    >>> bool(ab2.stable(-0.9)), bool(ab2.stable(-1.1))
    (True, False)
    """

    name: str
    alpha: Any
    beta: Any
    order: int
    cost_weight: float = 1.0
    description: str = ""
    label: str = ""
    starter: str = "rk4"
    operations: str = ""
    memory: str = ""
    exact_alpha: tuple = field(init=False, repr=False)
    exact_beta: tuple = field(init=False, repr=False)
    error_weights: Any = field(init=False, default=None, repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise SpecError("a linear multistep method needs a non-empty name")
        ea = _fraction_array(self.alpha, "alpha", self.name)
        eb = _fraction_array(self.beta, "beta", self.name)
        if len(ea) < 2 or len(ea) != len(eb):
            raise SpecError(f"method {self.name!r}: alpha and beta need the same length k + 1 >= 2; "
                            f"got {len(ea)} and {len(eb)}")
        if ea[-1] != 1:
            raise SpecError(f"method {self.name!r}: normalise so that alpha[k] == 1; got {ea[-1]}")
        if not isinstance(self.order, numbers.Integral) or self.order < 1:
            raise SpecError(f"method {self.name!r}: `order` must be a positive integer; got {self.order!r}")
        object.__setattr__(self, "exact_alpha", ea)
        object.__setattr__(self, "exact_beta", eb)
        object.__setattr__(self, "alpha", np.array([float(v) for v in ea]))
        object.__setattr__(self, "beta", np.array([float(v) for v in eb]))
        self.alpha.setflags(write=False)
        self.beta.setflags(write=False)
        if not self.label:
            object.__setattr__(self, "label", self.name)
        res = self.order_residuals()
        bad = [q for q, c in res[:self.order + 1] if c != 0]
        if bad:
            raise SpecError(f"method {self.name!r}: the order condition C_{bad[0]} = {res[bad[0]][1]} is not "
                            f"zero, so the method is not of order {self.order}")
        if res[self.order + 1][1] == 0:
            raise SpecError(f"method {self.name!r}: the coefficients satisfy order {self.order + 1} too; "
                            f"declare order={self.order + 1} or more")
        rho_roots = np.roots(self.alpha[::-1])
        on = np.abs(rho_roots) > 1 - 1e-12
        if np.any(np.abs(rho_roots) > 1 + 1e-12) or _repeated(rho_roots[on]):
            raise SpecError(f"method {self.name!r} is not zero-stable: ρ(ζ) has roots "
                            f"{np.round(rho_roots, 6).tolist()}")

    # ---- properties -------------------------------------------------------
    @property
    def steps(self) -> int:
        """k, the number of previous points the method uses."""
        return len(self.exact_alpha) - 1

    @property
    def implicit(self) -> bool:
        """True iff ``β_k != 0`` (a Newton iteration solves each step)."""
        return self.exact_beta[-1] != 0

    @property
    def stages(self) -> int:
        """Right-hand-side evaluations per step, ``N_f``: 1 for Adams–Bashforth; for an implicit
        method 1 per Newton iteration (its Jacobian comes on top)."""
        return 1

    @property
    def achieved_order(self) -> int:
        return self.order

    @property
    def has_error_estimate(self) -> bool:
        return False

    def order_residuals(self):
        """``[(q, C_q)]`` for q = 0 … order + 1, exact fractions.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> [str(c) for _, c in method("ab2").order_residuals()]
        ['0', '0', '0', '5/2']
        """
        ea, eb = self.exact_alpha, self.exact_beta
        out = []
        for q in range(self.order + 2):
            c = sum(a * j**q for j, a in enumerate(ea)) - q * sum(b * j**(q - 1) for j, b in enumerate(eb) if q > 0)
            out.append((q, c))
        return out

    @property
    def error_constant(self) -> float:
        """``C_{p+1} / ((p+1)! σ(1))``: the leading local error coefficient."""
        c = self.order_residuals()[-1][1]
        return float(c / math.factorial(self.order + 1) / sum(self.exact_beta))

    def cost(self, weight="stages") -> float:
        """Normalisation weight (as :meth:`ButcherTableau.cost`)."""
        return _weight(self, weight)

    # ---- roots of ρ(ζ) − zσ(ζ) --------------------------------------------
    def roots(self, z):
        """All roots ``ζ_i(z)``, shape ``z.shape + (k,)``, sorted by decreasing modulus.

        Where ``α_k − zβ_k = 0`` (an implicit method at ``z = 1/β_k``) one root
        is infinite.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> method("implicit-euler").roots(-1.0).real.round(12).tolist()
        [0.5]
        """
        z = np.asarray(z, dtype=complex)
        flat = z.ravel()
        k = self.steps
        coef = self.alpha[None, :] - flat[:, None] * self.beta[None, :]     # (N, k+1), ascending
        lead = coef[:, -1]
        scale = np.max(np.abs(coef), axis=1)
        degenerate = np.abs(lead) <= 1e-14 * np.where(scale > 0, scale, 1.0)
        safe = np.where(degenerate, 1.0, lead)
        if k == 1:
            out = (-coef[:, 0] / safe)[:, None]
        else:
            comp = np.zeros((flat.size, k, k), dtype=complex)
            comp[:, 0, :] = -coef[:, -2::-1] / safe[:, None]
            comp[:, np.arange(1, k), np.arange(0, k - 1)] = 1.0
            with np.errstate(all="ignore"):
                out = np.linalg.eigvals(comp) if flat.size else np.zeros((0, k), complex)
        out = np.where(degenerate[:, None], np.inf, out)
        order = np.argsort(-np.abs(out), axis=1, kind="stable")
        out = np.take_along_axis(out, order, axis=1)
        return out.reshape(z.shape + (k,))

    def _principal_index(self, z, r):
        with np.errstate(all="ignore"):
            dist = np.abs(np.log(r) - z[..., None])
        dist = np.where(np.isfinite(dist), dist, np.inf)
        return np.argmin(dist, axis=-1)

    def _split(self, z):
        """(roots, index of the principal root, w = ln ζ_1 refined to full relative accuracy).

        ``w`` is polished by Newton on ``Σ α_j expm1(j w) − z Σ β_j e^{j w} = 0`` (``Σ α_j = 0``
        makes the first sum free of cancellation), so that ``Re w`` keeps its sign near ``z = 0``.
        """
        z = np.asarray(z, dtype=complex)
        r = self.roots(z)
        i = self._principal_index(z, r)
        zeta = np.take_along_axis(r, i[..., None], axis=-1)[..., 0]
        j = np.arange(self.steps + 1, dtype=float)
        with np.errstate(all="ignore"):
            w = np.where(np.isfinite(zeta) & (zeta != 0), np.log(zeta), z)
            for _ in range(4):
                e = np.exp(w[..., None] * j)
                phi = (np.expm1(w[..., None] * j) @ self.alpha) - z * (e @ self.beta)
                dphi = (e * j) @ self.alpha - z * ((e * j) @ self.beta)
                step = np.where(np.isfinite(phi / dphi) & (dphi != 0), phi / dphi, 0.0)
                w = w - step
            w = np.where(np.isfinite(zeta), w, np.inf)
            w = np.where(zeta == 0, -np.inf + 0j, w)
            # real coefficients: on the real axis a real principal root stays real (eigvals of the
            # complex companion matrix leave ~1e-17 imaginary parts)
            w = np.where((z.imag == 0) & (np.abs(w.imag) <= 1e-10 * np.abs(w)), w.real + 0j, w)
        return r, i, w

    def stability(self, z):
        """The principal root ``ζ_1(z)`` (the one approximating ``e^z``), vectorised.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> abs(complex(method("trapezoid").stability(-2.0))) < 1e-15
        True
        """
        _, _, w = self._split(z)
        with np.errstate(all="ignore"):
            out = np.exp(w)
        return complex(out) if np.ndim(out) == 0 else out

    def parasitic(self, z):
        """The other ``k − 1`` roots (shape ``z.shape + (k−1,)``): Adams' ones start at ζ = 0.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> method("ab2").parasitic(0.0).round(12).tolist()
        [0j]
        """
        z = np.asarray(z, dtype=complex)
        r = self.roots(z)
        i = self._principal_index(z, r)
        keep = np.ones(r.shape, dtype=bool)
        np.put_along_axis(keep, i[..., None], False, axis=-1)
        return r[keep].reshape(z.shape + (self.steps - 1,))

    def spectral_radius(self, z):
        """``max_i |ζ_i(z)|`` (a level set of 1 is the boundary of the stability region).

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> round(float(method("ab2").spectral_radius(-2.0)), 6)   # 1 + √2
        2.414214
        """
        r = self.roots(z)
        with np.errstate(invalid="ignore"):
            out = np.max(np.abs(r), axis=-1)
        return float(out) if np.ndim(out) == 0 else out

    def stable(self, z):
        """Root condition: every ``|ζ_i(z)| <= 1``, those on the unit circle simple.

        The principal root is tested as ``Re ln ζ_1 <= 0`` (to rounding), the
        parasitic ones as ``|ζ| <= 1`` within a relative 1e-12; points on the
        boundary count as inside.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> ie = method("implicit-euler")
        >>> bool(ie.stable(-100.0)), bool(ie.stable(3.0)), bool(ie.stable(0.5))
        (True, True, False)
        """
        z = np.asarray(z, dtype=complex)
        r, i, w = self._split(z)
        with np.errstate(invalid="ignore"):
            # ζ_1 = 0 (w = -inf) is stable, an infinite root (w = +inf) is not
            ok = ~np.isnan(w) & (w.real < np.inf) & (w.real <= 16.0 * _EPS * np.abs(w))
        if self.steps == 1:
            return ok
        with np.errstate(all="ignore"):
            zeta = np.exp(np.where(np.isnan(w) | (w.real == np.inf), 0.0, w))
        r = r.copy()
        np.put_along_axis(r, i[..., None], zeta[..., None], axis=-1)
        mod = np.abs(r)
        tol = 1e-12
        principal = np.zeros(r.shape, dtype=bool)
        np.put_along_axis(principal, i[..., None], True, axis=-1)
        ok = ok & np.all(principal | (mod <= 1.0 + tol), axis=-1)
        # a multiple root on the unit circle violates the root condition
        on = np.abs(mod - 1.0) <= tol
        d = np.abs(r[..., :, None] - r[..., None, :])
        pair = on[..., :, None] & on[..., None, :] & (d <= 1e-6)
        eye = np.eye(self.steps, dtype=bool)
        return ok & ~np.any(pair & ~eye, axis=(-1, -2))

    def distorted(self, hlam):
        """``h·λ_D = ln ζ_1(hλ)``, the principal root's logarithm (full relative accuracy).

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> round(method("implicit-euler").distorted(-0.1).real, 10)   # ln(1/1.1)
        -0.0953101798
        """
        _, _, w = self._split(hlam)
        return complex(w) if np.ndim(w) == 0 else w

    def accuracy_margin(self, z, tol=0.10, damping_tol=0.01):
        """As :meth:`ButcherTableau.accuracy_margin`, on the principal root; a real ``z`` whose
        principal root is complex or not positive is inaccurate."""
        z = np.asarray(z, dtype=complex)
        w = np.asarray(self.distorted(z), dtype=complex)
        _, _, wr = self._split(z.real)
        positive = np.isfinite(wr) & (wr.imag == 0)   # principal root real and > 0
        return _accuracy_margin(z, w, positive, tol, damping_tol)

    def accurate(self, z, tol=0.10, damping_tol=0.01):
        """Boolean mask of the accuracy region (paper 2's criteria, on the principal root).

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> bool(method("bdf2").accurate(-0.1)), bool(method("bdf2").accurate(-1.0))
        (True, False)
        """
        return np.asarray(self.accuracy_margin(z, tol, damping_tol)) <= 1.0

    def scan_radius(self) -> float:
        """A radius beyond which no ray leaves or re-enters the stability region: the
        largest ``|z|`` of the boundary locus ``z(θ) = ρ(e^{iθ})/σ(e^{iθ})`` (capped at 1e6,
        where the locus runs to infinity, as for the trapezoid rule)."""
        th = np.linspace(0.0, 2 * np.pi, 4097)
        zeta = np.exp(1j * th)
        rho = np.polynomial.polynomial.polyval(zeta, self.alpha)
        sig = np.polynomial.polynomial.polyval(zeta, self.beta)
        with np.errstate(all="ignore"):
            loc = np.abs(rho / sig)
        loc = loc[np.isfinite(loc)]
        r = float(loc.max()) if loc.size else 1.0
        return min(2.0 * r + 1.0, 1e6)

    def __repr__(self):
        kind = "implicit" if self.implicit else "explicit"
        return f"LinearMultistep({self.name!r}, {kind}, steps={self.steps}, order={self.order})"


def _repeated(r, tol=1e-6):
    r = np.asarray(r)
    return any(abs(r[i] - r[j]) <= tol for i in range(r.size) for j in range(i + 1, r.size))


def _multistep_entries():
    from fractions import Fraction as Fr

    return [
        LinearMultistep("ab2", alpha=[0, -1, 1], beta=[Fr(-1, 2), Fr(3, 2), 0], order=2, cost_weight=1,
                        label="AB2", description="Adams–Bashforth 2: y+ = y + h (3 f_n − f_{n−1})/2",
                        memory="3n"),
        LinearMultistep("ab3", alpha=[0, 0, -1, 1], beta=[Fr(5, 12), Fr(-16, 12), Fr(23, 12), 0], order=3,
                        cost_weight=1, label="AB3",
                        description="Adams–Bashforth 3: y+ = y + h (23 f_n − 16 f_{n−1} + 5 f_{n−2})/12",
                        memory="4n"),
        LinearMultistep("ab4", alpha=[0, 0, 0, -1, 1],
                        beta=[Fr(-9, 24), Fr(37, 24), Fr(-59, 24), Fr(55, 24), 0], order=4, cost_weight=1,
                        label="AB4",
                        description="Adams–Bashforth 4: y+ = y + h (55 f_n − 59 f_{n−1} + 37 f_{n−2} − 9 f_{n−3})/24",
                        memory="5n"),
        LinearMultistep("implicit-euler", alpha=[-1, 1], beta=[0, 1], order=1, cost_weight=3,
                        label="implicit Euler", description="implicit (backward) Euler: y+ = y + h f(y+)",
                        memory="2n + n²"),
        LinearMultistep("trapezoid", alpha=[-1, 1], beta=[Fr(1, 2), Fr(1, 2)], order=2, cost_weight=3,
                        label="trapezoid", description="implicit trapezoid rule: y+ = y + h (f + f+)/2",
                        memory="3n + n²"),
        LinearMultistep("bdf2", alpha=[Fr(1, 3), Fr(-4, 3), 1], beta=[0, 0, Fr(2, 3)], order=2, cost_weight=3,
                        label="BDF2", description="BDF2: y+ − 4/3 y + 1/3 y− = 2/3 h f(y+)", memory="3n + n²"),
    ]


#: The paper's predictor–corrector RK2 (Euler predictor, one trapezoid correction): the same
#: coefficients as Heun's method, registered under its own name so that the claim
#: "the predictor–corrector version loses the implicit method's stability" can be checked.
METHODS["rk2-pc"] = ButcherTableau(
    "rk2-pc", A=[[0, 0], [1, 0]], b=[0.5, 0.5], order=2, cost_weight=2,
    description="RK2 as predictor–corrector: Euler predictor, one trapezoid corrector",
    operations="5…6", memory="(2+3)n", label="RK2-PC",
)
METHODS.update({m.name: m for m in _multistep_entries()})
__all__ += ["LinearMultistep"]
