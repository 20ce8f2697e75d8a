"""Explicit Runge–Kutta methods as data: :class:`ButcherTableau`, validated when built, and the paper's table.

Paper 2 (A. V. Nei, "Features of modelling GTE controllers on digital
computers", CIAM, 2022) compares Euler, RK2 (modified Euler) and its trapezoid
variant Heun, the classic RK4 and Kutta–Merson; :data:`RUNGE_KUTTA` holds them
(and Bogacki–Shampine 3(2), the paper's predictor–corrector RK2, and the
Dormand–Prince 5(4) pair, kept as exact rationals in :data:`EXACT`) as tableaux.
A tableau is checked when built: explicit, consistent nodes, the order
conditions of its stated order (rooted trees to order 5), a consistent
embedded estimate, a continuous extension (dense output) that reproduces
``b`` at θ = 1. The stability function ``R(z)``, the distorted eigenvalue
``h·λ_D = ln R(hλ)`` and the paper's accuracy criteria are methods of the
tableau (see :mod:`lpre_sym.integrate.regions` for the regions and the step
advice built on them).

Accuracy criteria (paper 2, "Accuracy region"), with ``w = ln R(z) = hλ_D``:

* *real* ``z`` (``Im z == 0`` exactly): time constant ``T = -1/λ`` against the
  distorted ``T_D = -1/Re λ_D``; accurate iff ``|T_D/T - 1| <= tol`` **and**
  ``R(z) > 0`` (a sign-alternating discrete solution is never accurate);
* *complex* ``z``: natural frequency ``|λ_D|`` within ``tol`` (relative) of
  ``|λ|`` and damping ratio ``ζ_D = -Re λ_D/|λ_D|`` within ``damping_tol``
  (absolute) of ``ζ = -Re λ/|λ|``, **and** ``λ_D`` on the same side of the
  real axis as ``λ``.

``z = 0`` is accurate and (marginally) stable.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Optional

import numpy as np

from ..errors import SpecError

__all__ = ["ButcherTableau", "ORDER_CONDITIONS", "RUNGE_KUTTA", "EXACT"]

_EPS = np.finfo(float).eps


def _oc(order, label, fun, value):
    return (order, label, fun, value)


#: The order conditions for all rooted trees up to order 5 (17 trees), as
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
    _oc(5, "b·c⁴ = 1/5", lambda A, b, c: b @ c**4, 1.0 / 5.0),
    _oc(5, "b·(c²∘Ac) = 1/10", lambda A, b, c: b @ (c**2 * (A @ c)), 1.0 / 10.0),
    _oc(5, "b·(c∘Ac²) = 1/15", lambda A, b, c: b @ (c * (A @ c**2)), 1.0 / 15.0),
    _oc(5, "b·(c∘A²c) = 1/30", lambda A, b, c: b @ (c * (A @ (A @ c))), 1.0 / 30.0),
    _oc(5, "b·(Ac)² = 1/20", lambda A, b, c: b @ ((A @ c) * (A @ c)), 1.0 / 20.0),
    _oc(5, "b·Ac³ = 1/20", lambda A, b, c: b @ (A @ c**3), 1.0 / 20.0),
    _oc(5, "b·A(c∘Ac) = 1/40", lambda A, b, c: b @ (A @ (c * (A @ c))), 1.0 / 40.0),
    _oc(5, "b·A²c² = 1/60", lambda A, b, c: b @ (A @ (A @ c**2)), 1.0 / 60.0),
    _oc(5, "b·A³c = 1/120", lambda A, b, c: b @ (A @ (A @ (A @ c))), 1.0 / 120.0),
)


_MAX_CHECKED_ORDER = 5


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


def _explicit_stage_matrix(values, s, name):
    """``A`` as a frozen array, checked to be (s, s) and strictly lower triangular.

    Raises
    ------
    SpecError
        Wrong shape, or an entry on or above the diagonal.
    """
    A = _frozen_array(values, "A", name, 2)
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
    return A


def _nodes(values, A, s, name):
    """The nodes ``c``: the row sums of ``A`` when not given, else checked against them.

    Raises
    ------
    SpecError
        ``c`` of the wrong size, or a row of ``A`` not summing to its node.
    """
    rows = A.sum(axis=1)
    if values is None:
        c = rows.copy()
        c.setflags(write=False)
        return c
    c = _frozen_array(values, "c", name, 1)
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
    return c


def _achieved_order(A, b, c):
    """The highest order (at most 5) whose conditions all hold, and the first failure above it.

    Returns
    -------
    achieved : int
    first_fail : (order, (label, got, expected)) or None
        None when every checked condition holds.

    Raises
    ------
    SpecError
        Not even the consistency condition ``b·1 = 1`` holds.
    """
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
    return achieved, first_fail


def _stated_order(order, achieved, first_fail, name):
    """The order of the tableau: the stated one, checked against the achieved one, or the achieved one.

    Raises
    ------
    SpecError
        The tableau is inconsistent, or the stated order is not a positive integer, above 5, or above
        the achieved order.
    """
    if achieved < 1:
        (_, (label, got, want)) = first_fail
        raise SpecError(
            f"tableau {name!r} is not consistent: {label} fails (b·1 = {got:.15g})"
        )
    if order is None:
        return achieved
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
    return order


def _embedded_estimate(b_hat, err, b, s, name):
    """``(b_hat, error_weights)`` completed from whichever is given (both None without an estimate).

    Raises
    ------
    SpecError
        A size other than s, the two given and disagreeing, or error weights not summing to 0.
    """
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
    return b_hat, err


def _error_order(stated, A, b_hat, c, order, name):
    """The order the step control assumes for the embedded solution (None without one)."""
    if b_hat is None:
        if stated is not None:
            raise SpecError(f"tableau {name!r}: `error_order` needs an embedded estimate (b_hat or error_weights)")
        return None
    if stated is None:
        return _achieved_order(A, b_hat, c)[0]
    if isinstance(stated, bool) or not isinstance(stated, numbers.Integral) or not 1 <= stated <= order:
        raise SpecError(f"tableau {name!r}: `error_order` must be an integer from 1 to the order {order}; "
                        f"got {stated!r}")
    return int(stated)


def _dense_output(values, A, b, c, s, name):
    """``(dense, order)``: the continuous extension as a frozen (s, m) array and the order its weights
    ``b_i(θ) = Σ_k dense[i, k] θ^(k+1)`` satisfy (``(None, None)`` without one).

    Raises
    ------
    SpecError
        Not (s, m), non-finite, or ``b(1) != b``.
    """
    if values is None:
        return None, None
    D = _frozen_array(values, "dense", name, 2)
    if D.shape[0] != s or D.shape[1] < 1:
        raise SpecError(f"tableau {name!r}: `dense` must have shape ({s}, m) (a row per stage, a column per "
                        f"power θ^1 … θ^m); got {D.shape}")
    if np.any(np.abs(D.sum(axis=1) - b) > _COND_TOL * max(1.0, np.abs(D).sum())):
        raise SpecError(f"tableau {name!r}: the continuous extension must give b at θ = 1; its row sums are "
                        f"{D.sum(axis=1).tolist()} against b = {b.tolist()}")
    achieved, tol = 0, _COND_TOL * max(1.0, np.abs(D).sum())
    for p in range(1, min(D.shape[1], _MAX_CHECKED_ORDER) + 1):
        # the θ^k coefficient of Σ b_i(θ) Φ_i(tree) must be 1/γ for k = |tree| and 0 otherwise
        if any(abs(f(A, D[:, k], c) - (v if k + 1 == o else 0.0)) > tol
               for (o, _, f, v) in ORDER_CONDITIONS if o == p for k in range(D.shape[1])):
            break
        achieved = p
    return D, achieved


def _cost_weight(cw, s, name):
    """The cost weight as a positive float; the number of stages s when None.

    Raises
    ------
    SpecError
        Not a number, or not positive and finite.
    """
    if cw is None:
        return float(s)
    try:
        cw = float(cw)
    except (TypeError, ValueError):
        raise SpecError(f"tableau {name!r}: `cost_weight` must be a number; got {cw!r}") from None
    if not (math.isfinite(cw) and cw > 0):
        raise SpecError(f"tableau {name!r}: `cost_weight` must be positive and finite; got {cw!r}")
    return cw


def _stability_coefficients(A, b, s):
    """Ascending coefficients of R(z) = 1 + Σ_k (b^T A^{k-1} 1) z^k, trailing exact zeros dropped (frozen)."""
    coeffs = [1.0]
    v = np.ones(s)
    for _ in range(s):
        coeffs.append(float(b @ v))
        v = A @ v
    coeffs = np.array(coeffs)
    while coeffs.size > 2 and coeffs[-1] == 0.0:
        coeffs = coeffs[:-1]
    coeffs.setflags(write=False)
    return coeffs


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
        conditions, at most 5).  A stated order above the achieved one, or
        above 5 (not verifiable here), is rejected.
    b_hat : array_like, shape (s,), optional
        Weights of an embedded lower-order solution.
    error_weights : array_like, shape (s,), optional
        ``e`` with local error estimate ``E = h·Σ e_i F_i`` (``e = b - b_hat``).
        Either of ``b_hat`` / ``error_weights`` determines the other; both
        given must agree.
    error_order : int, optional
        The order ``q`` the step control assumes for the embedded solution:
        the estimate is taken to be O(h^(q+1)) and the step factor is
        ``(1/err)^(1/(q+1))`` (SciPy's ``error_estimator_order``; ``q`` is at
        most the order ``p``, so the exponent is ``1/(min(p, q)+1)``). Default:
        the achieved order of ``b_hat``. Merson states 4, the classical choice,
        although its embedded solution is of order 3: its estimate is O(h⁵)
        for linear problems with constant coefficients only.
    description : str
        One line for tables and plots.
    cost_weight : float, optional
        The paper's cost weight for the equal-cost comparison; default the
        number of stages ``N_f``.
    operations, memory : str
        The paper's table entries (operation count ``N_y``, memory) as quoted.
    label : str
        Display name for plots and tables; default ``name``.
    dense : array_like, shape (s, m), optional
        The continuous extension (dense output) as data: the solution inside a
        step is ``x(t + θh) ≈ x + h Σ_i b_i(θ) F_i`` with the weights
        ``b_i(θ) = Σ_k dense[i][k] θ^(k+1)`` (column ``k`` holds the coefficient
        of ``θ^(k+1)``); the row sums must be ``b`` (θ = 1). Its order, derived
        from the order conditions in θ, is :attr:`dense_order`.

    Raises
    ------
    SpecError
        If the tableau is malformed: shapes, non-finite entries, row sums of
        ``A`` not equal to ``c``, entries on or above the diagonal, the order
        conditions of the stated order violated, an inconsistent embedded
        estimate, or a continuous extension that does not end at ``b``.  The
        message names the tableau and the failing condition.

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
    error_order: Optional[int] = None
    description: str = ""
    cost_weight: Optional[float] = None
    operations: str = ""
    memory: str = ""
    label: str = ""
    dense: Any = None
    _dense_order: Optional[int] = field(default=None, init=False, repr=False)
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
        A = _explicit_stage_matrix(self.A, s, name)
        c = _nodes(self.c, A, s, name)
        set_("A", A)
        set_("b", b)
        set_("c", c)
        achieved, first_fail = _achieved_order(A, b, c)
        set_("_achieved", achieved)
        set_("order", _stated_order(self.order, achieved, first_fail, name))
        b_hat, err = _embedded_estimate(self.b_hat, self.error_weights, b, s, name)
        set_("b_hat", b_hat)
        set_("error_weights", err)
        set_("error_order", _error_order(self.error_order, A, b_hat, c, self.order, name))
        set_("cost_weight", _cost_weight(self.cost_weight, s, name))
        dense, dense_order = _dense_output(self.dense, A, b, c, s, name)
        set_("dense", dense)
        set_("_dense_order", dense_order)
        if not self.label:
            set_("label", name)
        coeffs = _stability_coefficients(A, b, s)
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
        """The order the coefficients satisfy (checked up to 5)."""
        return self._achieved

    @property
    def dense_order(self) -> Optional[int]:
        """The order of the continuous extension (checked up to 5; None without one)."""
        return self._dense_order

    def dense_weights(self, theta):
        """The weights ``b_i(θ)`` of the continuous extension at ``θ`` (fractions of the step).

        Parameters
        ----------
        theta : float or array_like
            Points of the step, 0 at its start and 1 at its end.

        Returns
        -------
        numpy.ndarray
            Shape ``(s,)`` for a scalar ``θ``, else ``θ.shape + (s,)``.

        Raises
        ------
        SpecError
            The tableau has no continuous extension.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> dp = method("dopri5")
        >>> bool(np.allclose(dp.dense_weights(1.0), dp.b)), float(dp.dense_weights(0.0).sum())
        (True, 0.0)
        """
        if self.dense is None:
            raise SpecError(f"tableau {self.name!r} has no continuous extension (`dense`)")
        th = np.asarray(theta, dtype=float)
        powers = th[..., None] ** np.arange(1, self.dense.shape[1] + 1)
        return powers @ self.dense.T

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
        """Residuals of the order conditions up to order 5.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ``; a point with ``Im z == 0`` exactly is judged by the real criterion.
        tol : float
            Relative tolerance on the time constant (real ``z``) and on the natural frequency
            (complex ``z``); positive.
        damping_tol : float
            Absolute tolerance on the damping ratio (complex ``z``); positive.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.
        tol, damping_tol : float
            The relative and absolute tolerances of :meth:`accuracy_margin`; the mask is
            ``accuracy_margin(z, tol, damping_tol) <= 1``.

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



