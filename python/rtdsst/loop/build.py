"""Build the three loop blocks of a test description from the models of rtdsst.

Each node builds only its own block (``build_soil_block`` etc.): the compensator
and the emulator never assemble the soil. ``rtdsst node --blocks MODULE`` can swap
this module for another one with the same functions (``loop_motion``, the three
``build_*_block``, ``build_blocks``, ``integrated_solutions``: e.g. a lab's own
specimen model, or the small models of the tests).
"""

from __future__ import annotations

import numpy as np

from rtdsst.loop.blocks import CompensatorBlock, EmulatorBlock, LoopBlocks, SoilBlock


def loop_dt(config) -> float:
    """Sample time of the loop [s]."""
    return 1.0 / config.loop.rate


def loop_motion(config, dt: float | None = None):
    """The test's ground motion at the soil model's base, at the loop's samples k dt, within the drive's band.

    :func:`rtdsst.motion.resolve_spec` of ``[motion]`` with ``band_hz =
    compensator.bandwidth_hz`` (:func:`rtdsst.compensation.band.bandwidth_hz`) and a
    record defined at the outcrop or the surface (``motion.defined_at``) converted to the
    base through the test's soil (:func:`rtdsst.models.site_response.base_motion_of`: the
    one conversion); a resolved record is used as it is. ``dt``: another grid [s] (an
    integrated solution's), the same motion sampled there.

    Raises
    ------
    ConfigError
        ``site.equivalent_linear.enabled``: a test builds its soil from ``[soil]``; the
        strain-compatible soil of a record and level is ``rtdsst campaign``'s.
    """
    from rtdsst.compensation.band import bandwidth_hz
    from rtdsst.errors import ConfigError
    from rtdsst.models.site_response import base_motion_of
    from rtdsst.motion import resolve_spec

    if config.site.equivalent_linear.enabled and not config.motion.resolved:
        raise ConfigError("site.equivalent_linear.enabled = true: a test builds its soil from [soil] as given; "
                          "expected false (rtdsst campaign --properties equivalent-linear iterates the soil per "
                          "record and level and lists the properties to put in [soil])")
    step = loop_dt(config)
    return resolve_spec(config.motion, step if dt is None else dt, band_hz=bandwidth_hz(config.compensator, step),
                        to_base=lambda acc, acc_dt: base_motion_of(config, acc, acc_dt))


def loop_ground_motion(config) -> np.ndarray:
    """ug [m/s^2] at the loop's samples k dt (:func:`loop_motion`)."""
    return np.asarray(loop_motion(config).acceleration, dtype=float)


def soil_state_space(config):
    """The reduced soil state space of the test (:class:`rtdsst.models.coupling.SoilStateSpace`)."""
    return build_reduced_model_cached(config).state_space


def make_kernel(state_space, dt: float):
    """The C++ state-space kernel, exact ZOH discretisation of the continuous soil."""
    from rtdsst.kernel import StateSpaceKernel

    return StateSpaceKernel(state_space.A, state_space.B, state_space.C, state_space.D, dt, method="zoh")


#: Samples by which the soil's reference leads t_k for the methods that do not invert
#: the table model (docs/fidelity.md): with ``none`` the table lags by ~45 ms and only
#: the loop's own sample is predicted; ``polynomial`` and ``adaptive`` keep the lead
#: measured for them.
LEAD_SAMPLES = {"none": 1, "polynomial": 2, "adaptive": 2}


def loop_hops(config):
    """The delay of each hop of the test's loop (``loop.schedule``: :func:`rtdsst.loop.schedule.hop_delays`)."""
    from rtdsst.loop.schedule import hop_delays

    return hop_delays(config.loop.schedule)


def soil_lead(config) -> int:
    """Samples ahead at which the soil predicts the table reference.

    A method that inverts the table model (idcs, inverse_ff, ...) leaves a flat
    low-frequency delay, the sample the table needs to realise a held command plus its
    own: measured on its nominal table (:func:`rtdsst.compensation.delay.compensated_delay`;
    IDCS at 200 Hz, 1 kHz: 2.8 ms, lead 3), and the reference is predicted that far ahead.
    The schedule's forward hops (:attr:`rtdsst.loop.schedule.HopDelays.forward`: 0 in the
    ring, 2 pipelined) come on top: the reference reaches the table that much later.
    """
    method = config.compensator.method
    forward = loop_hops(config).forward
    if method in LEAD_SAMPLES:
        return LEAD_SAMPLES[method] + forward
    from rtdsst.compensation.delay import compensated_delay

    dt = loop_dt(config)
    return max(1, int(round(compensated_delay(config.compensator, config.table, dt) / dt))) + forward


