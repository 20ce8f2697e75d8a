"""Frequency responses of the model with its delays exact or approximated: :func:`freqresp`, :func:`frequency_response`.

The response protocol of :mod:`lpre_sym.core.linalg` (W(λ) = C M(λ)⁻¹ R(λ) + D,
MIMO as a (ny, nu) matrix) evaluated on the delayed linearisation, so the
delays enter exactly as e^{−jωτ}; a ``delays=`` spec evaluates the
approximated model instead.
"""

from __future__ import annotations

import numpy as np

from ..core.validate import MAX_FREQUENCIES, check_frequencies, check_int, check_range, renamed
from ..errors import ModelError, SpecError, suggest, warn
from ..results.response import FrequencyResponse
from .auto import approximate
from .linear import _names, delayed_linearization

__all__ = ["freqresp", "frequency_response"]

#: The highest frequency of a response (Hz): 2π f stays finite with room to spare.
F_MAX_HZ = 1e12


def freqresp(model, input, output, freqs_hz, delays=None, *, op=None, approx=None) -> np.ndarray:
    """Frequency response W(j 2π f) from ``input`` to ``output``.

    Parameters
    ----------
    model : Model
    input, output : str or list of str
        Names of inputs and of outputs (or states / algebraic variables).
        One of each gives the SISO response, shape (N,); a list for either
        gives the MIMO response, shape (n_outputs, n_inputs, N) — one solve
        per frequency for all inputs, SISO responses its slices.
    freqs_hz : array_like
        Frequencies in Hz: a number or a 1-D sequence of at most 10⁶
        finite numbers in [0, 1e12].
    delays : str or dict, optional
        None: the exact delays (e^{−jωτ} terms); otherwise a scheme for
        :func:`lpre_sym.approximate` and the response of that model.
    op : OperatingPoint, optional
        Where to linearise (default: the steady state).
    approx : str or dict, optional
        The earlier name of ``delays`` (warns).

    Notes
    -----
    At a pole of the linearised model on the imaginary axis (an integrator
    at f = 0, an undamped mode at a requested frequency), M(j 2π f) is
    singular and W is infinite there: a legitimate value of the response,
    not a failure of the call, so it is returned, as ``complex(inf, nan)``
    (C99's complex infinity: ``abs`` is inf, the phase undefined), with an
    :class:`~lpre_sym.errors.LpreWarning` naming the model, the input and
    output and the frequency; the other frequencies are unaffected. An
    (output, input) pair that does not see the pole (the pole's mode is
    not excited by that input or not seen in that output) gets its finite
    value there, W's limit, as the mean of W over a small circle around the
    pole (``_POLE_POINTS`` points, radius ``_POLE_RADIUS`` · max(1, |λ|)
    rad/s: exact for an analytic W up to rounding, and up to other poles
    closer to it than that).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x"); u = m.input("u")
    >>> m.ode(x, -x + m.delay(u, 0.1, name="d")); y = m.output("y", x)
    >>> W = ls.freqresp(m, "u", "y", [0.0, 1.0])
    >>> bool(abs(W[0] - 1.0) < 1e-12)
    True
    >>> ls.freqresp(m, ["u"], ["y", "x"], [0.0, 1.0]).shape    # (outputs, inputs, frequencies)
    (2, 1, 2)

    An integrator's response is infinite at f = 0 (a warning says so):

    >>> import warnings
    >>> mi = ls.Model("int"); xi = mi.state("x"); ui = mi.input("u"); mi.ode(xi, ui); _ = mi.output("y", xi)
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")
    ...     Wi = ls.freqresp(mi, "u", "y", [0.0, 1.0])
    >>> bool(abs(Wi[0]) == float("inf")), bool(abs(Wi[1] * 2j * np.pi - 1.0) < 1e-12)
    (True, True)
    """
    f = check_frequencies(freqs_hz, "freqs_hz", "freqresp", hi=F_MAX_HZ)
    delays = renamed(delays, approx, "delays", "approx", "freqresp")
    ins, one_in = _names(input, "input")
    outs, one_out = _names(output, "output")
    if delays is not None:
        model = approximate(model, delays)
        s = model.system()
        for i in ins:
            if i not in s.u_names:
                raise ModelError(f"{i!r} is not an input of model {s.name!r}" + suggest(i, s.u_names))
    W = _response(delayed_linearization(model, op), 2j * np.pi * f, ins, outs)     # (N, ny, nu)
    if one_in and one_out:
        return W[:, 0, 0]
    return np.moveaxis(W, 0, -1)



def _model_unit(model, name):
    """The unit the model declares for ``name`` (None if none or unknown)."""
    try:
        return model.info(name).get("unit")
    except (AttributeError, KeyError):
        return None


