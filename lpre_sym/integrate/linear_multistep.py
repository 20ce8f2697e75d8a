"""Linear multistep methods as data: :class:`LinearMultistep` (Adams–Bashforth, implicit Euler, trapezoid, BDF2).

The order conditions are checked in exact rational arithmetic when a method
is built; the same region, ray and step-advice functions as for
:class:`~lpre_sym.integrate.tableaux.ButcherTableau` apply. Paper 2 (Nei,
2022) argues against both families: parasitic roots shrink the explicit ones'
stability regions and they need a starting procedure at every start from a
steady state; the implicit ones' regions cover much of the right half-plane,
where a physically unstable root looks stable.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SpecError
from .tableaux import _EPS, _accuracy_margin, _weight

__all__ = ["LinearMultistep", "LINEAR_MULTISTEP"]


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
    description : str
        One line for tables and plots.
    label : str
        Display name (default ``name``).
    starter : str
        The one-step method that provides the first ``k − 1`` points (and
        restarts after a limit switches).
    operations, memory : str
        Table entries (operation count, memory) as quoted.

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
        """Normalisation weight (as :meth:`ButcherTableau.cost`).

        Parameters
        ----------
        weight : {"stages", "paper"}, float or None
            ``"stages"``: ``N_f`` (:attr:`stages`); ``"paper"``: :attr:`cost_weight`; a positive float is
            returned as given; None: no normalisation (unit weight).
        """
        return _weight(self, weight)

    # ---- roots of ρ(ζ) − zσ(ζ) --------------------------------------------
    def roots(self, z):
        """All roots ``ζ_i(z)``, shape ``z.shape + (k,)``, sorted by decreasing modulus.

        Where ``α_k − zβ_k = 0`` (an implicit method at ``z = 1/β_k``) one root
        is infinite.

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ`` of the complex plane.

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

        Parameters
        ----------
        hlam : complex or array_like
            The point(s) ``hλ`` of the complex plane.

        Examples
        --------
        >>> from lpre_sym.methods import method
        >>> round(method("implicit-euler").distorted(-0.1).real, 10)   # ln(1/1.1)
        -0.0953101798
        """
        _, _, w = self._split(hlam)
        return complex(w) if np.ndim(w) == 0 else w

    def accuracy_margin(self, z, tol=0.10, damping_tol=0.01):
        """Normalised distortion of the principal root: ``<= 1`` inside the accuracy region.

        As :meth:`ButcherTableau.accuracy_margin`, on the principal root; a real ``z`` whose
        principal root is complex or not positive is inaccurate.

        Parameters
        ----------
        z : complex or array_like
            The point(s) ``hλ``; a point with ``Im z == 0`` exactly is judged by the real criterion.
        tol : float
            Relative tolerance on the time constant (real ``z``) and on the natural frequency
            (complex ``z``); positive.
        damping_tol : float
            Absolute tolerance on the damping ratio (complex ``z``); positive.
        """
        z = np.asarray(z, dtype=complex)
        w = np.asarray(self.distorted(z), dtype=complex)
        _, _, wr = self._split(z.real)
        positive = np.isfinite(wr) & (wr.imag == 0)   # principal root real and > 0
        return _accuracy_margin(z, w, positive, tol, damping_tol)

    def accurate(self, z, tol=0.10, damping_tol=0.01):
        """Boolean mask of the accuracy region (paper 2's criteria, on the principal root).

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



#: The linear multistep methods, in registry order (see :data:`lpre_sym.integrate.tableaux.RUNGE_KUTTA`).
LINEAR_MULTISTEP = tuple(_multistep_entries())
