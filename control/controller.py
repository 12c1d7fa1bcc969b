"""One step of Figure 2: sensor reading in, spool voltages out.

``step(reading, reference, state, params, dt) -> (u_spool_v, state)`` chains, for the
arm: potentiometers -> joint angles -> task position (Appendix B); accelerometers ->
task accelerations; the estimator (eq. 8, or the 50 Hz Butterworth baseline); the
adaptive position law (eqs. 2-5); cylinder forces (eq. 11); chamber forces (eq. 13 or
26); the mass-flow law with leakage adaptation (eqs. 17-19); the valve maps (eqs. 20,
24). On the cylinder bench the chain starts at the desired cylinder force.

No clock, no thread, no I/O. The state is explicit and never mutated: each step
returns a new state. The hot part is one numba kernel over flat arrays, because NumPy's
per-call overhead on 4-element arrays would exceed the whole budget of a 1 kHz tick.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from control.laws import chambers, estimator, force, kinematics, position, valve
from control.params import geometry as geo
from control.params import physical as phys
from control.params.gains import ControllerGains
from control.rig.base import Reading
from control.runtime.supervisor import SafetyLimits
from control.runtime.tasks import Reference, RefMode

__all__ = [
    "LEARNED_VERSION",
    "STATE_OFFSETS",
    "ControllerParams",
    "ControllerState",
    "bench_cases",
    "check_learned",
    "default_limits",
    "export_learned",
    "import_learned",
    "initial_state",
    "restart_estimator",
    "resync_position",
    "step",
    "update_params",
]

#: Version of the learned-state structure (export_learned / import_learned).
LEARNED_VERSION = 1
N_RBF = int(np.prod(geo.RBF_GRID_SHAPE))
N_A = 3 * N_RBF
ESTIMATORS = {"kalman": 0, "butterworth": 1, "raw": 2}

# ---------------------------------------------------------------------------- state layout
# One flat float64 vector; each field is a slice. Shapes are for 4 task axes, up to
# 4 cylinders and 8 chambers (the bench uses the first entries).
_FIELDS: dict[str, int] = {
    "r_hat": 12,  # estimator state, (4, 3): [delta (V), x, x_dot] per axis
    "bw": 12,  # Butterworth state, (4, 3)
    "x_prev": 4,  # previous raw position (raw estimator)
    "a_hat": N_A,  # adaptive weights (eq. 5), N
    "leak_hat": 8,  # leakage estimates l_hat (eq. 18), kg/s, chamber order
    "q": 4,
    "x_hat": 4,
    "xd_hat": 4,
    "s": 4,
    "F_des": 4,
    "dF_des": 4,
    "f_des": 4,
    "fd_des": 4,  # filtered rate of f_des
    "f_meas": 4,
    "fA_d": 4,
    "fB_d": 4,
    "mdot": 8,
    "p_filt": 8,  # chamber pressures after the pre-filter, Pa absolute, channel order
    "pinned": 8,  # valves at a limit on the last tick: -1 exhaust, +1 supply, 0 between
}
_OFF: dict[str, tuple[int, int]] = {}
_o = 0
for _name, _w in _FIELDS.items():
    _OFF[_name] = (_o, _o + _w)
    _o += _w
STATE_SIZE = _o
#: Where each field sits in ``ControllerState.vec``: name -> (start, stop).
STATE_OFFSETS = _OFF
del _o, _name, _w
# The kernel reads the layout by fixed offsets: keep them in step with _FIELDS.
assert _OFF["a_hat"][0] == 28 and _OFF["q"][0] == 28 + N_A + 8
assert _OFF["p_filt"] == (_OFF["q"][0] + 52, _OFF["q"][0] + 60)
assert _OFF["pinned"] == (_OFF["q"][0] + 60, STATE_SIZE)


def _view(name: str, shape: tuple[int, ...] | None = None) -> property:
    """A property reading field ``name`` of ``ControllerState.vec`` (a view, no copy)."""
    sl = slice(*_OFF[name])
    if shape is None:
        return property(lambda self: self.vec[sl])
    return property(lambda self: self.vec[sl].reshape(shape))


@dataclass(frozen=True)
class ControllerState:
    """The controller's explicit state: one flat vector with named views.

    Views are read-only windows into ``vec``; a step returns a new state with a new
    vector, so a reader holding an old state sees a consistent tick.
    """

    vec: np.ndarray

    r_hat = _view("r_hat", (4, 3))
    a_hat = _view("a_hat")
    leak_hat = _view("leak_hat")
    q = _view("q")
    x_hat = _view("x_hat")
    xd_hat = _view("xd_hat")
    s = _view("s")
    F_des = _view("F_des")
    dF_des = _view("dF_des")
    f_des = _view("f_des")
    f_meas = _view("f_meas")
    mdot = _view("mdot")
    p_filt = _view("p_filt")
    pinned = _view("pinned")
    #: The baselines computed beside the estimator from the same samples (Fig. 10):
    #: the 50 Hz Butterworth position and the raw (unfiltered) position, (4,) each.
    x_butterworth = property(lambda self: self.vec[_OFF["bw"][0] + 2 : _OFF["bw"][1] : 3])
    x_raw = _view("x_prev")


# ---------------------------------------------------------------------------- parameters
@dataclass(frozen=True, eq=False)
class ControllerParams:
    """Everything the step needs besides the reading, the reference and the state.

    Build with :meth:`build`; change with :func:`update_params`.
    """

    kind: str  #: "arm" or "cylinder"
    gains: ControllerGains
    estimator: str
    smoothing: bool
    adaptation: bool
    leak_adaptation: bool
    arm: geo.ArmGeometry
    cylinders: tuple[geo.CylinderSpec, ...]
    valve_map: valve.ValveMap
    origin: np.ndarray  #: RBF grid centre as a task vector (4,), shoulder frame
    dt: float
    # derived, packed for the kernel
    g_packed: np.ndarray = dataclasses.field(repr=False)
    cyl_packed: np.ndarray = dataclasses.field(repr=False)
    centres: np.ndarray = dataclasses.field(repr=False)
    Phi: np.ndarray = dataclasses.field(repr=False)
    G: np.ndarray = dataclasses.field(repr=False)
    bw_b: np.ndarray = dataclasses.field(repr=False)
    bw_a: np.ndarray = dataclasses.field(repr=False)
    k_vec: np.ndarray = dataclasses.field(repr=False)
    map_packed: np.ndarray = dataclasses.field(repr=False)
    #: Weights a cold start begins from (see :func:`prior_weights`), (360,).
    a_hat_prior: np.ndarray = dataclasses.field(repr=False, default=None)
    #: The device's own weight map alone: what zero-force mode applies, (360,).
    a_hat_device: np.ndarray = dataclasses.field(repr=False, default=None)
    #: Potentiometer calibration, (8,): each joint's volts at zero angle, then volts per
    #: radian (:func:`pot_calibration`); nominal when none was given.
    pots: np.ndarray = dataclasses.field(repr=False, default=None)
    P: np.ndarray = dataclasses.field(repr=False, default=None)  # everything, packed

    def __post_init__(self) -> None:
        object.__setattr__(self, "P", _pack_all(self))

    @property
    def p_atm_pa(self) -> float:
        """The atmospheric pressure the chamber-force law (eq. 12) assumes, Pa."""
        return float(self.k_vec[35])

    @property
    def actuation_delay_s(self) -> float:
        """Delay from a valve command to the chamber the controller believes, s.

        Tube transport (``TUBE_LENGTH_M`` at the speed of sound) plus the lag of a
        second-order spool at low frequency (``2 zeta / omega_n``).
        """
        spool = 2.0 * phys.SPOOL_DAMPING / (2.0 * math.pi * phys.SPOOL_NATURAL_HZ)
        return geo.TUBE_LENGTH_M / phys.SPEED_OF_SOUND_M_S + spool

    OPTIONS = ("estimator", "smoothing", "adaptation", "leak_adaptation", "valve_map", "gains",
               "prior", "pots")

    @classmethod
    def build(
        cls,
        kind: str = "arm",
        dt: float = 1e-3,
        options: Mapping[str, Any] | None = None,
        patient: Mapping[str, Any] | None = None,
    ) -> ControllerParams:
        """Parameters for a rig kind from options and the patient's geometry.

        ``options``: ``estimator`` ("kalman" | "butterworth" | "raw"), ``smoothing``,
        ``adaptation``, ``leak_adaptation`` (bools), ``valve_map`` ("characterized" |
        "published" | a path), ``gains`` (a mapping of :class:`ControllerGains` fields),
        ``pots`` (a potentiometer calibration, :func:`pot_calibration`, or a path to one).
        ``patient``: ``upper_arm_length_m``, ``shoulder_offset_m``.
        """
        o = dict(options or {})
        unknown = set(o) - set(cls.OPTIONS)
        if unknown:
            raise ValueError(
                f"unknown controller option(s): {', '.join(sorted(unknown))}; "
                f"known: {', '.join(cls.OPTIONS)}"
            )
        if kind not in ("arm", "cylinder"):
            raise ValueError(f"the controller drives an 'arm' or a 'cylinder', not {kind!r}")
        est = o.get("estimator", "kalman")
        if est not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {est!r}")
        gains = ControllerGains().replace(**dict(o.get("gains", {})))
        p = dict(patient or {})
        arm = geo.arm_geometry(
            ua_m=float(p.get("upper_arm_length_m", geo.UA_DEFAULT_M)),
            v_m=float(p.get("shoulder_offset_m", geo.V_DEFAULT_M)),
        )
        cylinders = geo.CYLINDERS if kind == "arm" else (geo.BENCH_CYLINDER,)
        from control.rig.characterize import load_valve_map

        vmap = load_valve_map(o.get("valve_map", "characterized"))
        prior = o.get("prior", "device+arm")
        if prior not in ("device+arm", "device", "none"):
            raise ValueError(f"prior must be 'device+arm', 'device' or 'none', not {prior!r}")
        arm_weight_n = float(p.get("arm_weight_n", 0.0)) if prior == "device+arm" else 0.0
        if not 0.0 <= arm_weight_n <= 300.0:
            raise ValueError(f"arm_weight_n must be within 0-300 N, not {arm_weight_n}")
        return cls._derive(
            a_hat_prior=prior_weights(kind, prior != "none", arm_weight_n),
            a_hat_device=prior_weights(kind, prior != "none", 0.0),
            pots=pot_calibration(o.get("pots")),
            kind=kind,
            gains=gains,
            estimator=est,
            smoothing=bool(o.get("smoothing", True)),
            adaptation=bool(o.get("adaptation", True)),
            leak_adaptation=bool(o.get("leak_adaptation", True)),
            arm=arm,
            cylinders=cylinders,
            valve_map=vmap,
            dt=dt,
        )

    @classmethod
    def _derive(cls, **kw: Any) -> ControllerParams:
        g: ControllerGains = kw["gains"]
        dt = kw["dt"]
        alphas = np.array([geo.ACCEL_ALPHA_M_S2_PER_V] * 3
                          + [geo.ACCEL_ALPHA_M_S2_PER_V / geo.ACCEL_BASELINE_M])
        K = estimator.axis_observer_gains(alphas, np.asarray(g.K_e, dtype=float), g.K_e_alpha_ref)
        Phi, G = estimator.discretize_observer_axes(alphas, K, dt)
        bw_b, bw_a = estimator.butterworth_coefficients(g.butterworth_cutoff_hz, dt)
        origin = np.r_[geo.RBF_GRID_CENTRE_M, geo.THETA_Z_WORK_RAD]
        return cls(
            origin=origin,
            g_packed=kw["arm"].packed(),
            cyl_packed=geo.pack_cylinders(kw["cylinders"]),
            centres=position.rbf_centres(geo.RBF_GRID_CENTRE_M, geo.RBF_SPACING_M,
                                         geo.RBF_GRID_SHAPE),
            Phi=Phi,
            G=G,
            bw_b=bw_b,
            bw_a=bw_a,
            k_vec=_pack_gains(kw, g),
            map_packed=kw["valve_map"].pack(),
            **kw,
        )


def _pack_all(p: ControllerParams) -> np.ndarray:
    """All kernel parameters in one vector: a header of offsets, then the blocks."""
    device = p.a_hat_device if p.a_hat_device is not None else np.zeros(N_A)
    blocks = [
        p.g_packed.ravel(), p.cyl_packed.T.ravel(), p.centres.ravel(), p.Phi.ravel(),
        p.G.ravel(), p.bw_b, p.bw_a, p.k_vec, p.map_packed, device,
    ]
    header = np.zeros(16)
    header[0] = 1.0 if p.kind == "arm" else 0.0
    header[1] = len(p.cylinders)
    offset = header.size
    for i, b in enumerate(blocks):
        header[2 + i] = offset
        offset += b.size
    header[12] = p.map_packed.size  # header[2..11] hold the ten blocks' offsets
    return np.ascontiguousarray(np.concatenate([header, *blocks]), dtype=np.float64)


def _pack_gains(kw: Mapping[str, Any], g: ControllerGains) -> np.ndarray:
    """Scalar gains and switches in a fixed order the kernel reads by index."""
    v = np.zeros(52)
    v[0:4] = g.Lambda
    v[4:8] = g.K_P
    v[8:12] = g.K_D
    v[12:15] = g.Gamma_inv
    v[15] = g.tau_f_s
    v[16:19] = g.a_max_n
    v[19] = g.Psi
    v[20] = g.Omega
    v[21] = g.Phi
    v[22] = g.leak_max_kg_s
    v[23] = g.p_0_margin_pa
    v[24] = g.delta_smooth
    v[25] = 1.0 if kw["smoothing"] else 0.0
    v[26] = 1.0 if kw["adaptation"] else 0.0
    v[27] = 1.0 if kw["leak_adaptation"] else 0.0
    v[28] = ESTIMATORS[kw["estimator"]]
    v[29] = g.force_rate_limit_n_s
    v[30] = g.fdot_cutoff_hz
    v[31] = geo.ACCEL_V0
    # 32-33 held the one nominal potentiometer calibration; per joint it is 44-51
    v[34] = geo.RBF_SIGMA_M
    v[35] = phys.P_ATM_PA
    v[36] = geo.ACCEL_BASELINE_M
    v[37] = geo.BENCH_ROD_EXTENSION_M
    v[38] = phys.K_AIR
    v[39] = phys.R_AIR_J_KG_K
    v[40] = phys.T_AIR_K
    v[41] = g.p_filter_hz
    v[42] = g.exhaust_handover
    v[43] = g.exhaust_handover_max_pa
    v[44:52] = kw["pots"] if kw.get("pots") is not None else pot_calibration(None)
    return v


def update_params(params: ControllerParams, changes: Mapping[str, Any]) -> ControllerParams:
    """New parameters with ``changes`` applied (gains by field name, or option names).

    Raises
    ------
    ValueError
        For an unknown name or a bad value; ``params`` is unchanged.
    """
    changes = dict(changes)
    opts = {k: changes.pop(k) for k in list(changes) if k in ("estimator", "smoothing",
                                                                 "adaptation", "leak_adaptation")}
    gains = params.gains.replace(**changes) if changes else params.gains
    est = opts.get("estimator", params.estimator)
    if est not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {est!r}")
    return ControllerParams._derive(
        a_hat_prior=params.a_hat_prior,
        a_hat_device=params.a_hat_device,
        pots=params.pots,
        kind=params.kind,
        gains=gains,
        estimator=est,
        smoothing=bool(opts.get("smoothing", params.smoothing)),
        adaptation=bool(opts.get("adaptation", params.adaptation)),
        leak_adaptation=bool(opts.get("leak_adaptation", params.leak_adaptation)),
        arm=params.arm,
        cylinders=params.cylinders,
        valve_map=params.valve_map,
        dt=params.dt,
    )


def pot_calibration(cal: Mapping[str, Any] | str | Path | None) -> np.ndarray:
    """The potentiometers' calibration as the kernel reads it: (8,) volts, volts/rad.

    ``cal`` is ``None`` (the nominal ``POT_V0`` and ``POT_V_PER_RAD`` for every joint), a
    mapping with ``v0_v`` and ``v_per_rad`` (four each, as
    :func:`control.calibrate.fit_pot_calibration` writes them) or a path to a JSON file
    holding one. A gain more than 10 % from nominal or a zero angle outside the ADC's
    range is refused: it is a wiring or jig error, not a calibration.
    """
    if cal is None:
        return np.r_[np.full(4, geo.POT_V0), np.full(4, geo.POT_V_PER_RAD)]
    if isinstance(cal, (str, Path)):
        with open(cal, encoding="utf-8") as fh:
            cal = json.load(fh)
    try:
        v0 = np.asarray(cal["v0_v"], dtype=float)
        gain = np.asarray(cal["v_per_rad"], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError("a potentiometer calibration needs v0_v and v_per_rad, four "
                         "numbers each") from exc
    if v0.shape != (4,) or gain.shape != (4,) or not np.all(np.isfinite(np.r_[v0, gain])):
        raise ValueError("a potentiometer calibration needs v0_v and v_per_rad, four "
                         "finite numbers each")
    off = np.abs(gain / geo.POT_V_PER_RAD - 1.0)
    if np.any(off > 0.10):
        j = int(np.argmax(off))
        raise ValueError(f"potentiometer {j + 1}: {gain[j]:.4g} V/rad is more than 10 % "
                         f"from the nominal {geo.POT_V_PER_RAD:.4g} V/rad")
    if np.any((v0 < 0.0) | (v0 > 10.0)):
        raise ValueError("a potentiometer's zero-angle voltage must lie within 0-10 V")
    return np.r_[v0, gain]


#: The device calibration: weights learned on a rig with no patient attached (the
#: orthosis carrying its own weight), made by ``pneuwrex calibrate``.
DEVICE_MAP_PATH = Path(__file__).resolve().parent / "data" / "device_map_sim.json"


def prior_weights(kind: str, device: bool, arm_weight_n: float) -> np.ndarray:
    """Eq. (5)'s starting point for a patient with no map of their own yet.

    Not in the paper, which starts from zero: with the paper's compliance (109 N/m) a
    cold start lets a relaxed 40 N arm plus the orthosis's own weight sag some 60 cm,
    out of the RBF grid where the model cannot learn. A new patient therefore starts
    from the device's own calibration (its weight, learned once without a patient) plus
    the patient's relaxed arm weight as a uniform upward force over the grid
    (:func:`uniform_field_weights`): the most support the patient can need, which
    adaptation then reduces where they help. A patient's own map from an earlier
    session replaces all of it (``import_learned``).
    """
    a = np.zeros(N_A)
    if kind != "arm":
        return a
    if device and DEVICE_MAP_PATH.exists():
        data = json.loads(DEVICE_MAP_PATH.read_text())
        check_learned(data)
        a += np.asarray(data["a_hat"], dtype=float)
    if arm_weight_n > 0.0:
        a[2 * N_RBF : 3 * N_RBF] += arm_weight_n * uniform_field_weights()  # z: upwards
    return a


_UNIFORM_W: np.ndarray | None = None


def uniform_field_weights() -> np.ndarray:
    """Weights ``w`` (N_RBF,) with ``g(x) . w ~= 1`` over the grid's box (eqs. 27-29).

    The Gaussians of Appendix A are not normalized, so equal weights make a force that
    is largest at the grid centre and falls off towards the faces (to 0.79 of it at the
    centres of the top and bottom layers, 0.46 at the corners): a "uniform" prior made
    that way is not uniform. These weights are the least-squares fit of a unit field at
    points a quarter spacing apart filling the box of the centres; the fit is within
    -10 %/+9 % of 1 everywhere in the box (worst at its corners and edges).
    """
    global _UNIFORM_W
    if _UNIFORM_W is None:
        centres = position.rbf_centres(geo.RBF_GRID_CENTRE_M, geo.RBF_SPACING_M,
                                       geo.RBF_GRID_SHAPE)
        axes = [np.linspace(centres[:, k].min(), centres[:, k].max(), 4 * (n - 1) + 1)
                for k, n in enumerate(geo.RBF_GRID_SHAPE)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        G = np.array([position.rbf_vector(p, centres, geo.RBF_SIGMA_M) for p in pts])
        _UNIFORM_W = np.linalg.lstsq(G, np.ones(pts.shape[0]), rcond=None)[0]
    return _UNIFORM_W.copy()


def default_limits(params: ControllerParams) -> SafetyLimits:
    """Safety limits whose workspace box is the arm's reach within its joint limits.

    The box (plus 5 cm) catches an estimate that runs away or a hand that leaves the
    mechanism's range; it must not trip on the postures a session really starts from,
    such as the arm resting low with the chambers vented.
    """
    if params.kind != "arm":
        return SafetyLimits()
    axes = [np.linspace(a, b, 7) for a, b in zip(geo.JOINT_MIN_RAD, geo.JOINT_MAX_RAD,
                                                  strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    pts = np.array([kinematics.forward_kinematics(q, params.g_packed)[:3] for q in grid])
    margin = 0.05
    return SafetyLimits(workspace_min_m=pts.min(axis=0) - margin,
                        workspace_max_m=pts.max(axis=0) + margin)


# ---------------------------------------------------------------------------- the kernel
@numba.njit(cache=True, error_model="numpy")
def _accel_task_v(accel_v, theta_z, v0):
    """Accelerometer channels to per-axis task accelerations in volts (architecture.md).

    Channels 0, 1 measure along the end effector's own x and y; rotating them by theta_z
    gives task x and y. Channel 2 is vertical. Channel 3 sits ``baseline`` along the
    end effector's y and measures along its x, so ``a_0 - a_3 = baseline * theta_z_ddot``.
    """
    a0 = accel_v[0] - v0
    a1 = accel_v[1] - v0
    c = math.cos(theta_z)
    s = math.sin(theta_z)
    out = np.empty(4)
    out[0] = c * a0 - s * a1
    out[1] = s * a0 + c * a1
    out[2] = accel_v[2] - v0
    out[3] = accel_v[0] - accel_v[3]
    return out


@numba.njit(cache=True, error_model="numpy")
def _kernel(S, pot_v, accel_v, p_pa, p_supply_pa, ref_vec, mode, adapt_now, P, dt):
    # Parameters arrive packed in one vector (fewer arguments: numba's dispatch cost
    # grows with each array argument); see _pack_all for the layout.
    is_arm = P[0] > 0.5
    n_cyl = int(P[1])
    g = P[int(P[2]) : int(P[2]) + 63].reshape((21, 3))
    # cylinder constants by column (a_A, a_B, l_ret, stroke, V_dead_A, V_dead_B), each a
    # contiguous row over the cylinders
    cyl = P[int(P[3]) : int(P[3]) + 6 * n_cyl].reshape((6, n_cyl))
    centres = P[int(P[4]) : int(P[4]) + 3 * N_RBF].reshape((N_RBF, 3))
    Phi = P[int(P[5]) : int(P[5]) + 36].reshape((4, 3, 3))
    G = P[int(P[6]) : int(P[6]) + 24].reshape((4, 3, 2))
    bw_b = P[int(P[7]) : int(P[7]) + 3]
    bw_a = P[int(P[8]) : int(P[8]) + 3]
    k = P[int(P[9]) : int(P[9]) + 52]
    vmap = P[int(P[10]) : int(P[10]) + int(P[12])]
    a_device = P[int(P[11]) : int(P[11]) + 3 * N_RBF]
    N = S.copy()
    n_ch = 2 * n_cyl
    est = int(k[28])
    # Every temporary of the kernel is a view into one scratch allocation.
    W = np.zeros(108)
    q, x_hat, xd_hat, F, s = W[0:4], W[4:8], W[8:12], W[12:16], W[16:20]
    f_d, fd, mdot, u = W[20:24], W[24:28], W[28:36], W[36:44]
    Psi, Omega, Phi_l, lc = W[44:48], W[48:52], W[52:56], W[56:60]
    ld, coupling, x_m, ln = W[60:64], W[64:68], W[68:72], W[72:76]
    J_e = W[76:92].reshape((4, 4))
    J_c = W[92:108].reshape((4, 4))
    # --- sensors -> task position (Appendix B) and accelerations -------------------
    if is_arm:
        for j in range(4):
            q[j] = (pot_v[j] - k[44 + j]) / k[48 + j]
        x_m, J_e, ln, J_c = kinematics.arm_kinematics(q, g)
    r_hat = S[0:12].reshape(4, 3)
    # --- estimator (eq. 8) or the baseline ------------------------------------------
    if is_arm:
        a_m = _accel_task_v(accel_v, x_m[3], k[31])
        r_new = estimator.observer_step(r_hat, x_m, a_m, Phi, G)
        N[0:12] = r_new.ravel()
        bw = S[12:24].reshape(4, 3)
        x_f, v_f, bw_new = estimator.butterworth_step(bw, x_m, bw_b, bw_a, dt)
        N[12:24] = bw_new.ravel()
        x_raw, v_raw = estimator.raw_step(x_m, S[24:28], dt)
        N[24:28] = x_m
        if est == 0:
            for j in range(4):
                x_hat[j] = r_new[j, 1]
                xd_hat[j] = r_new[j, 2]
        elif est == 1:
            x_hat = x_f
            xd_hat = v_f
        else:
            x_hat = x_raw
            xd_hat = v_raw
    a0 = 28
    a_hat = S[a0 : a0 + 360]
    l0 = a0 + 360
    o = l0 + 8
    N[o : o + 4] = q
    N[o + 4 : o + 8] = x_hat
    N[o + 8 : o + 12] = xd_hat
    F_prev = S[o + 16 : o + 20]
    f_prev = S[o + 24 : o + 28]
    fd_prev = S[o + 28 : o + 32]
    # --- position law (eqs. 2-5) ----------------------------------------------------
    x_d = ref_vec[0:4]
    xd_d = ref_vec[4:8]
    if is_arm and (mode == 1 or mode == 2):
        s, _w = position.sliding_surface(x_hat, xd_hat, x_d, xd_d, k[0:4])
        gv = position.rbf_vector(x_hat, centres, k[34])
        if mode == 1:
            F = position.desired_task_force(x_hat, xd_hat, x_d, xd_d, gv, a_hat,
                                            k[4:8], k[8:12])
            if adapt_now and k[26] > 0.5:
                N[a0 : a0 + 360] = position.adapt_weights(a_hat, gv, s, k[12:15], k[15],
                                                          k[16:19], dt)
        else:  # zero force: carry the device's own weight only (transparent to the patient)
            Ya = position.model_force(gv, a_device)
            for j in range(3):
                F[j] = Ya[j]
        # slew limit on assistance (the supervisor's rate rule is the safety net)
        step_max = k[29] * dt
        for j in range(4):
            dF = F[j] - F_prev[j]
            if dF > step_max:
                F[j] = F_prev[j] + step_max
            elif dF < -step_max:
                F[j] = F_prev[j] - step_max
    dF = (F - F_prev) / dt
    N[o + 12 : o + 16] = s
    N[o + 16 : o + 20] = F
    N[o + 20 : o + 24] = dF
    # --- cylinder forces (eq. 11) -----------------------------------------------------
    if is_arm:
        if mode == 1 or mode == 2:
            f_d = kinematics.cylinder_forces(J_e, J_c, F)
    elif mode == 3:
        f_d[0] = ref_vec[12]
    # rate of f_d: analytic on the bench, filtered difference on the arm
    if is_arm:
        beta = 1.0 - math.exp(-2.0 * math.pi * k[30] * dt)
        for c in range(4):
            raw = (f_d[c] - f_prev[c]) / dt
            fd[c] = fd_prev[c] + beta * (raw - fd_prev[c])
    else:
        fd[0] = ref_vec[13]
    N[o + 24 : o + 28] = f_d
    N[o + 28 : o + 32] = fd
    # --- volumes (eq. 15) and the pressures the force law sees ----------------------
    n = n_cyl
    aA = cyl[0]
    aB = cyl[1]
    if is_arm:
        ld = kinematics.cylinder_rates(J_e, J_c, xd_hat)
        lc = ln
    else:
        ld, lc = ld[:n], lc[:n]
        lc[:] = cyl[2] + k[37]  # the bench's rod is held
    VA, VB, VdA, VdB = force.chamber_volumes(lc, ld, cyl[2], cyl[3], aA, aB, cyl[4], cyl[5])
    # low-passed, with the piston's compression predicted (p_filter_hz; 0 = raw readings)
    p_pa = force.pressure_prefilter(S[o + 52 : o + 52 + n_ch], p_pa[:n_ch], VA, VB, VdA,
                                    VdB, k[38], k[41], dt)
    N[o + 52 : o + 52 + n_ch] = p_pa
    # --- chamber forces (eq. 13 / 26), measured forces --------------------------------
    if mode == 0:
        N[o + 44 : o + 52] = 0.0
        N[o + 60 : o + 68] = 0.0
        for c in range(n_cyl):
            N[o + 32 + c] = p_pa[2 * c] * cyl[0, c] - p_pa[2 * c + 1] * cyl[1, c] - (
                k[35] * (cyl[0, c] - cyl[1, c]))
        return N, u[:n_ch]
    f_atm = k[35] * (aA - aB)  # atmosphere on the exposed rod (eq. 12)
    # f_0: the least chamber force, a pressure margin above atmosphere on the rod side
    # (eq. 13; ControllerGains.p_0_margin_pa); the cap side's least force is f_0 + f_atm.
    f_0 = (k[35] + k[23]) * aB
    if k[25] > 0.5:
        fA_d, fB_d, fdA_d, fdB_d = chambers.desired_chamber_forces(f_d[:n], fd[:n], f_0,
                                                                   f_atm, k[24])
    else:
        fA_d, fB_d, fdA_d, fdB_d = chambers.desired_chamber_forces_unsmoothed(
            f_d[:n], fd[:n], f_0, f_atm)
    fA, fB = force.chamber_forces_from_pressure(p_pa[: 2 * n], aA, aB)
    if k[42] > 0.0:
        fA_d, fB_d = chambers.hand_over_pinned_exhaust(fA, fB, fA_d, fB_d,
                                                       S[o + 60 : o + 60 + n_ch], k[42],
                                                       k[43], aB)
    # J_c J_e^-1 s of eq. (17); the bench has no position loop
    coupling = kinematics.cylinder_rates(J_e, J_c, s) if is_arm else coupling[:n]
    lA = S[l0 : l0 + 2 * n : 2]
    lB = S[l0 + 1 : l0 + 2 * n : 2]
    Psi, Omega, Phi_l = Psi[:n], Omega[:n], Phi_l[:n]
    Psi[:] = k[19]
    Omega[:] = k[20]
    Phi_l[:] = k[21]
    mA, mB = force.mass_flows(fA, fB, fA_d, fB_d, fdA_d, fdB_d, VA, VB, VdA, VdB, aA, aB,
                              lA, lB, coupling, Psi, Omega, k[38], k[39], k[40])
    if k[27] > 0.5:
        ftA, ftB = force.force_errors(fA, fB, fA_d, fB_d)
        lA, lB = force.leak_update(lA, lB, ftA, ftB, VA, VB, aA, aB, Phi_l, Omega, k[38],
                                   k[39], k[40], -k[22], k[22], dt)
    for c in range(n):
        N[o + 32 + c] = fA[c] - fB[c] - f_atm[c]
        N[o + 36 + c] = fA_d[c]
        N[o + 40 + c] = fB_d[c]
        N[l0 + 2 * c] = lA[c]
        N[l0 + 2 * c + 1] = lB[c]
        mdot[2 * c] = mA[c]
        mdot[2 * c + 1] = mB[c]
    N[o + 44 : o + 52] = mdot
    # --- valve maps (eqs. 20, 24) -----------------------------------------------------
    u_ch = valve.spool_voltages(mdot[:n_ch], p_pa[:n_ch], p_supply_pa, vmap)
    for i in range(n_ch):
        N[o + 60 + i] = -1.0 if u_ch[i] <= vmap[2] else (1.0 if u_ch[i] >= vmap[3] else 0.0)
    return N, u_ch


# ---------------------------------------------------------------------------- Python API
def restart_estimator(
    state: ControllerState, params: ControllerParams, reading: Reading
) -> ControllerState:
    """A state whose estimator starts again at ``reading``, keeping what was learned.

    After a fault the estimate may hold NaN (a NaN sensor) or a jump (a stuck sensor
    let go); the weights and leakage estimates are kept where finite.
    """
    fresh = initial_state(params, reading)
    S = fresh.vec.copy()
    for name in ("a_hat", "leak_hat"):
        a, b = _OFF[name]
        old = state.vec[a:b]
        S[a:b] = np.where(np.isfinite(old), old, S[a:b])
    return ControllerState(S)


def _measured_pose(params: ControllerParams, reading: Reading) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles and task pose from a reading's potentiometers, as the kernel finds them."""
    pots = params.k_vec[44:52]
    q = (np.asarray(reading.pot_v) - pots[:4]) / pots[4:]
    return q, kinematics.forward_kinematics(q, params.g_packed)