def frequency_response(model, input, output, freqs_hz=None, *, delays=(None,), op=None, f_min=None, f_max=None,
                       n=400, approx=None):
    """Compute W(j 2π f) for the exact delays and/or approximants (plot it with :func:`plot_bode`).

    Parameters
    ----------
    model : Model
    input, output : str
    freqs_hz : array_like, optional
        Default: ``n`` log-spaced frequencies from ``f_min`` to ``f_max``
        (default 0.1 … 100 Hz).
    delays : None, str, or sequence of (None or str), keyword-only
        The treatments: None is the exact delays (label ``"exact"``), a spec
        such as ``"pade:2"`` the approximated model (labelled by the spec).
    op : OperatingPoint, keyword-only
        Where to linearise (default: the steady state).
    f_min, f_max : float, keyword-only
        The band of the default frequencies, Hz (default 0.1 … 100), in
        (0, 1e12] with ``f_min < f_max``.
    n : int, keyword-only
        The number of default frequencies, in [2, 10⁶].
    approx : keyword-only
        The earlier name of ``delays`` (warns).

    Returns
    -------
    FrequencyResponse

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", unit="K"); u = m.input("u", unit="W")
    >>> m.ode(x, -x + m.delay(u, 0.01, name="d")); _ = m.output("y", x, unit="K")
    >>> r = frequency_response(m, "u", "y", delays=[None, "pade:2"], f_max=10.0)
    >>> sorted(r.responses), r.unit
    (['exact', 'pade:2'], 'K/W')
    """

    who = "frequency_response"
    lo = check_range(0.1 if f_min is None else f_min, "f_min", who, lo=0.0, hi=F_MAX_HZ, lo_open=True, unit="Hz")
    hi = check_range(100.0 if f_max is None else f_max, "f_max", who, lo=0.0, hi=F_MAX_HZ, lo_open=True, unit="Hz")
    n = check_int(n, "n", who, minimum=2, maximum=MAX_FREQUENCIES)
    if freqs_hz is None:
        if not lo < hi:
            raise SpecError(f"{who}: need 0 < f_min < f_max (finite, Hz); got f_min={f_min!r}, f_max={f_max!r}")
        freqs_hz = np.logspace(np.log10(lo), np.log10(hi), n)
    f = check_frequencies(freqs_hz, "freqs_hz", who, hi=F_MAX_HZ)
    delays = renamed(delays, approx, "delays", "approx", "frequency_response", default=(None,))
    treatments = [delays] if (delays is None or isinstance(delays, (str, dict))) else list(delays)
    if not treatments:
        raise SpecError("delays: give at least one treatment (None for the exact delays, or a spec)")
    out = {}
    for a in treatments:
        label = "exact" if a is None else (a if isinstance(a, str) else str(a))
        out[label] = freqresp(model, input, output, f, delays=a, op=op)
    return FrequencyResponse(f, out, input=input, output=output, input_unit=_model_unit(model, input),
                             output_unit=_model_unit(model, output), model=getattr(model, "name", ""))


_POLE_POINTS = 32       # points on the circle around a pole (the mean is exact to degree 31)
_POLE_RADIUS = 1e-4     # its radius, relative to max(1, |λ|) rad/s


def _response(lin, lam, ins, outs) -> np.ndarray:
    """W(λ) of :func:`freqresp`, (N, ny, nu): one batched solve; where some M(λ) is exactly singular (a pole
    on the axis), the halves of the batch in turn down to the singular points, those by :func:`_at_pole`."""
    try:
        return lin.response(lam, ins, outs)
    except np.linalg.LinAlgError:
        if lam.size == 1:
            return _at_pole(lin, complex(lam[0]), ins, outs)[None]
    half = lam.size // 2
    return np.concatenate([_response(lin, lam[:half], ins, outs), _response(lin, lam[half:], ins, outs)])


def _at_pole(lin, lam0: complex, ins, outs) -> np.ndarray:
    """W at a λ where M(λ) is singular: complex(inf, nan) for the pairs that see the pole (its right null
    vectors show in the output's row and its left ones in the input's column), W's limit for the others
    (the mean over a circle around λ); warns naming the infinite pairs."""
    s = lin.system
    M0 = lin.char_matrix(np.array([lam0]))[0]
    R0 = lin.input_matrix(np.array([lam0]))[0][:, [lin._in_index(i) for i in ins]]
    C = np.array([lin._out_row(o)[0] for o in outs]).reshape(len(outs), M0.shape[0])
    U, S, Vh = np.linalg.svd(M0)
    null = S <= 1e-10 * S[0] if S[0] > 0 else np.ones(S.size, dtype=bool)
    seen_out = np.linalg.norm(C @ Vh[null].conj().T, axis=1) > 1e-8 * np.linalg.norm(C, axis=1)
    seen_in = np.linalg.norm(U[:, null].conj().T @ R0, axis=0) > 1e-8 * np.linalg.norm(R0, axis=0)
    infinite = seen_out[:, None] & seen_in[None, :]
    rho = _POLE_RADIUS * max(1.0, abs(lam0))
    circle = lam0 + rho * np.exp(2j * np.pi * (np.arange(_POLE_POINTS) + 0.5) / _POLE_POINTS)
    W = lin.response(circle, ins, outs).mean(axis=0)
    W[infinite] = complex(np.inf, np.nan)
    if infinite.any():
        pairs = [f"{ins[j]!r} to {outs[i]!r}" for i, j in zip(*np.nonzero(infinite))]
        more = f" and {len(pairs) - 3} more" if len(pairs) > 3 else ""
        warn(f"freqresp: model {s.name!r} has a pole on the imaginary axis at f = {lam0.imag / (2 * np.pi):g} Hz "
             f"(λ = {lam0.imag:g}j): W from {', '.join(pairs[:3])}{more} is infinite there, returned as "
             "complex(inf, nan) (|W| = inf, phase undefined); leave that frequency out, or move it slightly to "
             "see the response next to the pole")
    return W
