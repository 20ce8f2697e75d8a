"""Export: self-contained C (``c/``), compiled steppers (``jit``), FMI 2.0 FMUs (``fmu/``).

===============  ==============================================================================
module           concept
===============  ==============================================================================
``c.target``     what is generated: the step Function and its metadata
``c.casadi_code``  CasADi's C made embeddable, C literals, single precision
``c.common``     the C every emitter shares: limits, the non-finite exit, Newton, LU
``c.rk``         Runge–Kutta steps: stage loops, or the whole step graph with ring buffers
``c.multistep``  linear multistep steps with their starter
``c.dense``      exact delays by the method of steps (a dense Hermite ring)
``c.emit``       the three files: header, source, example
``c.files``      writing them: marker, names, all-or-nothing
``c.generate``   :func:`lpre_sym.codegen`
``jit``          :func:`lpre_sym.jit_stepper`: generated, compiled, cached, loaded
``fmu.*``        :func:`lpre_sym.fmu`: description, numerics, build
===============  ==============================================================================
"""
