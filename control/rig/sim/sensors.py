"""Sensors of the simulated rig: potentiometers, accelerometers, pressure, load, flow.

Each sensor draws its fixed errors (offset, scale) once from the rig's seeded generator
when it is built, and its noise from a :class:`NoiseBank` at every sample, so one seed
makes a run repeatable and different seeds give different noise. Channel definitions
follow ``docs/architecture.md`` ("Sensor channels") and the calibration the controller
believes (``control.params.geometry``); the true sensors differ slightly from it.
"""

from __future__ import annotations

import numba
import numpy as np

from control.params import geometry as geo
from control.params.physical import G_M_S2, KG_S_PER_SLPM
from control.rig.sim.params import BenchConfig, RigConfig, SensorConfig

__all__ = [
    "AccelSensors",
    "ArmSensors",
    "FlowSensor",
    "LoadCell",
    "NoiseBank",
    "PotSensors",
    "PressureSensors",
    "quantize_adc",
]


class NoiseBank:
    """Standard normal numbers drawn in blocks from one seeded generator.

    Drawing a few numbers per call from NumPy costs microseconds; a block of many ticks
    at a time costs almost nothing per tick and gives the same stream for the same seed.
    """

    def __init__(self, rng: np.random.Generator, width: int, block: int = 2048) -> None:
        self._rng = rng
        self._width = width
        self._block = block
        self._buf = np.empty((0, width))
        self._k = block  # the first block is drawn by the first call, not by the builder

    def next(self) -> np.ndarray:
        """The next row of ``width`` independent standard normal numbers."""
        if self._k >= self._block:
            self._buf = self._rng.standard_normal((self._block, self._width))
            self._k = 0
        row = self._buf[self._k]
        self._k += 1
        return row


def quantize_adc(v: np.ndarray, bits: int, range_v: float) -> np.ndarray:
    """Clip to 0..range_v and round to the ADC's steps (mid-tread), V."""
    out = np.empty(np.shape(v))
    _adc(np.ascontiguousarray(v, dtype=np.float64).reshape(-1), range_v / 2**bits,
         float(2**bits - 1), out.reshape(-1))
    return out


@numba.njit(cache=True, error_model="numpy")
def _adc(v, lsb, max_code, out):
    """Round to the nearest ADC code (0..max_code) and back to volts, into ``out``."""
    for i in range(v.shape[0]):
        c = np.floor(v[i] / lsb + 0.5)
        if c < 0.0:
            c = 0.0
        elif c > max_code:
            c = max_code
        out[i] = c * lsb


@numba.njit(cache=True, error_model="numpy")
def _pot_volts(q, v0, gain, noise_v, w, lsb, max_code, out):
    for i in range(q.shape[0]):
        out[i] = v0[i] + gain[i] * q[i] + noise_v * w[i]
    _adc(out, lsb, max_code, out)


@numba.njit(cache=True, error_model="numpy")
def _accel_volts(a, n, a_pole, sigma, w, v0, alpha, bias, v_min, v_max, lsb, max_code, out):
    b = np.sqrt(1.0 - a_pole * a_pole) * sigma
    for i in range(a.shape[0]):
        n[i] = a_pole * n[i] + b * w[i]
        v = v0 + (a[i] + n[i]) / alpha[i] + bias[i]
        out[i] = min(max(v, v_min), v_max)
    _adc(out, lsb, max_code, out)


