"""The first Lyapunov coefficient of a Hopf point of a delay model (the normal form on the centre manifold).

The model in its delayed-linearisation form (:mod:`lpre_sym.analysis.linear`): with w = (x, z, d),

    E ẇ(t) = G(w(t), w(t − τ_1), …, w(t − τ_K)),   G = [f(w(t)); g(w(t)); e_k(w(t − τ_k)) − d_k(t)],

E = diag(I_x, 0, 0), characteristic matrix Δ(λ) = M(λ). At a Hopf point (Δ(iω) q = 0, pᴴ Δ(iω) = 0,
pᴴ Δ'(iω) q = 1, the states' part of q of unit length) the normal form ż = iω z + c₁ z|z|² has (Kuznetsov's
formula with the characteristic matrix, as in DDE-BIFTOOL's ``nmfm_hopf``)

    c₁ = ½ pᴴ [ C(φ, φ, φ̄) + B(φ̄, h₂₀) + 2 B(φ, h₁₁) ],
    h₂₀ = Δ(2iω)⁻¹ B(φ, φ) e^{2iωθ},  h₁₁ = Δ(0)⁻¹ B(φ, φ̄),

where φ(θ) = q e^{iωθ} and the multilinear forms B, C are the second and third derivatives of G taken in
the directions (φ(0), φ(−τ_1), …, φ(−τ_K)) — by CasADi's forward AD of the model's own expressions. The
first Lyapunov coefficient is l₁ = Re c₁ / ω: negative, a supercritical Hopf (a small stable orbit of
amplitude ∝ √|p − p_H| on the side where the equilibrium is unstable); positive, subcritical.
With the normalisation above, the orbit near the Hopf point is x ≈ x* + 2 r Re(q_x e^{iωt}) with
r² = −α'(p − p_H)/Re c₁, α' = d Re λ/dp at the crossing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..core.validate import check_real
from ..errors import ModelError, SpectrumError, suggest
from ..model import Model, as_system
from .linear import delayed_linearization
from .steady import steady_state

__all__ = ["first_lyapunov", "HopfData", "hopf_data"]


def hopf_fields(hopf, who: str):
    """(name, parameter value, omega, state dict) of a Hopf event given as an object or a dict."""
    get = (lambda k, d=None: hopf.get(k, d)) if isinstance(hopf, Mapping) else \
        (lambda k, d=None: getattr(hopf, k, d))
    name, value, omega = get("name"), get("parameter"), get("omega")
    if not isinstance(name, str) or value is None or omega is None:
        raise ModelError(f"{who}: `hopf` must have a parameter name (name), its value (parameter) and the "
                         f"crossing frequency in rad/s (omega), e.g. a Hopf BranchEvent of ls.continuation or "
                         f"a dict; got {hopf!r}")
    value = check_real(value, "hopf.parameter", who, error=ModelError)
    omega = check_real(omega, "hopf.omega", who, positive=True, error=ModelError)
    state = get("state") or {}
    if not isinstance(state, Mapping):
        state = {}
    return name, value, omega, dict(state)


def model_at(model, params: Mapping, who: str):
    """The model with some parameter values changed (a copy), the unknown names refused."""
    if not params:
        return model
    s = as_system(model, who)
    for n in params:
        if n not in s.p_names:
            raise ModelError(f"{who}: {n!r} is not a parameter of model {s.name!r} (parameters: "
                             f"{', '.join(s.p_names) or 'none'})" + suggest(n, s.p_names))
    if not isinstance(model, Model):
        raise ModelError(f"{who}: changing parameters needs the Model, not its frozen System")
    return model.with_parameters(**{n: check_real(v, f"params[{n!r}]", who, error=ModelError)
                                    for n, v in params.items()})


def equilibrium(model, state, who: str):
    """The steady state of ``model`` with ``state`` (name -> value) as the guess."""
    s = as_system(model, who)
    guess = {n: float(v) for n, v in (state or {}).items() if n in s.x_names or n in s.z_names}
    return steady_state(model, guess=guess or None)


@dataclass
class HopfData:
    """What the normal form gives at a Hopf point: the critical vectors, c₁, l₁ and the crossing speed."""

    name: str
    parameter: float
    omega: float
    q: np.ndarray          # right null vector of Δ(iω) over w = (x, z, d), states' part of unit length
    p: np.ndarray          # left null vector, pᴴ Δ'(iω) q = 1
    c1: complex
    l1: float
    alpha_prime: float     # d Re λ / d parameter at the crossing (nan if not computed)
    op: Any                # the equilibrium there
    model: Any             # the model with the parameter at the Hopf value


def _null_vectors(dl, omega, who):
    M = dl.char_matrix(1j * omega)
    U, S, Vh = np.linalg.svd(M)
    if S[-1] > 1e-6 * max(S[0], 1.0):
        raise SpectrumError(f"{who}: iω = {omega:.6g}i is not a root of the characteristic matrix at the given "
                            f"Hopf point (smallest singular value {S[-1]:.2e} of {S[0]:.2e}); pass the Hopf "
                            "event's exact parameter value and omega (rad/s)")
    q = Vh[-1].conj()
    pv = U[:, -1]
    nx = dl.system.nx
    q = q / np.linalg.norm(q[:nx])
    q = q * np.exp(-1j * np.angle(q[np.argmax(np.abs(q[:nx]))]))
    d = pv.conj() @ dl.char_matrix_derivative(1j * omega) @ q
    return q, pv / np.conj(d)


def _forms(s):
    """CasADi Functions (X0, a, b) -> B and (X0, a, b, c) -> C of G over X = (w(t), w(t − τ_1), …)."""
    def build():
        w = [ca.SX.sym(f"w{k}", s.nx + s.nz + s.nd) for k in range(s.nd + 1)]
        nx, nz = s.nx, s.nz
        parts = lambda v: (v[:nx], v[nx:nx + nz], v[nx + nz:])
        d0 = parts(w[0])[2]
        sub = lambda ex, v: ca.substitute(ca.substitute(ca.substitute(ex, s.x, parts(v)[0]), s.z, parts(v)[1]),
                                          s.d, parts(v)[2])
        rows = [sub(s.f, w[0]), sub(s.g, w[0])]
        for k in range(s.nd):
            rows.append(sub(s.e[k], w[k + 1]) - d0[k])
        G = ca.substitute(ca.vertcat(*rows), s.u, ca.DM(s.u0))
        X = ca.vertcat(*w)
        a, b, c = (ca.SX.sym(n, X.shape[0]) for n in "abc")
        Ga = ca.jtimes(G, X, a)
        Gab = ca.jtimes(Ga, X, b)
        Gabc = ca.jtimes(Gab, X, c)
        return (ca.Function("B", [X, s.p, a, b], [Gab]), ca.Function("C", [X, s.p, a, b, c], [Gabc]))
    return s.cached("analysis.lyapunov.forms", build)


def _complex_form(F, X0, P, *vecs):
    """A real multilinear CasADi form evaluated on complex directions (multilinear expansion)."""
    total = np.zeros(F.size1_out(0), dtype=complex)
    n = len(vecs)
    for mask in range(2 ** n):
        args, factor = [], 1.0 + 0j
        for k, v in enumerate(vecs):
            if mask >> k & 1:
                args.append(v.imag)
                factor *= 1j
            else:
                args.append(v.real)
        if any(not np.any(a) for a in args):
            continue
        total = total + factor * np.asarray(F(X0, P, *args).full()).ravel()
    return total


def _lagged(v, lam, taus):
    """The direction (φ(0), φ(−τ_1), …) of φ(θ) = v e^{λθ}."""
    return np.concatenate([v] + [v * np.exp(-lam * t) for t in taus])


def hopf_data(model, hopf, *, who: str = "first_lyapunov", slope: bool = True, params=None) -> HopfData:
    """The normal-form data of a Hopf point (see the module docstring); ``params``: other parameter values
    (name -> number) in place of the model's."""
    name, value, omega, state = hopf_fields(hopf, who)
    others = {n: v for n, v in (params or {}).items() if n != name}
    if others:
        model = model_at(model, others, who)
    m = model_at(model, {name: value}, who)
    op = equilibrium(m, state, who)
    dl = delayed_linearization(m, op)
    s = dl.system
    q, pv = _null_vectors(dl, omega, who)
    Bf, Cf = _forms(s)
    taus = dl.taus
    X0 = np.concatenate([np.concatenate([op.x, op.z, op.d])] * (s.nd + 1))
    P = op.p
    qb = q.conj()
    B = lambda u, lu, v, lv: _complex_form(Bf, X0, P, _lagged(u, lu, taus), _lagged(v, lv, taus))
    w = 1j * omega
    b20 = B(q, w, q, w)
    b11 = B(q, w, qb, -w)
    h20 = np.linalg.solve(dl.char_matrix(2 * w), b20) if np.any(b20) else np.zeros_like(q)
    h11 = np.linalg.solve(dl.char_matrix(0.0).real.astype(complex), b11) if np.any(b11) else np.zeros_like(q)
    C = _complex_form(Cf, X0, P, _lagged(q, w, taus), _lagged(q, w, taus), _lagged(qb, -w, taus))
    rhs = C + B(qb, -w, h20, 2 * w) + 2 * B(q, w, h11, 0.0)
    c1 = 0.5 * (pv.conj() @ rhs)
    alpha = _crossing_speed(model, name, value, omega, op, q, pv, who) if slope else float("nan")
    return HopfData(name, value, omega, q, pv, complex(c1), float(c1.real / omega), alpha, op, m)


