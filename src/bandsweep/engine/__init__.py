"""The model's engine: its parameters, coefficients, boundaries, state and the time stepper around
the kernels."""