def _set_position(S: np.ndarray, params: ControllerParams, q: np.ndarray,
                  x_m: np.ndarray) -> None:
    """Put every position the estimators hold at the measured ``x_m`` (in place)."""
    a, _ = _OFF["r_hat"]
    S[a + 1 : a + 12 : 3] = x_m
    a, b = _OFF["bw"]
    S[a:b] = estimator.butterworth_init(x_m, params.bw_b, params.bw_a).ravel()
    for name, val in (("x_prev", x_m), ("q", q), ("x_hat", x_m)):
        a, b = _OFF[name]
        S[a:b] = val


def initial_state(params: ControllerParams, reading: Reading | None = None) -> ControllerState:
    """A fresh state at rest where the first reading says the arm is, from the prior."""
    S = np.zeros(STATE_SIZE)
    a, b = _OFF["a_hat"]
    bound = np.repeat(params.gains.a_max_n, N_RBF)
    S[a:b] = np.clip(params.a_hat_prior, -bound, bound)
    if reading is not None and params.kind == "arm":
        q, x_m = _measured_pose(params, reading)
        a_m = _accel_task_v(np.asarray(reading.accel_v, dtype=float), x_m[3], geo.ACCEL_V0)
        a, b = _OFF["r_hat"]
        S[a:b] = estimator.observer_init(x_m, a_m).ravel()
        _set_position(S, params, q, x_m)
    return ControllerState(S)