def _crossing_speed(model, name, value, omega, op, q, pv, who) -> float:
    """d Re λ/dp at the Hopf point: −Re pᴴ (∂M/∂p)(iω) q, the derivative by central differences."""
    h = 1e-5 * max(1.0, abs(value))
    state = {n: float(op[n]) for n in op.system.x_names + op.system.z_names}
    Ms = []
    for sgn in (1, -1):
        m = model_at(model, {name: value + sgn * h}, who)
        Ms.append(delayed_linearization(m, equilibrium(m, state, who)).char_matrix(1j * omega))
    dM = (Ms[0] - Ms[1]) / (2 * h)
    return float(-(pv.conj() @ dM @ q).real)


def first_lyapunov(model, hopf) -> float:
    """The first Lyapunov coefficient l₁ of a Hopf point of a delay model (negative: supercritical).

    Parameters
    ----------
    model : Model
        The model (with or without delays; ODEs or index-1 DAEs).
    hopf : object or dict
        The Hopf point: attributes (or keys) ``name`` (the parameter), ``parameter`` (its value at the
        Hopf point), ``omega`` (the crossing frequency, rad/s) and optionally ``state`` (name -> value,
        the equilibrium's guess) — e.g. a Hopf event of :func:`lpre_sym.continuation`.

    Returns
    -------
    float
        l₁ = Re c₁ / ω of the normal form ż = iωz + c₁ z|z|², with the critical eigenvector's states' part
        of unit length (the normalisation of the module docstring: then a supercritical orbit has
        amplitude² ≈ −α'(p − p_H) / (ω l₁) in z).

    Raises
    ------
    SpectrumError
        If iω is not a root of the characteristic matrix at the given parameter value.

    Examples
    --------
    The Hopf normal form x' = μx − y + a x(x² + y²), y' = x + μy + a y(x² + y²) at μ = 0: l₁ = 2a with
    this normalisation.

    >>> import lpre_sym as ls
    >>> m = ls.Model("nf"); mu = m.parameter("mu", 0.0); x = m.state("x", 0.0); y = m.state("y", 0.0)
    >>> m.ode(x, mu * x - y - 0.5 * x * (x**2 + y**2)); m.ode(y, x + mu * y - 0.5 * y * (x**2 + y**2))
    >>> round(first_lyapunov(m, {"name": "mu", "parameter": 0.0, "omega": 1.0}), 10)
    -1.0
    """
    return hopf_data(model, hopf, who="first_lyapunov", slope=False).l1
