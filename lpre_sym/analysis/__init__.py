"""Analysis of a model: linear models, exact spectra, certified and proved verdicts, margins, branches,
stability charts and limit cycles.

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
``sparse_det``     the characteristic determinant through a sparse LU, reduced onto the delay-coupled part
``equilibrate``    the variables of the characteristic matrix equilibrated, so counts do not depend on units
``neutral``        the difference operator of a neutral loop: its chain and Hale's strong stability
``proof``          :func:`lpre_sym.stability` with ``proof=True``: the count redone in ball arithmetic
``bifurcation``    the defining systems of equilibria, Hopf and fold points (CasADi, exact Jacobians)
``continuation``   :func:`lpre_sym.continuation`: pseudo-arclength branches, tracked roots, events
``chart``          :func:`lpre_sym.stability_chart`: exact crossing curves in two parameters, regions
``sensitivity``    :func:`lpre_sym.sensitivity`: dλ/dp of exact roots, the operating point moving along
``collocation``    orthogonal collocation of a periodic delay problem (the delays wrapped by periodicity)
``floquet``        Floquet multipliers from the discretised monodromy
``periodic``       :func:`lpre_sym.periodic_orbit` and the continuation of orbits
``lyapunov``       the first Lyapunov coefficient of a Hopf point of the delay system
=================  ==========================================================================
"""
