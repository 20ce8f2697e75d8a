"""Rational approximants of the delay link exp(-z), z = s*tau (paper 1).

A delay link ``y(t) = x(t - tau)`` has the transfer function ``exp(-s*tau)``.
To analyse a delay system by the spectrum of one matrix, each delay is replaced
by a fractional rational function ``F(z) = B_m(z)/A_n(z)`` of ``z = s*tau``,
which adds ``n`` states per delay. This module holds the approximant families
of the paper *as data*: the coefficients are derived here with sympy in exact
rational arithmetic (``pi`` kept symbolic), never typed in, and converted to
floats only at the end.

Families (spec strings; see :data:`FAMILIES`):

==================  ===========================================================
``pade:n``          Padé P_{n,n} of exp(-z) (all-pass)
``pade:m,n``        Padé P_{m,n}, numerator degree m <= n
``taylor:n``        T_{n,n} = trunc exp(-z/2) / trunc exp(z/2) (all-pass)
``taylor0:n``       T_{0,n} = 1 / (1 + z + ... + z^n/n!)
``product:n``       product-expansion n,n form E_n(-z/2)/E_n(z/2) (all-pass)
``product0:n``      product-expansion 0,n form 1/E_n(z)
``chain:k*SPEC``    k equal links in series, each SPEC applied to z/k
==================  ===========================================================

``E_n(z) = C_kc(z) + z*S_ks(z)`` truncates the products of eq. (12),
``C_kc = prod_{i<=kc} (1 + 4z^2/((2i-1)^2 pi^2))``,
``S_ks = prod_{i<=ks} (1 + z^2/(i^2 pi^2))``, with ``kc = n/2, ks = n/2 - 1``
for even ``n`` and ``kc = ks = (n-1)/2`` for odd ``n``; this reproduces the
paper's Tables 1-2.

Numerics never go through an expanded high-order polynomial: poles and zeros
are found per elementary link (in high precision, from the exact
coefficients), responses are products of per-factor responses, and
:meth:`Approximant.realization` is a cascade of small real sections.
"""

from __future__ import annotations

import functools
import math
import re
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
import sympy

from ..core.validate import check_real
from ..errors import DelayError, SpecError, UnstableApproximantWarning, warn
from .polynomials import ascending_floats, is_hurwitz, polynomial_roots
from .sections import cascade, series

__all__ = [
    "Approximant",
    "approximant",
    "select",
    "error_table",
    "FAMILIES",
    "DEFAULT_CANDIDATES",
    "MAX_DEGREE",
    "MAX_ORDER",
    "Z",
]

#: The symbol ``z = s*tau`` of the exact polynomials.
Z = sympy.Symbol("z")

#: Largest degree of one elementary (non-chain) link.
MAX_DEGREE = 40
#: Largest total order (states per delay) of any approximant, chains included.
MAX_ORDER = 400

#: The approximant families: name -> (spec forms, description). Usable for help text.
FAMILIES: Dict[str, Tuple[str, str]] = {
    "pade": ("pade:n | pade:m,n",
             "Pade P_{m,n} of exp(-z), numerator degree m <= n (pade:n = P_{n,n}, all-pass)"),
    "taylor": ("taylor:n",
               "Taylor T_{n,n} = truncated exp(-z/2) / truncated exp(z/2) (all-pass)"),
    "taylor0": ("taylor0:n",
                "Taylor T_{0,n} = 1/(1 + z + ... + z^n/n!) (unstable for n >= 5)"),
    "product": ("product:n",
                "product-expansion n,n form E_n(-z/2)/E_n(z/2) of eq. (12) (all-pass)"),
    "product0": ("product0:n",
                 "product-expansion 0,n form 1/E_n(z) of eq. (12)"),
    "chain": ("chain:k*SPEC",
              "k equal links in series, each SPEC applied to z/k, "
              "e.g. chain:4*pade:1 = R_4(11), chain:3*taylor0:2 = R_3(02)"),
}

_VALID_FORMS = (
    "valid forms: pade:n, pade:m,n (0 <= m <= n), taylor:n, taylor0:n, product:n, "
    "product0:n, chain:k*SPEC (k >= 1, SPEC any form, nested chains allowed); "
    f"1 <= n <= {MAX_DEGREE}, total order <= {MAX_ORDER}; "
    "e.g. 'pade:4', 'pade:2,3', 'chain:4*pade:1'"
)

