"""Sensor models on the truth side: star tracker, rate gyro, wheel tachometers, piezo strain sensors.

Each sensor is a compiled sample function of the *truth* state and a block of standard normal
numbers, with its parameters in one named structure (a ``NamedTuple``, built from the scenario's
``[sensors]`` section by :func:`sensor_models`). The noise comes from numpy Generators seeded from
the run's :class:`numpy.random.SeedSequence` (:func:`sensor_rng`), one child stream per sensor:

``SeedSequence(sensors.seed, spawn_key=(crc32("sensor:" + name),))``  with ``name`` one of
:data:`SENSOR_NAMES` (``star_tracker``, ``gyro``, ``tachometer``, ``strain``).

A campaign disperses the noise by dispersing ``sensors.seed`` (an integer, one value per run) and
the sensor parameters like any other field; adding a sensor never changes another sensor's stream.

Models (units in the NamedTuples are SI: rad, rad/s, s):

* **Star tracker** (Basilisk ``starTracker``): the sensor frame S is mounted by ``C_SB``
  (boresight = S z axis); the measured attitude is ``C_SN,m = exp(-[v x]) C_SB C_BN`` with
  ``v = [s_c n1, s_c n2, s_a n3]`` (S components; ``s_c`` across, ``s_a`` about the boresight).
  A sample taken at ``t_k`` is delivered at ``t_k + latency``; none is taken inside an outage
  window ``[start, end)``.
* **Rate gyro** (integrating, Crassidis & Junkins, *Optimal Estimation of Dynamic Systems*, 2nd ed.,
  §7.2.1, Eq. 7.29 discretised): from the true rotation vector ``phi`` over the sample interval
  ``dt`` (``omega_bar = phi / dt``),
  ``omega_m = S omega_bar + (beta_k+1 + beta_k) / 2 + b_0 + g_k+1 + sqrt(s_v^2 / dt + s_u^2 dt / 12) n_v``,
  ``beta_k+1 = beta_k + s_u sqrt(dt) n_u`` (rate random walk), ``g`` a first-order Gauss-Markov bias
  (bias instability ``s_g``, correlation time ``tau_g``), ``S = I + diag(scale_factor) + misalignment``;
  the angle increment ``omega_m dt`` is quantised to ``quantum`` with the remainder carried over
  (no angle is lost). Allan deviation: ``s_v / sqrt(tau)`` (ARW) and ``s_u sqrt(tau / 3)`` (RRW).
* **Wheel tachometer**: ``Omega_m = q round((Omega + s n) / q)`` (``q = 0``: no quantisation).
* **Strain sensors**: ``y = delta_p^T eta + s n`` (one per piezo patch, the patches' influence
  matrix ``delta_p`` of the nominal modes).
"""

from __future__ import annotations

import math
import zlib
from typing import NamedTuple

import numpy as np
from numba import njit

from flexsat.jit import KERNEL
from flexsat.navigation.small import mm

__all__ = [
    "ARCSEC",
    "ARW_UNIT",
    "RRW_UNIT",
    "DEG_PER_H",
    "SENSOR_NAMES",
    "sensor_stream_id",
    "sensor_rng",
    "StarTrackerModel",
    "GyroModel",
    "TachometerModel",
    "StrainModel",
    "SensorModels",
    "sensor_models",
    "rotation_dcm",
    "dcm_small_angle",
    "rotation_vector",
    "star_tracker_sample",
    "star_tracker_available",
    "gyro_sample",
    "gyro_series",
    "tachometer_sample",
    "strain_sample",
    "NoiseBlock",
]

#: One arcsecond in radians.
ARCSEC = math.pi / 180.0 / 3600.0
#: 1 deg/sqrt(h) in rad/sqrt(s) (angle random walk).
ARW_UNIT = math.pi / 180.0 / 60.0
#: 1 deg/h^(3/2) in rad/s^(3/2) (rate random walk).
RRW_UNIT = math.pi / 180.0 / 3600.0**1.5
#: 1 deg/h in rad/s (bias, bias instability).
DEG_PER_H = math.pi / 180.0 / 3600.0