def _rationals(rows):
    """Rows of space-separated rationals ("1/5 -3/40 0") as tuples of :class:`fractions.Fraction`."""
    return tuple(tuple(Fraction(v) for v in row.split()) for row in rows)


def _lower(rows, s):
    """The strictly lower-triangular (s, s) stage matrix of the rows below the diagonal (row i has i entries)."""
    return tuple(row + (Fraction(0),) * (s - len(row)) for row in ((),) + _rationals(rows))


#: Coefficients kept as exact rationals, by tableau name (``A``, ``b``, ``b_hat``, ``c``, ``dense``: tuples of
#: :class:`fractions.Fraction`); the tableaux of :data:`RUNGE_KUTTA` are their float values.
#: Dormand–Prince 5(4) (J. R. Dormand, P. J. Prince, J. Comput. Appl. Math. 6, 1980; the pair of SciPy's RK45 and
#: Hairer's DOPRI5): 7 stages, FSAL (A's last row is b), the 5th-order solution propagated, the 4th-order one
#: embedded; its continuous extension of order 4 is Shampine's (Math. Comp. 46, 1986), as in DOPRI5 and RK45.
EXACT = {
    "dopri5": dict(
        c=_rationals(["0 1/5 3/10 4/5 8/9 1 1"])[0],
        A=_lower(["1/5",
                  "3/40 9/40",
                  "44/45 -56/15 32/9",
                  "19372/6561 -25360/2187 64448/6561 -212/729",
                  "9017/3168 -355/33 46732/5247 49/176 -5103/18656",
                  "35/384 0 500/1113 125/192 -2187/6784 11/84"], 7),
        b=_rationals(["35/384 0 500/1113 125/192 -2187/6784 11/84 0"])[0],
        b_hat=_rationals(["5179/57600 0 7571/16695 393/640 -92097/339200 187/2100 1/40"])[0],
        dense=_rationals([
            "1 -8048581381/2820520608 8663915743/2820520608 -12715105075/11282082432",
            "0 0 0 0",
            "0 131558114200/32700410799 -68118460800/10900136933 87487479700/32700410799",
            "0 -1754552775/470086768 14199869525/1410260304 -10690763975/1880347072",
            "0 127303824393/49829197408 -318862633887/49829197408 701980252875/199316789632",
            "0 -282668133/205662961 2019193451/616988883 -1453857185/822651844",
            "0 40617522/29380423 -110615467/29380423 69997945/29380423"]),
    ),
}


