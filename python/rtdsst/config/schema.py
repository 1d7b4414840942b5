"""The one config schema of rtdsst: every section of a test description and its defaults.

A test is described by one TOML file (the built-in default is the paper's system,
``rtdsst/data/paper_ess.toml``). Each TOML table maps to a frozen dataclass below;
every value is in SI units (the unit is given with each field). Cross-field checks
live in each section's ``check`` method and raise :class:`rtdsst.errors.ConfigError`
through the loader, which adds the file and key to the message.

Defaults that are the paper's numbers say so; the rest are stated assumptions
(see ``docs/model.md`` §1: Poisson's ratio, soil damping and mesh size are not
given by the paper).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rtdsst.config.fields import param

# ---------------------------------------------------------------------------
# Soil and foundation (the numerical substructure)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SoilLayer:
    """One horizontal soil layer, listed from the top down (paper Table 1)."""

    name: str = param("layer", doc="label used in reports")
    thickness: float = param(1.0, unit="m", gt=0.0)
    youngs_modulus: float = param(1.0e7, unit="Pa", gt=0.0)
    density: float = param(1800.0, unit="kg/m^3", gt=0.0)
    poisson_ratio: float = param(0.35, gt=0.0, lt=0.5, doc="assumed: not given by the paper")
    cohesion: float = param(0.0, unit="Pa", ge=0.0, doc="recorded only (linear soil)")
    friction_angle: float = param(0.0, unit="deg", ge=0.0, lt=90.0,
                                  doc="sets K0 = 1 - sin(phi) (Jaky) for the equivalent-linear confining stress")
    damping_ratio: float = param(0.0, ge=0.0, lt=1.0,
                                 doc="this layer's Rayleigh damping ratio; 0: soil.damping_ratio "
                                     "(the equivalent-linear iteration sets it)")


def _paper_layers() -> tuple[SoilLayer, ...]:
    return (
        SoilLayer("soil 1", 3.6, 2.11e7, 1730.0, 0.35, 1.27e5, 15.3),
        SoilLayer("soil 2", 8.4, 5.64e7, 1950.0, 0.35, 1.65e5, 16.8),
        SoilLayer("soil 3", 3.0, 3.37e8, 2030.0, 0.30, 1.84e5, 21.6),
    )


@dataclass(frozen=True)
class MeshSpec:
    """Element size rule h_max = wavelength_fraction * lambda_s at max_frequency (paper §3.2)."""

    max_frequency: float = param(10.0, unit="Hz", gt=0.0, doc="highest frequency the mesh claims")
    wavelength_fraction: float = param(0.2, gt=0.0, le=0.5, doc="paper: 0.125-0.2")
    max_element_size: float = param(1.5, unit="m", gt=0.0, doc="upper cap on any element edge")
    max_aspect_ratio: float = param(5.0, ge=1.0, doc="paper: width <= 5 x height")


@dataclass(frozen=True)
class BoundarySpec:
    """Artificial boundary on the four lateral faces.

    ``viscoelastic``: springs K = alpha * G / R * A and dashpots C = rho * c * A per node
    (Liu et al. 2006), normal and tangential. ``fixed``: all lateral DOFs fixed.
    ``free``: no springs, no dashpots (traction-free sides; a study case).
    ``tie = "x-per-depth"`` makes the lateral-face nodes at each depth share one u_x
    (an ANSYS CP set per grid plane: the sides move like a laminar free-field column).
    """

    kind: str = param("viscoelastic", choices=("viscoelastic", "fixed", "free"))
    alpha_normal: float = param(1.33, gt=0.0, doc="Liu et al. 2006, 3-D: 1.33")
    alpha_tangential: float = param(0.67, gt=0.0, doc="Liu et al. 2006, 3-D: 0.67")
    source_distance: float = param(
        0.0, unit="m", ge=0.0,
        doc="R of the springs; 0: perpendicular distance from the foundation centre to each face",
    )
    tie: str = param("none", choices=("none", "x-per-depth"),
                     doc="x-per-depth: lateral-face nodes of each depth share u_x")


#: ``soil.source``: the built-in layered FE box, or matrices another FE program exported.
SOIL_SOURCES = ("fe", "files")

#: ``soil.files.format``: each file's format from its suffix (auto), or one for every file
#: (the readers: :mod:`rtdsst.models.matrix_import`).
SOIL_FILE_FORMATS = ("auto", "mtx", "hb", "npz")


@dataclass(frozen=True)
class SoilFilesSpec:
    """A soil exported by another FE program (``soil.source = "files"``): its matrices and DOF map.

    Paths relative to the test description's folder; SI units (docs/soil_model.md §6).
    """

    stiffness: str = param("", path=True, doc="K, relative to the bedrock (springs included) [N/m, N/rad, N m/rad]")
    mass: str = param("", path=True, doc="M [kg, kg m, kg m^2]")
    damping: str = param("", path=True, doc="C [N s/m, ...]; '': Rayleigh damping soil.damping_ratio at "
                                            "soil.rayleigh_frequencies")
    dof_map: str = param("", path=True, doc="TOML or JSON: dof_h, dof_phi (the foundation's x translation and "
                                            "rocking), index_base, the x translations (x_dofs or x_dof_start, "
                                            "x_dof_step)")
    format: str = param("auto", choices=SOIL_FILE_FORMATS,
                        doc="auto: by suffix (.mtx Matrix Market; .rb .hb .rua .rsa .hbmat .hbm Harwell-Boeing; .npz)")


#: ``[soil]`` keys that describe the built-in FE box: with ``soil.source = "files"`` they keep their defaults.
FE_SOIL_KEYS = ("length_x", "width_y", "layers", "mesh", "boundary", "kinematics")


def changed_keys(value, default, prefix: str = "") -> list[str]:
    """Dotted keys where the section ``value`` differs from ``default`` (nested sections compared key by key)."""
    if not dataclasses.is_dataclass(value) or type(value) is not type(default):
        return [prefix] if value != default else []
    keys = []
    for f in dataclasses.fields(value):
        key = f"{prefix}.{f.name}" if prefix else f.name
        keys += changed_keys(getattr(value, f.name), getattr(default, f.name), key)
    return keys


def _only_for_fe(key: str, default, why: str) -> tuple[str, str]:
    """A key the built-in box needs, set with the soil from files: expected at its default."""
    shown = f"its default ({default!r})" if isinstance(default, (int, float, str, bool)) else "its default"
    return key, f"{shown}: soil.source = 'files' takes the soil from its matrix files, and this key {why}"


def _default_at(section, key: str):
    """The value of the dotted ``key`` in ``section`` (a default section)."""
    for part in key.split("."):
        section = getattr(section, part)
    return section


@dataclass(frozen=True)
class SoilSpec:
    """The numerical substructure's soil: the built-in layered FE box, or matrices from files.

    ``source = "fe"``: a layered box with a fixed base (bedrock input) and lateral artificial
    boundaries, built from the keys below. ``source = "files"``: the K, M (C) matrices and
    DOF map of ``[soil.files]``; the box's keys then keep their defaults.
    """

    source: str = param("fe", choices=SOIL_SOURCES,
                        doc="fe: the built-in layered FE box; files: the matrices of [soil.files]")
    files: SoilFilesSpec = param(default_factory=SoilFilesSpec)
    length_x: float = param(30.0, unit="m", gt=0.0, doc="along the excitation")
    width_y: float = param(15.0, unit="m", gt=0.0)
    damping_ratio: float = param(0.05, ge=0.0, lt=1.0, doc="Rayleigh, assumed")
    rayleigh_frequencies: tuple[float, ...] = param(
        (1.8, 10.0), unit="Hz", gt=0.0, length=2, doc="the two frequencies where damping_ratio holds"
    )
    layers: tuple[SoilLayer, ...] = param(default_factory=_paper_layers)
    mesh: MeshSpec = param(default_factory=MeshSpec)
    boundary: BoundarySpec = param(default_factory=BoundarySpec)
    kinematics: str = param(
        "3d", choices=("3d", "xz", "x-only"),
        doc="paper §3.2 'constraint equation': xz: u_y = 0 at every node (foundation U_x, U_z, theta_y); "
        "x-only: u_y = u_z = 0 at every soil node (foundation U_x, theta_y)",
    )

    @property
    def depth(self) -> float:
        """Total soil depth [m] (sum of the layer thicknesses)."""
        return float(sum(layer.thickness for layer in self.layers))

    def check(self) -> list[tuple[str, str]]:
        problems = []
        if not self.layers:
            problems.append(("layers", "at least one [[soil.layers]] table"))
        f1, f2 = self.rayleigh_frequencies
        if not f1 < f2:
            problems.append(("rayleigh_frequencies", "two increasing frequencies [f1, f2] with f1 < f2"))
        if self.source == "fe":
            problems += [(f"files.{key}", "no [soil.files] keys with soil.source = 'fe' (the built-in box); "
                          "soil.source = 'files' to take the soil from them") for key in changed_keys(
                              self.files, SoilFilesSpec())[:1]]
            return problems
        from rtdsst.models.soil_files import check_files

        problems += check_files(self.files, prefix="files.")
        default = SoilSpec()
        for name in FE_SOIL_KEYS:
            problems += [_only_for_fe(key, _default_at(default, key), "describes the built-in FE box")
                         for key in changed_keys(getattr(self, name), getattr(default, name), name)[:1]]
        if self.files.damping:
            problems += [_only_for_fe(name, getattr(default, name), "sets Rayleigh damping, which a damping file "
                                      "(soil.files.damping) replaces") for name in ("damping_ratio",
                                                                                    "rayleigh_frequencies")
                         if getattr(self, name) != getattr(default, name)]
        return problems


@dataclass(frozen=True)
class FoundationSpec:
    """Rigid foundation block embedded at the centre of the soil's top face."""

    length_x: float = param(2.2, unit="m", gt=0.0)
    width_y: float = param(2.2, unit="m", gt=0.0)
    height: float = param(0.4, unit="m", gt=0.0, doc="embedded depth")
    youngs_modulus: float = param(3.52e10, unit="Pa", gt=0.0)
    density: float = param(2650.0, unit="kg/m^3", gt=0.0)
    poisson_ratio: float = param(0.2, gt=0.0, lt=0.5)