#: The sensors with a noise stream of their own, in the order of :func:`sensor_rng`'s spawn keys.
SENSOR_NAMES = ("star_tracker", "gyro", "tachometer", "strain")


def sensor_stream_id(name: str) -> int:
    """Spawn key of sensor ``name``'s stream: ``zlib.crc32(b"sensor:" + name)``."""
    return zlib.crc32(("sensor:" + name).encode("utf-8"))


def sensor_rng(seed: int, name: str) -> np.random.Generator:
    """PCG64 generator of sensor ``name``: ``SeedSequence(seed, spawn_key=(sensor_stream_id(name),))``."""
    if name not in SENSOR_NAMES:
        raise ValueError(f"unknown sensor {name!r} (one of {', '.join(SENSOR_NAMES)})")
    ss = np.random.SeedSequence(int(seed), spawn_key=(sensor_stream_id(name),))
    return np.random.Generator(np.random.PCG64(ss))


class NoiseBlock:
    """Standard normal numbers of one sensor, drawn ``width`` per sample in blocks of ``chunk`` samples.

    ``next()`` returns the ``(width,)`` row of the next sample (a view; refilled from the
    Generator when the block is used up, so that the stream of a run does not depend on its length).
    """

    def __init__(self, rng: np.random.Generator, width: int, chunk: int = 4096):
        self.rng, self.width, self.chunk = rng, int(width), int(chunk)
        self._block = np.empty((0, self.width))
        self._i = 0

    def next(self) -> np.ndarray:
        if self._i >= self._block.shape[0]:
            self._block = self.rng.standard_normal((self.chunk, self.width))
            self._i = 0
        row = self._block[self._i]
        self._i += 1
        return row


class StarTrackerModel(NamedTuple):
    """Star tracker: ``sigma_cross``, ``sigma_about`` (rad, 1 sigma), ``period`` (s), ``latency`` (s),
    ``C_SB`` (3, 3) mounting (S components from B), ``outages`` (k, 2) windows ``[start, end)``, s."""

    sigma_cross: float
    sigma_about: float
    period: float
    latency: float
    C_SB: np.ndarray
    outages: np.ndarray


class GyroModel(NamedTuple):
    """Rate gyro: ``period`` (s), ``sigma_v`` ARW (rad/sqrt(s)), ``sigma_u`` RRW (rad/s^(3/2)),
    ``sigma_g`` Gauss-Markov bias instability (rad/s) with ``tau_g`` (s), ``bias0`` (3,) constant
    bias (rad/s), ``S`` (3, 3) scale factor and misalignment ``I + diag(sf) + M``, ``quantum``
    angle quantum (rad; 0 = none)."""

    period: float
    sigma_v: float
    sigma_u: float
    sigma_g: float
    tau_g: float
    bias0: np.ndarray
    S: np.ndarray
    quantum: float


class TachometerModel(NamedTuple):
    """Wheel tachometers: ``sigma`` (rad/s, 1 sigma) and ``quantum`` (rad/s; 0 = none)."""

    sigma: float
    quantum: float


class StrainModel(NamedTuple):
    """Strain sensors ``y = delta_p^T eta + sigma n``: ``delta_p`` (N, 3), ``sigma`` (1 sigma, paper units)."""

    delta_p: np.ndarray
    sigma: float


class SensorModels(NamedTuple):
    """The sensor suite of a scenario (:func:`sensor_models`)."""

    star_tracker: StarTrackerModel
    gyro: GyroModel
    tachometer: TachometerModel
    strain: StrainModel