def resync_position(
    state: ControllerState, params: ControllerParams, reading: Reading
) -> ControllerState:
    """A state whose estimated positions jump to where ``reading`` says the arm is.

    For a loop that lost the CPU for many periods while the arm moved: the estimator
    (eq. 8), discretized for one period, would read the whole stall's travel as one
    period's and its velocity would spike. Only the positions move; the velocity, the
    accelerometer offsets (delta), the assistance and everything learned are kept.
    """
    S = state.vec.copy()
    if params.kind == "arm":
        _set_position(S, params, *_measured_pose(params, reading))
    return ControllerState(S)


def step(
    reading: Reading,
    reference: Reference,
    state: ControllerState,
    params: ControllerParams,
    dt: float,
) -> tuple[np.ndarray, ControllerState]:
    """Figure 2, one tick: the valve voltages and the new state.

    Parameters
    ----------
    reading
        The rig's sensors this tick.
    reference
        The task's reference (mode, desired trajectory or cylinder force).
    state
        The state after the previous tick (not changed).
    params
        Controller parameters.
    dt
        Loop period, s.

    Returns
    -------
    u_spool_v, state
        One voltage per chamber (0-10 V) and the new state. In ``RefMode.OBSERVE`` only
        the estimator runs and the voltages are zeros (the caller sends the safe state).
    """
    ref_vec = np.empty(14)
    ref_vec[0:4] = reference.x_d
    ref_vec[4:8] = reference.xd_d
    ref_vec[8:12] = reference.xdd_d
    ref_vec[12] = reference.f_d_n
    ref_vec[13] = reference.fd_d_n_s
    N, u = _kernel(
        state.vec, reading.pot_v, reading.accel_v, reading.p_chamber_pa,
        float(reading.p_supply_pa), ref_vec, int(reference.mode), reference.adapt,
        params.P, dt,
    )
    return u, ControllerState(N)