@dataclass(frozen=True)
class ReductionSpec:
    """Load-dependent Ritz-vector reduction of the soil (Wilson, Yuan and Dickens)."""

    n_vectors: int = param(60, ge=1, doc="paper: 60")
    mass_participation_target: float = param(
        0.90, gt=0.0, le=1.0, doc="code criterion: cumulative participation >= 0.90"
    )
    stop: str = param("count", choices=("count", "participation"))
    shifts_hz: tuple[float, ...] = param(
        (3.0, 6.0, 9.0, 12.0, 15.0), unit="Hz", ge=0.0,
        doc="frequency shifts: each adds the damped response to M iota, e_h, e_phi at that "
        "frequency (6 vectors), the 0 Hz recursion fills the rest (at least 6: higher shifts "
        "that do not fit are left out); empty: the classic 0 Hz recursion only",
    )
    damping_vectors: bool = param(True, doc="also K^-1 C X_j in the 0 Hz recursion (the dashpots)")

    def check(self) -> list[tuple[str, str]]:
        if len(set(self.shifts_hz)) != len(self.shifts_hz):
            return [("shifts_hz", "distinct frequencies")]
        return []


@dataclass(frozen=True)
class BedrockSpec:
    """The elastic half-space under the soil: what an outcrop record is defined on."""

    shear_wave_speed: float = param(500.0, unit="m/s", gt=0.0, le=5000.0,
                                    doc="assumed: GB 50011 puts the base of the overburden where V_s > 500 m/s; "
                                        "at most 5000 m/s (above the hardest rock)")
    density: float = param(2200.0, unit="kg/m^3", ge=1000.0, le=4000.0, doc="assumed; 1000-4000 (water to rock)")
    damping_ratio: float = param(0.01, ge=0.0, lt=1.0, doc="hysteretic, assumed")


@dataclass(frozen=True)
class EquivalentLinearSpec:
    """Strain-compatible soil (SHAKE-style equivalent-linear iteration on the 1-D free field).

    Each soil layer is split into sublayers; from the free-field response to the record the
    effective strain ``strain_ratio * max |gamma|`` of each sublayer sets its shear
    modulus and damping on the curves, until they change by less than ``tolerance``.
    ``darendeli-2001``: Darendeli, M. B. (2001), Development of a new family of normalized
    modulus reduction and material damping curves, PhD thesis, University of Texas at
    Austin (by plasticity index, OCR, mean effective stress, loading cycles and frequency).
    """

    enabled: bool = param(False, doc="iterate the soil's properties for each record and level")
    plasticity_index: tuple[float, ...] = param((15.0,), unit="%", ge=0.0, le=200.0,
                                                doc="PI per soil layer (one value: every layer); assumed, the "
                                                    "paper's soils (cohesion 127-184 kPa) are clays")
    over_consolidation_ratio: tuple[float, ...] = param((1.0,), ge=1.0, le=10.0,
                                                        doc="OCR per soil layer (or one); assumed; at most 10 "
                                                            "(Darendeli's specimens span OCR 1-8)")
    curves: str = param("darendeli-2001", choices=("darendeli-2001",), doc="published family of curves")
    strain_ratio: float = param(0.65, gt=0.0, le=1.0, doc="effective / peak strain (Idriss and Sun 1992: 0.65)")
    sublayer_thickness: float = param(1.5, unit="m", gt=0.0, le=20.0, doc="largest sublayer the iteration uses")
    max_iterations: int = param(30, ge=1, le=1000)
    tolerance: float = param(0.02, gt=0.0, lt=1.0, doc="largest relative change of G and damping to stop")
    loading_cycles: float = param(10.0, ge=1.0, le=1000.0, doc="Darendeli's N (1-1000)")
    loading_frequency: float = param(1.0, unit="Hz", gt=0.0, le=100.0,
                                     doc="Darendeli's f for the small-strain damping (at most 100 Hz)")
    water_table_depth: float = param(-1.0, unit="m", doc="below the surface; < 0: no water table (dry)")


@dataclass(frozen=True)
class SiteSpec:
    """The site around the soil model: the bedrock under it and its strain-compatible properties.

    Kept apart from ``[soil]``, the FE model's section: these keys change the record's
    conversion and the iteration, not the model built from given properties (its cache key).
    """

    bedrock: BedrockSpec = param(default_factory=BedrockSpec)
    equivalent_linear: EquivalentLinearSpec = param(default_factory=EquivalentLinearSpec)


# ---------------------------------------------------------------------------
# Equipment-structure (the physical substructure)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class NonlinearSpec:
    """Optional hysteretic storeys (for the emulator and nonlinear reference runs)."""

    model: str = param("linear", choices=("linear", "bilinear", "bouc-wen"))
    yield_displacements: tuple[float, ...] = param(
        (), unit="m", gt=0.0, doc="per DOF; empty: derived from the steel's yield strain"
    )
    post_yield_ratio: float = param(0.05, ge=0.0, lt=1.0)
    bouc_wen_n: float = param(2.0, gt=0.0)
    bouc_wen_beta: float = param(0.5)
    bouc_wen_gamma: float = param(0.5)


#: Largest ratio between the biggest and smallest storey mass (or stiffness) of the ES model.
MAX_SPREAD = 1.0e9


#: ``structure.source``: a shear model from its storeys' masses and springs, or M, K (C) from matrix files.
STRUCTURE_SOURCES = ("shear", "files")

#: ``[structure]`` keys of the shear model: with ``structure.source = "files"`` they keep their defaults.
SHEAR_ONLY_KEYS = ("masses", "stiffnesses", "dampings", "steel_yield_strains")