class PotSensors:
    """Joint potentiometers through a 16-bit ADC: ``POT_V0 + POT_V_PER_RAD * q`` plus errors."""

    def __init__(self, n: int, cfg: SensorConfig, rig: RigConfig,
                 rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.v0_true = geo.POT_V0 + cfg.pot_offset_v * rng.standard_normal(n)
        self.gain_true = geo.POT_V_PER_RAD * (1.0 + cfg.pot_gain_error * rng.standard_normal(n))
        self.noise_v = cfg.pot_noise_lsb * cfg.adc_range_v / 2**cfg.adc_bits
        self.noise_v *= rig.sensor_noise_scale
        self._bank = NoiseBank(rng, n)

    def sample(self, q_rad: np.ndarray) -> np.ndarray:
        """Potentiometer volts for joint angles ``q_rad``."""
        out = np.empty(q_rad.shape[0])
        bits = self.cfg.adc_bits
        _pot_volts(q_rad, self.v0_true, self.gain_true, self.noise_v, self._bank.next(),
                   self.cfg.adc_range_v / 2**bits, float(2**bits - 1), out)
        return out


class AccelSensors:
    """ADXL320 channels: ``ACCEL_V0 + a / alpha + offset + noise``, band-limited.

    The RC band limit acts on the true specific force inside the plant loop (the arm
    integrates it); here the sensor adds band-limited noise (an AR(1) sequence with the
    RC's pole and the ADXL320's noise density over the RC's noise bandwidth), the
    per-channel bias and scale error, the output swing limit and the ADC.
    """

    def __init__(self, n: int, cfg: SensorConfig, rig: RigConfig, tick_s: float,
                 rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.alpha_true = geo.ACCEL_ALPHA_M_S2_PER_V * (
            1.0 + cfg.accel_scale_error * rng.standard_normal(n))
        self.bias_v = cfg.accel_bias_v * rng.standard_normal(n) + rig.accel_offset_v
        # Noise bandwidth of a one-pole filter: (pi / 2) f_c.
        sigma = cfg.accel_noise_ug_rthz * 1e-6 * G_M_S2 * np.sqrt(np.pi / 2 * cfg.accel_rc_hz)
        self.sigma_m_s2 = sigma * rig.sensor_noise_scale
        self.a_pole = float(np.exp(-2.0 * np.pi * cfg.accel_rc_hz * tick_s))
        self._n = np.zeros(n)
        self._bank = NoiseBank(rng, n)
        swing = cfg.accel_range_g * G_M_S2 / geo.ACCEL_ALPHA_M_S2_PER_V
        self.v_min = geo.ACCEL_V0 - 1.2 * swing
        self.v_max = geo.ACCEL_V0 + 1.2 * swing

    def sample(self, a_filtered_m_s2: np.ndarray) -> np.ndarray:
        """Accelerometer volts for band-limited specific forces along each channel."""
        out = np.empty(a_filtered_m_s2.shape[0])
        bits = self.cfg.adc_bits
        _accel_volts(a_filtered_m_s2, self._n, self.a_pole, self.sigma_m_s2, self._bank.next(),
                     geo.ACCEL_V0, self.alpha_true, self.bias_v, self.v_min, self.v_max,
                     self.cfg.adc_range_v / 2**bits, float(2**bits - 1), out)
        return out


class PressureSensors:
    """Pressure transducers (chambers, then the supply) with offset and noise, Pa abs."""

    def __init__(self, n: int, cfg: SensorConfig, rig: RigConfig,
                 rng: np.random.Generator) -> None:
        self.offset_pa = cfg.p_offset_pa * rng.standard_normal(n)
        self.noise_pa = cfg.p_noise_pa * rig.sensor_noise_scale
        self._bank = NoiseBank(rng, n)

    def sample(self, p_pa: np.ndarray) -> np.ndarray:
        """Measured absolute pressures for true ones."""
        return p_pa + self.offset_pa + self.noise_pa * self._bank.next()


class LoadCell:
    """Load cell between the bench cylinder's rod and the frame, N."""

    def __init__(self, cfg: BenchConfig, rig: RigConfig, rng: np.random.Generator) -> None:
        self.offset_n = cfg.load_offset_n * float(rng.standard_normal())
        self.noise_n = cfg.load_noise_n * rig.sensor_noise_scale
        self._bank = NoiseBank(rng, 1)

    def sample(self, f_n: float) -> float:
        """Measured force for the true rod force."""
        return float(f_n + self.offset_n + self.noise_n * self._bank.next()[0])


class FlowSensor:
    """Honeywell AWM720P1 on the valve bench's exhaust: 0-200 SLPM, first-order, saturating.

    Flow in the reverse direction reads 0 (the sensor is unidirectional here).
    """

    def __init__(self, cfg: BenchConfig, rig: RigConfig, tick_s: float,
                 rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.noise = cfg.flow_noise_slpm * rig.sensor_noise_scale
        self.a_pole = float(np.exp(-tick_s / cfg.flow_tau_s)) if cfg.flow_tau_s > 0 else 0.0
        self._y = 0.0
        self._bank = NoiseBank(rng, 1)

    def sample(self, mdot_kg_s: float) -> float:
        """SLPM reading for the mean true mass flow over the last tick."""
        slpm = mdot_kg_s / KG_S_PER_SLPM
        self._y = self.a_pole * self._y + (1.0 - self.a_pole) * slpm
        y = self._y + self.noise * self._bank.next()[0]
        return float(min(max(y, 0.0), self.cfg.flow_max_slpm))


# Packed parameters of the arm's sensors (ArmSensors.SP), by offset.
_SP_POT_V0, _SP_POT_GAIN, _SP_ACC_ALPHA, _SP_ACC_BIAS, _SP_P_OFF = 0, 4, 8, 12, 16
_SP_SCAL = 25  # pot noise, ADC lsb, ADC max code, accel sigma, pole, V0, v_min, v_max, p noise
_SP_SIZE = _SP_SCAL + 9


@numba.njit(cache=True, error_model="numpy")
def _arm_sample(q, acc, p_true, p_supply, SP, acc_state, w, out):
    """All 17 channels of the arm in one call: pots (4), accelerometers (4), pressures (9).

    The pot and accelerometer models are :func:`_pot_volts` and :func:`_accel_volts`;
    ``w`` holds 17 standard normal numbers; ``acc_state`` is the accelerometers' AR(1)
    noise (updated). ``out[16]`` is the supply transducer.
    """
    lsb = SP[_SP_SCAL + 1]
    max_code = SP[_SP_SCAL + 2]
    _pot_volts(q, SP[_SP_POT_V0:_SP_POT_V0 + 4], SP[_SP_POT_GAIN:_SP_POT_GAIN + 4],
               SP[_SP_SCAL], w[0:4], lsb, max_code, out[0:4])
    _accel_volts(acc, acc_state, SP[_SP_SCAL + 4], SP[_SP_SCAL + 3], w[4:8], SP[_SP_SCAL + 5],
                 SP[_SP_ACC_ALPHA:_SP_ACC_ALPHA + 4], SP[_SP_ACC_BIAS:_SP_ACC_BIAS + 4],
                 SP[_SP_SCAL + 6], SP[_SP_SCAL + 7], lsb, max_code, out[4:8])
    noise_p = SP[_SP_SCAL + 8]
    for i in range(8):
        out[8 + i] = p_true[i] + SP[_SP_P_OFF + i] + noise_p * w[8 + i]
    out[16] = p_supply + SP[_SP_P_OFF + 8] + noise_p * w[16]


class ArmSensors:
    """The arm's sensors sampled in one compiled call (one 17-wide noise stream).

    The fixed errors are those of ``pots``, ``accels`` and ``pressures`` (the objects
    keep them as the truth); their attributes are views into the packed ``SP``.
    """

    def __init__(self, pots: PotSensors, accels: AccelSensors, pressures: PressureSensors,
                 rng: np.random.Generator) -> None:
        self.pots, self.accels, self.pressures = pots, accels, pressures
        SP = np.zeros(_SP_SIZE)
        views = {"v0_true": (pots, _SP_POT_V0, 4), "gain_true": (pots, _SP_POT_GAIN, 4),
                 "alpha_true": (accels, _SP_ACC_ALPHA, 4), "bias_v": (accels, _SP_ACC_BIAS, 4),
                 "offset_pa": (pressures, _SP_P_OFF, 9)}
        for name, (obj, o, n) in views.items():
            SP[o:o + n] = getattr(obj, name)
            setattr(obj, name, SP[o:o + n])
        bits = pots.cfg.adc_bits
        SP[_SP_SCAL:] = (pots.noise_v, pots.cfg.adc_range_v / 2**bits, float(2**bits - 1),
                         accels.sigma_m_s2, accels.a_pole, geo.ACCEL_V0, accels.v_min,
                         accels.v_max, pressures.noise_pa)
        self.SP = SP
        self._bank = NoiseBank(rng, 17)

    def sample(self, q_rad: np.ndarray, acc_m_s2: np.ndarray, p_chamber_pa: np.ndarray,
               p_supply_pa: float) -> np.ndarray:
        """A new (17,) array: pot volts, accelerometer volts, chamber and supply Pa."""
        out = np.empty(17)
        _arm_sample(q_rad, acc_m_s2, p_chamber_pa, p_supply_pa, self.SP, self.accels._n,
                    self._bank.next(), out)
        return out
