"""How the accelerometers' noise reaches the table drive: linearised gains per frequency.

White noise on a sensor reaches the drive along

    sensor --[soil block: interface load, soil, reference lead]--> reference --[compensator]--> drive

and, for the table's own sensor, also through the compensator's physical feedback. Every
piece is linear, so the gains are the Fourier transforms of impulse responses of the
real blocks (built as the test builds them, with the ground motion off), stepped with the
loop's own step functions. The path is taken open: the table closes it only through its
own response to the drive, which is negligible where the noise matters (the nominal
table's |G| is below 0.03 above 40 Hz and 1e-4 above 200 Hz).

:func:`sensor_noise_gains` returns the gains; :func:`band_rms` turns a gain into the rms
a white noise of given rms produces within a band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtdsst.loop.blocks import N_REFERENCE

#: Samples of the impulse responses (8.2 s at 1 kHz: the soil's and the ES's modes decay).
N_SAMPLES = 8192


@dataclass(frozen=True)
class NoiseGains:
    """Linearised gains of the sensor noise, per frequency (one-sided DFT bins).

    Attributes
    ----------
    frequency_hz
        Bin frequencies [Hz].
    dt
        Sample time [s].
    to_reference
        (N + 1, n_bins) complex: reference u_eq per unit of a_table, a_1..a_N (in that order).
    compensator
        (n_bins,) complex: drive per unit reference (feedforward and its model).
    feedback
        (n_bins,) complex: drive per unit measured table acceleration (the physical loop).
    """

    frequency_hz: np.ndarray
    dt: float
    to_reference: np.ndarray
    compensator: np.ndarray
    feedback: np.ndarray

    def reference_gain2(self, channels) -> np.ndarray:
        """|reference / sensor|^2 summed over independent sensors ``channels`` (0: table, 1..5: floors)."""
        return np.sum(np.abs(self.to_reference[list(channels)]) ** 2, axis=0)

    def drive_gain2(self, channels) -> np.ndarray:
        """|drive / sensor|^2 summed over ``channels``; the table's sensor also through the feedback."""
        total = np.zeros(self.frequency_hz.size)
        for ch in channels:
            path = self.to_reference[ch] * self.compensator
            if ch == 0:
                path = path + self.feedback
            total += np.abs(path) ** 2
        return total


def band_rms(gain2, frequency_hz, noise_rms: float, low_hz: float = 0.0, high_hz: float = np.inf) -> float:
    """rms [signal unit] that white noise of ``noise_rms`` makes through a gain |H|^2 within (low, high].

    Parseval on the one-sided bins of an N-sample transform: variance = noise_rms^2
    sum |H_f|^2 / (N / 2) over the bins of the band (the 0 Hz and Nyquist bins counted
    once: negligible here).
    """
    f = np.asarray(frequency_hz)
    n = 2 * (f.size - 1)
    sel = (f > low_hz) & (f <= high_hz)
    return float(noise_rms * np.sqrt(np.sum(np.asarray(gain2)[sel]) / (n / 2)))


def _impulse_to_reference(soil, channel: int, n: int) -> np.ndarray:
    """u_eq of the soil block after a unit measurement of ``channel`` at step 0 (read at step 1)."""
    out = np.zeros(n)
    row = np.zeros(N_REFERENCE)
    meas = np.zeros(soil.row.size)
    soil.reset()
    for k in range(n):
        measurement = None
        if k >= 1:
            meas[channel] = 1.0 if k == 1 else 0.0
            measurement = meas
        soil.step_measured(k, measurement, row)
        out[k] = row[0]
    return out


def _impulse_of_compensator(compensator, n: int, measured: bool) -> np.ndarray:
    compensator.reset()
    out = np.zeros(n)
    for k in range(n):
        x = 1.0 if k == 0 else 0.0
        out[k] = compensator.step(0.0 if measured else x, x if measured else 0.0)
    return out


def sensor_noise_gains(config, state_space=None, n: int = N_SAMPLES) -> NoiseGains:
    """The linearised sensor-to-reference and reference-to-drive gains of the test ``config``.

    Parameters
    ----------
    config
        The test (:class:`rtdsst.config.schema.TestConfig`): the soil block and the
        compensator are built from it as the loop builds them.
    state_space
        The reduced soil state space, if the caller has it.
    n
        Length of the impulse responses.
    """
    from rtdsst.compensation.base import make_compensator
    from rtdsst.loop.build import build_soil_block, loop_dt

    dt = loop_dt(config)
    soil = build_soil_block(config, state_space=state_space, ground=np.zeros(n + 1))
    to_reference = np.array([np.fft.rfft(_impulse_to_reference(soil, ch, n)) for ch in range(1 + soil.row.n_dofs)])
    comp = make_compensator(config.compensator, config.table, dt)
    return NoiseGains(
        frequency_hz=np.fft.rfftfreq(n, dt), dt=dt, to_reference=to_reference,
        compensator=np.fft.rfft(_impulse_of_compensator(comp, n, measured=False)),
        feedback=np.fft.rfft(_impulse_of_compensator(comp, n, measured=True)),
    )