_RE_PADE = re.compile(r"^pade:(\d+)(?:,(\d+))?$")
_RE_SIMPLE = re.compile(r"^(taylor|taylor0|product|product0):(\d+)$")
_RE_CHAIN = re.compile(r"^chain:(\d+)\*(.+)$")


def _spec_error(spec, reason: str) -> SpecError:
    return SpecError(f"invalid approximant spec {spec!r}: {reason}; {_VALID_FORMS}")


# ---------------------------------------------------------------------------
# parsing
# ---------------------------------------------------------------------------

def _parse(spec: str, original) -> Tuple[Tuple[str, int, int], int]:
    """Parse a normalised spec into ((family, m, n), k): an elementary link and
    its chain count (nested chains multiply out)."""
    m_chain = _RE_CHAIN.match(spec)
    if m_chain:
        k = int(m_chain.group(1))
        if k < 1:
            raise _spec_error(original, f"chain count must be >= 1, got {k}")
        if k > MAX_ORDER:
            raise _spec_error(original, f"chain count {k} exceeds {MAX_ORDER}")
        link, k_inner = _parse(m_chain.group(2), original)
        k_total = k * k_inner
        if k_total * link[2] > MAX_ORDER:
            raise _spec_error(original, f"total order {k_total * link[2]} exceeds {MAX_ORDER}")
        return link, k_total
    m_pade = _RE_PADE.match(spec)
    if m_pade:
        if m_pade.group(2) is None:
            m = n = int(m_pade.group(1))
        else:
            m, n = int(m_pade.group(1)), int(m_pade.group(2))
            if m > n:
                raise _spec_error(original, f"numerator degree m={m} exceeds n={n} (need m <= n)")
        _check_degree(n, original)
        return ("pade", m, n), 1
    m_simple = _RE_SIMPLE.match(spec)
    if m_simple:
        family, n = m_simple.group(1), int(m_simple.group(2))
        _check_degree(n, original)
        m = 0 if family.endswith("0") else n
        return (family, m, n), 1
    if spec.startswith("chain:"):
        raise _spec_error(original, "a chain is written chain:k*SPEC with k >= 1")
    raise _spec_error(original, "not understood")


def _check_degree(n: int, original) -> None:
    if n < 1:
        raise _spec_error(original, f"degree n must be >= 1, got {n}")
    if n > MAX_DEGREE:
        raise _spec_error(original, f"degree n={n} exceeds {MAX_DEGREE} (use a chain for higher orders)")


def _link_spec(link: Tuple[str, int, int]) -> str:
    family, m, n = link
    if family == "pade":
        return f"pade:{n}" if m == n else f"pade:{m},{n}"
    return f"{family}:{n}"


def _normalise(spec) -> str:
    if isinstance(spec, Approximant):
        return spec.spec
    if not isinstance(spec, str):
        raise _spec_error(spec, f"expected a string, got {type(spec).__name__}")
    return re.sub(r"\s+", "", spec).lower()


# ---------------------------------------------------------------------------
# exact construction (sympy)
# ---------------------------------------------------------------------------

def _trunc_exp(z, n: int):
    """1 + z + z^2/2! + ... + z^n/n! (exact)."""
    return sympy.Add(*[z ** k / sympy.factorial(k) for k in range(n + 1)])


def _product_exp(z, n: int):
    """E_n(z) = C_kc(z) + z*S_ks(z), the truncated products of eq. (12)."""
    if n % 2 == 0:
        kc, ks = n // 2, n // 2 - 1
    else:
        kc = ks = (n - 1) // 2
    c = sympy.Mul(*[1 + 4 * z ** 2 / ((2 * i - 1) ** 2 * sympy.pi ** 2) for i in range(1, kc + 1)])
    s = sympy.Mul(*[1 + z ** 2 / (i ** 2 * sympy.pi ** 2) for i in range(1, ks + 1)])
    return c + z * s


def _pade_exact(m: int, n: int):
    """Padé P_{m,n} of exp(-z), eq. (15): the classical closed form
    b_k = (-1)^k m!/(m-k)! (m+n-k)!/(m+n)!/k!,  a_k = n!/(n-k)! (m+n-k)!/(m+n)!/k!."""
    f = sympy.factorial
    num = sympy.Add(*[(-1) ** k * f(m) / f(m - k) * f(m + n - k) / f(m + n) / f(k) * Z ** k
                      for k in range(m + 1)])
    den = sympy.Add(*[f(n) / f(n - k) * f(m + n - k) / f(m + n) / f(k) * Z ** k
                      for k in range(n + 1)])
    return num, den


