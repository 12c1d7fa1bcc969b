"""The simulated patient: an arm of some weight and some impairment, relaxed or moving.

Model, at the hand (task frame, N):

- the arm's weight ``W = arm_weight_n`` hangs at the hand as a point mass (the plant's
  dynamics carry it);
- ``relaxed``: the patient supplies no force of their own, so all of ``W`` rests on the
  orthosis;
- ``reach`` and ``oscillate``: the patient holds their own arm up except for the
  impairment's deficit, ``F_support = W z_hat - impairment_force(x)``, and adds a
  voluntary pull ``K s (x_i - x) + D s (xd_i - xd)`` toward an intent ``x_i(t)`` (a
  minimum-jerk reach to a target, or a sine along x), ``s`` the strength (``oscillate``
  always uses full strength: it is the experiment's motion source, section 4.1);
- impairment: ``none``; ``gravity`` (the deficit grows with height and reach);
  ``weak_spot`` (a Gaussian region of weakness), each scaled by ``W (1 - strength)``;
- tone ``-tone * xd`` (velocity-dependent resistance), tremor (a sine of a few Hz along
  a seeded horizontal direction) and pushes (a constant force for a while).

The force is handed to the plant once per tick as a spring-damper description (see
:meth:`Patient.force_params`) so that the stiff parts act at the substep rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from control.params import geometry as geo
from control.rig.sim.mechanics import PAT_SIZE
from control.rig.sim.params import PatientConfig

__all__ = ["Patient", "min_jerk"]

_Z = np.array([0.0, 0.0, 1.0])


def min_jerk(tau: float) -> tuple[float, float]:
    """Minimum-jerk profile and its rate in normalized time: ``(s(tau), ds/dtau)``."""
    t = min(max(tau, 0.0), 1.0)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    ds = 30 * t**2 - 60 * t**3 + 30 * t**4
    return s, ds


class Patient:
    """The simulated patient.

    Parameters
    ----------
    cfg
        Patient parameters.
    rng
        Seeded generator (tremor direction).
    orthosis_weight_fn
        ``x_m -> (3,)`` force the robot needs at the hand to hold its own weight at task
        position ``x_m``; the rig provides it (it knows the orthosis).
    """

    def __init__(self, cfg: PatientConfig, rng: np.random.Generator,
                 orthosis_weight_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.cfg = cfg
        self.attached = cfg.attached
        self.strength = cfg.strength
        self.effort = cfg.effort
        self.tone = cfg.tone
        self.tremor_n = cfg.tremor
        self.tremor_hz = cfg.tremor_hz
        self.oscillate_amplitude_m = cfg.oscillate_amplitude_m
        self.oscillate_hz = cfg.oscillate_hz
        self._orthosis_weight_fn = orthosis_weight_fn
        phi = rng.uniform(0.0, 2.0 * math.pi)
        self._tremor_dir = np.array([math.cos(phi), math.sin(phi), 0.0])
        self.weak_spot_abs_m = np.asarray(geo.RBF_GRID_CENTRE_M) + np.asarray(cfg.weak_spot_m)
        self._intent: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._osc_centre: np.ndarray | None = None
        self._osc_t0 = 0.0  # the oscillation starts where and when the hand first is
        self._push_f = np.zeros(4)
        self._push_until = -math.inf
        #: Clock time at plant time zero, s (the rig sets it; see set_intent_target_callback).
        self.clock_origin_fn: Callable[[], float] = lambda: 0.0

    # ------------------------------------------------------------------ masses
    @property
    def arm_mass_kg(self) -> float:
        """Mass of the arm at the hand, kg (0 when not attached)."""
        return self.cfg.arm_weight_n / 9.80665 if self.attached else 0.0

    # ------------------------------------------------------------------ fields
    def impairment_force(self, x_m: np.ndarray) -> np.ndarray:
        """The impairment's deficit at task position ``x_m``: upward force the patient
        cannot provide, N, shape (3,). Independent of the effort mode."""
        x = np.asarray(x_m, dtype=float)[:3]
        if not self.attached or self.cfg.impairment == "none":
            return np.zeros(3)
        scale = self.cfg.arm_weight_n * (1.0 - self.strength)
        if self.cfg.impairment == "gravity":
            c = np.asarray(geo.RBF_GRID_CENTRE_M)
            reach = math.hypot(x[0], x[1]) - math.hypot(c[0], c[1])
            shape = 0.5 + self.cfg.gravity_gain_per_m * ((x[2] - c[2]) + reach)
            return scale * min(max(shape, 0.0), 1.0) * _Z
        d = x - self.weak_spot_abs_m
        sig = self.cfg.weak_spot_sigma_m
        return scale * math.exp(-float(d @ d) / (2.0 * sig * sig)) * _Z

    def unsupported_weight_force(self, x_m: np.ndarray) -> np.ndarray:
        """Upward force at ``x_m`` the patient leaves to the robot at rest, N (3,):
        the whole arm weight when relaxed, else the impairment's deficit."""
        if not self.attached:
            return np.zeros(3)
        if self.effort == "relaxed":
            return self.cfg.arm_weight_n * _Z
        return self.impairment_force(x_m)

    def static_support_force(self, x_m: np.ndarray) -> np.ndarray:
        """Everything the robot must supply at rest at ``x_m``, N (3,): the orthosis's own
        weight in task space plus what the patient leaves to it."""
        return self.static_support_wrench(x_m)[:3]

    def static_support_wrench(self, x_m: np.ndarray) -> np.ndarray:
        """:meth:`static_support_force` with the moment about z the orthosis needs, (4,).

        The orthosis's weight in task space, ``J_e^-T tau_g``, generally has a moment
        about z as well (the task force ``F_r`` has four components).
        """
        w = np.zeros(4)
        w[:3] = self.unsupported_weight_force(x_m)
        if self._orthosis_weight_fn is not None:
            w += self._orthosis_weight_fn(np.asarray(x_m, dtype=float))
        return w

    # ------------------------------------------------------------------ commands
    def set_intent_target(self, x_target_m: np.ndarray, t_now_s: float, duration_s: float,
                          x_start_m: np.ndarray | None = None) -> None:
        """Reach: move toward ``x_target_m`` (3,) along a minimum-jerk intent.

        The intent starts at ``x_start_m`` (the hand's position, set by the rig when
        omitted) at ``t_now_s`` and lasts ``duration_s``.
        """
        if duration_s <= 0:
            raise ValueError("duration_s must be positive")
        x0 = None if x_start_m is None else np.asarray(x_start_m, dtype=float)[:3].copy()
        self._intent = (x0, np.asarray(x_target_m, dtype=float)[:3].copy(), float(t_now_s),
                        float(duration_s))

    def set_intent_target_callback(self) -> Callable[[np.ndarray, float, float], None]:
        """A callback ``(target (3,) or (4,), t_s, duration_s)`` for the reaching game.

        ``t_s`` is clock time (the runtime's), converted here to plant time.
        """

        def on_target(target: np.ndarray, t_s: float, duration_s: float) -> None:
            self.set_intent_target(np.asarray(target)[:3], t_s - self.clock_origin_fn(),
                                   duration_s)

        return on_target

    def set_oscillation(self, amplitude_m: float, frequency_hz: float) -> None:
        """Oscillate: amplitude (m) and frequency (Hz) of the hand's motion along x."""
        if amplitude_m < 0 or frequency_hz < 0:
            raise ValueError("amplitude and frequency must be >= 0")
        self.oscillate_amplitude_m = float(amplitude_m)
        self.oscillate_hz = float(frequency_hz)

    def push(self, force_n: np.ndarray, duration_s: float, t_now_s: float) -> None:
        """An external push at the hand for ``duration_s`` from ``t_now_s``.

        ``force_n`` is ``(3,)`` (N) or ``(4,)`` with a moment about z (N m) last, like
        the task force ``F_r``.
        """
        f = np.asarray(force_n, dtype=float).reshape(-1)
        if f.shape[0] not in (3, 4) or not np.all(np.isfinite(f)):
            raise ValueError("a push is 3 forces (N), optionally and a moment about z (N m)")
        self._push_f = np.zeros(4)
        self._push_f[: f.shape[0]] = f
        self._push_until = float(t_now_s) + float(duration_s)

    # ------------------------------------------------------------------ the force
    def force_params(self, t_s: float, x_hand_m: np.ndarray, out: np.ndarray) -> None:
        """Fill the plant's patient-force description for the next tick.

        ``out`` (PAT_SIZE,) receives ``F0`` (3), ``x_t`` (3), ``xd_t`` (3), ``K``, ``D``,
        ``tone`` and ``Mz``, meaning ``F_h = F0 + K (x_t - x_h) + D (xd_t - xd_h) -
        tone xd_h`` plus a moment ``Mz`` about z (from a push).
        """
        out[:] = 0.0
        if t_s < self._push_until:
            out[0:3] += self._push_f[:3]
            out[12] = self._push_f[3]
        if not self.attached:
            return
        out[11] = self.tone
        if self.tremor_n > 0.0:
            out[0:3] += self.tremor_n * math.sin(2 * math.pi * self.tremor_hz * t_s) \
                * self._tremor_dir
        if self.effort == "relaxed":
            return
        out[0:3] += self.cfg.arm_weight_n * _Z - self.impairment_force(x_hand_m)
        if self.effort == "reach":
            if self._intent is None:
                return
            x0, xt, t0, dur = self._intent
            if x0 is None:
                x0 = np.asarray(x_hand_m, dtype=float)[:3].copy()
                self._intent = (x0, xt, t0, dur)
            sv, ds = min_jerk((t_s - t0) / dur)
            out[3:6] = x0 + sv * (xt - x0)
            out[6:9] = ds / dur * (xt - x0)
            out[9] = self.cfg.reach_gain_n_m * self.strength
            out[10] = self.cfg.reach_damping_n_s_m * self.strength
        elif self.effort == "oscillate":
            if self._osc_centre is None:
                self._osc_centre = np.asarray(x_hand_m, dtype=float)[:3].copy()
                self._osc_t0 = t_s
            w = 2 * math.pi * self.oscillate_hz
            A = self.oscillate_amplitude_m
            ph = w * (t_s - self._osc_t0)
            out[3:6] = self._osc_centre
            out[3] += A * math.sin(ph)
            out[6] = A * w * math.cos(ph)
            out[9] = self.cfg.reach_gain_n_m
            out[10] = self.cfg.reach_damping_n_s_m

    def needs_update(self, t_s: float) -> bool:
        """Whether the force description may differ from the last tick's at ``t_s``."""
        if t_s < self._push_until + 0.002:
            return True
        if not self.attached:
            return False
        return not (self.effort == "relaxed" and self.tremor_n == 0.0)

    @staticmethod
    def force_params_size() -> int:
        """Length of the array :meth:`force_params` fills."""
        return PAT_SIZE
