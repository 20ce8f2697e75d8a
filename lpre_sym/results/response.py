"""A computed frequency response W(j 2π f) under one or more treatments of the delays."""

from __future__ import annotations

import numpy as np

from ..errors import SpecError
from ..plots.figure import _ratio_unit
from ..plots.response import plot_bode, plot_nyquist

__all__ = ["FrequencyResponse"]


class FrequencyResponse:
    """W(j 2π f) from one input to one output under one or more treatments of the delays.

    Attributes
    ----------
    freqs : numpy.ndarray
        Frequencies, Hz.
    responses : dict
        Label -> complex array over ``freqs`` (``"exact"`` for the exact delays).
    input, output : str
    input_unit, output_unit : str or None
        The units the model declares.
    model : str
    """

    def __init__(self, freqs, responses, *, input="u", output="y", input_unit=None, output_unit=None, model=""):
        self.freqs = np.asarray(freqs, dtype=float)
        self.responses = {str(k): np.asarray(v, dtype=complex) for k, v in responses.items()}
        for k, v in self.responses.items():
            if v.shape != self.freqs.shape:

                raise SpecError(f"response {k!r} has shape {v.shape}, expected {self.freqs.shape} like freqs")
        self.input, self.output = input, output
        self.input_unit, self.output_unit = input_unit, output_unit
        self.model = model

    @property
    def unit(self):
        """The unit of W (output unit per input unit), or None."""
        return _ratio_unit(self.output_unit, self.input_unit)

    def magnitude_db(self, label="exact"):
        """20 log10 |W| of one response.

        Parameters
        ----------
        label : str, optional
            Key of :attr:`responses` (default ``"exact"``, the exact delays).

        Returns
        -------
        numpy.ndarray
            The gain in dB over :attr:`freqs`.
        """
        return 20.0 * np.log10(np.abs(self.responses[label]))

    def phase_deg(self, label="exact"):
        """The unwrapped phase of one response, degrees.

        Parameters
        ----------
        label : str, optional
            Key of :attr:`responses` (default ``"exact"``, the exact delays).

        Returns
        -------
        numpy.ndarray
            The phase in degrees over :attr:`freqs`.
        """
        return np.degrees(np.unwrap(np.angle(self.responses[label])))

    def plot(self, kind="bode", **kwargs):
        """:func:`plot_bode` (``kind="bode"``) or :func:`plot_nyquist` (``kind="nyquist"``).

        Parameters
        ----------
        kind : {"bode", "nyquist"}, optional
            Which diagram (default ``"bode"``).
        **kwargs
            Passed on to the plotting function (``ax``, ``figsize``, ``title``; ``margins`` for Bode,
            ``mirror`` for Nyquist).

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        SpecError
            For another ``kind``.
        """
        if kind == "bode":
            return plot_bode(self, **kwargs)
        if kind == "nyquist":
            return plot_nyquist(self, **kwargs)

        raise SpecError(f"unknown plot kind {kind!r}; use 'bode' or 'nyquist'")

    def __repr__(self):
        return (f"<FrequencyResponse {self.model!r} {self.input} -> {self.output}: {len(self.freqs)} frequencies "
                f"{self.freqs.min():g}…{self.freqs.max():g} Hz, {', '.join(self.responses)}>")

