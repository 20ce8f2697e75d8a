"""The numerical core: what every layer above calls, and nothing of the layers above.

=================  ===========================================================================
module             concept
=================  ===========================================================================
``validate``       argument checks (type, finiteness, range) shared by the public functions
``io``             every file write: atomic, no half files, the user's files never overwritten
``memo``           the one memo rule: what is derived from a frozen system lives on it
``linalg``         the one index-1 elimination (Schur complement), the response protocol, sparse and
                   banded log-determinants
``spectral``       large sparse state matrices: the sparse elimination, proved spectral bounds, band eigenvalues
``modal``          frequencies and logarithmic decrements of eigenvalues
``newton``         the one numeric Newton (batched) and pseudo-transient continuation
``graph_newton``   the one builder of Newton iterations inside CasADi graphs
``kernels``        the CasADi Functions of a frozen system, and consistent algebraic values
``compiler``       the system C compiler
``cache``          the verified on-disk cache of compiled libraries
``native``         CasADi Functions compiled to C and called on numpy's memory
=================  ===========================================================================

The core knows no model class: it works on the frozen system's vectors and
Functions, which :mod:`lpre_sym.model` builds.
"""
