"""Controller gains: the estimator, the adaptive position law and the force law.

Every gain lives in :class:`ControllerGains`, with its unit and the reasoning behind its
default. Diagonal gain matrices are stored by their diagonals; task-axis vectors are in
the order ``[x, y, z, theta_z]``, adaptive-axis vectors ``[x, y, z]``. Gains shared by all
cylinders (Psi, Omega, Phi) are scalars.

The defaults are a starting point for a pneumatic loop with a few ms of tube delay, to be
revised once closed-loop runs on the simulated rig exist; the reasoning is written next
to each field so a revision knows what it trades.

Effective stiffness
-------------------
The paper quotes an effective stiffness of 109 N/m (a 40 N push moves the hand about
37 cm). With eq. (3) and eq. (5) the restoring force to a sudden displacement ``x~`` at
a fixed place is not ``K_P x~`` alone: eq. (5) integrates ``s = x~_dot + Lambda x~``, so
``Y a_hat`` changes by ``-Gamma^-1 (sum_n g_n^2) (x~ + Lambda int x~ dt)``. We define the
effective stiffness as the proportional part of that response,

    K_eff = K_P + Gamma^-1 * G2,   G2 = sum_n g_n^2 ~= 2.48 inside the grid

(``G2`` for the paper's 10 cm spacing and sigma = 7.62 cm: about 1.35 per axis), and the
remaining integral part, ``Gamma^-1 G2 Lambda`` (N/(m s)), is what removes a steady load
over time: that is the assistance being learned. Defaults: K_P = 80 N/m and
Gamma^-1 = 12 N/m give K_eff = 110 N/m (40 N -> 36 cm) and an integral rate of 300
N/(m s), so a steady 40 N load is learned with a time constant of about K_eff / 300 =
0.37 s at one place, and over seconds along a path.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from control.params.physical import K_AIR, P_ATM_PA, R_AIR_J_KG_K, T_AIR_K

__all__ = [
    "ALPHA_PAPER_M_S2_V",
    "K_E_PAPER",
    "RBF_G2_INTERIOR",
    "ControllerGains",
    "leak_phi_for_bandwidth",
]

#: The paper's estimator gain K_e = [-316, 101, 5050]^T (section 2.3): V/m, 1/s, 1/s^2.
K_E_PAPER = (-316.0, 101.0, 5050.0)
#: The accelerometer scale K_E_PAPER places at -48 +/- 48j and -3.8 1/s (ADXL320 at 3 V,
#: 174 mV/g), m/s^2 per V (physics notes, "The paper's estimator gain").
ALPHA_PAPER_M_S2_V = 56.4
#: Sum of g_n^2 over the 8 x 5 x 3 RBF grid at its centre (10 cm spacing, sigma 7.62 cm):
#: each axis contributes a factor near 1.35 (1.360 on a centre, 1.342 half-way between
#: two), so the sum is 2.48 at the grid centre and within a few per cent of it over the
#: interior; it falls towards the grid's faces.
RBF_G2_INTERIOR = 2.48


def leak_phi_for_bandwidth(
    omega_l_rad_s: float, Omega_1_s: float, a_over_V_1_m: float, T_K: float = T_AIR_K
) -> float:
    """Phi of eq. (18) that gives the leak loop a natural frequency ``omega_l``.

    With ``beta = k R T a / V`` the force and leak errors obey ``f~_dot = -Omega f~ -
    beta l~`` and ``l~_dot = (beta Omega / Phi) f~``: a second-order loop with
    ``omega_l^2 = beta^2 Omega / Phi`` and damping ratio ``Omega / (2 omega_l)``.

    Parameters
    ----------
    omega_l_rad_s
        Desired natural frequency of the leak loop, rad/s.
    Omega_1_s
        Force-error gain Omega, 1/s.
    a_over_V_1_m
        Piston area over chamber volume at the design point, 1/m.
    T_K
        Air temperature, K.

    Returns
    -------
    float
        Phi, N^2 s / kg^2.
    """
    beta = K_AIR * R_AIR_J_KG_K * T_K * a_over_V_1_m
    return beta**2 * Omega_1_s / omega_l_rad_s**2


# The design point for Phi: the paper's bench cylinder, 5.08 cm bore, cap side 157 cm^3
# (section 4.2): a / V = 12.9 1/m. The arm's cylinders sit near that at mid stroke
# (e.g. 3.2 cm bore with 24 cm^3 of tubing and fittings and 5 cm of travel: 12.6 1/m).
_A_OVER_V_DESIGN = math.pi / 4.0 * 0.0508**2 / 157e-6
_OMEGA_DEFAULT = 100.0
_OMEGA_LEAK_DEFAULT = 20.0


def _tuple(name: str, value: Any, n: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1 and n > 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ValueError(f"{name} needs {n} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class ControllerGains:
    """Every gain of the controller, with unit and reasoning (see the module docstring).

    Build a variant with :meth:`replace`; values are validated on construction, so an
    instance is always usable (positive where the paper asks for positive definite).
    """

    # ---- position law, eqs. (2)-(5) -------------------------------------------------
    #: Lambda of eq. (2), 1/s, per task axis. Weights position against velocity error in
    #: s; 10 1/s puts the corner at 1.6 Hz, above the 0.1-2 Hz of training movements and
    #: below the 16 Hz force loop.
    Lambda: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0)
    #: K_P of eq. (3): N/m for x, y, z; N m/rad for theta_z. With Gamma_inv, the
    #: effective stiffness is 110 N/m (the paper's 109 N/m; module docstring). theta_z:
    #: 1.5 N m/rad, so a 1 N m twist turns the hand about 38 degrees.
    K_P: tuple[float, ...] = (80.0, 80.0, 80.0, 1.5)
    #: K_D of eq. (3): N s/m; N m s/rad. 20 N s/m damps a 3-5 kg hand-plus-arm on
    #: 110 N/m at a damping ratio of 0.43-0.55; the estimator's ~4 mm/s velocity noise
    #: makes under 0.1 N of force noise through it.
    K_D: tuple[float, ...] = (20.0, 20.0, 20.0, 0.05)
    #: Gamma^-1 of eq. (5) per adaptive axis (all 120 weights of an axis share it), N/m:
    #: a_hat_dot [N/s] = -Gamma^-1 g s [m/s]. 12 N/m: see "Effective stiffness". Much
    #: larger values (order 1e4 N/m) make the 1 kHz Euler update itself oscillate.
    Gamma_inv: tuple[float, ...] = (12.0, 12.0, 12.0)
    #: Forgetting time constant of Wolbrecht et al. (2008), s; 0 = off (the paper's law).
    tau_f_s: float = 0.0
    #: Bound on each weight, N, per adaptive axis. A uniform force F needs weights of
    #: about F / 6.7 (sum of g_n ~= 6.7 inside the grid), so 30 N per weight allows some
    #: 200 N of learned force (40 for z, which also carries the orthosis' own weight);
    #: the bound exists so noise cannot make weights drift without limit.
    a_max_n: tuple[float, ...] = (30.0, 30.0, 40.0)
    # ---- chamber forces, eq. (13) -----------------------------------------------------
    #: Margin of the minimum chamber pressure over atmosphere, Pa. f_0 = (P_ATM_PA +
    #: p_0_margin_pa) * a_B per cylinder (:meth:`f_0_n`): "slightly greater than the force
    #: of atmospheric pressure". 10 kPa keeps both chambers above atmosphere (so each can
    #: still exhaust) while keeping pressures, friction and air use low. The trade-off,
    #: measured on the simulated bench: a chamber exhausts only as fast as its pressure
    #: above atmosphere drives air out, so at 10 kPa a 50 N peak-to-peak force reaches
    #: only 0.75 of its amplitude at 20 Hz (50 kPa: 1.02), while the smoothing of
    #: eq. (13) matters near zero force only when the floor is this low.
    p_0_margin_pa: float = 10_000.0
    #: Smoothing constant delta of eq. (13), 1/N. At zero force each chamber carries an
    #: extra 1 / (2 delta) = 10 N, decaying over 1 / delta = 20 N of net force.
    delta_smooth: float = 0.05
    # ---- force law, eqs. (17)-(18) ----------------------------------------------------
    #: Psi of eq. (17), m/N (same for every cylinder). The coupling term pushes each
    #: chamber by Psi^-1 J_c J_e^-1 s; through the force loop that is about 2 / (Psi
    #: Omega) = 2 N s/m of extra damping on s per cylinder, small next to K_D.
    Psi: float = 0.01
    #: Omega of eq. (17), 1/s: force-error decay rate. 100 1/s (16 Hz, the paper tracks
    #: 20 Hz) loses only 0.4 rad of phase to a 4 ms tube delay at crossover.
    Omega: float = _OMEGA_DEFAULT
    #: Phi of eq. (18), N^2 s / kg^2 (same for every cylinder): sets the leak loop's
    #: natural frequency to 20 rad/s at the design point (:func:`leak_phi_for_bandwidth`),
    #: a damping ratio of 2.5, a slow pole near 4 1/s: leaks are learned in about a second.
    Phi: float = leak_phi_for_bandwidth(_OMEGA_LEAK_DEFAULT, _OMEGA_DEFAULT, _A_OVER_V_DESIGN)
    #: Bound on |l_hat| of eq. (18), kg/s. Centre leakage of these valves is 0.2-0.4 g/s
    #: (physics notes) and grows with wear: 1 g/s leaves room without letting a
    #: saturated valve wind the estimate up.
    leak_max_kg_s: float = 1.0e-3
    # ---- estimator, eqs. (6)-(10) and the baseline ------------------------------------
    #: The paper's observer gain K_e for r = [delta, x, x_dot] (V/m, 1/s, 1/s^2), designed
    #: at K_e_alpha_ref; other axes scale its first entry (estimator.axis_observer_gains).
    K_e: tuple[float, ...] = K_E_PAPER
    #: Accelerometer scale K_e was designed for, m/s^2 per V.
    K_e_alpha_ref: float = ALPHA_PAPER_M_S2_V
    #: Cut-off of the Butterworth baseline (section 4.1), Hz.
    butterworth_cutoff_hz: float = 50.0
    # ---- controller step (not in the paper) -------------------------------------------
    #: Slew limit on F_r^d, N/s per axis: a 40 N change takes at least 40 ms, so a
    #: glitch cannot slam the patient; normal assistance changes far slower.
    force_rate_limit_n_s: float = 1000.0
    #: Cut-off of the first-order filter on the numerical derivative of f^d used as
    #: f_dot^d in eq. (17), Hz: 30 Hz keeps the feedforward inside the force loop's
    #: bandwidth and the 1 kHz difference noise out.
    fdot_cutoff_hz: float = 30.0
    #: Cut-off of the pressure pre-filter, Hz (:func:`control.laws.force.pressure_prefilter`:
    #: the readings low-passed, the piston's compression predicted); 0 = the paper's raw
    #: readings. 50 Hz is the "common filter choice for control applications" of the
    #: paper's section 4.1; its pole lags 22 deg at the paper's 20 Hz force bandwidth
    #: (the bench, whose rod is held, has nothing to predict: its 20 Hz sine lags 7 deg
    #: more than on raw pressures). Measured on the simulated rig (docs/reproduction.md,
    #: "Where the effort comes from"): the spool chatter of Fig. 11 falls 4.4 times and
    #: the 2 Hz sine of Fig. 14 tracks as on raw pressures; without the prediction, a
    #: plain low-pass at 50 Hz (commit 9b93a58) made that sine end 10 % worse.
    p_filter_hz: float = 50.0
    #: Share of a pinned chamber's shortfall that both chamber targets are raised by
    #: (:func:`control.laws.chambers.hand_over_pinned_exhaust`), 0-1; 0 = eq. (13) as
    #: printed. A chamber at the 10 kPa floor cannot exhaust fast enough for a 20 Hz,
    #: 50 N peak-to-peak sine; handing the change to the other chamber lifts the mean
    #: chamber pressure only while a valve is pinned (docs/reproduction.md, Fig. 13).
    exhaust_handover: float = 1.0
    #: Most the hand-over may raise the chamber targets, as a pressure on the rod face,
    #: Pa: it bounds what a transducer reading falsely high, whose valve then pins at
    #: exhaust, can push into the other chamber. Twice the floor margin; in the trial
    #: that chose it, lifting the cap left Fig. 13's 20 Hz sine where it was (0.86).
    exhaust_handover_max_pa: float = 20_000.0

    def __post_init__(self) -> None:
        vectors = {"Lambda": 4, "K_P": 4, "K_D": 4, "Gamma_inv": 3, "a_max_n": 3, "K_e": 3}
        for name, n in vectors.items():
            object.__setattr__(self, name, _tuple(name, getattr(self, name), n))
        for f in dataclasses.fields(self):
            if f.name not in vectors:
                try:
                    value = float(getattr(self, f.name))
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"{f.name} must be a number") from exc
                if not math.isfinite(value):
                    raise ValueError(f"{f.name} must be finite, got {value}")
                object.__setattr__(self, f.name, value)
        positive_vectors = ("Lambda", "K_P", "K_D", "Gamma_inv", "a_max_n")
        for name in positive_vectors:
            if min(getattr(self, name)) <= 0.0:
                raise ValueError(f"{name} must be positive (positive definite), got "
                                 f"{getattr(self, name)}")
        positive = ("delta_smooth", "Psi", "Omega", "Phi", "leak_max_kg_s", "K_e_alpha_ref",
                    "butterworth_cutoff_hz", "force_rate_limit_n_s", "fdot_cutoff_hz")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("tau_f_s", "p_0_margin_pa", "p_filter_hz", "exhaust_handover_max_pa"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.exhaust_handover <= 1.0:
            raise ValueError(f"exhaust_handover must be in [0, 1], got {self.exhaust_handover}")
        # The observer must be stable: A - K C has the characteristic polynomial
        # s^3 + k2 s^2 + k3 s - k1 alpha; Routh-Hurwitz for a cubic.
        k1, k2, k3 = self.K_e
        a0 = -k1 * self.K_e_alpha_ref
        if not (k2 > 0.0 and a0 > 0.0 and k2 * k3 > a0):
            raise ValueError(f"K_e = {self.K_e} does not give a stable observer")

    def replace(self, **changes: Any) -> ControllerGains:
        """A copy with ``changes`` applied, validated.

        Raises
        ------
        ValueError
            For an unknown field name or a value out of range; ``self`` is unchanged.
        """
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown gain(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)

    def f_0_n(self, a_B_m2: Any) -> np.ndarray:
        """Minimum chamber force f_0 of eq. (13) per cylinder, N: ``(P_ATM + margin) a_B``.

        Sized on the rod-side face, so ``f_B^d >= f_0`` keeps the rod side above
        ``P_ATM_PA + p_0_margin_pa``; the cap side, ``f_A^d >= f_0 + f_atm`` with
        ``f_atm = P_ATM_PA a_rod``, is then above ``P_ATM_PA`` plus the margin scaled by
        ``a_B / a_A``.
        """
        return (P_ATM_PA + self.p_0_margin_pa) * np.asarray(a_B_m2, dtype=float)

    def effective_stiffness_n_m(self) -> np.ndarray:
        """K_P + Gamma^-1 * G2 for x, y, z, N/m (module docstring, "Effective stiffness")."""
        return np.asarray(self.K_P[:3]) + np.asarray(self.Gamma_inv) * RBF_G2_INTERIOR

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (tuples as lists), for session records."""
        return {
            f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
            for f in dataclasses.fields(self)
        }
