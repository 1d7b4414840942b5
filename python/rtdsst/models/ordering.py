"""Fill-reducing orderings for the sparse factorisation of the soil matrices.

SuperLU's built-in orderings fill in badly on 3-D FE meshes; on a structured grid a
geometric nested dissection (split the node box at its middle plane, order the two
halves recursively, the separating plane last) is close to optimal and costs nothing.
"""

from __future__ import annotations

import numpy as np


def grid_nested_dissection(nodes_x: int, nodes_y: int, nodes_z: int, *, leaf: int = 64) -> np.ndarray:
    """Node numbers ``i + nx * (j + ny * k)`` of a structured grid in nested-dissection order."""
    if min(nodes_x, nodes_y, nodes_z) < 1:
        return np.zeros(0, dtype=np.int64)
    order: list[np.ndarray] = []
    stack = [((0, nodes_x), (0, nodes_y), (0, nodes_z), False)]
    # Iterative post-order: a box is emitted after its two halves, so the separator comes last.
    while stack:
        box = stack.pop()
        (i0, i1), (j0, j1), (k0, k1), expanded = box
        sizes = (i1 - i0, j1 - j0, k1 - k0)
        if sizes[0] * sizes[1] * sizes[2] == 0:
            continue
        if expanded or sizes[0] * sizes[1] * sizes[2] <= leaf or max(sizes) < 3:
            I, J, K = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), np.arange(k0, k1), indexing="ij")
            order.append((I + nodes_x * (J + nodes_y * K)).ravel())
            continue
        axis = int(np.argmax(sizes))
        bounds = [(i0, i1), (j0, j1), (k0, k1)]
        mid = (bounds[axis][0] + bounds[axis][1]) // 2
        left, sep, right = list(bounds), list(bounds), list(bounds)
        left[axis] = (bounds[axis][0], mid)
        sep[axis] = (mid, mid + 1)
        right[axis] = (mid + 1, bounds[axis][1])
        # pushed in reverse: left, right, then separator are emitted in this order
        stack.append((*sep, True))
        stack.append((*right, False))
        stack.append((*left, False))
    return np.concatenate(order)