# ---------------------------------------------------------------------------- learned state
def export_learned(state: ControllerState | None, params: ControllerParams) -> dict[str, Any]:
    """The learned state as a plain, versioned structure (JSON-ready)."""
    if state is None:
        state = ControllerState(np.zeros(STATE_SIZE))
    return {
        "version": LEARNED_VERSION,
        "a_hat": state.a_hat.tolist(),
        "leak_hat_kg_s": state.leak_hat.tolist(),
        "delta_v": state.r_hat[:, 0].tolist(),
        "grid": {
            "centre_m": list(map(float, geo.RBF_GRID_CENTRE_M)),
            "spacing_m": geo.RBF_SPACING_M,
            "shape": list(geo.RBF_GRID_SHAPE),
            "sigma_m": geo.RBF_SIGMA_M,
        },
    }


def check_learned(data: Mapping[str, Any]) -> None:
    """Refuse a learned structure of another version or with wrong sizes."""
    if not isinstance(data, Mapping):
        raise ValueError("learned state must be a mapping")
    if data.get("version") != LEARNED_VERSION:
        raise ValueError(
            f"learned state version {data.get('version')!r} is not {LEARNED_VERSION}"
        )
    for key, n in (("a_hat", N_A), ("leak_hat_kg_s", 8), ("delta_v", 4)):
        v = np.asarray(data.get(key, []), dtype=float)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ValueError(f"learned state {key!r} must be {n} finite numbers")