def _link_exact(link: Tuple[str, int, int]):
    """Exact (num, den) expressions in Z of one elementary link."""
    family, m, n = link
    if family == "pade":
        num, den = _pade_exact(m, n)
    elif family == "taylor":
        num, den = _trunc_exp(-Z / 2, n), _trunc_exp(Z / 2, n)
    elif family == "taylor0":
        num, den = sympy.Integer(1), _trunc_exp(Z, n)
    elif family == "product":
        num, den = _product_exp(-Z / 2, n), _product_exp(Z / 2, n)
    elif family == "product0":
        num, den = sympy.Integer(1), _product_exp(Z, n)
    else:  # pragma: no cover - the parser admits no other family
        raise SpecError(f"unknown family {family!r}")
    return _normalised_pair(num, den)


def _normalised_pair(num, den):
    pn = sympy.Poly(sympy.expand(num), Z)
    pd = sympy.Poly(sympy.expand(den), Z)
    c0 = pd.coeff_monomial(1)
    return (sympy.Poly(sympy.expand(pn.as_expr() / c0), Z),
            sympy.Poly(sympy.expand(pd.as_expr() / c0), Z))


# ---------------------------------------------------------------------------
# realisation: cascade of first- and second-order real sections
# ---------------------------------------------------------------------------

# ---------------------------------------------------------------------------
# the Approximant object
# ---------------------------------------------------------------------------

def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    a.setflags(write=False)
    return a


