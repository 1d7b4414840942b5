"""Analytic reference shared by the soil tests: the 1-D layered shear column."""

import numpy as np
from scipy.optimize import brentq


def layered_column_f1(layers, f_max: float = 30.0, n_scan: int = 3000) -> float:
    """First natural frequency of a 1-D layered shear column, free top and fixed base [Hz].

    Transfer matrices through the layers (top to base); the first sign change of the
    base displacement on a scan up to ``f_max`` is refined with ``brentq``.
    """
    def base_u(f):
        w = 2 * np.pi * f
        u, tau = 1.0, 0.0
        for layer in layers:
            G = layer.youngs_modulus / (2 * (1 + layer.poisson_ratio))
            k = w / np.sqrt(G / layer.density)
            c, s = np.cos(k * layer.thickness), np.sin(k * layer.thickness)
            u, tau = c * u + s / (G * k) * tau, -G * k * s * u + c * tau
        return u
    fs = np.linspace(0.1, f_max, n_scan)
    v = [base_u(f) for f in fs]
    i = next(i for i in range(len(fs) - 1) if v[i] * v[i + 1] < 0)
    return brentq(base_u, fs[i], fs[i + 1])
