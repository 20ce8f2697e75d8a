"""Self-contained C99 of a model's fixed-step stepper (:func:`lpre_sym.codegen`)."""