class Approximant:
    """A rational approximant ``W(z) ≈ exp(-z)`` of the delay link, ``z = s*tau``.

    Immutable; obtain one with :func:`approximant` (cached by spec).

    Attributes
    ----------
    spec : str
        Canonical spec (lower case, ``pade:n,n`` written ``pade:n``, nested
        chains multiplied out: ``chain:2*chain:3*pade:1`` is ``chain:6*pade:1``).
    family : str
        ``"pade"``, ``"taylor"``, ``"taylor0"``, ``"product"``, ``"product0"``
        or ``"chain"``.
    order : int
        Degree of the denominator = states added per delay.
    num, den : numpy.ndarray
        Float coefficients in ascending powers of ``z``, ``den[0] == 1`` (for chains those of the expanded
        product; informational only — at very high chain orders the top coefficients underflow. Nothing
        numerical in this module uses them).
    num_exact, den_exact : sympy.Poly
        Exact polynomials in :data:`Z` (rationals, ``sympy.pi`` symbolic),
        constant term of ``den_exact`` equal to 1.
    links : tuple
        ``(link, k)``: the elementary (non-chain) link approximant and the
        number of equal links in series; ``(self, 1)`` for a non-chain.
    poles, zeros : numpy.ndarray
        Complex poles/zeros in the z-plane (per link, scaled by ``k``, repeated).
    is_stable : bool
        Every pole strictly in the open left half-plane, decided exactly by
        Routh–Hurwitz on the link's exact denominator.

    Examples
    --------
    >>> from lpre_sym.delays.approximants import approximant
    >>> a = approximant("pade:2")
    >>> a.den.tolist()
    [1.0, 0.5, 0.08333333333333333]
    >>> a.order, a.is_stable
    (2, True)
    >>> err_amp, err_phase_deg = a.errors(1.0)
    >>> err_amp < 1e-12 and err_phase_deg < 0.1
    True
    """

    __slots__ = ("_spec", "_family", "_order", "_link", "_k", "_mn", "_cache")
    _spec: str
    _family: str
    _order: int
    _link: Tuple[str, int, int]
    _k: int
    _mn: Tuple[int, int]
    _cache: Dict[str, Any]

    def __init__(self, link: Tuple[str, int, int], k: int, _parent: Optional["Approximant"] = None):
        set_ = object.__setattr__
        set_(self, "_link", link)
        set_(self, "_k", k)
        set_(self, "_mn", (link[1], link[2]))
        set_(self, "_cache", {})
        if _parent is None:  # elementary link
            set_(self, "_spec", _link_spec(link))
            set_(self, "_family", link[0])
            set_(self, "_order", link[2])
        else:
            set_(self, "_spec", f"chain:{k}*{_parent.spec}")
            set_(self, "_family", "chain")
            set_(self, "_order", link[2] * k)
        if _parent is not None:
            self._cache["link"] = _parent

    def __setattr__(self, name, value):
        raise AttributeError(f"Approximant is immutable (cannot set {name!r})")

    def __delattr__(self, name):
        raise AttributeError(f"Approximant is immutable (cannot delete {name!r})")

    def _cached(self, key, fn):
        c = self._cache
        if key not in c:
            c[key] = fn()
        return c[key]

    # -- identity ---------------------------------------------------------
    @property
    def spec(self) -> str:
        return self._spec

    @property
    def family(self) -> str:
        return self._family

    @property
    def order(self) -> int:
        return self._order

    @property
    def links(self) -> Tuple["Approximant", int]:
        if self._k == 1 and self._family != "chain":
            return (self, 1)
        return (self._cache["link"], self._k)

    def __repr__(self) -> str:
        return (f"Approximant({self._spec!r}, family={self._family!r}, order={self._order}, "
                f"stable={self.is_stable})")

    def __eq__(self, other):
        return isinstance(other, Approximant) and other._spec == self._spec

    def __hash__(self):
        return hash(("Approximant", self._spec))

    def __reduce__(self):
        return (approximant, (self._spec,))

    # -- exact and float coefficients ---------------------------------------
    def _exact_pair(self):
        def build():
            if self._family != "chain":
                return _link_exact(self._link)
            link, k = self.links
            sub = {Z: Z / k}
            num = sympy.Poly(link.num_exact.as_expr().subs(sub), Z) ** k
            den = sympy.Poly(link.den_exact.as_expr().subs(sub), Z) ** k
            return num, den
        return self._cached("exact", build)

    @property
    def num_exact(self) -> sympy.Poly:
        return self._exact_pair()[0]

    @property
    def den_exact(self) -> sympy.Poly:
        return self._exact_pair()[1]

    @property
    def num(self) -> np.ndarray:
        return self._cached("num", lambda: _readonly(ascending_floats(self.num_exact)))

    @property
    def den(self) -> np.ndarray:
        return self._cached("den", lambda: _readonly(ascending_floats(self.den_exact)))

    # -- poles, zeros, stability -------------------------------------------
    def _link_roots(self):
        """(poles, zeros, gain) of the elementary link in its own variable."""
        link, _ = self.links

        def build():
            num, den = link._exact_pair()
            gain = float(sympy.N(num.coeff_monomial(1) / den.coeff_monomial(1), 30))
            return polynomial_roots(den), polynomial_roots(num), gain
        return link._cached("roots", build)

    @property
    def poles(self) -> np.ndarray:
        def build():
            p, _, _ = self._link_roots()
            return _readonly(np.tile(p * self._k, self._k))
        return self._cached("poles", build)

    @property
    def zeros(self) -> np.ndarray:
        def build():
            _, q, _ = self._link_roots()
            return _readonly(np.tile(q * self._k, self._k))
        return self._cached("zeros", build)

    @property
    def is_stable(self) -> bool:
        link, _ = self.links
        return link._cached("stable", lambda: is_hurwitz(link.den_exact))

    def check_stable(self, name: str = "?") -> bool:
        """Warn with :class:`~lpre_sym.errors.UnstableApproximantWarning` if unstable.

        Parameters
        ----------
        name : str
            Name of the delay the approximant replaces (for the message).

        Returns
        -------
        bool
            :attr:`is_stable`.

        Examples
        --------
        >>> import warnings
        >>> from lpre_sym.delays.approximants import approximant
        >>> with warnings.catch_warnings(record=True) as w:
        ...     warnings.simplefilter("always")
        ...     approximant("taylor0:5").check_stable("d1")
        ...     print("d1" in str(w[0].message))
        False
        True
        """
        if self.is_stable:
            return True
        p = self.poles
        bad = p[p.real >= 0]
        warn(
            f"delay {name!r}: approximant {self._spec!r} is unstable "
            f"({len(bad)} pole(s) of W(z) in the closed right half-plane, e.g. z = "
            f"{bad[0]:.4g}); it adds spurious growing modes - choose a stable spec "
            f"such as 'pade:{max(1, min(self._order, MAX_DEGREE))}'",
            UnstableApproximantWarning)
        return False

    # -- frequency response --------------------------------------------------
    def __call__(self, z):
        """W at complex ``z`` (vectorised), as a product of link factors.

        Examples
        --------
        >>> from lpre_sym.delays.approximants import approximant
        >>> complex(approximant("pade:1")(0.0))
        (1+0j)
        """
        z = np.asarray(z, dtype=complex)
        p, q, g = self._link_roots()
        k = self._k
        zk = z[..., None] / k
        w = g * np.prod(1.0 - zk / q, axis=-1) / np.prod(1.0 - zk / p, axis=-1)
        return w ** k

    def response(self, wt):
        """Complex ``W(j*wt)`` (vectorised over ``wt = omega*tau``).

        Evaluated per link as ``g * prod(1 - z/z_i) / prod(1 - z/p_i)`` and
        raised to the chain count — never through an expanded polynomial.

        Parameters
        ----------
        wt : float or array_like
            Dimensionless frequency ``ω·τ`` (rad): a real number or array (else a :class:`SpecError`).

        Examples
        --------
        >>> import numpy as np
        >>> from lpre_sym.delays.approximants import approximant
        >>> w = approximant("pade:4").response(np.array([0.0, 1.0]))
        >>> np.allclose(w, np.exp(-1j * np.array([0.0, 1.0])), atol=1e-6)
        True
        """
        try:
            wt = np.asarray(wt, dtype=float)
        except (TypeError, ValueError):
            raise SpecError(f"response: `wt` must be a real number or array (ω·τ); got {wt!r}") from None
        return self(1j * wt)

    def _phase(self, wt) -> np.ndarray:
        """Continuous (unwrapped) arg W(j wt), radians.

        Each factor ``1 - j*wt/r`` moves on a straight line from 1 that does
        not cross the negative real axis (unless r is imaginary), so the sum
        of the factors' principal arguments is the exactly unwrapped phase of
        a link, independent of the sampling; links add up.
        """
        wt = np.asarray(wt, dtype=float)
        p, q, g = self._link_roots()
        zk = (1j * wt)[..., None] / self._k
        ph = (np.sum(np.angle(1.0 - zk / q), axis=-1) - np.sum(np.angle(1.0 - zk / p), axis=-1)
              + (math.pi if g < 0 else 0.0))
        return self._k * ph

    def phase_error(self, wt, *, deg: bool = True):
        """Phase error ``Δφ = arg W(j wt) + wt`` (unwrapped), degrees by default.

        Parameters
        ----------
        wt : float or array_like
            Dimensionless frequency ``ω·τ`` (rad).
        deg : bool, optional
            Degrees if true (default), radians otherwise.

        Examples
        --------
        >>> from lpre_sym.delays.approximants import approximant
        >>> float(approximant("pade:1").phase_error(0.0))
        0.0
        """
        wt = np.asarray(wt, dtype=float)
        e = self._phase(wt) + wt
        return np.degrees(e) if deg else e

    def amplitude_error(self, wt):
        """Amplitude error ``ΔA = |W(j wt)| - 1``.

        Parameters
        ----------
        wt : float or array_like
            Dimensionless frequency ``ω·τ`` (rad).

        Examples
        --------
        >>> from lpre_sym.delays.approximants import approximant
        >>> round(float(approximant("taylor0:1").amplitude_error(1.0)), 6)
        -0.292893
        """
        return np.abs(self.response(wt)) - 1.0

    def errors(self, wt_max: float, n: int = 2001) -> Tuple[float, float]:
        """Maximum errors over ``0 <= wt <= wt_max`` (``n`` equally spaced samples).

        Parameters
        ----------
        wt_max : float
            Upper end of the dimensionless frequency range ``ω·τ`` (rad), non-negative.
        n : int, optional
            Number of equally spaced samples, both ends included (default 2001).

        Returns
        -------
        (float, float)
            ``max |ΔA|`` and ``max |Δφ|`` in degrees.

        Examples
        --------
        >>> from lpre_sym.delays.approximants import approximant
        >>> dA, dphi = approximant("taylor0:1").errors(1.0)
        >>> round(dA, 4), round(dphi, 2)
        (0.2929, 12.3)
        """
        wt_max = check_real(wt_max, "wt_max", "errors", nonneg=True)
        wt = np.linspace(0.0, float(wt_max), int(n))
        return (float(np.max(np.abs(self.amplitude_error(wt)))),
                float(np.max(np.abs(self.phase_error(wt)))))

    # -- state space -------------------------------------------------------
    def realization(self):
        """State-space realisation ``(A, B, C, D)`` of ``W`` in the variable ``z``.

        With a delay ``tau``: ``dxi/dt = (A xi + B u)/tau``, ``y = C xi + D u``.
        Shapes ``(n, n), (n, 1), (1, n), (1, 1)``, ``n = order``.

        Built to stay well conditioned at high order: the companion (controllable canonical) form of one
        expanded polynomial, as in the paper's eq. (11), has coefficients spanning tens of orders of magnitude
        (``z^n/n!``, ``(1 + z/k)^k``) and its eigenvalues are catastrophically sensitive to rounding. Instead a
        single link of degree n is a cascade of first- and second-order real sections built from its
        (high-precision) poles and zeros — complex pairs in modal form ``[[σ, ω], [-ω, σ]]``, real poles as
        first-order lags, each section with unit DC gain and balanced ``B``/``C`` — and a chain is its links in
        series, giving a block lower-triangular ``A``.

        Examples
        --------
        >>> import numpy as np
        >>> from lpre_sym.delays.approximants import approximant
        >>> a = approximant("pade:3")
        >>> A, B, C, D = a.realization()
        >>> w = 0.7
        >>> g = (C @ np.linalg.solve(1j * w * np.eye(3) - A, B) + D)[0, 0]
        >>> bool(abs(g - a.response(w)) < 1e-12)
        True
        """
        def build():
            link, k = self.links
            p, q, g = self._link_roots()
            A, B, C, D = link._cached("ss", lambda: cascade(p, q, g))
            if k == 1:
                return A, B, C, D
            r = math.sqrt(k)
            one = (A * k, B * r, C * r, D)
            return series([one] * k)
        A, B, C, D = self._cached("realization", build)
        return A.copy(), B.copy(), C.copy(), D.copy()