def sensor_models(scenario) -> SensorModels:
    """The :class:`SensorModels` of ``scenario.sensors`` in SI units (``delta_p`` of the nominal modes)."""
    from flexsat.attitude import euler321_to_dcm

    s = scenario.sensors
    st, gy, ta, sg = s.star_tracker, s.gyro, s.tachometer, s.strain
    phi, th, psi = np.deg2rad(np.asarray(st.mounting_euler321_deg, dtype=float))
    outages = np.ascontiguousarray(np.column_stack([np.asarray(st.outage_start, dtype=float),
                                                    np.asarray(st.outage_end, dtype=float)]).reshape(-1, 2))
    stm = StarTrackerModel(float(st.sigma_cross) * ARCSEC, float(st.sigma_about) * ARCSEC, 1.0 / float(st.rate),
                           float(st.latency), np.ascontiguousarray(euler321_to_dcm(phi, th, psi)), outages)
    S = np.eye(3) + np.diag(np.asarray(gy.scale_factor, dtype=float)) + np.asarray(gy.misalignment, dtype=float)
    gym = GyroModel(1.0 / float(gy.rate), float(gy.arw) * ARW_UNIT, float(gy.rrw) * RRW_UNIT,
                    float(gy.bias_instability) * DEG_PER_H, float(gy.correlation_time),
                    np.ascontiguousarray(np.asarray(gy.bias, dtype=float) * DEG_PER_H), np.ascontiguousarray(S),
                    float(gy.quantization) * ARCSEC)
    tam = TachometerModel(float(ta.sigma), float(ta.quantization))
    sgm = StrainModel(np.ascontiguousarray(np.asarray(scenario.spacecraft.modes.delta_p, dtype=float)),
                      float(sg.sigma))
    return SensorModels(stm, gym, tam, sgm)


# --------------------------------------------------------------------------------------------
# rotation helpers (C = exp(-[phi x]): the frame turned by phi)
# --------------------------------------------------------------------------------------------


@njit(**KERNEL)
def rotation_dcm(phi):
    """``exp(-[phi x]) = I - sin(a)/a [phi x] + (1 - cos a)/a^2 [phi x]^2``, ``a = |phi|`` (Rodrigues):
    the DCM of a frame turned by the rotation vector ``phi`` (``C_B'N = rotation_dcm(phi) C_BN``)."""
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    a = math.sqrt(a2)
    if a < 1e-8:
        s, c = 1.0 - a2 / 6.0, 0.5 - a2 / 24.0
    else:
        s, c = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    x, y, z = phi[0], phi[1], phi[2]
    C = np.empty((3, 3))
    C[0, 0] = 1.0 - c * (y * y + z * z)
    C[1, 1] = 1.0 - c * (x * x + z * z)
    C[2, 2] = 1.0 - c * (x * x + y * y)
    C[0, 1] = s * z + c * x * y
    C[1, 0] = -s * z + c * x * y
    C[0, 2] = -s * y + c * x * z
    C[2, 0] = s * y + c * x * z
    C[1, 2] = s * x + c * y * z
    C[2, 1] = -s * x + c * y * z
    return C


@njit(**KERNEL)
def dcm_small_angle(E):
    """``a`` with ``E ~ I - [a x]``: ``a = 1/2 [E23 - E32, E31 - E13, E12 - E21]`` (exact to first order;
    ``sin|phi| phi/|phi|`` for ``E = exp(-[phi x])``)."""
    a = np.empty(3)
    a[0] = 0.5 * (E[1, 2] - E[2, 1])
    a[1] = 0.5 * (E[2, 0] - E[0, 2])
    a[2] = 0.5 * (E[0, 1] - E[1, 0])
    return a


@njit(**KERNEL)
def rotation_vector(E):
    """``phi`` with ``E = exp(-[phi x])`` (the inverse of :func:`rotation_dcm`, for ``|phi| < pi``)."""
    a = dcm_small_angle(E)
    s = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    ang = math.atan2(s, c)
    f = 1.0 if s < 1e-12 else ang / s
    return a * f


# --------------------------------------------------------------------------------------------
# sample functions
# --------------------------------------------------------------------------------------------