def build_soil_block(config, state_space=None, ground=None) -> SoilBlock:
    """The soil block: reduced soil (FOH, absolute interface, predicted reference) + ground motion."""
    from rtdsst.loop.blocks import PredictiveSoilBlock
    from rtdsst.loop.soil_foh import FohSoil, absolute_interface

    ss = soil_state_space(config) if state_space is None else state_space
    dt = loop_dt(config)
    ug = loop_ground_motion(config) if ground is None else np.asarray(ground, dtype=float)
    stepper = FohSoil(*absolute_interface(ss), dt, ug, lead=soil_lead(config))
    return PredictiveSoilBlock(stepper, ug, ss.masses, ss.heights, hbar=ss.h_bar,
                               load_estimator=interface_load_estimator(config, ss.masses, ss.heights))


def interface_load_estimator(config, masses, heights):
    """The load the soil uses (``loop.load_filter_hz``, ``loop.load_filter_order``, ``loop.load_complement``).

    A :class:`rtdsst.loop.stability.DiscreteSystem` from (a_table, a_1..a_N, the expected a_table) to (V, M)
    (the DOFs without an accelerometer, ``[sensors]``, estimated as it says):
    the measured load (filter off), the complementary pair with the specimen's model
    (:func:`rtdsst.loop.load_estimate.complementary`) or the low-pass with its delay
    predicted (:mod:`rtdsst.loop.load_filter`).
    """
    from rtdsst.loop import load_estimate
    from rtdsst.loop.load_filter import load_filter
    from rtdsst.loop.stability import DiscreteSystem
    from rtdsst.models.es import ESModel, ESStepper

    loop, dt = config.loop, loop_dt(config)
    es = ESModel.from_spec(config.structure)
    model = ESStepper(es, dt, config.emulator.substeps, nonlinear=False)  # the specimen as modelled, linear
    sensors = config.sensors
    measured = load_estimate.measured_load(masses, heights, sensors.instrumented(len(masses)),
                                           sensors.uninstrumented, model)
    if loop.load_filter_hz <= 0.0:
        return measured
    if loop.load_complement == "prediction":
        return load_estimate.filtered(measured, DiscreteSystem(*load_filter(loop.load_filter_hz,
                                                                             loop.load_filter_order, dt)))
    low_pass = load_estimate.low_pass(loop.load_filter_hz, loop.load_filter_order, dt)
    table = load_estimate.table_acceleration(low_pass, len(masses))
    if loop.load_correction > 0.0:
        specimen = load_estimate.corrected_specimen_load(model, masses, heights, table, loop.load_correction,
                                                         float(es.frequencies_hz[0]))
    else:
        specimen = load_estimate.specimen_load(model, masses, heights, table)
    return load_estimate.complementary(specimen, measured, low_pass)


#: Methods whose command does not depend on the measurement: any schedule's feedback delay suits them.
OPEN_LOOP_METHODS = ("none", "polynomial")


def build_compensator_block(config) -> CompensatorBlock:
    """The compensator of ``[compensator]`` with its feedback aligned to the schedule's delay.

    Raises
    ------
    ConfigError
        A method that reads the measurement without a model's ``expected`` acceleration
        (``adaptive``: its identification pairs the measurement with the previous
        command) on a schedule whose feedback takes more than one sample.
    """
    from rtdsst.compensation.base import make_compensator
    from rtdsst.errors import ConfigError

    comp = make_compensator(config.compensator, config.table, loop_dt(config))
    delay = loop_hops(config).feedback
    if delay > 1 and not hasattr(comp, "expected") and config.compensator.method not in OPEN_LOOP_METHODS:
        raise ConfigError(f"compensator.method: found {config.compensator.method!r} with loop.schedule = "
                          f"{config.loop.schedule!r} (the table's response reaches the compensator {delay} "
                          f"samples after the command), expected a model-based method (idcs, inverse_ff) or "
                          f"one that does not read the measurement ({', '.join(OPEN_LOOP_METHODS)}), or "
                          f'loop.schedule = "ring"')
    return CompensatorBlock(comp, config.limits, feedback_delay=delay)


class TableAdapter:
    """:class:`rtdsst.table.EmulatedTable` in the EmulatorBlock's table protocol."""

    def __init__(self, table):
        self.table = table

    def reset(self) -> None:
        self.table.reset()

    def step(self, command: float):
        measured = self.table.step(command)
        t = self.table
        return measured, t.true_acceleration, t.velocity, t.displacement

    @property
    def applied_command(self) -> float:
        """The last command after the table's governor [m/s^2]."""
        return self.table.applied_command


class SpecimenAdapter:
    """:class:`rtdsst.models.es.ESStepper` driven by the platen acceleration, linear over the sample."""

    def __init__(self, stepper):
        self.stepper = stepper
        self._previous = 0.0

    def reset(self) -> None:
        self.stepper.reset()
        self._previous = 0.0

    def step(self, table_acc: float):
        s = self.stepper
        s.step(self._previous, table_acc)
        self._previous = table_acc
        return s.absolute_acceleration, s.displacement