def import_learned(
    state: ControllerState | None, params: ControllerParams, data: Mapping[str, Any]
) -> ControllerState:
    """A state that starts from ``data`` (a_hat, leakage, accelerometer offsets)."""
    check_learned(data)
    S = (state.vec if state is not None else np.zeros(STATE_SIZE)).copy()
    a, b = _OFF["a_hat"]
    bound = np.repeat(params.gains.a_max_n, N_RBF)
    S[a:b] = np.clip(np.asarray(data["a_hat"], dtype=float), -bound, bound)
    a, b = _OFF["leak_hat"]
    S[a:b] = np.asarray(data["leak_hat_kg_s"], dtype=float)
    a, _ = _OFF["r_hat"]
    S[a : a + 12 : 3] = np.asarray(data["delta_v"], dtype=float)
    return ControllerState(S)


def bench_cases() -> list[tuple[str, Callable[[], object]]]:
    """One whole controller step on the arm, tracking, for ``pneuwrex bench``."""
    params = ControllerParams.build("arm")
    q = np.asarray(geo.Q_WORK, dtype=float)
    reading = Reading(
        seq=1, t_s=0.0, pot_v=geo.POT_V0 + geo.POT_V_PER_RAD * q,
        accel_v=np.array([1.5, 1.5, 1.674, 1.5]), p_chamber_pa=np.full(8, 2.0e5),
        p_supply_pa=phys.P_SUPPLY_PA,
    )
    state = initial_state(params, reading)
    ref = Reference(RefMode.POSITION, state.x_hat + 0.01, np.full(4, 0.05), np.zeros(4))
    return [("controller.step (arm, position)", lambda: step(reading, ref, state, params, 1e-3))]
