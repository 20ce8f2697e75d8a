"""Integration: methods as data and as objects, their regions, the steps, the delay history, the runs.

=====================  ====================================================================
module                 concept
=====================  ====================================================================
``tableaux``           explicit Runge–Kutta methods as data (paper 2's table)
``linear_multistep``   linear multistep methods as data
``registry``           the methods by name; :func:`lpre_sym.register_method`
``regions``            stability and accuracy regions, rays, step advice (paper 2)
``integrators``        the protocol every path calls, one object per method
``base``               :class:`Transient` and :class:`Run`: what runs take and give
``explicit``           the explicit step in the CasADi graph (:func:`lpre_sym.build_stepper`)
``step_lag``           paper 2's step-lagging
``multistep``          the multistep step with its starter
``dde_step``           the delay step with the delayed values as inputs
``history``            breaking points and the dense Hermite history
``dde_fixed``          fixed-step runs with exact delays (method of steps)
``dde_adaptive``       embedded pairs with error control
``dde_native``         the compiled C loops of both
``adaptive``           what error-controlled runs report
``fixed``              fixed-step runs of a stepper (mapaccum, compiled)
``fixed_pieces``       those runs through the jumps of step inputs, piece by piece
``sundials``           CVODES and IDAS
``inputs``             inputs traced or sampled
``piecewise``          inputs given as steps (:func:`lpre_sym.steps`), integrated exactly
``step_check``         the step check before fixed-step runs
=====================  ====================================================================
"""
