"""The specimen of a test description from matrix files (``structure.source = "files"``).

The files are those of the soil's import (:mod:`rtdsst.models.matrix_import`: Matrix
Market, Harwell-Boeing, npz), read with the same readers and the same symmetry and
definiteness rules. A specimen is small, so the loader reads and checks its matrices
every time a description is read (:func:`check_specimen_files`), and the model is built
from them again when it is needed (:func:`read_specimen_files`).

The mass matrix must be diagonal: the soil's interface load is the sum of each DOF's
mass times its measured acceleration (and times its height for the moment), which is
the load of lumped masses at the DOFs only.
"""

from __future__ import annotations

import numpy as np

from rtdsst.errors import ConfigError, ModelError

#: The matrix keys of ``[structure.files]``: key, the matrix's symbol, what it is.
MATRIX_KEYS = (("mass", "M", "mass"), ("stiffness", "K", "stiffness"), ("damping", "C", "damping"))


class _Problem(Exception):
    """One key of ``[structure]`` and what it expected (found included)."""

    def __init__(self, key: str, expected: str) -> None:
        super().__init__(key, expected)
        self.key, self.expected = key, expected


def _definite(what: str, symbol: str) -> str:
    kind = "semidefinite" if symbol == "C" else "definite"
    return f"a symmetric positive {kind} {what} matrix {symbol}"


def _found(exc: ModelError) -> str:
    """What a matrix check found, without the soil's prefix and its own 'expected' clause."""
    return str(exc).removeprefix("soil model: ").split("; expected")[0].split("; FE stiffness")[0]


def _read(files, key: str, symbol: str, what: str, n: int | None) -> np.ndarray:
    """The dense, checked matrix of ``files.<key>`` (raises _Problem)."""
    from rtdsst.models.matrix_import import check_definite, read_matrix
    from rtdsst.models.soil_model import _frozen_csr as symmetric_csr  # the one symmetry rule of a matrix

    path = getattr(files, key)
    try:
        a = read_matrix(path, symbol, files.format)
    except ModelError as exc:
        raise _Problem(f"files.{key}", f"a readable {what} matrix {symbol} ({exc})") from None
    if a.shape[0] != a.shape[1] or (n is not None and a.shape != (n, n)):
        like = f" of {n} x {n} like M" if n is not None else ""
        raise _Problem(f"files.{key}", f"a square {what} matrix {symbol}{like}; found {a.shape[0]} x {a.shape[1]}")
    try:
        a = symmetric_csr(symbol, a, a.shape[0])
        check_definite(symbol, a, semi=symbol == "C")
    except ModelError as exc:
        raise _Problem(f"files.{key}", f"{_definite(what, symbol)}; found {_found(exc)}") from None
    return a.toarray()


def _matrices(spec) -> dict[str, np.ndarray]:
    """M, K and C (when a file gives it) of ``spec`` (a StructureSpec), checked (raises _Problem)."""
    from rtdsst.config.schema import MAX_SPREAD

    files = spec.files
    for key, symbol, what in MATRIX_KEYS[:2]:
        if not getattr(files, key):
            raise _Problem(f"files.{key}", f"the file of the specimen's {what} matrix {symbol} (with "
                           "structure.source = 'files')")
    M = _read(files, "mass", "M", "mass", None)
    n = M.shape[0]
    masses = np.diag(M)
    if np.count_nonzero(M - np.diag(masses)):
        raise _Problem("files.mass", "a diagonal mass matrix M (lumped masses at the DOFs: the soil's interface "
                       "load is sum m_i a_i); found off-diagonal entries")
    if masses.max() > MAX_SPREAD * masses.min():
        raise _Problem("files.mass", f"masses within a factor {MAX_SPREAD:g} of each other (a wider spread makes "
                       "the model ill-conditioned)")
    if len(spec.heights) != n:
        raise _Problem("heights", f"{n} values, one per DOF of the matrices in [structure.files]")
    out = {"M": M, "K": _read(files, "stiffness", "K", "stiffness", n)}
    if files.damping:
        out["C"] = _read(files, "damping", "C", "damping", n)
    return out


def check_specimen_files(spec) -> list[tuple[str, str]]:
    """Problems of the matrix files of ``spec`` (a StructureSpec with ``source = "files"``) as (key, expected)."""
    try:
        _matrices(spec)
    except _Problem as p:
        return [(p.key, p.expected)]
    return []


def read_specimen_files(spec):
    """The :class:`~rtdsst.models.es.ESModel` of ``spec`` (a StructureSpec with ``source = "files"``).

    Raises
    ------
    ConfigError
        naming the key of ``[structure]``, the file and what was expected.
    """
    from rtdsst.models.es import ESModel

    try:
        mats = _matrices(spec)
    except _Problem as p:
        found = spec
        for part in p.key.split("."):
            found = getattr(found, part)
        raise ConfigError(f"[structure.{p.key}] = {found!r}: expected {p.expected}") from None
    return ESModel(masses=np.diag(mats["M"]), stiffnesses=None, dampings=None, heights=spec.heights,
                   labels=spec.labels, attached_to=spec.attached_to, equipment=spec.equipment,
                   modal_damping=spec.damping_ratios, stiffness_matrix=mats["K"], damping_matrix=mats.get("C"),
                   nonlinear=spec.nonlinear)