@dataclass(frozen=True)
class StructureFilesSpec:
    """The specimen's matrices from files (``structure.source = "files"``): lumped masses at its DOFs.

    Paths relative to the test description's folder; SI units; the formats of the soil's
    files (:mod:`rtdsst.models.matrix_import`). The DOFs' heights, labels and equipment are
    ``structure.heights``, ``labels`` and ``equipment``.
    """

    mass: str = param("", path=True, doc="M [kg]: diagonal (lumped masses at the DOFs)")
    stiffness: str = param("", path=True, doc="K [N/m]: symmetric positive definite, relative to the table")
    damping: str = param("", path=True, doc="C [N s/m]; '': classical damping from structure.damping_ratios")
    format: str = param("auto", choices=SOIL_FILE_FORMATS,
                        doc="auto: by suffix (.mtx Matrix Market; .rb .hb .rua .rsa .hbmat .hbm Harwell-Boeing; .npz)")


@dataclass(frozen=True)
class StructureSpec:
    """Equipment-structure: a shear chain or tree of storeys and equipment items, or matrices from files.

    The default is the paper's (§3.2): 4 storeys in a chain, the equipment on the 4th.
    """

    source: str = param("shear", choices=STRUCTURE_SOURCES,
                        doc="shear: springs from masses, stiffnesses and dampings (or damping_ratios); files: the "
                            "matrices of [structure.files]")
    labels: tuple[str, ...] = param(("storey 1", "storey 2", "storey 3", "storey 4", "equipment"),
                                    doc="one per DOF; []: DOF 1, DOF 2, ...")
    masses: tuple[float, ...] = param((1700.0, 1700.0, 1700.0, 1540.0, 90.0), unit="kg", gt=0.0)
    stiffnesses: tuple[float, ...] = param(
        (2423080.0, 3833120.0, 3833120.0, 3833120.0, 93046.0), unit="N/m", gt=0.0,
        doc="of the spring below each DOF (joining it to the DOF it is attached to)"
    )
    dampings: tuple[float, ...] = param(
        (4463.0, 7061.0, 7061.0, 7061.0, 42.0), unit="N s/m", ge=0.0, doc="of the dashpot beside each spring"
    )
    damping_ratios: tuple[float, ...] = param(
        (), ge=0.0, lt=1.0, doc="instead of dampings (which then keep their default): the damping ratio of each "
                                "mode, lowest first, or one for every mode (classical damping)"
    )
    heights: tuple[float, ...] = param(
        (0.68, 1.31, 1.94, 2.57, 3.07), unit="m", ge=0.0,
        doc="above the rocking pivot; each DOF higher than the DOF it is attached to"
    )
    attached_to: tuple[int, ...] = param(
        (), ge=0, doc="per DOF, the DOF (1-based) its spring joins, 0: the table; each a DOF listed before it; "
                      "[]: the chain (DOF i on DOF i-1). With files: the DOF each drift is measured from"
    )
    equipment: tuple[int, ...] = param((), ge=1, doc="the DOFs (1-based) that are equipment; []: the last DOF")
    steel_yield_strains: tuple[float, ...] = param(
        (339.6e6 / 202.0e9,) * 4 + (421.4e6 / 192.0e9,), gt=0.0,
        doc="fy / E per DOF (paper §3.1); []: none (linear storeys, or nonlinear.yield_displacements)"
    )
    nonlinear: NonlinearSpec = param(default_factory=NonlinearSpec)
    files: StructureFilesSpec = param(default_factory=StructureFilesSpec)

    @property
    def n_dofs(self) -> int:
        """The specimen's DOFs: what a measurement of the run carries (a1..aN, d1..dN).

        Of the shear model, its masses; with files, its heights (one per DOF of the matrices).
        """
        return len(self.masses) if self.source == "shear" else len(self.heights)

    def check(self) -> list[tuple[str, str]]:
        problems = self._check_files() if self.source == "files" else self._check_shear()
        return problems or self._check_tree(self.n_dofs)

    def _check_shear(self) -> list[tuple[str, str]]:
        n = len(self.masses)
        problems = [(f"files.{key}", "no [structure.files] keys with structure.source = 'shear'; "
                     "structure.source = 'files' to take the specimen from them")
                    for key in changed_keys(self.files, StructureFilesSpec())[:1]]
        per_dof = ["stiffnesses", "heights"] + ([] if self.damping_ratios else ["dampings"])
        for name in per_dof:
            if len(getattr(self, name)) != n:
                problems.append((name, f"{n} values, one per DOF as in 'masses'"))
        for name in ("labels", "steel_yield_strains"):
            if len(getattr(self, name)) not in (0, n):
                problems.append((name, f"{n} values, one per DOF as in 'masses', or []"))
        for name in ("masses", "stiffnesses"):
            values = getattr(self, name)
            if values and max(values) > MAX_SPREAD * min(values):
                problems.append((name, f"values within a factor {MAX_SPREAD:g} of each other (a wider spread "
                                 "makes the model ill-conditioned: its frequencies lose all their digits)"))
        if self.damping_ratios and self.dampings != StructureSpec.dampings:
            problems.append(("damping_ratios", "[] when dampings are given: the dampings or the damping ratios, "
                             "not both"))
        ny = len(self.nonlinear.yield_displacements)
        if ny not in (0, n):
            problems.append(("nonlinear.yield_displacements", f"empty or {n} values"))
        elif self.nonlinear.model != "linear" and not ny and not self.steel_yield_strains:
            problems.append(("nonlinear.yield_displacements", f"{n} yield drifts, or structure.steel_yield_strains "
                             "to derive them (the hysteretic storeys need one or the other)"))
        return problems

    def _check_files(self) -> list[tuple[str, str]]:
        from rtdsst.models.specimen_files import check_specimen_files

        default = StructureSpec()
        problems = [(key, "its default: structure.source = 'files' takes M, K (C) from [structure.files], and "
                     "this key describes the shear model") for key in SHEAR_ONLY_KEYS
                    if getattr(self, key) != getattr(default, key)][:1]
        if self.nonlinear.model != "linear":
            problems.append(("nonlinear.model", "'linear' with structure.source = 'files': a specimen from matrix "
                             "files has no storey springs to yield"))
        if self.files.damping and self.damping_ratios:
            problems.append(("damping_ratios", "[] with structure.files.damping: the damping matrix or the damping "
                             "ratios, not both"))
        elif not self.files.damping and not self.damping_ratios:
            problems.append(("files.damping", "a damping matrix file, or structure.damping_ratios (classical "
                             "damping), with structure.source = 'files'"))
        if problems:
            return problems
        return check_specimen_files(self)

    def _check_tree(self, n: int) -> list[tuple[str, str]]:
        """attached_to, heights and equipment: the rules of :mod:`rtdsst.models.es`."""
        from rtdsst.errors import ModelError
        from rtdsst.models.es import height_problem, parents_of

        if self.source == "files" and len(self.labels) not in (0, n):
            return [("labels", f"{n} values, one per DOF of the matrices, or []")]
        if self.damping_ratios and len(self.damping_ratios) not in (1, n):
            return [("damping_ratios", f"one value for every mode, or {n} (one per mode)")]
        try:
            parents = parents_of(self.attached_to, n)
        except ModelError as exc:
            return [("attached_to", f"[] (the chain) or {n} values, each 0 (the table) or a DOF listed before its "
                     f"own ({str(exc).removeprefix('ES model: ')})")]
        if not self.attached_to and any(b <= a for a, b in zip(self.heights, self.heights[1:])):
            return [("heights", "strictly increasing heights, bottom DOF first")]
        problem = height_problem(self.heights, parents)
        if problem:
            return [("heights", f"each DOF higher than the DOF it is attached to ({problem})")]
        bad = [e for e in self.equipment if e > n]
        if bad or len(set(self.equipment)) != len(self.equipment):
            return [("equipment", f"distinct DOF numbers 1 to {n}")]
        if len(self.equipment or (n,)) == n:
            return [("equipment", f"DOF numbers 1 to {n} that leave at least one DOF to the structure")]
        return []


