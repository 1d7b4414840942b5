"""Specimens of the specimen tests: a 3-storey chain, a 10-DOF tree with two equipment items, files.

Each is a TOML fragment for ``[structure]`` plus its springs written out here, so a test can
assemble M, K, C on its own (not through :class:`rtdsst.models.es.ESModel`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.io

CHAIN3 = dict(masses=[3000.0, 3000.0, 2500.0], stiffnesses=[6.0e6, 5.0e6, 4.0e6], heights=[1.0, 2.0, 3.0],
              damping_ratios=[0.02, 0.03, 0.04], labels=["floor 1", "floor 2", "roof"], equipment=[],
              steel_yield_strains=[])

# storeys 1-8 in a chain (3 m each), equipment 9 on storey 3, equipment 10 on the roof (storey 8)
TREE10 = dict(
    masses=[2.0e4] * 7 + [1.5e4, 500.0, 300.0],
    stiffnesses=[4.0e7, 3.6e7, 3.2e7, 2.8e7, 2.4e7, 2.0e7, 1.6e7, 1.2e7, 4.0e5, 1.5e5],
    dampings=[4.0e4, 3.6e4, 3.2e4, 2.8e4, 2.4e4, 2.0e4, 1.6e4, 1.2e4, 300.0, 80.0],
    heights=[3.0 * (i + 1) for i in range(8)] + [9.6, 24.8],
    attached_to=[0, 1, 2, 3, 4, 5, 6, 7, 3, 8],
    equipment=[9, 10],
    labels=[],
    steel_yield_strains=[],
)


def toml_of(spec: dict, source: str = "") -> str:
    """The ``[structure]`` table of ``spec`` (lists of numbers or strings)."""
    lines = ["[structure]"] + ([f'source = "{source}"'] if source else [])
    for key, value in spec.items():
        if key == "files":
            continue
        shown = ", ".join(f'"{v}"' if isinstance(v, str) else repr(v) for v in value)
        lines.append(f"{key} = [{shown}]")
    if "files" in spec:
        lines.append("[structure.files]")
        lines += [f'{k} = "{v}"' for k, v in spec["files"].items()]
    return "\n".join(lines) + "\n"


def spring_matrices(masses, stiffnesses, dampings, attached_to=None):
    """M, K, C of springs joining DOF i to ``attached_to[i]`` (1-based, 0: the base), assembled spring by spring."""
    n = len(masses)
    parents = list(attached_to) if attached_to else list(range(n))  # the chain: DOF i on DOF i - 1
    K, C = np.zeros((n, n)), np.zeros((n, n))
    for i, (k, c, p) in enumerate(zip(stiffnesses, dampings, parents)):
        for A, v in ((K, k), (C, c)):
            A[i, i] += v
            if p:
                A[p - 1, p - 1] += v
                A[i, p - 1] -= v
                A[p - 1, i] -= v
    return np.diag(masses), K, C


def modal_damping(M, K, ratios):
    """C with damping ratio ``ratios[j]`` in mode j: the sum of 2 zeta omega (M phi)(M phi)^T, mode by mode."""
    import scipy.linalg as sla

    w2, phi = sla.eigh(K, M)
    C = np.zeros_like(K)
    for j in range(K.shape[0]):
        mp = M @ phi[:, j] / np.sqrt(phi[:, j] @ M @ phi[:, j])
        C += 2.0 * ratios[j] * np.sqrt(w2[j]) * np.outer(mp, mp)
    return C


def write_files_specimen(folder: Path) -> tuple[dict, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A 4-DOF specimen as a lab exports it (Matrix Market; K with a coupling no shear chain has).

    Returns the ``[structure]`` spec (relative file names) and its (M, K, C).
    """
    folder.mkdir(parents=True, exist_ok=True)
    M, K, C = spring_matrices([1200.0, 1100.0, 1000.0, 60.0], [3.0e6, 2.6e6, 2.2e6, 5.0e4],
                              [2.0e3, 1.8e3, 1.5e3, 30.0])
    K[0, 2] = K[2, 0] = -2.0e5  # a bracing that skips storey 2 (still positive definite)
    K[0, 0] += 2.0e5
    K[2, 2] += 2.0e5
    scipy.io.mmwrite(str(folder / "spec_M.mtx"), scipy.sparse.coo_matrix(M), symmetry="symmetric")
    scipy.io.mmwrite(str(folder / "spec_K.mtx"), scipy.sparse.coo_matrix(K), symmetry="symmetric")
    scipy.io.mmwrite(str(folder / "spec_C.mtx"), scipy.sparse.coo_matrix(C), symmetry="symmetric")
    spec = dict(heights=[0.8, 1.6, 2.4, 2.9], labels=["s1", "s2", "s3", "cabinet"], equipment=[4],
                files={"mass": "spec_M.mtx", "stiffness": "spec_K.mtx", "damping": "spec_C.mtx"})
    return spec, (M, K, C)