class FloorSensors:
    """Noise (``emulator.noise_rms``) and quantisation (``emulator.quantization``) on a1..aN.

    ``sensors(acc)`` returns the readings in a buffer of its own (overwritten by the next
    call): the loop's step allocates nothing, the noise is drawn in blocks.
    """

    #: Samples of noise drawn at once.
    BLOCK = 4096

    def __init__(self, noise_rms: float, quantization: float, seed: int, n_floors: int):
        self.noise_rms = float(noise_rms)
        self.quantization = float(quantization)
        self._rng = np.random.default_rng(seed + 1)  # not the table's stream
        self._noise = np.zeros((self.BLOCK, n_floors))
        self._index = self.BLOCK
        self._out = np.zeros(n_floors)

    def __call__(self, acc):
        out = self._out
        out[:] = acc
        if self.noise_rms > 0:
            if self._index >= self.BLOCK:
                self._rng.standard_normal(out=self._noise)  # the same stream as one draw per call
                self._noise *= self.noise_rms
                self._index = 0
            out += self._noise[self._index]
            self._index += 1
        if self.quantization > 0:
            q = self.quantization
            np.divide(out, q, out=out)
            out += 0.5
            np.floor(out, out=out)
            out *= q
        return out


def build_emulator_block(config) -> EmulatorBlock:
    from rtdsst.models.es import ESModel, ESStepper
    from rtdsst.table import EmulatedTable

    dt = loop_dt(config)
    emu = config.emulator
    table = EmulatedTable(config.table, emu, config.limits, dt)
    es = ESModel.from_spec(config.structure)
    stepper = ESStepper(es, dt, emu.substeps, nonlinear=emu.specimen == "nonlinear")
    noisy = emu.noise_rms or emu.quantization
    sensor = FloorSensors(emu.noise_rms, emu.quantization, emu.seed, es.n_dofs) if noisy else None
    from rtdsst.loop.plant import linear_plant

    return EmulatorBlock(TableAdapter(table), SpecimenAdapter(stepper), es.masses, config.limits, sensor,
                         plant=linear_plant(table, stepper))


def build_blocks(config) -> LoopBlocks:
    """All three blocks of ``config`` (the in-process reference loop)."""
    return LoopBlocks(build_soil_block(config), build_compensator_block(config), build_emulator_block(config),
                      loop_dt(config), config.loop.schedule)


#: Integrated systems the split test is compared with (see :mod:`rtdsst.sim.integrated`):
#: ``ess-eq`` is the RTDSST idealisation with a perfect table (the ES driven by the
#: equivalent translation [9]), so its error isolates table, compensation and loop
#: delay; ``ess`` is the coupled ESS with true translation and rocking.
COMPARED_SYSTEMS = ("ess-eq", "ess")


def integrated_solutions(config, reduced=None, ground=None) -> dict:
    """The integrated numerical solutions of the same test on the loop's grid, by system.

    ``ground``: the loop's ug when the caller has it already (it is resolved otherwise).
    """
    model = build_reduced_model_cached(config) if reduced is None else reduced
    ug = loop_ground_motion(config) if ground is None else np.asarray(ground, dtype=float)
    return {system: integrated_solution(system, config, model, ug) for system in COMPARED_SYSTEMS}


#: The last integrations (one per system): rtdsst-up's demand check before START and its
#: summary after the run integrate the same test; the second reads the first's (seconds each).
_SOLVED: dict = {}


def integrated_solution(system: str, config, model, ug: np.ndarray):
    """One system's integrated solution of the test on the loop's grid (the last one of each system kept)."""
    import hashlib

    from rtdsst.config.loader import config_digest
    from rtdsst.sim.integrated import simulate

    motion = hashlib.sha256(np.ascontiguousarray(ug).tobytes()).hexdigest()
    key = (config_digest(config), getattr(model, "digest", "") or id(model), motion)
    kept = _SOLVED.get(system)
    if kept is not None and kept[0] == key:
        return kept[1]
    dt = loop_dt(config)
    solution = simulate(system, model.es, ug, dt, soil=model.soil_block, dt=dt,
                        nonlinear=config.emulator.specimen == "nonlinear")
    _SOLVED[system] = (key, solution)
    return solution


def table_demand(config, ground=None, progress=None):
    """What the test asks of the table (:func:`rtdsst.analysis.table_demand.predict_demand`); rtdsst-up checks it.

    ``progress(stage, fraction)``: the model's build, when it is not in the cache (the first run).
    """
    from rtdsst.analysis.table_demand import predict_demand

    return predict_demand(config, model=build_reduced_model_cached(config, progress=progress), ground=ground)


def build_reduced_model_cached(config, progress=None):
    """The test's reduced model, from the cache or built (``progress(stage, fraction)`` while it builds)."""
    from rtdsst.models.pipeline import build_reduced_model

    return build_reduced_model(config, progress=progress)