@njit(**KERNEL)
def star_tracker_available(t, model):
    """Whether a star-tracker sample taken at ``t`` lies outside every outage window ``[start, end)``."""
    o = model.outages
    for i in range(o.shape[0]):
        if o[i, 0] <= t < o[i, 1]:
            return False
    return True


@njit(**KERNEL)
def star_tracker_sample(C_BN, model, z):
    """Measured sensor attitude ``C_SN,m = exp(-[v x]) C_SB C_BN`` with ``v = [s_c z0, s_c z1, s_a z2]``."""
    v = np.empty(3)
    v[0] = model.sigma_cross * z[0]
    v[1] = model.sigma_cross * z[1]
    v[2] = model.sigma_about * z[2]
    return mm(rotation_dcm(v), mm(model.C_SB, C_BN))


@njit(**KERNEL)
def gyro_sample(phi, state, model, z):
    """One gyro output (rad/s) from the true rotation vector ``phi`` over the last period.

    ``state`` (9,) is ``[beta (RRW) | g (Gauss-Markov) | quantisation remainder (rad)]``, updated in
    place; ``z`` (9,) standard normals ``[n_v | n_u | n_g]`` (module docstring).
    """
    dt = model.period
    sv, su = model.sigma_v, model.sigma_u
    sw = math.sqrt(sv * sv / dt + su * su * dt / 12.0)
    if model.tau_g > 0.0:
        a = math.exp(-dt / model.tau_g)
        sg = model.sigma_g * math.sqrt(max(0.0, 1.0 - a * a))
    else:
        a, sg = 0.0, 0.0
    S = model.S
    out = np.empty(3)
    for i in range(3):
        b_old = state[i]
        b_new = b_old + su * math.sqrt(dt) * z[3 + i]
        state[i] = b_new
        g = a * state[3 + i] + sg * z[6 + i]
        state[3 + i] = g
        wb = (S[i, 0] * phi[0] + S[i, 1] * phi[1] + S[i, 2] * phi[2]) / dt
        out[i] = wb + 0.5 * (b_old + b_new) + model.bias0[i] + g + sw * z[i]
    q = model.quantum
    if q > 0.0:
        for i in range(3):
            ang = out[i] * dt + state[6 + i]
            qa = q * math.floor(ang / q + 0.5)
            state[6 + i] = ang - qa
            out[i] = qa / dt
    return out


@njit(**KERNEL)
def gyro_series(phis, model, Z, state):
    """:func:`gyro_sample` over rows of ``phis`` (n, 3) with normals ``Z`` (n, 9); returns the outputs
    (n, 3) and the total bias (RRW + Gauss-Markov + constant) after each sample (n, 3)."""
    n = phis.shape[0]
    out = np.empty((n, 3))
    bias = np.empty((n, 3))
    for k in range(n):
        w = gyro_sample(phis[k], state, model, Z[k])
        for i in range(3):
            out[k, i] = w[i]
            bias[k, i] = state[i] + state[3 + i] + model.bias0[i]
    return out, bias


@njit(**KERNEL)
def tachometer_sample(Omega, model, z):
    """``Omega_m = q round((Omega + s z) / q)`` (``q = 0``: no quantisation), rad/s."""
    n = Omega.shape[0]
    out = np.empty(n)
    for j in range(n):
        w = Omega[j] + model.sigma * z[j]
        if model.quantum > 0.0:
            w = model.quantum * math.floor(w / model.quantum + 0.5)
        out[j] = w
    return out


@njit(**KERNEL)
def strain_sample(eta, model, z):
    """``y = delta_p^T eta + s z`` (3,)."""
    dp = model.delta_p
    out = np.empty(3)
    for i in range(3):
        acc = 0.0
        for j in range(dp.shape[0]):
            acc += dp[j, i] * eta[j]
        out[i] = acc + model.sigma * z[i]
    return out