_T = 1.0 / 3.0

#: The Runge–Kutta methods, in registry order: paper 2's table (Euler, RK2, RK4, Merson) with Heun (the
#: trapezoid variant of its RK2 row), Bogacki–Shampine 3(2), the paper's predictor–corrector RK2
#: (Euler predictor, one trapezoid correction: Heun's coefficients under its own name, so that the claim
#: "the predictor–corrector version loses the implicit method's stability" can be checked), and
#: Dormand–Prince 5(4), the pair recommended for error control (``"dopri5-adaptive"``). Adding a
#: tableau here (or :func:`lpre_sym.integrate.registry.register`) makes it a method of ``simulate``,
#: ``jit=True``, ``codegen`` and ``fmu``; one with an embedded estimate also ``NAME-adaptive``.
RUNGE_KUTTA = (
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
           [_T, 0, 0, 0, 0],
           [1 / 6, 1 / 6, 0, 0, 0],
           [1 / 8, 0, 3 / 8, 0, 0],
           [1 / 2, 0, -3 / 2, 2, 0]],
        b=[1 / 6, 0, 0, 2 / 3, 1 / 6],
        c=[0, _T, _T, 0.5, 1],
        error_weights=[2 / 30, 0, -9 / 30, 8 / 30, -1 / 30],
        # Merson's classical step control: estimate O(h^5) for linear problems, O(h^4) nonlinear
        order=4, cost_weight=6, error_order=4,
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
    ButcherTableau(
        "rk2-pc", A=[[0, 0], [1, 0]], b=[0.5, 0.5], order=2, cost_weight=2,
        description="RK2 as predictor–corrector: Euler predictor, one trapezoid corrector",
        operations="5…6", memory="(2+3)n", label="RK2-PC",
    ),
    ButcherTableau(
        "dopri5", **EXACT["dopri5"], order=5, error_order=4,
        description="Dormand–Prince 5(4), 7 stages, FSAL (F7 = f at the new point); advances the 5th-order "
                    "solution, error from the embedded 4th-order one; continuous extension of order 4",
        label="DP5(4)",
    ),
)
