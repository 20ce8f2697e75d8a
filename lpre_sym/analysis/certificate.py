"""A stability verdict for the whole half-plane, certified.

:func:`stability` answers "is there a characteristic root with
Re λ ≥ −margin?" for the exact (unapproximated) linearised delay system, not
for a frequency band: it bounds every such root a priori, counts the roots in
the bounded region by the argument principle and finds each of them.

The bound
---------
With the algebraic variables eliminated (index 1: z = −g_z⁻¹(g_x x + g_d d)),
a root λ with eigenvector (x, d) satisfies

    λx = A0 x + F d,        (I − E(λ) Ed) d = E(λ) Ex x,        E(λ) = diag(e^{−λτ_k}),

A0 = f_x − f_z g_z⁻¹ g_x, F = f_d − f_z g_z⁻¹ g_d, Ex = e_x − e_z g_z⁻¹ g_x,
Ed = e_d − e_z g_z⁻¹ g_d (Ed couples delays: a delay of a delay, or a delay
of an algebraic variable that depends on a delay). On Re λ ≥ −μ (μ the
margin) |E(λ)| ≤ Q = diag(e^{μτ_k}) entrywise.

* If ρ(Q|Ed|) < 1, then ρ(E(λ)Ed) ≤ ρ(|E||Ed|) ≤ ρ(Q|Ed|) < 1, so I − E Ed is
  invertible (x ≠ 0) and λ is an eigenvalue of
  T(λ) = A0 + F (I − E Ed)⁻¹ E Ex. Entrywise |(I − E Ed)⁻¹E| ≤ Σ_j (Q|Ed|)^j Q
  = (I − Q|Ed|)⁻¹Q, and for any real shift c, |λ − c| ≤ ρ(T − cI) ≤
  ρ(|T − cI|) ≤ R_c = ρ(|A0 − cI| + |F|(I − Q|Ed|)⁻¹Q|Ex|) (the spectral
  radius is monotone on nonnegative matrices). For a retarded system (no
  cycle in Ed) T(λ) = A0 + Σ_p e^{−λθ_p} A_p exactly (θ_p the delays and
  their chained sums) and the sharper R_c = ρ(|A0 − cI| + Σ_p |A_p| e^{μθ_p})
  is used — with c = 0 this is ρ of |A0| + Σ|A_k| e^{μτ_k} ≤ ‖A0‖ + Σ‖A_k‖e^{μτ_k},
  and it does not depend on the scaling of the variables.
* So every root with Re λ ≥ −μ lies in the disc |λ − c| ≤ R_c; c is chosen
  among a few shifts (0 and negative ones, which help stiff systems) to make
  the rectangle re_lo ≤ Re λ ≤ c + R_c, |Im λ| ≤ w holding the disc's part in
  the half-plane smallest. If the disc does not reach the half-plane at all,
  there is no root there and nothing needs counting.
* A neutral system (a cycle in Ed: a delayed algebraic loop) has chains of
  roots along the zeros of det(I − E(λ)Ed). ρ(Q|Ed|) < 1 — for μ = 0 the
  condition ρ(|Ed|) < 1, sufficient for the strong stability of the
  difference operator d(t) = Σ Ed_k d(t − τ_k) — keeps every chain left of
  Re λ = −μ and gives the bound above: a "neutral" certificate. When
  ρ(Q|Ed|) ≥ 1 the exact condition on the difference operator is used
  (:mod:`lpre_sym.analysis.neutral`): for commensurate delays the chains
  are the lines Re λ = −ln|z_j|/h of the roots z_j of det(I − Σ E_k z^{n_k}),
  otherwise Hale's strong stability sup_θ ρ(Σ E_k e^{iθ_k}) < 1. When the
  loop has no zero in Re λ ≥ −μ, the entrywise maximum N of
  |(I − E(λ)Ed)⁻¹E(λ)| on the torus (maximum principle) replaces
  (I − Q|Ed|)⁻¹Q in the bound and the count proceeds as above. A
  commensurate chain right of the line is a certified instability (the
  roots approach it). Otherwise no finite contour covers the half-plane;
  the roots of a box reaching several chain periods high are searched, and
  a root found there is a certified instability; if none is found,
  :class:`SpectrumError`.

With ``proof=True`` every step is re-done in ball arithmetic
(:mod:`lpre_sym.analysis.proof`).

The count
---------
The rectangle's boundary (left edge at Re λ = −μ − ε, ε = 1e-9·max(1, |μ|))
is followed by the argument principle on Δ(λ) = det N(λ),

    N(λ) = [[λI − A0, −F], [−E(λ)Ex, I − E(λ)Ed]],

the (x, d) characteristic matrix above (retarded and neutral systems
alike); the count is the number of roots with Re λ > −μ − ε, conjugates and
multiplicities included. A root within ε left of the line counts as on it
(conservative: a marginal root makes the verdict "not stable").

The count is *validated*: the polyline of the adaptive sampling (see
:mod:`lpre_sym.analysis.contour`) is checked segment by segment, and a segment
that fails is cut and checked again. On a segment with midpoint m and
half-length r, take constant positive diagonal scalings D1 (rows: delay row
k by its largest term at m, then equilibration) and D2 (columns); they
change neither the zeros nor the phase. For |λ − m| ≤ r, with
|e^{−λτ} − e^{−mτ}| ≤ |e^{−mτ}|(e^{rτ} − 1),

    ‖D1(N(λ) − N(m))D2‖₂² ≤ (r·max_i d1_i d2_i)²
        + Σ_k ((e^{rτ_k} − 1)·d1_k|e^{−mτ_k}|·‖[Ex_k, Ed_k]D2‖)² = Lr²

(the state rows differ by (λ − m)I, delay row k by a multiple of
[Ex_k, Ed_k]). If q = Lr/σ_min(D1N(m)D2) ≤ 1/2, then
X(λ) = (D1N(m)D2)⁻¹D1(N(λ) − N(m))D2 has ‖X‖₂ ≤ q < 1 on the segment: N is
nonsingular there, and the phase change of Δ from m to λ is Σ_j Arg(1 + x_j),
x_j the eigenvalues of X(λ), of modulus ≤ q. It is at most
(arcsin q/q)·‖X‖_* ≤ (arcsin q/q)·Ln/σ_min (Ln the same bound on the nuclear
norm); when twice that is below 3π/4 the principal angle of Δ(b)/Δ(a) is
the exact phase change along the segment [a, b]. Otherwise the segment is
sampled so that the phase moves by less than 3π/4 between samples, from
|d arg Δ/dλ| ≤ ‖D1N′D2‖_*/((1 − q)σ_min). Counts use the mirror symmetry
Δ(λ̄) = conj Δ(λ) (real A0, F, Ex, Ed): the lower half of the boundary is
the mirror of the upper half, root-free with the opposite phase change
traversed the other way, so the count is the upper half's phase change
divided by π; it must be within 1e-6 of an integer.

The same bounds are also taken direction by direction, through an
approximate inverse Y ≈ (D1N(m)D2)⁻¹ checked by η ≥ ‖I − Y·D1N(m)D2‖ < 1/2
(then ‖(D1N(m)D2)⁻¹B‖ ≤ ‖YB‖/(1 − η) for any B): the change is (λ − m)·Dx on
the state rows plus a rank-one term per delay row, so
‖X‖₂ ≤ (r‖YDx‖_F + Σ_k (e^{rτ_k} − 1)|e^{−mτ_k}|·‖Ye_k‖·‖w_k‖)/(1 − η), w_k the
scaled row d1_k[Ex_k, Ed_k]D2 (and likewise the nuclear norm and the
derivative). The smaller of the two is used: where N(m) is ill-conditioned
in directions the change does not excite (the imaginary axis of a lightly
damped engine model) it needs several times fewer segments.

Rounding: σ_min is lowered by 16·n·ε·σ_max (a backward-error bound of the
SVD and of the matrix entries, n = n_x + n_d), η and the norms through Y
by 16·n·ε times the sizes of the products, and the bounds are rounded up;
the certificate is validated up to that rounding margin for the reduced
matrices as computed — it is not interval arithmetic. Models with more than
60 unknowns n_x + n_d keep the adaptive count alone (an O(n³) SVD per
segment and thousands of segments: too slow for a default), and their certificate
says "not validated" (``details["validated"]``).

A count above zero is matched by finding every root (seeds, Newton, the
completeness check of :func:`lpre_sym.exact_spectrum`); a mismatch
raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..core.validate import check_bool, check_int, check_range
from ..errors import SpecError, SpectrumError
from . import proof as _proof
from . import validated as _validated
from .contour import _check_box_budget, _region, _seeds
from .determinant import _Det, re_bound
from .equilibrate import equilibrated
from .linear import DelayedLinearization, delayed_linearization
from .neutral import difference_operator, strong_region
from .spectrum import MAX_POINTS_CAP, _Search

__all__ = ["stability", "StabilityCertificate"]

#: margin·τ_max may not exceed this: e^{margin·τ} bounds the delayed terms on the half-plane, and beyond
#: e^{50} ≈ 5e21 the region holding the roots is too large for any count (see :func:`stability`).
MARGIN_TAU_MAX = 50.0


@dataclass(frozen=True)
class StabilityCertificate:
    """The certified answer of :func:`stability`.

    Attributes
    ----------
    stable : bool
        True iff no characteristic root has Re λ ≥ −margin.
    roots : numpy.ndarray
        Every root with Re λ ≥ −margin (conjugates and multiple roots
        repeated), sorted by real part, largest first. For a neutral system
        with an unstable difference operator: the roots found in the
        searched box (``complete`` is then False: more lie higher).
    bound : float
        Every root with Re λ ≥ −margin has |λ| ≤ bound (inf when no bound
        exists: ``complete`` False).
    count : int
        The argument-principle count of roots in the certified region (equal
        to ``roots.size`` when ``complete``).
    margin : float
        The half-plane is Re λ ≥ −margin.
    kind : str
        ``"retarded"`` (no delayed algebraic loop; a delay-free model too) or
        ``"neutral"`` (the difference-operator test was needed).
    region : str
        The region the certificate covers, in words.
    complete : bool
        True when ``roots`` is every root of the half-plane.
    details : dict
        ``rho_neutral`` (ρ(e^{μτ}|Ed|)), ``center``/``radius`` of the disc,
        ``box`` (the counted rectangle), ``contour_points`` (samples and
        verified segments), ``seeds``, ``validated`` (True when every count
        the verdict rests on was validated segment by segment, or none was
        needed; see the module docstring) and ``segments`` (how many
        contour segments were verified); ``difference_operator`` (a
        :class:`lpre_sym.analysis.neutral.DifferenceOperator`) for a neutral
        loop whose essential chain was needed; ``proof`` (with
        ``proof=True``: what was proved, or why not).
    proved : bool
        True when the verdict was proved in ball arithmetic (``proof=True``;
        see :mod:`lpre_sym.analysis.proof`): the bound, the count and the
        root enclosures, for the linearisation with the floating-point
        Jacobian entries as given.
    """

    stable: bool
    roots: np.ndarray
    bound: float
    count: int
    margin: float
    kind: str
    region: str
    complete: bool = True
    model: str = ""
    details: dict = field(default_factory=dict, compare=False)
    proved: bool = False

    def __bool__(self):
        return bool(self.stable)

    def _edge(self):
        return f"Re λ ≥ {-self.margin:g}" if self.margin else "Re λ ≥ 0"

    def __str__(self):
        pr = self.details.get("proof") if self.details else None
        tail = ""
        if pr is not None:
            tail = ("\n  " + pr["text"]) if self.proved else f"\n  not proved in ball arithmetic: {pr['reason']}"
        if self.stable:
            return (f"stable: no root with {self._edge()} ({'proved' if self.proved else 'certified'}, "
                    f"|λ| ≤ {self.bound:.6g}; {self.kind} certificate: {self.region})" + tail)
        n = self.roots.size
        head = (f"UNSTABLE: {n} root{'s' if n != 1 else ''} with {self._edge()}"
                + ("" if self.complete else " found (more lie higher: a neutral chain)"))
        shown = [z for z in self.roots if z.imag >= 0]
        lines = []
        for z in shown[:12]:
            pm = " ± " if z.imag > 0 else " "
            im = f"{abs(z.imag):.6g}j" if z.imag > 0 else ""
            f = f"   (f = {z.imag / (2 * math.pi):.4g} Hz)" if z.imag > 0 else "   (real)"
            lines.append(f"  λ = {z.real:.6g}{pm}{im}{f}")
        if len(shown) > 12:
            lines.append(f"  ... and {len(shown) - 12} more")
        return "\n".join([head + f" ({self.kind} certificate: {self.region})"] + lines) + tail

    def __repr__(self):
        return (f"StabilityCertificate(stable={self.stable}, count={self.count}, bound={self.bound:.6g}, "
                f"margin={self.margin:g}, kind={self.kind!r})")


def stability(model, op=None, margin: float = 0.0, *, tol: float = 1e-12,
              max_points: int = 200_000, validate: bool = True, proof: bool = False) -> StabilityCertificate:
    """Whether any characteristic root of the exact delay system has Re λ ≥ −margin — certified.

    A verdict on the whole half-plane, not on a frequency band: every root
    with Re λ ≥ −margin is bounded a priori, counted by the argument
    principle and, if there is any, found (see the module docstring for the
    derivation of the bound and for the neutral case).

    Parameters
    ----------
    model : Model, System or DelayedLinearization
        ODEs or index-1 DAEs, with or without delays (delays of states, of
        algebraic variables, of inputs and of other delays).
    op : OperatingPoint or dict, optional
        Default: ``steady_state(model)``.
    margin : float
        The half-plane is Re λ ≥ −margin (s⁻¹); 0: asymptotic stability, a
        negative margin a half-plane right of the axis. A finite number with
        ``margin·τ_max ≤ 50`` (:data:`MARGIN_TAU_MAX`, τ_max the longest
        delay): the delayed terms grow like e^{margin·τ} on the half-plane,
        and so does the region that must hold its roots.
    tol : float
        Newton tolerance for the roots found (relative step), in (0, 1e-3).
    max_points : int
        Budget of contour points per count (verified segments included), in
        [1000, 10⁸]; a region whose roots need more is refused before the
        count.
    validate : bool
        Prove every contour segment root-free and its phase change exact
        (see the module docstring; models with more than 60 unknowns
        n_x + n_d are not validated either). False: the adaptive-sampling
        count only, faster; ``details["validated"]`` and the text say so.
    proof : bool
        Also prove the verdict in ball arithmetic (python-flint, the
        ``[proof]`` extra; :mod:`lpre_sym.analysis.proof`): the bound on the
        roots, the count on a contour whose left edge is exactly
        Re λ = −margin (so the ε rule is replaced by what is proved: a root
        enclosed strictly left of the line does not count), and a ball
        around every root counted. ``.proved`` says whether it succeeded;
        ``details["proof"]`` lists what was proved, or why not. Proved is
        the verdict of the linearisation with the floating-point Jacobian
        entries as given.

    Returns
    -------
    StabilityCertificate
        ``.stable``, ``.roots``, ``.bound``, ``.count``, ``.kind``; ``str()``
        gives the verdict in words.

    Raises
    ------
    SpectrumError
        When nothing can be certified: the neutral part has ρ(e^{μτ}|Ed|) ≥ 1
        and no root was found in Re λ ≥ −margin, or the count and the roots
        found differ (the message says which and what to change).
    MissingDependencyError
        ``proof=True`` without python-flint (``pip install lpre_sym[proof]``).
    SpecError
        For a bad ``margin``, ``tol``, ``max_points``, ``validate`` or ``proof`` (the
        message names it and its range), before any evaluation; for a
        region whose roots need more than ``max_points`` contour points,
        before the count.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x")
    >>> m.ode(x, -x - 0.5 * m.delay(x, 1.0, name="d"))      # λ + 1 + 0.5 e^{−λ} = 0
    >>> cert = ls.stability(m)
    >>> cert.stable, cert.count, cert.kind
    (True, 0, 'retarded')
    >>> m2 = ls.Model("m2"); y = m2.state("y")
    >>> m2.ode(y, 0.2 * y - 2.0 * m2.delay(y, 1.0, name="d"))
    >>> print(ls.stability(m2).roots.size)                   # one unstable pair
    2
    >>> ls.stability(m, proof=True).proved                  # needs python-flint
    True
    """
    margin, tol, max_points, validate = _check_arguments(margin, tol, max_points, validate)
    proof = check_bool(proof, "proof", "stability")
    if proof:
        _proof._flint()
    dl = model if isinstance(model, DelayedLinearization) else delayed_linearization(model, op)
    _check_margin_delays(margin, dl)
    dl = equilibrated(dl)   # counted (and proved) in equilibrated variables: the units change no verdict
    cert = _certify(dl, margin, tol, max_points, validate)
    return _proved(cert, dl, margin, max_points) if proof else cert


def _proved(cert, dl, margin, max_points):
    """The certificate with the ball-arithmetic proof (see :mod:`lpre_sym.analysis.proof`)."""
    d = dict(cert.details)
    if not cert.complete or not math.isfinite(cert.bound):
        d["proof"] = dict(proved=False, reason="the floating-point certificate is not complete (a neutral "
                          "chain right of the line): there is no finite region to prove", text="")
        return replace(cert, details=d, proved=False)
    res = _proof.prove(dl, margin, float(d.get("center") or 0.0), d.get("box"), cert.roots, max_points,
                       d.get("difference_operator"))
    if not res["proved"]:
        res["text"] = ""
        d["proof"] = res
        return replace(cert, details=d, proved=False)
    k = int(res["count"])
    inside = cert.roots[cert.roots.real > -margin] if cert.roots.size else cert.roots
    what = [f"the bound |λ| ≤ {res['bound']:.6g} on every root with Re λ ≥ {-margin + 0.0:g}"]
    if res.get("loop"):
        what.insert(0, "the delayed algebraic loop free of zeros in Re λ ≥ " + f"{-margin + 0.0:g} (its "
                    "polynomial in z = e^(−λh) has none in the disc |z| ≤ e^(margin·h)) and its resolvent bounded")
    if res["box"] is not None:
        what.append(f"the count {k} of roots with Re λ > {-margin + 0.0:g} on the boundary of the box "
                    f"{res['box'][0]:g} ≤ Re λ ≤ {res['box'][1]:.6g}, |Im λ| ≤ {res['box'][2]:.6g} "
                    f"({res['segments']} segments enclosed away from zero)")
    else:
        what.append(f"no root there: {res['reason']}")
    if res["roots"]:
        what.append("every root in a square: " + ", ".join(
            f"{z.real:.6g}{'+' if z.imag >= 0 else '-'}{abs(z.imag):.6g}j ± {r:.2g}"
            + (f" (multiplicity {m})" if m > 1 else "") for z, r, m in res["roots"]))
    near = cert.roots[(cert.roots.real <= -margin)] if cert.roots.size else cert.roots
    if near.size:
        what.append(f"{near.size} root(s) within ε of Re λ = {-margin + 0.0:g} lie strictly left of it")
    res["text"] = ("proved in ball arithmetic (python-flint; for the linearisation with the floating-point "
                   "Jacobian entries as given): " + "; ".join(what))
    d["proof"] = res
    region = cert.region if not near.size else cert.region + "; the proof counts Re λ > −margin exactly"
    return replace(cert, stable=(k == 0), roots=inside, count=k, details=d, proved=True, region=region,
                   bound=float(res["bound"]))


def _certify(dl, margin, tol, max_points, validate):
    """The floating-point certificate (the body of :func:`stability`)."""
    if dl.system.nx == 0 and (dl.system.nz == 0 or dl.system.nd == 0):
        # no state and no delayed algebraic loop: det M(λ) does not depend on λ (index 1: the algebraic
        # block is regular), so there is no root at all
        return StabilityCertificate(True, np.zeros(0, complex), 0.0, 0, margin, "retarded",
                                    "the model has no states (and no delayed algebraic loop): its characteristic function "
                                    "does not depend on "
                                    "λ, so it has no root anywhere", True, dl.system.name,
                                    dict(rho_neutral=0.0, center=0.0, radius=0.0, box=None, contour_points=0,
                                         seeds=0, validated=True, segments=0))
    _check_box_budget(dl, "stability", 0.0, 0.0, max_points, "")   # the dense matrices' memory
    cm = _Det(dl)
    name = dl.system.name
    kind = "neutral" if cm.neutral else "retarded"
    reg = _region(cm, margin)
    edge = f"Re λ ≥ {-margin:g}" if margin else "Re λ ≥ 0"
    tau_sum = float(np.sum(cm.taus)) if cm.nd else 0.0
    dop = None
    if not reg["ok"]:
        # the exact condition: the difference operator's essential chain left of the line
        dop = difference_operator(cm.Ed, cm.taus)
        sreg = strong_region(cm, margin, dop)
        if not sreg["ok"]:
            return _neutral_unbounded(dl, cm, margin, reg, tol, max_points, name, edge, bool(validate), dop)
        reg = sreg
    details = dict(rho_neutral=reg["rho_neutral"], center=reg["c"], radius=reg["R"], difference_operator=dop)
    c = reg["c"]
    disc = (f"|λ| ≤ {reg['R']:.6g}" if c == 0 else
            f"|λ {'+' if c < 0 else '−'} {abs(c):.4g}| ≤ {reg['R']:.6g}")
    if dop is not None:
        why = (f"the delayed algebraic loop has ρ(e^{{μτ}}|Ed|) ≥ 1 but its {dop}, so no neutral chain "
               f"reaches {edge}; every root there lies in {disc}")
    elif kind == "neutral":
        why = (f"the delayed algebraic loop has ρ(e^{{μτ}}|Ed|) = {reg['rho_neutral']:.4g} < 1, so no neutral "
               f"chain reaches {edge}; every root there lies in {disc}")
    else:
        why = f"every root with {edge} lies in {disc}"
    if reg["empty"]:
        details.update(box=None, contour_points=0, seeds=0, validated=True, segments=0)
        return StabilityCertificate(True, np.zeros(0, complex), float(abs(reg["c"]) + reg["R"]), 0, margin, kind, why + f", a disc that does not reach {edge}",
                                    True, name, details)
    _check_box_budget(dl, "stability", reg["w"], reg["re_lo"], max_points,
                      "lower the margin, or raise max_points")
    re_lo = reg["re_lo"]
    re_hi = reg["re_hi"] * (1 + 1e-6) + 1e-6 * max(1.0, reg["R"]) if reg["re_hi"] > 0 else \
        reg["re_hi"] + 1e-6 * max(1.0, reg["R"])
    w = reg["w"] * (1 + 1e-6) + 1e-6 * max(1.0, reg["R"])
    box = [re_lo, re_hi, w]
    size = math.hypot(re_hi - re_lo, w)
    h0 = min(size / 64, 0.5 / tau_sum if tau_sum > 0 else size / 64)
    st = _Search(cm, box, size, h0, tol, max_points, validate=bool(validate))
    count = st.count_all()
    if count:
        st.newton(_seeds(dl, cm, box))
        if st.n_found(count) < count:
            st.subdivide(count, tau_sum)
            count = st.count_all()
        n_found = st.n_found(count)
        if n_found != count:
            raise SpectrumError(
                f"stability of model {name!r}: the argument principle counts {count} roots with {box[0]:.6g} < "
                f"Re λ < {box[1]:.6g}, |Im λ| < {box[2]:.6g} but {n_found} were found from {st.n_seeds} Newton "
                "starts; no verdict is returned uncertified — a margin slightly different from this one moves "
                "the left edge away from a cluster of roots")
    inside, mult = st.inside()
    roots = np.repeat(inside, mult)
    roots = roots[roots.real >= re_lo]
    roots = np.concatenate([roots, roots[roots.imag > 0].conj()])
    roots = roots[np.lexsort((-roots.imag, -roots.real))]
    validated = bool(st.vstats is not None and st.vstats["validated"])
    details.update(box=tuple(st.box), contour_points=st.points, seeds=st.n_seeds, counted=count,
                   validated=validated, segments=int(st.vstats["segments"]) if st.vstats else 0)
    bound = math.hypot(max(abs(st.box[0]), abs(st.box[1])), st.box[2])
    if validated:
        how = (" (validated argument principle on its boundary: every segment proved free of roots and its "
               "phase change exact, up to a rounding margin)")
    else:
        why_not = ("validate=False" if not validate else
                   f"{cm.nx + cm.nd} unknowns, more than {_validated._VALIDATE_MAX_N}")
        how = f" (argument principle on its boundary by adaptive sampling, not validated: {why_not})"
    return StabilityCertificate(roots.size == 0, roots, float(bound), int(roots.size), margin, kind,
                                why + how, True, name, details)


def _check_arguments(margin, tol, max_points, validate):
    """The arguments of :func:`stability`, checked before any evaluation."""
    margin = check_range(margin, "margin", "stability", lo=-math.inf, hi=math.inf, lo_open=True, hi_open=True,
                         unit="s^-1", why="the half-plane is Re λ ≥ −margin")
    tol = check_range(tol, "tol", "stability", lo=0.0, hi=1e-3, lo_open=True, hi_open=True,
                      why="the relative Newton step of the roots")
    max_points = check_int(max_points, "max_points", "stability", minimum=1000, maximum=MAX_POINTS_CAP)
    return margin, tol, max_points, check_bool(validate, "validate", "stability")


def _check_margin_delays(margin, dl):
    """Refuse a margin whose e^{margin·τ} no contour can follow (before the region is computed)."""
    taus = np.asarray(dl.taus, dtype=float) if dl.system.nd else np.zeros(0)
    tau_max = float(taus.max()) if taus.size else 0.0
    if margin * tau_max > MARGIN_TAU_MAX:
        raise SpecError(f"stability of model {dl.system.name!r}: `margin` must be at most {MARGIN_TAU_MAX:g}/τ_max "
                        f"= {MARGIN_TAU_MAX / tau_max:.6g} s^-1 for its longest delay τ_max = {tau_max:.6g} s "
                        f"(the delayed terms grow like e^(margin·τ) on the half-plane); got {margin!r}")


def _neutral_unbounded(dl, cm, margin, reg, tol, max_points, name, edge, validate, dop=None):
    """ρ(e^{μτ}|Ed|) ≥ 1 and the difference operator not proved free of zeros in Re λ ≥ −margin: look
    for roots in a box several chain periods high; a commensurate chain right of the line is itself a
    certified instability (the roots approach it: infinitely many lie in the half-plane)."""
    rho = reg["rho_neutral"]
    chain_right = (dop is not None and dop.commensurate
                   and dop.abscissa > -margin + 1e-9 * max(1.0, abs(margin)))
    tau_min = float(np.min(cm.taus))
    tau_max = float(np.max(cm.taus))
    eps = 1e-9 * max(1.0, abs(margin))
    re_lo = -margin - eps
    re_hi = max(re_bound(dl), re_lo + 1.0)
    re_hi = re_hi + max(1.0, 0.05 * abs(re_hi))
    w = max(8 * math.pi / tau_min, 20 * math.pi / tau_max, 2.0 * (re_hi - re_lo))
    box = [re_lo, re_hi, w]
    size = math.hypot(re_hi - re_lo, w)
    tau_sum = float(np.sum(cm.taus))
    h0 = min(size / 64, 0.5 / tau_sum)
    st = _Search(cm, box, size, h0, tol, max_points, validate=validate)
    st.newton(_seeds(dl, cm, box))
    try:
        count = st.count_all()
        if st.n_found(count) < count:
            st.subdivide(count, tau_sum)
    except SpectrumError:
        count = -1
    r = st.roots
    verified = r[(r.real >= re_lo) & (r.real <= st.box[1]) & (r.imag <= st.box[2])]
    if verified.size:
        res = cm.residuals(verified)
        verified = verified[res < 1e-8]
    if not verified.size and chain_right:
        why = (f"the delayed algebraic loop's {dop}: right of Re λ = {-margin:g}, so infinitely many roots "
               f"approach it there; no root was found in {re_lo:.4g} ≤ Re λ, |Im λ| ≤ {w:.4g}")
        return StabilityCertificate(False, verified, math.inf, 0, margin, "neutral", why, False, name,
                                    dict(rho_neutral=rho, box=tuple(st.box), contour_points=st.points,
                                         seeds=st.n_seeds, validated=False, segments=0,
                                         difference_operator=dop))
    if not verified.size:
        raise SpectrumError(
            f"stability of model {name!r}: nothing can be certified — the delayed algebraic loop (a neutral "
            f"part) has ρ(e^{{μτ}}|Ed|) = {rho:.4g} ≥ 1, so the strong-stability test of the difference operator "
            f"fails and no finite region holds every root with {edge}, and no root was found there in "
            f"|Im λ| ≤ {w:.4g}. Check the algebraic loop through the delays (|gain| < 1 makes it certifiable) "
            "or study the band with exact_spectrum")
    roots = np.concatenate([verified, verified[verified.imag > 0].conj()])
    roots = roots[np.lexsort((-roots.imag, -roots.real))]
    why = (f"the delayed algebraic loop has ρ(e^{{μτ}}|Ed|) = {rho:.4g} ≥ 1"
           + (f" and its {dop}" if dop is not None else "")
           + f"; the roots listed were found and verified in {re_lo:.4g} ≤ Re λ, |Im λ| ≤ {w:.4g}")
    return StabilityCertificate(False, roots, math.inf, int(count if count >= 0 else roots.size), margin,
                                "neutral", why, False, name,
                                dict(rho_neutral=rho, box=tuple(st.box), contour_points=st.points,
                                     seeds=st.n_seeds,
                                     validated=bool(count >= 0 and st.vstats and st.vstats["validated"]),
                                     segments=int(st.vstats["segments"]) if st.vstats else 0,
                                     difference_operator=dop))
