"""Geometry of Pneu-WREX: Appendix B's points and axes, cylinders, sensors, RBF grid.

Appendix B prints its home-position points in inches as functions of two patient
parameters, ``ua`` (upper-arm length) and ``v`` (offset between the upper shoulder joint
and the shoulder, Fig. 16). This module is the only place where inches appear: the
points are read in as printed and converted to metres at once. The frame is the task
frame of ``docs/architecture.md``: origin at the centre of the impaired shoulder, x to
the patient's right, y forward, z up.

How the points are joined into bodies and how the passive joints follow the actuated
ones is the kinematics' business (:mod:`control.laws.kinematics`, ``docs/kinematics.md``).
The packed layout of :meth:`ArmGeometry.packed` (rows of a ``(21, 3)`` float64 array)
is::

    0..5    q1, q2, q3, q4, q5, q5b    points on the joint axes, m
    6..11   w1, w2, w3, w4, w5, w5b    unit axis directions (eq. 32)
    12..15  qc1b .. qc4b               cylinder base points, m
    16..19  qc1r .. qc4r               cylinder rod points, m
    20      hand                       hand: q_arm - q5 at home (rides on the forearm), m
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from control.params.physical import IN_TO_M

__all__ = [
    "ACCEL_ALPHA_M_S2_PER_V",
    "ACCEL_BASELINE_M",
    "ACCEL_V0",
    "ADC_BITS",
    "ADC_LSB_V",
    "ADC_MAX_V",
    "ADC_MIN_V",
    "BENCH_CYLINDER",
    "BENCH_ROD_EXTENSION_M",
    "COND_JC_MAX",
    "COND_JE_MAX",
    "CYLINDERS",
    "DEFAULT_ARM",
    "FITTING_DEAD_VOLUME_M3",
    "G_ROW",
    "HAND_IN",
    "JOINT_MAX_RAD",
    "JOINT_MIN_RAD",
    "POT_V0",
    "POT_V_PER_RAD",
    "Q_WORK",
    "RBF_GRID_CENTRE_M",
    "RBF_GRID_SHAPE",
    "RBF_REACHABLE_FRACTION",
    "RBF_SIGMA_M",
    "RBF_SPACING_M",
    "SIZING_FOREARM_KG",
    "SIZING_HAND_KG",
    "SIZING_HAND_LOAD_N",
    "SIZING_UPPER_ARM_KG",
    "THETA_Z_WORK_RAD",
    "TUBE_BORE_M",
    "TUBE_LENGTH_M",
    "TUBE_VOLUME_M3",
    "UA_DEFAULT_M",
    "V_DEAD_M3",
    "V_DEFAULT_M",
    "ArmGeometry",
    "CylinderSpec",
    "appendix_b_points_in",
    "arm_geometry",
    "pack_cylinders",
]

# --------------------------------------------------------------------------------------
# Appendix B, as printed (inches)
# --------------------------------------------------------------------------------------

#: Default upper-arm length ua, m (11 in: an adult upper arm, shoulder to elbow; brief).
UA_DEFAULT_M = 11.0 * IN_TO_M
#: Default shoulder offset v, m (6 in, brief).
V_DEFAULT_M = 6.0 * IN_TO_M

#: Hand offset from q5, inches, in the home frame: q_arm = q5 + hand (eq. 30). Appendix B
#: leaves ``hand`` to the patient. Our choice puts the grip 12.55 in (31.9 cm, an adult
#: elbow-to-grip length) above the elbow axis q4 at home, 4 in to its +x side; the
#: elbow is bent 90 deg in the home pose: -1.55 in along y brings it back over q4,
#: +15.925 in along z climbs 3.375 in from q5 up to q4's height and 12.55 in beyond. Why 90 deg: the
#: printed cylinder-4 lever (qc4r) gives its peak moment arm at theta_4 = -0.41 and none
#: at +1.45 and -1.75 rad, so with the elbow at 90 deg at home the cylinder covers human
#: elbow flexion from about 0 to 170 deg with its best leverage near 67 deg, while a
#: straight-arm home would lose all leverage at 83 deg of flexion. x = 0 keeps the grip
#: in line with q5 (and, at home, with the shoulder).
HAND_IN = (0.0, -1.55, 15.925)

#: Names of the rows of :meth:`ArmGeometry.packed`, in order.
G_ROW = {
    "q1": 0, "q2": 1, "q3": 2, "q4": 3, "q5": 4, "q5b": 5,
    "w1": 6, "w2": 7, "w3": 8, "w4": 9, "w5": 10, "w5b": 11,
    "qc1b": 12, "qc2b": 13, "qc3b": 14, "qc4b": 15,
    "qc1r": 16, "qc2r": 17, "qc3r": 18, "qc4r": 19,
    "hand": 20,
}  # fmt: skip


def appendix_b_points_in(ua_in: float = 11.0, v_in: float = 6.0) -> dict[str, np.ndarray]:
    """Appendix B's home-position points (eq. 30) in inches, exactly as printed.

    Parameters
    ----------
    ua_in
        Upper-arm length ua, in.
    v_in
        Offset v between the upper shoulder joint and the shoulder, in.

    Returns
    -------
    dict
        ``q1 .. q5, q5b`` (points on the joint axes), ``qc1b .. qc4b`` (cylinder base
        points), ``qc1r .. qc4r`` (cylinder rod points), each a ``(3,)`` array in inches.
    """
    ua, v = float(ua_in), float(v_in)
    # Columns of the three printed matrices of eq. (30): rows are x, y, z.
    pts = {
        "q1": (0.0, 0.0, 0.0),
        "q2": (-3.91, 0.0, 0.0),
        "q3": (-3.91, 1.4, -v - 3.0),
        "q4": (-3.91, 1.4 + ua, -v - 3.0),
        "q5": (0.09, 2.95 + ua, -v - 6.375),
        "q5b": (-0.016, 1.25 + ua, -v - 6.375),
        "qc1b": (-2.125, -12.9, 0.0),
        "qc2b": (-5.351, -20.75, 0.0),
        "qc3b": (-6.474, 1.4, -v - 1.5),
        "qc4b": (-6.574, -6.8, -v - 8.2),
        "qc1r": (-2.15, 0.0, 0.0),
        "qc2r": (-5.377, 1.467, 0.0),
        "qc3r": (-6.474, 12.051, -v - 3.0),
        "qc4r": (-6.29, 3.454 + ua, -v - 7.692),
    }
    return {k: np.array(p, dtype=np.float64) for k, p in pts.items()}


#: Axes of rotation, eq. (32): omega_1, omega_2 vertical; omega_3, omega_4 along x;
#: omega_5, omega_5b vertical.
_AXES = (
    (0.0, 0.0, 1.0),
    (0.0, 0.0, 1.0),
    (1.0, 0.0, 0.0),
    (1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, 0.0, 1.0),
)


@dataclass(frozen=True, eq=False)
class ArmGeometry:
    """Appendix B's home configuration for one patient, in metres.

    Attributes
    ----------
    ua_m, v_m
        Patient parameters: upper-arm length and shoulder offset, m.
    q
        Points on the joint axes ``q1, q2, q3, q4, q5, q5b``, shape ``(6, 3)``, m.
    w
        Unit axis directions ``omega_1 .. omega_5b`` (eq. 32), shape ``(6, 3)``.
    qc_b
        Cylinder base points ``qc1b .. qc4b``, shape ``(4, 3)``, m.
    qc_r
        Cylinder rod points ``qc1r .. qc4r``, shape ``(4, 3)``, m.
    hand_m
        Hand offset q_arm - q5 at home (fixed to the forearm bar), shape ``(3,)``, m
        (eq. 30: q_arm = q5 + hand at home).
    """

    ua_m: float
    v_m: float
    q: np.ndarray
    w: np.ndarray
    qc_b: np.ndarray
    qc_r: np.ndarray
    hand_m: np.ndarray
    _packed: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        packed = np.empty((21, 3), dtype=np.float64)
        packed[0:6] = self.q
        packed[6:12] = self.w
        packed[12:16] = self.qc_b
        packed[16:20] = self.qc_r
        packed[20] = self.hand_m
        packed.setflags(write=False)
        object.__setattr__(self, "_packed", packed)

    @property
    def q_arm_m(self) -> np.ndarray:
        """Hand point at home, q5 + hand (eq. 30), m."""
        return self.q[4] + self.hand_m

    def packed(self) -> np.ndarray:
        """The geometry as one C-contiguous float64 ``(21, 3)`` array for numba.

        The row layout is in the module docstring (and :data:`G_ROW`). The array is
        read-only; pass a copy if a caller needs to change it.
        """
        return self._packed


def arm_geometry(
    ua_m: float = UA_DEFAULT_M,
    v_m: float = V_DEFAULT_M,
    hand_m: np.ndarray | tuple[float, float, float] | None = None,
) -> ArmGeometry:
    """Build the Appendix B geometry for one patient.

    Parameters
    ----------
    ua_m
        Upper-arm length ua, m (default 11 in).
    v_m
        Shoulder offset v, m (default 6 in).
    hand_m
        Hand offset q_arm - q5 at home, m (default :data:`HAND_IN`).

    Returns
    -------
    ArmGeometry
    """
    pts = appendix_b_points_in(ua_m / IN_TO_M, v_m / IN_TO_M)
    q = np.array([pts[k] for k in ("q1", "q2", "q3", "q4", "q5", "q5b")]) * IN_TO_M
    qc_b = np.array([pts[f"qc{k}b"] for k in range(1, 5)]) * IN_TO_M
    qc_r = np.array([pts[f"qc{k}r"] for k in range(1, 5)]) * IN_TO_M
    hand = np.asarray(HAND_IN, dtype=np.float64) * IN_TO_M if hand_m is None else hand_m
    return ArmGeometry(
        ua_m=float(ua_m),
        v_m=float(v_m),
        q=q,
        w=np.array(_AXES, dtype=np.float64),
        qc_b=qc_b,
        qc_r=qc_r,
        hand_m=np.array(hand, dtype=np.float64).reshape(3),
    )


#: The default patient (ua = 11 in, v = 6 in, hand = HAND_IN).
DEFAULT_ARM = arm_geometry()

# --------------------------------------------------------------------------------------
# Cylinders
# --------------------------------------------------------------------------------------

#: Dead volume of the fittings at each chamber, m^3 (5 cm^3, brief).
FITTING_DEAD_VOLUME_M3 = 5.0e-6
#: Length of the tube from a valve to its chamber, m (the valves sit far from the
#: cylinders on Pneu-WREX: physics notes, "Tubing"; value the controller believes).
TUBE_LENGTH_M = 1.5
#: Inner bore of that tube, m (4 mm, physics notes).
TUBE_BORE_M = 0.004
#: Volume of one tube, m^3 (pi/4 * 4 mm^2 * 1.5 m = 18.85 cm^3).
TUBE_VOLUME_M3 = math.pi / 4.0 * TUBE_BORE_M**2 * TUBE_LENGTH_M
#: Dead volume per chamber of an arm cylinder, fittings plus tube, m^3 (23.85 cm^3).
V_DEAD_M3 = FITTING_DEAD_VOLUME_M3 + TUBE_VOLUME_M3


@dataclass(frozen=True)
class CylinderSpec:
    """One double-acting cylinder as the controller believes it.

    The cylinder length ``l`` is the distance between its two pivots (base point and rod
    point); a positive force extends the rod. Chamber A (cap side) grows as ``l`` grows.

    Attributes
    ----------
    name
        Free text.
    bore_m
        Piston diameter, m.
    rod_m
        Rod diameter, m.
    stroke_m
        Stroke, m.
    l_retracted_m
        Pivot-to-pivot length when fully retracted, m.
    v_dead_a_m3, v_dead_b_m3
        Dead volume of the cap (A) and rod (B) chamber including fittings and tubing, m^3.
    """

    name: str
    bore_m: float
    rod_m: float
    stroke_m: float
    l_retracted_m: float
    v_dead_a_m3: float = V_DEAD_M3
    v_dead_b_m3: float = V_DEAD_M3

    @property
    def area_a_m2(self) -> float:
        """Piston area on the cap side, A_A, m^2."""
        return math.pi / 4.0 * self.bore_m**2

    @property
    def area_rod_m2(self) -> float:
        """Rod cross-section, m^2 (atmosphere pushes on it: f_atm of eq. 12)."""
        return math.pi / 4.0 * self.rod_m**2

    @property
    def area_b_m2(self) -> float:
        """Annulus area on the rod side, A_B, m^2."""
        return self.area_a_m2 - self.area_rod_m2

    @property
    def l_extended_m(self) -> float:
        """Pivot-to-pivot length when fully extended, m."""
        return self.l_retracted_m + self.stroke_m

    def chamber_volumes_m3(self, l_m: float) -> tuple[float, float]:
        """Chamber volumes (V_A, V_B) at pivot length ``l_m``, m^3 (not clipped)."""
        s = l_m - self.l_retracted_m  # piston travel from the retracted end
        return (
            self.v_dead_a_m3 + self.area_a_m2 * s,
            self.v_dead_b_m3 + self.area_b_m2 * (self.stroke_m - s),
        )


def pack_cylinders(specs: tuple[CylinderSpec, ...]) -> np.ndarray:
    """Cylinder specs as a float64 ``(n, 6)`` array for numba.

    Columns: ``area_a_m2, area_b_m2, l_retracted_m, stroke_m, v_dead_a_m3, v_dead_b_m3``.
    """
    return np.array(
        [
            (c.area_a_m2, c.area_b_m2, c.l_retracted_m, c.stroke_m, c.v_dead_a_m3,
             c.v_dead_b_m3)
            for c in specs
        ],
        dtype=np.float64,
    )  # fmt: skip


# Sizing assumptions behind CYLINDERS (docs/kinematics.md, "Cylinders"): orthosis links
# of a few kg and a 40 N human arm carried at the hand (brief). The simulated rig keeps
# its own true masses; these only size the cylinders.
#: Upper-arm link of the orthosis (bars, cylinder 3's rod end), kg, at mid upper arm.
SIZING_UPPER_ARM_KG = 1.5
#: Forearm link of the orthosis, kg, at mid forearm (elbow to q5).
SIZING_FOREARM_KG = 1.0
#: Hand body (cuff, grip, accelerometers), kg, at the hand point.
SIZING_HAND_KG = 0.5
#: Weight of the patient's arm carried at the hand, N (brief).
SIZING_HAND_LOAD_N = 40.0

#: The four arm cylinders, index k drives joint k (docs/kinematics.md, "Cylinders").
#: Lengths: l_k depends on theta_k alone (each cylinder spans one joint), and over the
#: joint limits ``python -m control.laws.kinematics`` gives l_1 in [0.2856, 0.3710],
#: l_2 in [0.4887, 0.5540], l_3 in [0.2446, 0.3033], l_4 in [0.3901, 0.6214] m; each
#: stroke is the next catalogue stroke above that range plus 2 x 5 mm, centred on it
#: (>= 7 mm margin at both ends). Bores: cylinders 3 and 4 carry the sizing load
#: (SIZING_*); the report shows at most about 300 kPa gauge for 3 (63 mm bore) and
#: 220 kPa for 4 (40 mm) over the reachable grid. Cylinders 1 and 2 turn vertical axes
#: and carry no weight; 32 mm bores give about 240 N at 350 kPa (rod side), some
#: 70-120 N along x and y at the hand at Q_WORK. Rods: ISO 15552 / ISO 6432 pairings
#: (12, 16, 20 mm).
CYLINDERS: tuple[CylinderSpec, ...] = (
    CylinderSpec("cyl1 (axis 1)", bore_m=0.032, rod_m=0.012, stroke_m=0.100,
                 l_retracted_m=0.278),
    CylinderSpec("cyl2 (axis 2)", bore_m=0.032, rod_m=0.012, stroke_m=0.080,
                 l_retracted_m=0.481),
    CylinderSpec("cyl3 (axis 3, upper arm)", bore_m=0.063, rod_m=0.020, stroke_m=0.080,
                 l_retracted_m=0.234),
    CylinderSpec("cyl4 (axis 4, elbow)", bore_m=0.040, rod_m=0.016, stroke_m=0.250,
                 l_retracted_m=0.381),
)  # fmt: skip

#: Rod extension from the retracted end at which the bench cylinder's rod is held, m
#: (mid stroke: our choice; the paper gives only the resulting volumes).
BENCH_ROD_EXTENSION_M = 0.0381
_BENCH_BORE_M = 0.0508  # 2 in, paper section 4.2
_BENCH_ROD_M = 0.015875  # 5/8 in: the usual rod of a 2 in bore NFPA cylinder (our choice)
_BENCH_STROKE_M = 0.0762  # 3 in, paper section 4.2
_BENCH_A_M2 = math.pi / 4.0 * _BENCH_BORE_M**2
_BENCH_B_M2 = _BENCH_A_M2 - math.pi / 4.0 * _BENCH_ROD_M**2
#: The paper's bench cylinder (section 4.2): 5.08 cm bore, 7.62 cm stroke, rod held so
#: the chambers hold 157 cm^3 (cap side) and 182 cm^3 (rod side). Dead volumes are
#: chosen so those volumes come out at BENCH_ROD_EXTENSION_M (79.8 and 112.3 cm^3: the
#: bench's fittings and tubing). Pivot length is irrelevant on the bench (rod held):
#: 0.20 m is nominal.
BENCH_CYLINDER = CylinderSpec(
    "bench (5.08 cm bore, 7.62 cm stroke)",
    bore_m=_BENCH_BORE_M,
    rod_m=_BENCH_ROD_M,
    stroke_m=_BENCH_STROKE_M,
    l_retracted_m=0.20,
    v_dead_a_m3=157e-6 - _BENCH_A_M2 * BENCH_ROD_EXTENSION_M,
    v_dead_b_m3=182e-6 - _BENCH_B_M2 * (_BENCH_STROKE_M - BENCH_ROD_EXTENSION_M),
)

# --------------------------------------------------------------------------------------
# Sensor calibration the controller believes (docs/architecture.md, "Sensor channels")
# --------------------------------------------------------------------------------------

#: Potentiometer voltage at q_j = 0, V (mid range of 0-10 V).
POT_V0 = 5.0
#: Potentiometer gain, V/rad: 10 V over a 300 degree single-turn potentiometer.
POT_V_PER_RAD = 10.0 / math.radians(300.0)
#: ADC resolution, bits, over ADC_MIN_V..ADC_MAX_V (brief).
ADC_BITS = 16
ADC_MIN_V = 0.0
ADC_MAX_V = 10.0
#: One ADC step, V (10 V / 2^16 = 153 uV, 80 urad of joint angle).
ADC_LSB_V = (ADC_MAX_V - ADC_MIN_V) / 2**ADC_BITS
#: Accelerometer output at zero acceleration, V (ADXL320 at 3 V supply: half supply).
ACCEL_V0 = 1.5
#: Accelerometer sensitivity alpha, m/s^2 per V: ADXL320 at 3 V gives 174 mV/g.
ACCEL_ALPHA_M_S2_PER_V = 9.80665 / 0.174
#: Distance of accelerometer channel 3 from the hand point along the end effector's own
#: y axis, towards the elbow, m (docs/architecture.md).
ACCEL_BASELINE_M = 0.10

# --------------------------------------------------------------------------------------
# Workspace: RBF grid (Appendix A), working posture, joint limits
# --------------------------------------------------------------------------------------

#: Number of RBF centres along x (left to right), y (in and out), z (down to up),
#: Appendix A.
RBF_GRID_SHAPE = (8, 5, 3)
#: Spacing of the centres, m (Appendix A: 10 cm).
RBF_SPACING_M = 0.10
#: Width sigma of each Gaussian, m (Appendix A: 7.62 cm).
RBF_SIGMA_M = 0.0762
#: Centre of the grid in the shoulder (task) frame, m. Chosen by a search over centres
#: on a 10 cm lattice (docs/kinematics.md, "Workspace"): it maximises the fraction of
#: the 120 centres that ``reach_posture`` reaches within the joint limits with both
#: condition numbers under their bounds. 30 cm to the orthosis side (-x), 25 cm forward,
#: at shoulder height; the whole 70 x 40 x 20 cm grid cannot be reached (see
#: RBF_REACHABLE_FRACTION).
RBF_GRID_CENTRE_M = np.array([-0.30, 0.25, 0.0])
#: Fraction of the RBF centres reachable with cond(J_e) <= COND_JE_MAX and
#: cond(J_c) <= COND_JC_MAX inside the joint limits, as measured by
#: ``python -m control.laws.kinematics`` (89 of 120 = 0.742); the tests check at least
#: this much.
RBF_REACHABLE_FRACTION = 0.74
#: theta_z at the working posture, rad (60 deg: the arm plane points at the grid centre,
#: which lies 50 deg to the -x side of straight ahead, plus link 1's offset).
THETA_Z_WORK_RAD = 1.05
#: Nominal working posture, rad: the solution of ``inverse_kinematics`` for
#: [RBF_GRID_CENTRE_M, THETA_Z_WORK_RAD] (upper arm 19 deg below horizontal, elbow bent
#: 110 deg with the HAND_IN reading; the tests check it maps to the grid centre).
Q_WORK = np.array(
    [-0.17121481433046395, 1.221214814330464, -0.32815660528996526, 0.35557182009493304]
)
#: Joint limits, rad, set by the cylinder strokes (CYLINDERS) and chosen to keep every
#: moment arm useful and the arm off its singularities (docs/kinematics.md):
#: theta_1 in +/-0.9 (cylinder 1 keeps >= 56 % of its peak moment arm);
#: theta_2 in [0.25, 1.6] (J_e is singular at theta_2 = 0, the home pose; cylinder 2's
#: moment arm peaks at 0.82 and keeps >= 68 %); theta_3 in [-1.0, 0.8] (upper arm from
#: 57 deg below to 46 deg above horizontal; cylinder 3 keeps >= 48 %);
#: theta_4 in [-1.3, 0.9] (elbow flexion 16 to 142 deg with HAND_IN; the straight arm
#: at theta_4 = -pi/2 is singular; cylinder 4 keeps >= 40 %).
JOINT_MIN_RAD = np.array([-0.9, 0.25, -1.0, -1.3])
JOINT_MAX_RAD = np.array([0.9, 1.6, 0.8, 0.9])
#: Condition-number bounds over the RBF grid that the tests check.
COND_JE_MAX = 60.0
COND_JC_MAX = 4.0


