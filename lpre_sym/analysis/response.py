"""Frequency responses of the model with its delays exact or approximated: :func:`freqresp`, :func:`frequency_response`.

The response protocol of :mod:`lpre_sym.core.linalg` (W(λ) = C M(λ)⁻¹ R(λ) + D,
MIMO as a (ny, nu) matrix) evaluated on the delayed linearisation, so the
delays enter exactly as e^{−jωτ}; a ``delays=`` spec evaluates the
approximated model instead.
"""

from __future__ import annotations

import numpy as np

from ..core.validate import _shown, renamed
from ..errors import ModelError, SpecError, suggest
from ..results.response import FrequencyResponse
from .auto import approximate
from .linear import _names, delayed_linearization

__all__ = ["freqresp", "frequency_response"]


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
        Frequencies in Hz.
    delays : str or dict, optional
        None: the exact delays (e^{−jωτ} terms); otherwise a scheme for
        :func:`lpre_sym.approximate` and the response of that model.
    op : OperatingPoint, optional
        Where to linearise (default: the steady state).
    approx : str or dict, optional
        The earlier name of ``delays`` (warns).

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
    """
    try:
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    except (TypeError, ValueError):
        raise SpecError(f"freqresp: `freqs_hz` must be an array of frequencies in Hz; got {_shown(freqs_hz)}") from None
    if not np.all(np.isfinite(f)):
        raise SpecError(f"freqs_hz must be finite, got {f[~np.isfinite(f)][0]}")
    delays = renamed(delays, approx, "delays", "approx", "freqresp")
    ins, one_in = _names(input, "input")
    outs, one_out = _names(output, "output")
    if delays is not None:
        model = approximate(model, delays)
        s = model.system()
        for i in ins:
            if i not in s.u_names:
                raise ModelError(f"{i!r} is not an input of model {s.name!r}" + suggest(i, s.u_names))
    W = delayed_linearization(model, op).response(2j * np.pi * f, ins, outs)     # (N, ny, nu)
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
        The band of the default frequencies, Hz (default 0.1 … 100).
    n : int, keyword-only
        The number of default frequencies.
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

    if freqs_hz is None:
        lo = 0.1 if f_min is None else float(f_min)
        hi = 100.0 if f_max is None else float(f_max)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
            raise SpecError(f"need 0 < f_min < f_max (finite, Hz); got f_min={f_min!r}, f_max={f_max!r}")
        freqs_hz = np.logspace(np.log10(lo), np.log10(hi), int(n))
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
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