#: How the interface load treats a DOF without an accelerometer (:class:`SensorsSpec`).
UNINSTRUMENTED = ("interpolate", "model")


@dataclass(frozen=True)
class SensorsSpec:
    """The specimen's accelerometers as the lab has them: which DOFs carry one.

    The soil's interface load V = sum m_i a_i, M = sum m_i h_i a_i needs every DOF's
    absolute acceleration. A DOF without an accelerometer is estimated
    (docs/model.md, "Sensors"): ``interpolate``, linearly in height between the
    accelerometers below and above it (the table's at the base, height 0; above the top
    one, the top one's); ``model``, from the specimen's model (``[structure]``) driven by
    the measured table acceleration.
    """

    accelerometers: tuple[int, ...] = param((), doc="the DOFs (1-based, the order of [structure]) that carry an "
                                                    "accelerometer; empty: every DOF")
    uninstrumented: str = param("interpolate", choices=UNINSTRUMENTED,
                                doc="a DOF without an accelerometer in the interface load: interpolate (in "
                                    "height, between the instrumented ones and the table) or model (the "
                                    "specimen's model driven by the measured table acceleration)")

    def instrumented(self, n_dofs: int) -> tuple[int, ...]:
        """The 0-based DOFs with an accelerometer, for a specimen of ``n_dofs`` DOFs."""
        return tuple(i - 1 for i in self.accelerometers) if self.accelerometers else tuple(range(int(n_dofs)))

    def check(self) -> list[tuple[str, str]]:
        dofs = self.accelerometers
        if any(b <= a for a, b in zip(dofs, dofs[1:])):
            return [("accelerometers", "DOF numbers in increasing order, each once")]
        if any(i < 1 for i in dofs):
            return [("accelerometers", "DOF numbers from 1 (the first DOF of [structure])")]
        return []


# ---------------------------------------------------------------------------
# Ground motion and the loop
# ---------------------------------------------------------------------------

#: Where a record can be defined (``motion.defined_at``; rtdsst.models.site_response converts it).
DEFINED_AT = ("bedrock", "outcrop", "surface")


@dataclass(frozen=True)
class MotionSpec:
    """Ground motion: a record and how it is processed into the loop's input.

    ``rtdsst.motion.resolve_spec`` (through ``rtdsst.loop.build.loop_motion``) turns this
    description into the acceleration at the soil model's base at the loop's samples, in
    this order: read (units, record_dt, format), baseline, band-pass, scaling (pga, else
    level: the record's PGA where it is defined), resampling (interpolation), conversion
    to the base (defined_at), duration, the drive's band. ``RUN_DIR/motion.csv`` holds
    that result: the motion the soil model is driven with.
    """

    source: str = param("elcentro", doc="path, built-in name or synth:key=value,...")
    level: str = param("8-frequent", doc="GB 50011 preset, e.g. 8-frequent, 8-design; '' for none")
    pga: str = param("", doc="target PGA: m/s^2, or with suffix g or gal; overrides level")
    duration: float = param(0.0, unit="s", ge=0.0, doc="0: the whole record")
    defined_at: str = param("bedrock", choices=DEFINED_AT,
                            doc="where the record is: bedrock (within: the model's base), outcrop (twice the "
                                "upgoing wave in site.bedrock) or surface (free field; deconvolved to the base "
                                "through the layered soil) (rtdsst.models.site_response); the loop, rtdsst "
                                "simulate and RUN_DIR/motion.csv carry the converted base motion")
    transfer_cutoff_hz: float = param(20.0, unit="Hz", gt=0.0, le=100.0,
                                      doc="outcrop and surface records are converted up to this frequency (cosine "
                                          "taper to 1.25 times it): deconvolution grows without bound above; at "
                                          "most 100 Hz (ten times the soil mesh's default claimed frequency)")
    units: str = param("", doc="acceleration units of a file that does not declare them ('': from the file)")
    record_dt: float = param(0.0, unit="s", ge=0.0,
                             doc="time step of a file without a time column or DT header (0: from the file)")
    format: str = param("auto", doc="file format (auto: from the content)")
    baseline: int = param(-1, ge=-1, le=10, doc="degree of the polynomial removed from the acceleration; -1: none")
    baseline_displacement: int = param(-1, ge=-1, le=10,
                                       doc="degree (>= 2) of the polynomial removed from the displacement; -1: none")
    bandpass: tuple[float, ...] = param((0.0, 0.0), unit="Hz", ge=0.0, length=2,
                                        doc="zero-phase Butterworth corners [low, high]; 0 drops that side")
    bandpass_order: int = param(4, ge=1, le=10, doc="Butterworth order of the band-pass")
    interpolation: str = param("bandlimited", doc="resampling to the loop's rate: bandlimited (the record's "
                                                  "band-limited reconstruction: no kink at its samples), cubic "
                                                  "or linear")
    resolved: str = param("", doc="the record already resolved to the loop's samples (rtdsst-up writes "
                                  "RUN_DIR/motion.csv and sets it): the keys above then describe it and "
                                  "are not applied again")

    def check(self) -> list[tuple[str, str]]:
        from rtdsst.motion.processing import RESAMPLE_METHODS
        from rtdsst.motion.readers import FORMATS
        from rtdsst.motion.units import KNOWN_UNITS

        problems = []
        if self.units and self.units not in KNOWN_UNITS:
            problems.append(("units", f"'' or one of {', '.join(KNOWN_UNITS)}"))
        if self.format not in FORMATS:
            problems.append(("format", f"one of {', '.join(FORMATS)}"))
        if self.interpolation not in RESAMPLE_METHODS:
            problems.append(("interpolation", f"one of {', '.join(RESAMPLE_METHODS)}"))
        if self.baseline_displacement in (0, 1):
            problems.append(("baseline_displacement", "-1 (none) or a degree >= 2"))
        low, high = self.bandpass
        if low and high and not low < high:
            problems.append(("bandpass", "[low, high] with low < high (0 drops a side)"))
        return problems


#: ``loop.schedule``: the whole cycle within a sample, or one sample per hop (rtdsst.loop.schedule).
LOOP_SCHEDULES = ("ring", "pipelined")


@dataclass(frozen=True)
class LoopSpec:
    """The control loop."""

    rate: float = param(1000.0, unit="Hz", ge=500.0, le=5000.0)
    mode: str = param("realtime", choices=("realtime", "lockstep"))
    schedule: str = param("ring", choices=LOOP_SCHEDULES,
                          doc="ring: reference, command and measurement of step k all within sample k (the "
                              "whole cycle fits in one period); pipelined: each node's step k uses the newest "
                              "message of step k-1, so the hops soil -> compensator and compensator -> table "
                              "each add one sample, made up by the soil's lead and the compensator's feedback "
                              "(rtdsst.loop.schedule; docs/realtime.md)")
    load_filter_hz: float = param(15.0, unit="Hz", ge=0.0,
                                  doc="cut-off of the low-pass on the measured interface load (Butterworth), "
                                      "against the accelerometers' noise; 0: the load as measured "
                                      "(rtdsst.loop.load_estimate)")
    load_filter_order: int = param(4, ge=1, le=6, doc="order of that low-pass")
    load_complement: str = param("specimen", choices=("specimen", "prediction"),
                                 doc="what replaces the load above the cut-off: the specimen model's load "
                                     "driven by the measured table acceleration, or the filter's own delay "
                                     "predicted (rtdsst.loop.load_filter)")
    load_correction: float = param(0.0, ge=0.0, le=10.0,
                                   doc="loop gain (at the specimen's first mode) by which the specimen model is "
                                       "corrected to follow the measured load; 0: the model as given "
                                       "(rtdsst.loop.load_estimate)")

    @property
    def period_ns(self) -> int:
        """Sample time of the loop [ns] (an integer: every process computes the same grid)."""
        return int(round(1e9 / self.rate))

    def check(self) -> list[tuple[str, str]]:
        if self.load_filter_hz and not self.load_filter_hz < 0.25 * self.rate:
            return [("load_filter_hz", f"0 (off) or below a quarter of loop.rate ({0.25 * self.rate:g} Hz)")]
        return []


