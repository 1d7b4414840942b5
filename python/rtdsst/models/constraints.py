"""From the full grid DOFs to the model's DOFs: fixed base and the rigid foundation.

``u_full = T u`` with a sparse T. Fixed DOFs get a zero row; the nodes of the
foundation block follow a 6-DOF rigid-body master at the pivot p (top centre of the
foundation) with the small-rotation kinematics ``u = U + theta x (X - p)``::

    u_x = U_x + theta_y (z - p_z) - theta_z (y - p_y)
    u_y = U_y + theta_z (x - p_x) - theta_x (z - p_z)
    u_z = U_z + theta_x (y - p_y) - theta_y (x - p_x)

so theta_y is the rocking phi of the interface (positive phi moves points above the
pivot in +x). Master DOFs come last: [U_x, U_y, U_z, theta_x, theta_y, theta_z].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: Offsets of the master DOFs after the free node DOFs.
MASTER_UX, MASTER_UY, MASTER_UZ, MASTER_RX, MASTER_RY, MASTER_RZ = range(6)


def reduction_transformation(coords: np.ndarray, fixed_nodes: np.ndarray, rigid_nodes: np.ndarray,
                             pivot: np.ndarray) -> tuple[sp.csr_matrix, int]:
    """Sparse T (3 n_nodes, n) and the index of the first master DOF.

    Parameters
    ----------
    coords : (n_nodes, 3) node coordinates [m].
    fixed_nodes, rigid_nodes : boolean masks (n_nodes,); a node in both is fixed.
    pivot : (3,) the master point [m].
    """
    n_nodes = coords.shape[0]
    rigid = rigid_nodes & ~fixed_nodes
    free = ~fixed_nodes & ~rigid
    free_idx = np.flatnonzero(free)
    n_free = 3 * free_idx.size
    master = n_free
    rows, cols, vals = [], [], []
    for c in range(3):                                    # free nodes: identity
        rows.append(3 * free_idx + c)
        cols.append(3 * np.arange(free_idx.size) + c)
        vals.append(np.ones(free_idx.size))
    r_idx = np.flatnonzero(rigid)
    d = coords[r_idx] - pivot
    ones = np.ones(r_idx.size)
    terms = [  # (direction, master offset, coefficient)
        (0, MASTER_UX, ones), (0, MASTER_RY, d[:, 2]), (0, MASTER_RZ, -d[:, 1]),
        (1, MASTER_UY, ones), (1, MASTER_RZ, d[:, 0]), (1, MASTER_RX, -d[:, 2]),
        (2, MASTER_UZ, ones), (2, MASTER_RX, d[:, 1]), (2, MASTER_RY, -d[:, 0]),
    ]
    for direction, offset, coef in terms:
        rows.append(3 * r_idx + direction)
        cols.append(np.full(r_idx.size, master + offset))
        vals.append(coef)
    T = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(3 * n_nodes, n_free + 6),
    ).tocsr()
    T.eliminate_zeros()
    return T, master
