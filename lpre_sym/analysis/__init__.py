"""Analysis of a model at an operating point: linear models, exact spectra, certified verdicts, margins.

=================  ==========================================================================
module             concept
=================  ==========================================================================
``steady``         :func:`lpre_sym.steady_state`: the operating point (delays are identities there)
``linear``         :func:`lpre_sym.linearize`, the delayed linearisation and its characteristic matrix
``determinant``    the characteristic determinant of the delay system, bounds on where its roots lie
``validated``      the validated argument-principle count (segment bounds, exact phase changes)
``contour``        the search region, seeds, roots refined by Newton, winding counts
``spectrum``       :func:`lpre_sym.exact_spectrum`: the roots of the delay system in a window
``certificate``    :func:`lpre_sym.stability`: the certified verdict for the half-plane
``margins``        :func:`lpre_sym.margins`: exact gain and phase margins of a loop
``auto``           :func:`lpre_sym.approximate`, and approximants chosen by the modes (``"auto"``)
``response``       :func:`lpre_sym.freqresp`, :func:`lpre_sym.frequency_response`
=================  ==========================================================================
"""