# ---------------------------------------------------------------------------
# Shaking table, its emulator, the compensator and the table's limits
# ---------------------------------------------------------------------------


#: Word types of a datagram field (bridge/datagram.md): signed/unsigned integers and IEEE-754 floats.
LINK_TYPES = ("i16", "u16", "i32", "u32", "i64", "u64", "f32", "f64")
LINK_INTEGER_TYPES = LINK_TYPES[:6]
#: The vocabulary of the datagram rtdsst sends to the table's controller ...
LINK_COMMAND_FIELDS = ("magic", "version", "status", "step", "sample_time", "acceleration", "velocity",
                       "displacement", "spare")
#: ... and of the one the controller sends back.
LINK_SENSOR_FIELDS = ("magic", "version", "status", "step", "command_step", "sample_time", "channel", "spare")
#: Measurement fields a sensor channel can feed (the rest of the row is rtdsst's: base shear, command):
#: these, and a<i> / d<i> of each DOF i = 1..N of the specimen (:func:`link_channel_feeds`).
LINK_TABLE_FEEDS = ("a_table", "x_table", "v_table")


def link_channel_feeds(n_dofs: int) -> tuple[str, ...]:
    """The measurement fields a sensor channel can feed, for a specimen of ``n_dofs`` DOFs (wire order)."""
    from rtdsst.bridge import wire

    rtdsst_own = {f.name for f in wire.MEASUREMENT_TAIL} - set(LINK_TABLE_FEEDS)
    return tuple(f for f in wire.measurement_layout(n_dofs).field_names if f not in rtdsst_own)


def link_required_feeds(n_dofs: int, instrumented=None) -> tuple[str, ...]:
    """The channels every sensor layout needs: the compensator's feedback and the soil's interface load
    (the accelerometer of each instrumented DOF, 0-based; default every DOF)."""
    dofs = range(int(n_dofs)) if instrumented is None else instrumented
    return ("a_table", *(f"a{i + 1}" for i in dofs))


def _is_feed(name: str) -> bool:
    """A measurement field's name a channel may feed, whatever the specimen (a_table, a<i>, d<i>, x/v_table)."""
    return name in LINK_TABLE_FEEDS or (len(name) > 1 and name[0] in "ad" and name[1:].isdigit()
                                        and name[1] != "0")
#: Magic words of the default layouts: the ASCII bytes "RTDC" (command) and "RTDS" (sensors), little-endian.
LINK_COMMAND_MAGIC = 0x43445452
LINK_SENSOR_MAGIC = 0x53445452
LINK_VERSION = 1


@dataclass(frozen=True)
class LinkField:
    """One field of a datagram exchanged with the table's controller (bridge/datagram.md).

    Integer-valued words (magic, version, status, step, command_step) take an integer
    type; ``magic`` and ``version`` carry the constant ``value``. A kinematic field or
    a sensor ``channel`` reads physical = gain * raw + offset (SI units).
    """

    name: str = param("spare", choices=tuple(dict.fromkeys(LINK_COMMAND_FIELDS + LINK_SENSOR_FIELDS)),
                      doc="the field's meaning, from the vocabulary of its direction")
    type: str = param("f64", choices=LINK_TYPES)
    order: str = param("little", choices=("little", "big"), doc="byte order")
    value: int = param(0, ge=0, doc="magic, version: the constant word the datagram carries")
    feeds: str = param("", doc="channel: the measurement field it feeds (a_table, a1..aN, d1..dN of the "
                       "specimen's N DOFs, x_table, v_table)")
    gain: float = param(1.0, doc="physical = gain * raw + offset (SI units); not zero")
    offset: float = param(0.0, doc="physical value of a raw zero (SI units)")
    full_scale: float = param(0.0, ge=0.0, doc="channel: |physical| at which the sensor saturates; 0: the integer "
                              "type's limits (none for a float type)")

    def check(self) -> list[tuple[str, str]]:
        problems = []
        integer = self.type in LINK_INTEGER_TYPES
        if self.name in ("magic", "version", "status", "step", "command_step") and not integer:
            problems.append(("type", f"an integer type ({', '.join(LINK_INTEGER_TYPES)}) for the {self.name} word"))
        if self.name == "sample_time" and self.type not in ("f32", "f64", "i64", "u64"):
            problems.append(("type", "f32 or f64 (seconds), i64 or u64 (nanoseconds) for the sample time"))
        if self.name in ("magic", "version") and integer:
            bits = int(self.type[1:])
            top = (1 << (bits - 1)) - 1 if self.type[0] == "i" else (1 << bits) - 1
            if self.value > top:
                problems.append(("value", f"a {self.name} word that fits in {self.type} (<= {top})"))
        if self.gain == 0.0:
            problems.append(("gain", "a non-zero number (physical = gain * raw + offset)"))
        if self.name == "channel" and not _is_feed(self.feeds):
            problems.append(("feeds", "the measurement field this channel feeds: 'a_table', 'a<i>' or 'd<i>' "
                             "of a DOF i = 1..N of the specimen, 'x_table' or 'v_table'"))
        if self.name != "channel" and self.feeds:
            problems.append(("feeds", "'' (only a channel feeds a measurement field)"))
        return problems


def _link_field(name: str, type_: str, **kw) -> LinkField:
    return LinkField(name=name, type=type_, **kw)


def default_command_layout() -> tuple[LinkField, ...]:
    """The default datagram to the controller: 48 bytes, little-endian (bridge/datagram.md)."""
    return (_link_field("magic", "u32", value=LINK_COMMAND_MAGIC), _link_field("version", "u16", value=LINK_VERSION),
            _link_field("status", "u16"), _link_field("step", "u32"), _link_field("spare", "u32"),
            _link_field("sample_time", "f64"), _link_field("acceleration", "f64"), _link_field("velocity", "f64"),
            _link_field("displacement", "f64"))


def default_sensor_layout() -> tuple[LinkField, ...]:
    """The default datagram from the controller: 88 bytes, little-endian (bridge/datagram.md)."""
    head = (_link_field("magic", "u32", value=LINK_SENSOR_MAGIC), _link_field("version", "u16", value=LINK_VERSION),
            _link_field("status", "u16"), _link_field("step", "u32"), _link_field("command_step", "u32"),
            _link_field("sample_time", "f64"))
    feeds = ("a_table", "a1", "a2", "a3", "a4", "a5", "x_table", "v_table")
    return head + tuple(_link_field("channel", "f64", feeds=f) for f in feeds)


class _LayoutColumns:
    """One attribute of every field of a layout (``name``; ``feeds``: of the channels), for messages."""

    def __init__(self, layout):
        self._layout = layout

    def __getattr__(self, attr: str):
        values = tuple(getattr(f, attr) for f in self._layout)
        return tuple(v for v in values if v) if attr == "feeds" else values