# ---------------------------------------------------------------------------
# public constructors and selection
# ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=512)
def _build(canonical: str) -> Approximant:
    link, k = _parse(canonical, canonical)
    base = _LINKS(link)
    if canonical.startswith("chain:"):
        return Approximant(link, k, _parent=base)
    return base


@functools.lru_cache(maxsize=256)
def _LINKS(link: Tuple[str, int, int]) -> Approximant:
    return Approximant(link, 1)


def approximant(spec) -> Approximant:
    """The approximant named by ``spec`` (cached).

    Parameters
    ----------
    spec : str or Approximant
        One of ``pade:n``, ``pade:m,n`` (0 <= m <= n), ``taylor:n``,
        ``taylor0:n``, ``product:n``, ``product0:n``, ``chain:k*SPEC``, with
        ``1 <= n <= 40`` and total order <= 400. Whitespace and case are
        ignored. An :class:`Approximant` is returned as is.

    Returns
    -------
    Approximant

    Raises
    ------
    SpecError
        (a ``ValueError``) for anything else; the message repeats the spec
        and lists the valid forms.

    Examples
    --------
    >>> from lpre_sym.delays.approximants import approximant
    >>> approximant("pade:2").num_exact.as_expr()
    z**2/12 - z/2 + 1
    >>> approximant(" CHAIN:4*pade:1 ").spec
    'chain:4*pade:1'
    >>> approximant("chain:4*pade:1").links[1]
    4
    """
    if isinstance(spec, Approximant):
        return spec
    s = _normalise(spec)
    link, k = _parse(s, spec)  # errors quote the caller's spelling
    if _RE_CHAIN.match(s):
        canonical = f"chain:{k}*{_link_spec(link)}"
    else:
        canonical = _link_spec(link)
    return _build(canonical)


