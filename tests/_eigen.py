"""The lowest modes of a soil model's K v = w^2 M v by scipy alone: the tests' independent reference."""

from __future__ import annotations

import scipy.sparse as sp
import scipy.sparse.linalg as sla


def lowest_modes(K, M, k: int, return_eigenvectors: bool = True):
    """The ``k`` lowest eigenpairs of K v = w^2 M v (K positive definite), as :func:`scipy.sparse.linalg.eigsh`.

    ARPACK in shift-invert mode about 0 on SuperLU's factorisation of K in its symmetric mode (a minimum-degree
    order of K + K^T, no pivoting). eigsh's own factorisation (a column order, partial pivoting) fills in the
    dense rows of a rigid foundation and of tied DOFs several times more, for the same eigenvalues.
    """
    K = sp.csc_matrix(K)
    lu = sla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    inverse = sla.LinearOperator(K.shape, matvec=lu.solve, dtype=float)
    return sla.eigsh(K, k=k, M=sp.csc_matrix(M), sigma=0, which="LM", OPinv=inverse,
                     return_eigenvectors=return_eigenvectors)