@dataclass(frozen=True)
class LinkSpec:
    """Where the table is: the emulator, a controller over UDP, or a table node started elsewhere.

    ``udp``: rtdsst sends one ``command`` datagram per step to the controller at
    ``address:port`` and reads its ``sensors`` datagram back (layouts and timing:
    bridge/datagram.md). Keys other than ``kind`` are used by ``udp`` only.
    """

    kind: str = param("emulator", choices=("emulator", "udp", "outside"),
                      doc="emulator: rtdsst's own table and specimen; udp: a table controller over UDP; outside: "
                          "a table node started elsewhere that speaks the Zenoh wire contract")
    address: str = param("127.0.0.1", doc="the controller's IP address or host name")
    port: int = param(25000, ge=1, le=65535, doc="the controller's UDP port")
    bind_address: str = param("127.0.0.1", doc="local address rtdsst receives on (the lab interface's address)")
    bind_port: int = param(25001, ge=0, le=65535, doc="local UDP port; 0: any free port")
    clock: str = param("rtdsst", choices=("rtdsst", "controller"),
                       doc="rtdsst: the soil paces, the controller answers each command; controller: each "
                           "datagram from the controller paces the loop")
    armed: bool = param(False, doc="false: dry run (everything runs, the sensors are read, the command sent is "
                                   "zero); true: the table moves")
    reply_window: float = param(0.5, gt=0.0, le=1.0,
                                doc="rtdsst clock: the controller's answer must arrive within this fraction "
                                    "of a period after the command, else the last sample is held")
    hold_limit: int = param(10, ge=0, doc="most consecutive steps without a new sample before the safe stop, and "
                                          "most such steps among the last 10 x hold_limit; with clock = "
                                          "'controller' also the oldest command the controller may apply (steps "
                                          "behind its sample: rtdsst fell behind its clock)")
    silence_periods: int = param(100, ge=1, doc="a controller silent for this many periods ends the test "
                                                "(the safe stop names the link)")
    wait: str = param("sleep", choices=("sleep", "spin"),
                      doc="how the link waits for a datagram: sleep in select() until it comes or the "
                          "deadline, or spin (a busy poll: lowest latency, a whole core)")
    drift_corner_hz: float = param(0.0, ge=0.0, le=1.0,
                                   doc="recentre the commanded displacement: the command gets a second-order "
                                       "high-pass at this corner (0: off; the governor alone keeps the stroke)")
    sensor_check_samples: int = param(1000, ge=10, doc="samples of the dry run's sensor check (table at rest)")
    command: tuple[LinkField, ...] = param(default_factory=default_command_layout,
                                           doc="the datagram to the controller, field by field")
    sensors: tuple[LinkField, ...] = param(default_factory=default_sensor_layout,
                                           doc="the datagram from the controller, field by field")

    @property
    def paces_loop(self) -> bool:
        """True when the controller's datagrams pace the loop (the soil then keeps no deadlines of its own)."""
        return self.kind == "udp" and self.clock == "controller"

    @property
    def node(self) -> str:
        """Name of the table node on the bus: ``link`` for a controller over UDP, else ``emulator``.

        An ``outside`` table node (started elsewhere) plays the emulator's part: it is
        started as ``rtdsst node emulator`` or speaks the wire under that name.
        """
        return "link" if self.kind == "udp" else "emulator"

    def __getattr__(self, key: str):
        # "sensors[3]" (one field) and "sensors[*]" (all of them): lets the loader's
        # message show the value a check names
        name, _, index = key.partition("[")
        if name in ("command", "sensors") and index.endswith("]"):
            layout = object.__getattribute__(self, name)
            if index == "*]":
                return _LayoutColumns(layout)
            if index[:-1].isdigit() and int(index[:-1]) < len(layout):
                return layout[int(index[:-1])]
        raise AttributeError(key)

    def check_feeds(self, n_dofs: int, instrumented=None) -> list[tuple[str, str]]:
        """The sensor channels against a specimen of ``n_dofs`` DOFs (keys from the test's root).

        ``instrumented``: the 0-based DOFs with an accelerometer (``[sensors]``; default all),
        each of which needs a channel.

        A layout of the test's own always; the built-in one (the paper's specimen's) only
        with ``kind = "udp"``: the emulator and an outside table do not read it.
        """
        if self.kind != "udp" and self.sensors == default_sensor_layout():
            return []
        problems = []
        allowed = link_channel_feeds(n_dofs)
        for i, f in enumerate(self.sensors):
            if f.name == "channel" and f.feeds not in allowed:
                problems.append((f"table.link.sensors[{i}].feeds", f"a field of the measurement of this "
                                 f"{n_dofs}-DOF specimen ([structure]): a_table, a1..a{n_dofs}, d1..d{n_dofs}, "
                                 "x_table or v_table"))
        feeds = {f.feeds for f in self.sensors if f.name == "channel"}
        required = link_required_feeds(n_dofs, instrumented)
        missing = [f for f in required if f not in feeds]
        if missing:
            problems.append(("table.link.sensors[*].feeds", "a layout with a channel for each of "
                             + ", ".join(required) + f" (the loop needs them for this {n_dofs}-DOF specimen; "
                             f"missing: {', '.join(missing)})"))
        return problems

    def check(self) -> list[tuple[str, str]]:
        problems = []
        for direction, allowed in (("command", LINK_COMMAND_FIELDS), ("sensors", LINK_SENSOR_FIELDS)):
            layout = getattr(self, direction)
            seen: dict[str, int] = {}
            for i, f in enumerate(layout):
                if f.name not in allowed:
                    problems.append((f"{direction}[{i}].name", "a field of this direction: one of "
                                     + ", ".join(repr(n) for n in allowed)))
                    continue
                key = f"channel {f.feeds}" if f.name == "channel" else f.name
                if key in seen and f.name != "spare":
                    what = f"a channel feeding {f.feeds!r}" if f.name == "channel" else f"the {f.name} field"
                    problems.append((f"{direction}[{i}].{'feeds' if f.name == 'channel' else 'name'}",
                                     f"each field once: {what} is already {direction}[{seen[key]}]"))
                seen.setdefault(key, i)
            if "step" not in seen:
                problems.append((f"{direction}[*].name", "a layout with a step field (the step counter)"))
        names = {f.name for f in self.command}
        if not names & {"acceleration", "displacement"}:
            problems.append(("command[*].name", "a layout with an acceleration or a displacement field (the command)"))
        if self.kind == "udp" and self.bind_port and self.bind_port == self.port and \
                self.bind_address == self.address:
            problems.append(("bind_port", f"a local port other than the controller's own ({self.port}) "
                             "on the same address"))
        return problems


@dataclass(frozen=True)
class TableSpec:
    """Nominal table model G(s) = num(s) / den(s), acceleration in to acceleration out [11]."""

    numerator: tuple[float, ...] = param((2.611e8,))
    denominator: tuple[float, ...] = param((1.0, 913.6, 9.525e4, 1.245e7, 2.613e8))
    link: LinkSpec = param(default_factory=LinkSpec, doc="where the table is (bridge/datagram.md)")

    def check(self) -> list[tuple[str, str]]:
        if len(self.numerator) > len(self.denominator):
            return [("numerator", "a proper transfer function: no more coefficients than the denominator")]
        if not self.denominator or self.denominator[0] == 0.0:
            return [("denominator", "a non-zero leading coefficient")]
        return []


@dataclass(frozen=True)
class EmulatorSpec:
    """The 'true' table and specimen that stand in for the lab's hardware."""

    denominator_errors: tuple[float, ...] = param(
        (), doc="relative error on each coefficient of G's denominator; empty: none"
    )
    gain_error: float = param(0.0, gt=-1.0, doc="relative error on G's numerator")
    delay: float = param(0.0, unit="s", ge=0.0, le=0.1, doc="pure delay of the true table")
    noise_rms: float = param(0.0, unit="m/s^2", ge=0.0, doc="sensor noise on every acceleration")
    quantization: float = param(0.0, unit="m/s^2", ge=0.0, doc="sensor LSB; 0: none")
    specimen: str = param("linear", choices=("linear", "nonlinear"))
    substeps: int = param(10, ge=1, le=1000, doc="specimen integration steps per sample")
    clock: str = param("sample", choices=("sample", "wall"))
    seed: int = param(0, ge=0)


