"""The few linear-system tools the loop's blocks are built with, without ``scipy.signal``.

Every real-time node builds its blocks at start-up: a transfer function to state space,
its discretisation, a Butterworth low-pass, a state-feedback gain. ``scipy.signal`` has
all of them, but importing it loads ``scipy.stats`` and more, a few seconds of CPU in each
process; the nodes start faster without it. Each function follows the convention of its
``scipy.signal`` counterpart (named in its docstring) and is tested against it.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg


def tf2ss(numerator, denominator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the SISO num(s)/den(s) in controller canonical form, as ``scipy.signal.tf2ss``.

    Coefficients in descending powers (of s, or of z for a discrete (b, a) in powers of
    z^-1 of equal length). Leading zeros of the numerator are dropped.

    Raises
    ------
    ValueError
        A numerator longer than the denominator, or a zero leading denominator coefficient.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(numerator, dtype=float)), "f")
    den = np.atleast_1d(np.asarray(denominator, dtype=float))
    if den.size == 0 or den[0] == 0.0:
        raise ValueError(f"tf2ss: the denominator's leading coefficient must be non-zero, got {den!r}")
    if num.size > den.size:
        raise ValueError(f"tf2ss: improper transfer function (numerator of {num.size} coefficients, "
                         f"denominator of {den.size})")
    num, den = num / den[0], den / den[0]
    n = den.size - 1
    num = np.concatenate((np.zeros(den.size - num.size), num)) if num.size else np.zeros(den.size)
    d = np.array([[num[0]]])
    if n == 0:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), d
    a = np.vstack((-den[None, 1:], np.eye(n - 1, n)))
    b = np.eye(n, 1)
    c = (num[1:] - num[0] * den[1:])[None, :]
    return a, b, c, d


def discretize(a, b, c, d, dt: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, Cd, Dd) of a continuous state space, as ``scipy.signal.cont2discrete``.

    ``zoh``: the input held over the sample, exact (a matrix exponential); ``bilinear``:
    Tustin's rule (s = 2/dt (z - 1)/(z + 1)).
    """
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (a, b, c, d))
    n, m = a.shape[0], b.shape[1]
    if method == "zoh":
        em = np.zeros((n + m, n + m))
        em[:n, :n], em[:n, n:] = a, b
        ms = scipy.linalg.expm(dt * em)[:n]
        return ms[:, :n], ms[:, n:], c, d
    if method == "bilinear":
        ima = np.eye(n) - 0.5 * dt * a
        ad = scipy.linalg.solve(ima, np.eye(n) + 0.5 * dt * a)
        bd = scipy.linalg.solve(ima, dt * b)
        cd = scipy.linalg.solve(ima.T, c.T).T
        return ad, bd, cd, d + 0.5 * (c @ bd)
    raise ValueError(f"discretize: method {method!r} unknown; expected 'zoh' or 'bilinear'")


def butterworth_poles(order: int) -> np.ndarray:
    """Poles of the analog Butterworth low-pass of ``order`` at 1 rad/s, as ``scipy.signal.buttap``."""
    m = np.arange(-order + 1, order, 2)
    return -np.exp(1j * np.pi * m / (2 * order))


def butterworth_lowpass(order: int, cutoff_hz: float, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the digital Butterworth low-pass, as ``scipy.signal.butter(order, cutoff_hz, fs=fs)``.

    The analog prototype at the prewarped cut-off, mapped by the bilinear transform:
    the -3 dB point lands on ``cutoff_hz`` exactly, with all zeros at z = -1 and unit
    gain at 0 Hz. Coefficients in powers of z^-1.

    Raises
    ------
    ValueError
        An order below 1, or a cut-off not inside (0, fs / 2).
    """
    if int(order) != order or order < 1:
        raise ValueError(f"butterworth_lowpass: order must be a whole number >= 1, got {order!r}")
    if not 0.0 < cutoff_hz < 0.5 * fs:
        raise ValueError(f"butterworth_lowpass: cut-off {cutoff_hz!r} Hz must lie inside (0, {0.5 * fs:g}) Hz")
    order = int(order)
    fs2 = 2.0 * fs
    warped = fs2 * math.tan(math.pi * cutoff_hz / fs)
    analog = warped * butterworth_poles(order)
    poles = (fs2 + analog) / (fs2 - analog)
    gain = warped**order / np.real(np.prod(fs2 - analog))
    b = gain * np.real(np.poly(-np.ones(order)))
    a = np.real(np.poly(poles))
    return b, a


def dc_group_delay(b, a) -> float:
    """Group delay at 0 Hz [samples] of the discrete H(z) = B(z^-1) / A(z^-1).

    The limit of ``scipy.signal.group_delay`` at 0 Hz: with H = sum b_k z^-k / sum a_k z^-k,
    tau(0) = sum k b_k / sum b_k - sum k a_k / sum a_k.

    Raises
    ------
    ValueError
        H has a zero or a pole at z = 1 (no finite gain at 0 Hz).
    """
    b = np.asarray(b, dtype=float)
    a = np.asarray(a, dtype=float)
    sb, sa = float(np.sum(b)), float(np.sum(a))
    if sb == 0.0 or sa == 0.0:
        raise ValueError("dc_group_delay: H(z) has a zero or a pole at z = 1")
    return float(np.arange(b.size) @ b) / sb - float(np.arange(a.size) @ a) / sa


def place_poles_siso(a, b, poles) -> np.ndarray:
    """The gain row k with eig(A - b k) = ``poles`` for a single input (Ackermann's formula).

    For one input the gain is unique; ``scipy.signal.place_poles`` finds the same one.
    ``poles`` must be closed under complex conjugation.

    Raises
    ------
    ValueError
        (A, b) not controllable, or the poles not a conjugate-closed set of the state's size.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float).reshape(-1)
    n = a.shape[0]
    poles = np.asarray(poles, dtype=complex).reshape(-1)
    if poles.size != n:
        raise ValueError(f"place_poles_siso: {poles.size} poles for a state of {n}")
    coefficients = np.poly(poles)
    if np.max(np.abs(coefficients.imag)) > 1e-9 * max(1.0, np.max(np.abs(coefficients.real))):
        raise ValueError("place_poles_siso: the poles are not closed under complex conjugation")
    coefficients = coefficients.real
    columns = [b]
    for _ in range(n - 1):
        columns.append(a @ columns[-1])
    controllability = np.column_stack(columns)
    if np.linalg.matrix_rank(controllability) < n:
        raise ValueError("place_poles_siso: (A, b) is not controllable")
    characteristic = np.zeros((n, n))
    power = np.eye(n)
    for coefficient in coefficients[::-1]:  # p(A) = sum c_i A^(n-i), built from the constant term up
        characteristic += coefficient * power
        power = power @ a
    last = np.linalg.solve(controllability.T, np.eye(n)[-1])
    return last @ characteristic