def _default_candidates() -> Tuple[str, ...]:
    c = [f"pade:{n}" for n in range(1, 9)]
    c += [f"product:{n}" for n in range(1, 7)]
    c += [f"chain:{k}*pade:1" for k in range(2, 41)]
    c += [f"chain:{k}*pade:2" for k in range(2, 21)]
    c += [f"chain:{k}*pade:3" for k in range(2, 14)]
    return tuple(c)


#: Default candidates of :func:`select`: pade:1..8, product:1..6,
#: chain:2..40*pade:1, chain:2..20*pade:2, chain:2..13*pade:3 (at most 40 states).
DEFAULT_CANDIDATES: Tuple[str, ...] = _default_candidates()


def select(taus, f_max: float, *, phase_tol: float = 10.0, amp_tol: float = 0.05,
           candidates: Sequence[str] = DEFAULT_CANDIDATES) -> List[str]:
    """Choose, per delay, the cheapest approximant accurate up to ``f_max``.

    For each ``tau`` the errors are taken over ``0 <= wt <= 2*pi*f_max*tau``
    (see :meth:`Approximant.errors`); among the *stable* candidates whose
    ``max |Δφ| <= phase_tol`` (degrees) and ``max |ΔA| <= amp_tol``, the one
    with the fewest states wins, ties going to the smaller phase error.

    Parameters
    ----------
    taus : float or sequence of float
        Delays in seconds (> 0).
    f_max : float
        Upper frequency of interest, Hz (> 0).
    phase_tol : float, optional
        Accepted phase error, degrees (the paper accepts 10-15).
    amp_tol : float, optional
        Accepted absolute amplitude error.
    candidates : sequence of str, optional
        Specs to choose from; default :data:`DEFAULT_CANDIDATES`.

    Returns
    -------
    list of str
        One canonical spec per delay.

    Raises
    ------
    SpecError
        If a candidate is not a valid spec, a tolerance or ``f_max`` is not
        positive, or no candidate qualifies for some delay (the message says
        which tolerance failed and suggests what to add).
    DelayError
        If a delay is not finite and positive.

    Examples
    --------
    >>> from lpre_sym.delays.approximants import select
    >>> select([0.0019, 0.032], 50.0)
    ['pade:1', 'product:6']
    """
    scalar = np.isscalar(taus)
    tau_list = [taus] if scalar else list(taus)
    for name, v in (("f_max", f_max), ("phase_tol", phase_tol), ("amp_tol", amp_tol)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
            raise SpecError(f"`{name}` must be a finite positive number, got {v!r}")
    cands = [approximant(c) for c in candidates]
    stable = [a for a in cands if a.is_stable]
    if not stable:
        raise SpecError(f"none of the candidates {list(candidates)!r} is stable")
    stable.sort(key=lambda a: a.order)
    out = []
    for tau in tau_list:
        if not (isinstance(tau, (int, float, np.floating, np.integer)) and np.isfinite(tau) and tau > 0):
            raise DelayError(f"delay tau must be a finite positive number of seconds, got {tau!r}")
        wt_max = 2.0 * math.pi * f_max * float(tau)
        best, best_err = None, math.inf
        best_phase = math.inf
        best_amp = math.inf
        for a in stable:
            if best is not None and a.order > best.order:
                break
            dA, dphi = a.errors(wt_max)
            best_phase = min(best_phase, dphi)
            best_amp = min(best_amp, dA)
            if dA <= amp_tol and dphi <= phase_tol:
                if dphi < best_err:
                    best, best_err = a, dphi
        if best is None:
            raise SpecError(
                f"no candidate approximant meets the tolerances for tau = {tau} s up to "
                f"f_max = {f_max} Hz (wt_max = {wt_max:.4g}): the best phase error is "
                f"{best_phase:.3g} deg (phase_tol = {phase_tol}) and the best amplitude "
                f"error {best_amp:.3g} (amp_tol = {amp_tol}); "
                f"{'phase_tol' if best_phase > phase_tol else 'amp_tol'} failed - add larger "
                f"candidates (e.g. 'pade:{MAX_DEGREE // 2}', 'chain:20*pade:3') or relax it")
        out.append(best.spec)
    return out


def error_table(specs: Iterable[str], wt_max: float, *, n: int = 2001) -> List[dict]:
    """Error rows for a list of specs over ``0 <= wt <= wt_max`` (for the CLI).

    Parameters
    ----------
    specs : iterable of str
        Approximant specs (the grammar of :func:`approximant`).
    wt_max : float
        The band's upper end, ωτ (radians).
    n : int, keyword-only
        Sample points of the band.

    Returns
    -------
    list of dict
        Keys ``spec``, ``order``, ``stable``, ``max_dA``, ``max_dphi_deg``.

    Examples
    --------
    >>> from lpre_sym.delays.approximants import error_table
    >>> row = error_table(["pade:1"], 1.0)[0]
    >>> row["spec"], row["order"], row["stable"], round(row["max_dphi_deg"], 3)
    ('pade:1', 1, True, 4.166)
    """
    rows = []
    for s in specs:
        a = approximant(s)
        dA, dphi = a.errors(wt_max, n=n)
        rows.append({"spec": a.spec, "order": a.order, "stable": a.is_stable,
                     "max_dA": dA, "max_dphi_deg": dphi})
    return rows