@dataclass(frozen=True)
class CompensatorSpec:
    """Table compensation: the paper's inverse dynamics compensation via simulation + feedback."""

    method: str = param("idcs", doc="idcs, none, or another registered method")
    feedback_gain: float = param(0.5, ge=0.0, doc="physical closed-loop gain on the tracking error")
    params: dict = param(default_factory=dict, doc="method-specific parameters")
    bandwidth_hz: float = param(40.0, unit="Hz", gt=0.0,
                                doc="band of the drive: the motion is band-limited to it and the compensator "
                                    "corrects within it (the paper identified its table to 40 Hz); below a "
                                    "quarter of loop.rate (rtdsst.compensation.band)")


@dataclass(frozen=True)
class LimitsSpec:
    """The table's limits, enforced on the command path.

    Each limit is bounded by what a shaking table can be: the largest built have
    about +-1 m of stroke and 2 m/s, small ones reach 10-20 g bare; a value beyond
    the bound is a typing error, not a table (an unbounded limit disables the
    governor that protects the table).
    """

    stroke: float = param(0.25, unit="m", ge=1.0e-3, le=2.0,
                          doc="half the travel; 1 mm to 2 m (the largest tables: +-1 m)")
    velocity: float = param(1.0, unit="m/s", ge=1.0e-3, le=5.0, doc="1 mm/s to 5 m/s (the fastest tables: ~2 m/s)")
    acceleration: float = param(40.0, unit="m/s^2", ge=0.01, le=200.0, doc="0.01 to 200 m/s^2 (20 g)")
    force: float = param(2.0e5, unit="N", ge=1.0, le=1.0e8,
                         doc="payload force (base shear) interlock: the first sample beyond it stops the test "
                             "whatever on_limit says (a force cannot be saturated by clipping the command: it is the "
                             "specimen's response); at most 100 MN, beyond any table's actuators")
    on_limit: str = param("saturate", choices=("saturate", "abort"),
                          doc="a command beyond a kinematic limit: saturate (counted) or abort the test (after "
                              "saturating)")
    ramp_down: float = param(0.5, unit="s", ge=0.1, le=10.0,
                             doc="an abort brings the table to rest within this time: at least 0.1 s (a quicker stop "
                                 "is a jolt) and what the table needs to stop and settle (0.31 s for the paper's "
                                 "table: rtdsst.safety.ramp.check_ramp_down), at most 10 s (an aborted test must "
                                 "stop promptly)")


#: Shortest and longest silence of a peer before it is lost (``watchdog_periods * heartbeat_period``) [s].
#: Shorter trips on the ordinary stalls of a loaded host (stalls of over 1 s have been seen: docs/timing.md);
#: longer leaves a hung process driving nothing for seconds, and must stay well under the wait of a
#: node for one input (``--timeout``: :func:`rtdsst.config.timeouts.check_timeouts`) so that the
#: watchdog names the hung process before a waiting one times out and is blamed.
SILENCE_LIMIT_S = (0.5, 5.0)


@dataclass(frozen=True)
class SafetySpec:
    """Fail-safe behaviour of the split test: heartbeats, watchdogs, divergence bounds, ramp-down."""

    # 0.2 s x 5 = the same 1 s watchdog as 0.05 s x 20, with a quarter of the status messages, each of
    # which wakes every process on the critical core (2 kHz: cycle p99 650 -> 555 us, docs/timing.md)
    heartbeat_period: float = param(0.2, unit="s", ge=0.05, le=1.0,
                                    doc="status (heartbeat) period of every process: at least 0.05 s (each status "
                                        "message wakes every process on the critical core; at 0.05 s that is "
                                        "already ~100 wake-ups a second per node), at most 1 s")
    watchdog_periods: int = param(5, ge=2, le=100,
                                  doc="a peer silent for this many heartbeat periods is lost; the silence limit "
                                      "(periods x heartbeat_period) must lie within SILENCE_LIMIT_S, 0.5-5 s")
    max_acceleration: float = param(1.0e3, unit="m/s^2", ge=1.0, le=1.0e5,
                                    doc="any acceleration beyond this (or non-finite) is a divergence; above "
                                        "limits.acceleration (a table's own motion is no divergence), at most "
                                        "1e5 m/s^2 (10 000 g: no specimen survives that)")
    max_displacement: float = param(10.0, unit="m", ge=1.0e-3, le=1.0e3,
                                    doc="any displacement beyond this (or non-finite) is a divergence; above "
                                        "limits.stroke, at most 1 km")

    @property
    def silence_limit(self) -> float:
        """Longest silence of a peer before it is lost [s]."""
        return self.watchdog_periods * self.heartbeat_period

    def check(self) -> list[tuple[str, str]]:
        low, high = SILENCE_LIMIT_S
        if not low <= self.silence_limit <= high:
            return [("watchdog_periods", f"a silence limit watchdog_periods x heartbeat_period "
                     f"({self.watchdog_periods} x {self.heartbeat_period:g} s = {self.silence_limit:g} s) of "
                     f"{low:g} to {high:g} s (shorter trips on a loaded host's stalls, longer leaves a hung "
                     "process unnamed)")]
        return []


# ---------------------------------------------------------------------------
# Processes: transport, real-time settings and recording
# ---------------------------------------------------------------------------


#: ``zenoh.run_id``: one key-expression chunk (no '/', '*', '$', '?', '#') that is also a safe
#: directory name (no '..', no leading '.' or '-'), short enough for every key.
RUN_ID_PATTERN = (r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}",
                  "a run id of 1 to 64 letters, digits, '_', '-' or '.', starting with a letter or digit "
                  "(it is one chunk of every key expression and a directory name)")


@dataclass(frozen=True)
class ZenohSpec:
    profile: str = param("auto", doc="auto: rtdsst-up links its processes by unix sockets (mesh, the fastest; "
                         "--endpoint adds a read-only watch endpoint), or by local when a table node started "
                         "elsewhere joins or the recorder records without the taps; a process started on its own "
                         "uses local. Or local, mesh, multihost, secure (rtdsst-up: TLS, one certificate per "
                         "process, the role ACL; needs tls_dir), or a path to a Zenoh JSON5 config")
    run_id: str = param("auto", pattern=RUN_ID_PATTERN,
                        doc="the <run> part of every key expression and the run directory's default name; auto: "
                        "rtdsst-up picks a new, unique one per launch (printed, and in the run's config.json); a "
                        "process started on its own needs the run's id")
    tls_dir: str = param("", doc="profile secure: the directory of the lab CA and each role's certificate and "
                         "key (ca.pem, ROLE.pem, ROLE.key; docs/security.md)")


#: ``realtime.chain``: each loop process's priority above ``realtime.priority``, in the
#: order its input arrives within a cycle (reference -> compensator, command ->
#: emulator, measurement -> soil). Every put then wakes a process above its sender,
#: which runs at once; the sender's own work after the put (status, tap, the next
#: receive) runs once the soil waits for its deadline, outside the cycle. A cycle of
#: priorities cannot be strictly increasing: the soil's send of the reference is the
#: one hop that waits for its sender to block (the soil's tail after that put is short).
CHAIN_RANK = {"compensator": 0, "emulator": 1, "link": 1, "soil": 2}


