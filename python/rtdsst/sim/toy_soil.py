"""A small hand-made soil model (lumped shear column + rocking foundation) for tests and demos.

Not a model of any real site: N lumped masses on shear springs above the bedrock,
the top one the foundation's translation, plus a rocking DOF with a rotational
spring, dashpot and inertia, coupled to the translation by an off-diagonal
stiffness (as an embedded foundation is). Rayleigh damping. Small enough for exact
eigen-solutions, rich enough (translation-rocking coupling, non-diagonal reduced
mass) to check the coupling's signs.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rtdsst.models.soil_model import SoilModel, rayleigh_coefficients


def toy_soil_model(
    n_layers: int = 8,
    *,
    layer_mass: float = 2.0e4,
    layer_stiffness: float = 6.0e7,
    rocking_inertia: float = 8.0e3,
    rocking_stiffness: float = 6.0e7,
    coupling_stiffness: float = 5.0e6,
    rocking_damping: float = 2.0e5,
    damping_ratio: float = 0.05,
    rayleigh_hz: tuple[float, float] = (1.5, 10.0),
) -> SoilModel:
    """Shear column of ``n_layers`` masses [kg] and springs [N/m] plus a rocking DOF.

    DOFs: 0..n_layers-1 the x translations bottom-up (the last is the foundation,
    ``dof_h``), ``n_layers`` the rocking [rad] (``dof_phi``).
    """
    n = n_layers + 1
    K = np.zeros((n, n))
    for i in range(n_layers):  # spring below node i
        K[i, i] += layer_stiffness
        if i:
            K[i - 1, i - 1] += layer_stiffness
            K[i - 1, i] -= layer_stiffness
            K[i, i - 1] -= layer_stiffness
    h, p = n_layers - 1, n_layers
    K[p, p] = rocking_stiffness
    K[h, p] = K[p, h] = coupling_stiffness
    M = np.diag(np.concatenate([np.full(n_layers, layer_mass), [rocking_inertia]]))
    a0, a1 = rayleigh_coefficients(damping_ratio, *rayleigh_hz)
    C = a0 * M + a1 * K
    C[p, p] += rocking_damping
    iota = np.concatenate([np.ones(n_layers), [0.0]])
    return SoilModel(K=sp.csr_matrix(K), M=sp.csr_matrix(M), C=sp.csr_matrix(C), iota=iota,
                     dof_h=h, dof_phi=p, metadata={"source": "toy_soil_model"})
