"""Figures only: each function draws computed data and returns the figure; matplotlib is imported lazily.

Nothing here computes a model: the results (:class:`lpre_sym.SimulationResult`,
:class:`lpre_sym.SweepResult`, :class:`lpre_sym.FrequencyResponse`, …) are
computed first and drawn second, and no function writes a file itself
(:func:`savefig_atomic` does, for all figure writers).

=============  ================================================================
module         figures
=============  ================================================================
``figure``     pyplot, axes, :func:`savefig_atomic`
``regions``    stability and accuracy regions (paper 2, Figs. 2–3)
``modes``      the δ–f diagram and amplitude/phase of responses (paper 1)
``response``   Bode and Nyquist diagrams
``transient``  transients against time
``sweep``      stability maps of sweeps
=============  ================================================================
"""

from .figure import savefig_atomic
from .modes import plot_delta_f, plot_freqresp
from .regions import plot_regions
from .response import plot_bode, plot_nyquist
from .sweep import plot_sweep
from .transient import plot_transient

__all__ = ["plot_regions", "savefig_atomic", "plot_delta_f", "plot_freqresp", "plot_bode", "plot_nyquist",
           "plot_transient", "plot_sweep"]