@dataclass(frozen=True)
class RealtimeSpec:
    """Placement, scheduling and waiting of the processes (measured defaults: docs/timing.md).

    The critical processes (soil, compensator, emulator) share one core under
    SCHED_FIFO; the recorder and rtdsst-up keep to the other cores. A setting the
    machine does not permit is skipped with one warning per process.
    """

    pin: bool = param(True, doc="critical processes on one core (cpu), the recorder and rtdsst-up on the others")
    cpu: int = param(-1, ge=-1, doc="the critical core; -1: the last core the process may use")
    policy: str = param("fifo", choices=("other", "fifo", "rr"))
    priority: int = param(10, ge=0, le=99, doc="1-99 with fifo/rr (1-97 with chain: the compensator's); 10: "
                          "above normal tasks, below IRQ threads")
    chain: bool = param(True, doc="with fifo/rr, each process of the loop above the one that sends to it: "
                                  "compensator = priority, emulator + 1, soil + 2. A message's receiver then runs "
                                  "at once, and the sender's bookkeeping after its put waits for the soil's slack "
                                  "instead of lengthening the cycle (the ring; on the pipelined schedule all run at "
                                  "priority); false: all at priority")
    lock_memory: bool = param(True, doc="mlockall once the model is built (no page faults in the loop)")
    timer_slack_ns: int = param(1000, ge=0, doc="0: leave the kernel default (50 us)")
    wait: str = param("block", choices=("block", "callback", "sleep", "spin"),
                      doc="how a node waits for its inputs: block in Zenoh's channel (no callback thread), "
                          "callback (a Python callback thread queues each payload), or poll it (sleep, spin)")
    keep_warm: bool = param(True, doc="a SCHED_IDLE busy loop on the critical core keeps the (virtual) CPU from "
                                      "halting between messages; it only uses the core's idle time")
    zenoh_threads: str = param("single", choices=("single", "default"),
                               doc="single: all of a process's Zenoh runtimes on one worker thread (ZENOH_RUNTIME), so "
                                   "a message wakes fewer threads; default: Zenoh's own pools. A ZENOH_RUNTIME "
                                   "already in the environment wins")
    followers: str = param("one-process", choices=("one-process", "separate"),
                           doc="on the pipelined schedule in real time: one-process: the compensator and the "
                               "emulator (sample clock) share one process and its one wake-up a step, the "
                               "emulator's step first; separate: a process each (docs/realtime.md)")
    pacer: str = param("auto", choices=("auto", "sleep", "hybrid"),
                       doc="how the soil waits for its deadline: sleep, or hybrid (sleep, then spin the last quarter "
                           "period, at most 200 us); auto: hybrid under fifo/rr, sleep otherwise")

    def check(self) -> list[tuple[str, str]]:
        top = max(CHAIN_RANK.values())
        if self.policy in ("fifo", "rr") and self.chain and self.priority > 99 - top:
            return [("priority", f"at most {99 - top} with chain = true (the soil runs at priority + {top}, "
                                 "at most 99)")]
        return []


@dataclass(frozen=True)
class RecorderSpec:
    compression: str = param("zstd", choices=("zstd", "lz4", "none"))
    chunk_size: int = param(1 << 20, ge=1024, unit="B")
    tap: bool = param(True, doc="the loop nodes send their data messages to the recorder in batches (every 50 ms) "
                                "instead of the recorder subscribing to every message; false when a process "
                                "that does not tap (a lab's own table controller) publishes loop data")


@dataclass(frozen=True)
class MetaSpec:
    name: str = param("paper-ess")
    description: str = param("")


@dataclass(frozen=True)
class TestConfig:
    """A whole test description. Load one with :func:`rtdsst.config.load_config`.

    Each parameter is one table of the TOML file, of the same name; the keys of each,
    their units and defaults are in the section's class.

    Parameters
    ----------
    meta : MetaSpec
        The test's name and description.
    soil : SoilSpec
        The numerical substructure's soil.
    site : SiteSpec
        The bedrock under the soil model and its strain-compatible properties.
    foundation : FoundationSpec
        The rigid foundation block embedded in the soil.
    reduction : ReductionSpec
        The Ritz-vector reduction of the soil.
    structure : StructureSpec
        The equipment-structure specimen on the table.
    sensors : SensorsSpec
        The specimen's accelerometers.
    motion : MotionSpec
        The ground motion and how it is processed.
    loop : LoopSpec
        The control loop.
    table : TableSpec
        The nominal table model.
    emulator : EmulatorSpec
        The table and specimen that stand in for the lab's hardware.
    compensator : CompensatorSpec
        The table compensation.
    limits : LimitsSpec
        The table's limits, enforced on the command path.
    safety : SafetySpec
        Heartbeats, watchdogs, divergence bounds and ramp-down.
    zenoh : ZenohSpec
        How the processes are linked.
    realtime : RealtimeSpec
        Placement, scheduling and waiting of the processes.
    recorder : RecorderSpec
        The run file's compression and batching.
    """

    __test__ = False  # not a pytest test class, despite the name

    meta: MetaSpec = param(default_factory=MetaSpec)
    soil: SoilSpec = param(default_factory=SoilSpec)
    site: SiteSpec = param(default_factory=SiteSpec)
    foundation: FoundationSpec = param(default_factory=FoundationSpec)
    reduction: ReductionSpec = param(default_factory=ReductionSpec)
    structure: StructureSpec = param(default_factory=StructureSpec)
    sensors: SensorsSpec = param(default_factory=SensorsSpec)
    motion: MotionSpec = param(default_factory=MotionSpec)
    loop: LoopSpec = param(default_factory=LoopSpec)
    table: TableSpec = param(default_factory=TableSpec)
    emulator: EmulatorSpec = param(default_factory=EmulatorSpec)
    compensator: CompensatorSpec = param(default_factory=CompensatorSpec)
    limits: LimitsSpec = param(default_factory=LimitsSpec)
    safety: SafetySpec = param(default_factory=SafetySpec)
    zenoh: ZenohSpec = param(default_factory=ZenohSpec)
    realtime: RealtimeSpec = param(default_factory=RealtimeSpec)
    recorder: RecorderSpec = param(default_factory=RecorderSpec)

    def check(self) -> list[tuple[str, str]]:
        problems = self._check_soil_source()
        if self.structure.source == "files" and self.emulator.specimen == "nonlinear":
            problems.append(("emulator.specimen", "'linear' with structure.source = 'files': a specimen from matrix "
                             "files has no storey springs for the nonlinear path"))
        if self.foundation.length_x >= self.soil.length_x or self.foundation.width_y >= self.soil.width_y:
            problems.append(("foundation.length_x", "a foundation smaller than the soil box"))
        if self.foundation.height >= self.soil.layers[0].thickness if self.soil.layers else False:
            problems.append(("foundation.height", "an embedment shallower than the first soil layer"))
        eql = self.site.equivalent_linear
        for name in ("plasticity_index", "over_consolidation_ratio"):
            if len(getattr(eql, name)) not in (1, len(self.soil.layers)):
                problems.append((f"site.equivalent_linear.{name}",
                                 f"one value, or one per soil layer ({len(self.soil.layers)})"))
        n_dofs = self.structure.n_dofs
        if self.sensors.accelerometers and self.sensors.accelerometers[-1] > n_dofs:
            problems.append(("sensors.accelerometers", f"DOF numbers of the {n_dofs}-DOF specimen ([structure]): "
                             f"1 to {n_dofs}"))
        problems += self.table.link.check_feeds(n_dofs, self.sensors.instrumented(n_dofs))
        if not self.safety.max_acceleration > self.limits.acceleration:
            problems.append(("safety.max_acceleration", f"a divergence bound above limits.acceleration "
                             f"({self.limits.acceleration:g} m/s^2): the table's own motion is no divergence"))
        if not self.safety.max_displacement > self.limits.stroke:
            problems.append(("safety.max_displacement", f"a divergence bound above limits.stroke "
                             f"({self.limits.stroke:g} m): the table's own motion is no divergence"))
        return problems

    def _check_soil_source(self) -> list[tuple[str, str]]:
        """With the soil from files, the keys that need the built-in box's layers keep their defaults."""
        if self.soil.source != "files":
            return []
        problems = [_only_for_fe(key, _default_at(TestConfig(), key), "belongs to the built-in FE box (its "
                                 "rigid foundation)")
                    for key in changed_keys(self.foundation, FoundationSpec(), "foundation")[:1]]
        problems += [_only_for_fe(key, _default_at(TestConfig(), key), "needs the built-in box's layers (the "
                                  "free-field column, the equivalent-linear iteration)")
                     for key in changed_keys(self.site, SiteSpec(), "site")[:1]]
        if self.motion.defined_at != "bedrock":
            problems.append(("motion.defined_at", "'bedrock' with soil.source = 'files': an outcrop or surface "
                             "record is converted through the built-in box's layers, which matrix files do not have"))
        return problems
