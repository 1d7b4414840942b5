"""From a test description to the built, reduced model - cached on disk.

:func:`build_reduced_model` builds the soil FE model (or imports the soil's matrix files,
``soil.source = "files"``: :mod:`rtdsst.models.soil_files`), its load-dependent Ritz basis,
the reduced soil matrices, the ES model and the soil's state space [10], and
returns them as a :class:`ReducedModel`. The expensive part (soil model and
reduction) is cached, keyed by :func:`rtdsst.config.config_digest` of the sections
it depends on (soil, foundation, reduction; for a soil from files, the files' contents
instead of soil and foundation) plus a format version; the ES model and
the state space (which also depend on ``structure`` and ``loop.rate``) are rebuilt
from it in milliseconds, so editing the structure never rebuilds the soil.

Cache directory: the ``cache_dir`` argument, else ``$RTDSST_CACHE_DIR``, else
``~/.cache/rtdsst``. Files are written to a temporary name and renamed, so an entry
is whole or absent; an entry that cannot be read is rebuilt with a warning.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from rtdsst.atomic import atomic_open
from rtdsst.config import config_digest, config_to_dict
from rtdsst.errors import OutputError
from rtdsst.models.coupling import SoilBlock, SoilStateSpace
from rtdsst.models.es import ESModel

__all__ = [
    "ReducedModel",
    "build_reduced_model",
    "cached_soil_model",
    "default_cache_dir",
]

#: Bump when the cached arrays change meaning.
CACHE_FORMAT = 1
CACHE_ENV = "RTDSST_CACHE_DIR"

Progress = Callable[[str, float], None]


def default_cache_dir() -> Path:
    """The model cache's folder when no other is given.

    Returns
    -------
    pathlib.Path
        ``$RTDSST_CACHE_DIR``, or ``~/.cache/rtdsst``.
    """
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "rtdsst"


def _cache_dir(cache_dir) -> Path:
    path = Path(cache_dir).expanduser() if cache_dir else default_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cache directory {path}: cannot be created ({exc.strerror or exc})") from None
    return path


def _soil_key(config) -> dict:
    """What the unreduced soil depends on.

    The built-in box: the soil and foundation sections (without ``source`` and ``files``, so
    its key is what it was before the soil could come from files). Files: each file's
    content digest and reader and the Rayleigh damping keys; not the paths, not the times.
    """
    soil = config_to_dict(config.soil)
    del soil["source"], soil["files"]
    if config.soil.source == "files":
        from rtdsst.models.soil_files import files_digest

        return {"soil_files": files_digest(config.soil.files), "damping_ratio": soil["damping_ratio"],
                "rayleigh_frequencies": soil["rayleigh_frequencies"]}
    return {"soil": soil, "foundation": config.foundation}


def soil_digest(config) -> str:
    """Cache key of the soil model (soil + foundation sections, or the soil files' contents)."""
    return config_digest({"format": CACHE_FORMAT, **_soil_key(config)})


def reduction_digest(config) -> str:
    """Cache key of the reduced soil (the soil's key and the reduction section, incl. the Ritz
    method's ``shifts_hz`` and ``damping_vectors``, plus the Ritz algorithm's version)."""
    from rtdsst.models.ritz import RITZ_METHOD_VERSION

    return config_digest({"format": CACHE_FORMAT, "ritz_method": RITZ_METHOD_VERSION, **_soil_key(config),
                          "reduction": config.reduction})


@dataclass(frozen=True)
class ReducedModel:
    """Everything the simulation and the real-time loop need, built from one config.

    Attributes
    ----------
    es : ESModel
        The equipment-structure model of ``[structure]``.
    soil_block : SoilBlock
        Ritz-reduced soil matrices (without the ES).
    state_space : SoilStateSpace
        The soil's state space [10] with ``dt = 1 / loop.rate``.
    ritz_frequencies_hz, participation : ndarray (m,)
        Ritz frequencies of the soil alone [Hz] and each vector's x mass participation.
    soil_dofs : int
        DOFs of the unreduced soil model.
    digest : str
        Cache key of the reduced soil.
    cache_hit : bool
        Whether the reduced soil came from the cache.
    build_time_s : float
        Seconds spent building (0 on a cache hit apart from loading).
    metadata : dict
        How the reduced soil was made (the Ritz backend, shifts and timings, the soil's metadata).
    """

    es: ESModel
    soil_block: SoilBlock
    state_space: SoilStateSpace
    ritz_frequencies_hz: np.ndarray
    participation: np.ndarray
    soil_dofs: int
    digest: str
    cache_hit: bool = False
    build_time_s: float = 0.0
    metadata: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready summary numbers (``rtdsst model build --json``)."""
        return {
            "es_frequencies_hz": self.es.frequencies_hz.tolist(),
            "es_total_mass": self.es.total_mass,
            "h_bar": self.state_space.h_bar,
            "soil_dofs": self.soil_dofs,
            "ritz_vectors": int(self.soil_block.n),
            "mass_participation_sum": float(np.sum(self.participation)),
            "soil_frequencies_hz": self.ritz_frequencies_hz.tolist(),
            "state_dim": self.state_space.state_dim,
            "dt": self.state_space.dt,
            "digest": self.digest,
            "cache_hit": self.cache_hit,
            "build_time_s": self.build_time_s,
        }


def reduce_soil_model(soil_model, reduction, *, progress: Progress | None = None):
    """Ritz basis of ``soil_model`` per ``reduction`` and the reduced :class:`SoilBlock`."""
    from rtdsst.models.ritz import ritz_basis_from_spec

    basis = ritz_basis_from_spec(soil_model, reduction, progress=progress)
    return basis, SoilBlock.reduced(soil_model, basis.Phi)


def assemble_reduced_model(config, soil_block, ritz_frequencies_hz, participation, soil_dofs, *,
                           digest="", cache_hit=False, build_time_s=0.0, metadata=None) -> ReducedModel:
    """The ES model and state space on top of a reduced soil (cheap)."""
    es = ESModel.from_spec(config.structure)
    ss = SoilStateSpace.build(soil_block, es, dt=1.0 / config.loop.rate)
    return ReducedModel(es=es, soil_block=soil_block, state_space=ss,
                        ritz_frequencies_hz=np.asarray(ritz_frequencies_hz, dtype=float),
                        participation=np.asarray(participation, dtype=float), soil_dofs=int(soil_dofs),
                        digest=digest, cache_hit=cache_hit, build_time_s=build_time_s, metadata=metadata or {})


def build_reduced_model(config, *, cache_dir=None, progress: Progress | None = None,
                        use_cache: bool = True) -> ReducedModel:
    """Build (or load from the cache) the reduced model of ``config``.

    Parameters
    ----------
    config : rtdsst.config.schema.TestConfig
        The test description (its soil, foundation, reduction, structure and loop rate).
    cache_dir : path, optional
        The model cache (default :func:`default_cache_dir`).
    progress : callable(stage, fraction), optional
        Told each stage of a build.
    use_cache : bool
        Read and write the cache (False: always build, write nothing).

    Returns
    -------
    ReducedModel
        The ES, the reduced soil and its state space, and where they came from.
    """
    report = progress or (lambda stage, fraction: None)
    key = reduction_digest(config)
    folder = _cache_dir(cache_dir) if use_cache else None
    path = folder / f"reduced-{key}.npz" if folder else None
    if path is not None and path.exists():
        loaded = _read_reduced(path)
        if loaded is not None:
            report("loaded from cache", 1.0)
            block, freqs, part, n_dofs, meta = loaded
            return assemble_reduced_model(config, block, freqs, part, n_dofs, digest=key, cache_hit=True,
                                          metadata={**meta, "cache_path": str(path)})
    t0 = time.perf_counter()
    where = f"not in the cache {folder}" if folder else "cache off"
    report(f"building the soil model and its reduction ({where}; once the K factorisation is done, "
           f"the stages say how long the rest takes)", 0.0)
    soil_model = cached_soil_model(config, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    basis, block = reduce_soil_model(soil_model, config.reduction, progress=progress)
    elapsed = time.perf_counter() - t0
    meta = {"ritz_generation_time_s": float(basis.generation_time_s), "n_dropped": int(basis.n_dropped),
            "ritz_backend": basis.info.get("backend"),
            "ritz_shifts_hz": list(basis.info.get("shifts_hz", [0.0])),
            "ritz_vectors_per_shift": list(basis.info.get("vectors_per_shift", [])),
            "ritz_omitted_shifts_hz": list(basis.info.get("omitted_shifts_hz", [])),
            "soil_metadata": _jsonable(soil_model.metadata)}
    if path is not None:
        _write_atomic(path, {
            "M": block.M, "C": block.C, "K": block.K, "inertia": block.inertia, "L_h": block.L_h,
            "L_phi": block.L_phi, "frequencies_hz": basis.frequencies_hz, "participation": basis.participation,
            "n_dofs": np.array(soil_model.n_dofs), "meta": np.array(json.dumps(meta)),
            "format": np.array(CACHE_FORMAT),
        })
        meta["cache_path"] = str(path)
    return assemble_reduced_model(config, block, basis.frequencies_hz, basis.participation, soil_model.n_dofs,
                                  digest=key, build_time_s=elapsed, metadata=meta)


def cached_soil_model(config, *, cache_dir=None, progress: Progress | None = None, use_cache: bool = True):
    """The unreduced soil model of ``config`` (built once, then read from the cache).

    Parameters
    ----------
    config : rtdsst.config.schema.TestConfig
        The test description (its ``[soil]`` and ``[foundation]``).
    cache_dir : path, optional
        The model cache (default :func:`default_cache_dir`).
    progress : callable(stage, fraction), optional
        Told each stage of a build.
    use_cache : bool
        Read and write the cache (False: always build, write nothing).

    Returns
    -------
    rtdsst.models.soil_model.SoilModel
        The soil model, with its mirrors when it was built.
    """
    from rtdsst.models.soil_model import MirrorSymmetry, SoilModel, build_soil_model

    path = _cache_dir(cache_dir) / f"soil-{soil_digest(config)}.npz" if use_cache else None
    if path is not None and path.exists():
        try:
            # our handle, not np.load's: a corrupt entry that np.load refuses is still closed
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
                mats = {name: sp.csr_matrix((z[f"{name}_data"], z[f"{name}_indices"], z[f"{name}_indptr"]),
                                            shape=tuple(z[f"{name}_shape"])) for name in ("K", "M", "C")}
                # the fill-reducing order makes every factorisation ~10x cheaper, and the mirrors
                # the reduction's ~4x: an entry without them (written before they were stored) is
                # rebuilt
                order = z["fill_order"] if "fill_order" in z.files else None
                current = order is not None and "n_mirrors" in z.files
                mirrors = tuple(MirrorSymmetry(perm=z[f"mirror{i}_perm"], sign=z[f"mirror{i}_sign"],
                                               parity=float(z[f"mirror{i}_parity"]))
                                for i in range(int(z["n_mirrors"]) if current else 0))
                symmetric_order = z["symmetric_order"] if "symmetric_order" in z.files else None
                model = SoilModel(iota=z["iota"], dof_h=int(z["dof_h"]), dof_phi=int(z["dof_phi"]),
                                  metadata=json.loads(str(z["meta"])), fill_order=order, mirrors=mirrors,
                                  symmetric_order=symmetric_order, **mats)
            if int(model.n_dofs) == mats["K"].shape[0] and current:
                return model
        except Exception as exc:  # noqa: BLE001 - any unreadable entry is rebuilt
            warnings.warn(f"cache entry {path} unreadable ({exc}); rebuilding the soil model", stacklevel=2)
    if config.soil.source == "files":
        from rtdsst.models.soil_files import import_soil

        model = import_soil(config.soil)
    else:
        model = build_soil_model(config.soil, config.foundation, progress=progress)
    if path is not None:
        arrays = {"iota": model.iota, "dof_h": np.array(model.dof_h), "dof_phi": np.array(model.dof_phi),
                  "meta": np.array(json.dumps(_jsonable(model.metadata)))}
        if model.fill_order is not None:
            arrays["fill_order"] = np.asarray(model.fill_order)
        arrays["n_mirrors"] = np.array(len(model.mirrors))
        for i, mirror in enumerate(model.mirrors):
            arrays.update({f"mirror{i}_perm": mirror.perm, f"mirror{i}_sign": mirror.sign,
                           f"mirror{i}_parity": np.array(mirror.parity)})
        if model.symmetric_order is not None:
            arrays["symmetric_order"] = np.asarray(model.symmetric_order)
        for name in ("K", "M", "C"):
            X = getattr(model, name)
            arrays.update({f"{name}_data": X.data, f"{name}_indices": X.indices, f"{name}_indptr": X.indptr,
                           f"{name}_shape": np.array(X.shape)})
        _write_atomic(path, arrays)
    return model


def _read_reduced(path: Path):
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            if int(z["format"]) != CACHE_FORMAT:
                raise ValueError(f"format {int(z['format'])}, expected {CACHE_FORMAT}")
            block = SoilBlock(M=z["M"], C=z["C"], K=z["K"], inertia=z["inertia"], L_h=z["L_h"], L_phi=z["L_phi"])
            freqs, part, n_dofs = z["frequencies_hz"], z["participation"], int(z["n_dofs"])
            meta = json.loads(str(z["meta"]))
        m = block.M.shape[0]
        if (block.M.shape != (m, m) or block.L_h.shape != (m,) or freqs.shape != (m,)
                or not np.all(np.isfinite(block.M))):
            raise ValueError("inconsistent array shapes")
        for name in ("M", "C", "K", "inertia", "L_h", "L_phi"):
            getattr(block, name).setflags(write=False)
        return block, freqs, part, n_dofs, meta
    except Exception as exc:  # noqa: BLE001 - a corrupt or foreign file is rebuilt
        warnings.warn(f"cache entry {path} unreadable ({exc}); rebuilding the reduced model", stacklevel=3)
        return None


def _write_atomic(path: Path, arrays: dict) -> None:
    """np.savez to the cache entry, whole or not at all (:func:`rtdsst.atomic.atomic_open`)."""
    try:
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})
    except OSError as exc:
        warnings.warn(f"cannot write cache entry {path} ({exc.strerror or exc}); continuing without it", stacklevel=3)


def _jsonable(value):
    try:
        json.dumps(value)
        return value
    except TypeError:
        if isinstance(value, dict):
            return {str(k): _jsonable(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [_jsonable(v) for v in value]
        if isinstance(value, np.ndarray):
            return value.tolist() if value.size <= 64 else f"<array {value.shape}>"
        if isinstance(value, (np.integer, np.floating)):
            return value.item()
        return repr(value)


#: Former name of :func:`cached_soil_model` (used by the run report); same function.
load_soil_model = cached_soil_model
