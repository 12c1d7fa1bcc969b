"""Every parameter of the simulated plant, with its unit and its source, in one place.

The plant's truth lives here; the controller's beliefs live in ``control.params``. The two
agree on nominal values but the plant may differ (valve-to-valve leakage, sensor offsets,
scale errors), which is what the controller's estimators are there to absorb.

Each field carries ``metadata`` with its unit, its source (``physics.md``, ``paper`` or
``assumed (?)``) and its admissible range; :func:`parameter_table` renders them for the
docs and :meth:`SimConfig.from_overrides` validates against them.

Examples
--------
>>> cfg = SimConfig.from_overrides({"rig": {"supply_kpa": 600, "tube_length_m": 3}})
>>> cfg.rig.supply_kpa
600.0
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from control.params import geometry as _geo
from control.params.physical import G_M_S2, K_AIR, P_ATM_PA, R_AIR_J_KG_K, T_AIR_K

__all__ = [
    "ArmConfig",
    "BenchConfig",
    "CylinderConfig",
    "GasConfig",
    "IntegrationConfig",
    "PatientConfig",
    "RigConfig",
    "SensorConfig",
    "SimConfig",
    "ValveConfig",
    "parameter_table",
]


def _p(default: Any, unit: str, source: str, lo: float | None = None, hi: float | None = None,
       choices: tuple[str, ...] | None = None, length: int | None = None, doc: str = "") -> Any:
    """A dataclass field with unit, source and admissible range in its metadata."""
    meta = {"unit": unit, "source": source, "lo": lo, "hi": hi, "choices": choices,
            "length": length, "doc": doc}
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return field(default=value, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class RigConfig:
    """What a scenario file changes about the rig."""

    supply_kpa: float = _p(690.0, "kPa gauge", "paper, section 3.4", 0.0, 1000.0,
                           doc="supply pressure")
    tube_length_m: float = _p(1.5, "m", "assumed (?): valves sit far from the cylinders "
                              "(paper, section 4.2)", 0.0, 20.0, doc="valve-to-chamber tube")
    tube_bore_m: float = _p(0.004, "m", "physics.md (4 mm bore)", 1e-4, 0.05,
                            doc="tube inner diameter")
    leak_scale: float = _p(1.0, "-", "assumed (?)", 0.0, 100.0,
                           doc="multiplies every valve's leakage")
    sensor_noise_scale: float = _p(1.0, "-", "assumed (?)", 0.0, 100.0,
                                   doc="multiplies every sensor's noise")
    accel_offset_v: float = _p(0.0, "V", "assumed (?)", -2.0, 2.0,
                               doc="common offset added to every accelerometer channel")


@dataclass(frozen=True)
class GasConfig:
    """Air and its thermodynamics."""

    R_j_kg_k: float = _p(R_AIR_J_KG_K, "J/(kg K)", "control.params.physical", 1.0, 1e4)
    T_k: float = _p(T_AIR_K, "K", "control.params.physical", 100.0, 500.0,
                    doc="air temperature everywhere (no thermal model)")
    p_atm_pa: float = _p(P_ATM_PA, "Pa abs", "control.params.physical", 1e4, 2e5)
    k_fill: float = _p(K_AIR, "-", "physics.md (adiabatic filling)", 1.0, 1.67)
    k_exhaust: float = _p(1.0, "-", "physics.md (exhaust closer to isothermal)", 1.0, 1.67)
    k_compress: float = _p(1.2, "-", "physics.md (compression about 1.2)", 1.0, 1.67,
                           doc="polytropic exponent of the volume-change term")
    rho0_kg_m3: float = _p(1.185, "kg/m^3", "physics.md (ISO 6358 reference)", 0.5, 2.0)
    T0_k: float = _p(293.15, "K", "physics.md (ISO 6358 reference)", 200.0, 400.0)
    c_sound_m_s: float = _p(343.0, "m/s", "physics.md", 100.0, 1000.0)
    p_min_pa: float = _p(1000.0, "Pa abs", "assumed (?): numerical floor", 1.0, 5e4,
                         doc="pressures are clamped above this")


@dataclass(frozen=True)
class ValveConfig:
    """Festo MPYE-5-1/8-LF-010-B servovalve as an ISO 6358 restriction per path."""

    C_m3_s_pa: float = _p(1.45e-8, "m^3/(s Pa)", "physics.md (1.2-1.5 dm^3/(s bar))",
                          1e-10, 1e-6, doc="sonic conductance at full opening")
    b: float = _p(0.30, "-", "physics.md (0.2-0.45, not published)", 0.0, 0.95,
                  doc="critical pressure ratio")
    r_laminar: float = _p(0.999, "-", "physics.md (0.995-0.999)", 0.9, 0.99999,
                          doc="pressure ratio above which the flow is linear")
    spool_hz: float = _p(100.0, "Hz", "physics.md (?)", 1.0, 1000.0)
    spool_zeta: float = _p(0.7, "-", "physics.md (?)", 0.05, 5.0)
    overlap: float = _p(0.04, "fraction of half stroke", "assumed (?): dead band 0.2 V",
                        0.0, 0.5, doc="spool overlap around 5 V")
    ramp: float = _p(0.02, "fraction of half stroke", "assumed (?)", 1e-4, 0.5,
                     doc="width of the C1 rounding at the edge of the overlap")
    leak_frac: float = _p(0.02, "fraction of C", "physics.md (1-3 % of full area)",
                          0.0, 0.5, doc="mean leakage conductance, each path")
    leak_spread: float = _p(0.3, "-", "assumed (?)", 0.0, 0.9,
                            doc="relative spread of leakage from valve to valve (seeded)")
    wear_per_hour: float = _p(0.0, "1/h", "assumed (?)", 0.0, 100.0,
                              doc="leakage grows by this fraction per hour of plant time")


@dataclass(frozen=True)
class CylinderConfig:
    """Cylinder seals and stroke ends (geometry of the arm's cylinders: control.params)."""

    coulomb_n: float = _p(1.0, "N", "physics.md (low-friction: under 1 N to a few N)",
                          0.0, 500.0)
    viscous_n_s_m: float = _p(5.0, "N s/m", "assumed (?)", 0.0, 1e4)
    v_smooth_m_s: float = _p(0.002, "m/s", "assumed (?)", 1e-6, 1.0,
                             doc="tanh width of the Coulomb term")
    dead_volume_m3: float = _p(5e-6, "m^3", "assumed (?): ports and cushions", 0.0, 1e-3,
                               doc="per chamber, besides tube volume")
    stop_k_n_m: float = _p(2e5, "N/m", "assumed (?)", 0.0, 1e8, doc="end-of-stroke stop")
    stop_c_n_s_m: float = _p(2e3, "N s/m", "assumed (?)", 0.0, 1e6)


@dataclass(frozen=True)
class BenchConfig:
    """The two benches of the paper: cylinder with rod held (4.2), valve bench (Fig. 7)."""

    bore_m: float = _p(0.0508, "m", "paper, section 4.2", 1e-3, 1.0)
    rod_m: float = _p(0.015875, "m", "assumed (?): 5/8 in rod", 0.0, 1.0)
    stroke_m: float = _p(0.0762, "m", "paper, section 4.2", 1e-3, 2.0)
    V_A_m3: float = _p(157e-6, "m^3", "paper, section 4.2", 1e-7, 1e-2, doc="cap side")
    V_B_m3: float = _p(182e-6, "m^3", "paper, section 4.2", 1e-7, 1e-2, doc="rod side")
    V_valve_bench_m3: float = _p(100e-6, "m^3", "assumed (?)", 1e-7, 1e-2,
                                 doc="chamber between the two valves")
    valve_bench_tube_m: float = _p(0.3, "m", "assumed (?)", 0.0, 20.0,
                                   doc="tube from each bench valve to the chamber")
    flow_max_slpm: float = _p(200.0, "SLPM", "physics.md (AWM720P1 0-200 SLPM)", 1.0, 1e4)
    flow_tau_s: float = _p(0.006, "s", "assumed (?): AWM720P1 response time", 0.0, 1.0)
    flow_noise_slpm: float = _p(0.4, "SLPM", "assumed (?)", 0.0, 50.0)
    load_noise_n: float = _p(0.2, "N", "assumed (?)", 0.0, 50.0)
    load_offset_n: float = _p(0.5, "N", "assumed (?): load cell zero error, 1 sigma",
                              0.0, 50.0)


@dataclass(frozen=True)
class SensorConfig:
    """Potentiometers, accelerometers and pressure transducers."""

    adc_bits: int = _p(16, "bit", "physics.md", 8, 24)
    adc_range_v: float = _p(10.0, "V", "docs/architecture.md (0-10 V)", 1.0, 100.0)
    pot_noise_lsb: float = _p(2.0, "LSB rms", "physics.md (a few LSB)", 0.0, 1000.0)
    pot_gain_error: float = _p(0.005, "-", "physics.md (0.25-1 % FS), 1 sigma", 0.0, 0.2)
    pot_offset_v: float = _p(0.005, "V", "assumed (?), 1 sigma", 0.0, 1.0)
    accel_noise_ug_rthz: float = _p(250.0, "ug/sqrt(Hz)", "physics.md (ADXL320)", 0.0, 1e5)
    accel_rc_hz: float = _p(75.0, "Hz", "physics.md (RC band limit, 50-100 Hz)", 1.0, 5e3)
    accel_scale_error: float = _p(0.02, "-", "assumed (?), 1 sigma", 0.0, 0.5)
    accel_bias_v: float = _p(0.02, "V", "assumed (?), 1 sigma per channel", 0.0, 1.0)
    accel_range_g: float = _p(5.0, "g", "physics.md (+/-5 g)", 0.5, 100.0)
    p_noise_pa: float = _p(700.0, "Pa rms", "physics.md (0.1 % FS of 700 kPa)", 0.0, 1e5)
    p_offset_pa: float = _p(1500.0, "Pa", "physics.md (0.25-1 % FS), 1 sigma", 0.0, 1e5)


@dataclass(frozen=True)
class ArmConfig:
    """Masses and joints of the orthosis (bodies of ``control.laws.kinematics``).

    Bodies, in order: link1, link2, upper_arm, forearm, hand. Masses and inertias are
    plausible values for an aluminium exoskeleton of the WREX type carrying cylinders;
    the paper gives none. Each body's inertia is isotropic (a sphere-like lump): simple,
    and its world-frame inertia does not depend on the body's rotation.
    """

    link_mass_kg: tuple[float, ...] = _p((1.0, 0.8, 1.5, 1.0, 0.5), "kg", "assumed (?): "
                                         "near control.params.geometry's sizing masses",
                                         0.0, 50.0, length=5, doc="bodies 0-4")
    link_inertia_kg_m2: tuple[float, ...] = _p((0.004, 0.003, 0.010, 0.006, 0.001),
                                               "kg m^2", "assumed (?): m L^2 / 12 of bars",
                                               0.0, 10.0, length=5,
                                               doc="about the centre of mass, isotropic")
    com_fraction: float = _p(0.5, "-", "assumed (?)", 0.0, 1.0,
                             doc="centre of mass from a body's joint toward the next one")
    joint_viscous_n_m_s: float = _p(0.05, "N m s/rad", "assumed (?)", 0.0, 100.0)
    q_min_rad: tuple[float, ...] = _p(tuple(float(v) for v in _geo.JOINT_MIN_RAD), "rad",
                                      "control.params.geometry", -6.3, 6.3, length=4)
    q_max_rad: tuple[float, ...] = _p(tuple(float(v) for v in _geo.JOINT_MAX_RAD), "rad",
                                      "control.params.geometry", -6.3, 6.3, length=4)
    stop_k_n_m_rad: float = _p(2000.0, "N m/rad", "assumed (?)", 0.0, 1e7,
                               doc="joint-limit stop stiffness")
    stop_c_n_m_s_rad: float = _p(20.0, "N m s/rad", "assumed (?)", 0.0, 1e5,
                                 doc="joint-limit stop damping (only while in the stop)")
    q0_rad: tuple[float, ...] = _p(tuple(float(v) for v in _geo.Q_WORK), "rad",
                                   "control.params.geometry (Q_WORK)", -6.3, 6.3, length=4,
                                   doc="initial pose")
    gravity_m_s2: float = _p(G_M_S2, "m/s^2", "control.params.physical", 0.0, 100.0)
    table: bool = _p(False, "-", "setup: a therapy table under the hand",
                     doc="the hand rests on a table when the robot lets go (console setup)")
    table_below_grid_m: float = _p(0.15, "m", "assumed: just below the grid's lowest layer",
                                   0.0, 2.0, doc="table surface below the RBF grid centre")
    table_k_n_m: float = _p(4000.0, "N/m", "assumed (?): a padded surface", 0.0, 1e6)
    table_c_n_s_m: float = _p(150.0, "N s/m", "assumed (?)", 0.0, 1e5)
    hand_in: tuple[float, ...] = _p(tuple(float(v) for v in _geo.HAND_IN), "in",
                                    "control.params.geometry (HAND_IN)", -50.0, 50.0,
                                    length=3, doc="hand point from q5")
    relin_rad: float = _p(0.005, "rad", "assumed (?)", 1e-5, 0.1,
                          doc="joint travel after which the dynamics are linearized anew")


@dataclass(frozen=True)
class PatientConfig:
    """The simulated patient (see :mod:`control.rig.sim.patient`)."""

    attached: bool = _p(True, "-", "scenario")
    arm_weight_n: float = _p(40.0, "N", "brief (~40 N relaxed arm at the cuff)", 0.0, 300.0)
    upper_arm_in: float = _p(11.0, "in", "paper, Appendix B (ua)", 5.0, 20.0)
    shoulder_offset_in: float = _p(6.0, "in", "paper, Appendix B (v)", 0.0, 15.0)
    impairment: str = _p("none", "-", "scenario", choices=("none", "gravity", "weak_spot"))
    strength: float = _p(1.0, "-", "scenario", 0.0, 1.0,
                         doc="1 = healthy; the deficit scales with 1 - strength")
    weak_spot_m: tuple[float, ...] = _p((0.0, 0.0, 0.0), "m", "scenario", -1.0, 1.0,
                                        length=3, doc="relative to the RBF grid centre")
    weak_spot_sigma_m: float = _p(0.08, "m", "assumed (?)", 1e-3, 1.0)
    gravity_gain_per_m: float = _p(2.5, "1/m", "assumed (?)", 0.0, 100.0,
                                   doc="growth of the 'gravity' deficit with height+reach")
    effort: str = _p("relaxed", "-", "scenario", choices=("relaxed", "reach", "oscillate"))
    reach_gain_n_m: float = _p(300.0, "N/m", "assumed (?)", 0.0, 1e5,
                               doc="stiffness of the voluntary pull toward the intent")
    reach_damping_n_s_m: float = _p(30.0, "N s/m", "assumed (?)", 0.0, 1e4)
    oscillate_amplitude_m: float = _p(0.05, "m", "paper, section 4.1 (assumed amplitude)",
                                      0.0, 0.5)
    oscillate_hz: float = _p(1.0, "Hz", "assumed (?)", 0.0, 20.0)
    tone: float = _p(0.0, "N s/m", "scenario", 0.0, 1e4, doc="velocity-dependent resistance")
    tremor: float = _p(0.0, "N", "scenario", 0.0, 100.0, doc="tremor force amplitude")
    tremor_hz: float = _p(5.0, "Hz", "assumed (?): a few Hz", 0.1, 30.0)


@dataclass(frozen=True)
class IntegrationConfig:
    """Fixed-step integration."""

    dt_sub_s: float = _p(1e-4, "s", "physics.md (50-100 us)", 1e-6, 1e-3,
                         doc="pneumatic substep")
    mech_every: int = _p(2, "substeps", "physics.md: spring 100-400 rad/s, 0.08 rad a step",
                         1, 100, doc="mechanics step = mech_every * dt_sub_s")
    max_catchup_s: float = _p(0.05, "s", "brief", 1e-3, 10.0,
                              doc="longest stretch one read() integrates")
    tick_s: float = _p(0.001, "s", "1 kHz loop", 1e-5, 1.0)


_GROUPS: dict[str, type] = {
    "rig": RigConfig,
    "gas": GasConfig,
    "valve": ValveConfig,
    "cylinder": CylinderConfig,
    "bench": BenchConfig,
    "sensor": SensorConfig,
    "arm": ArmConfig,
    "patient": PatientConfig,
    "integration": IntegrationConfig,
}


def _check_value(key: str, f: dataclasses.Field, value: Any) -> Any:
    """Coerce and validate one override against the field's type and range."""
    meta = f.metadata
    default = f.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{key}: expected true/false, got {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{key}: expected a string, got {value!r}")
        if meta["choices"] and value not in meta["choices"]:
            raise ValueError(f"{key}: {value!r} is not one of {meta['choices']}")
        return value
    if isinstance(default, tuple):
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
            raise ValueError(f"{key}: expected a list of {meta['length']} numbers")
        if meta["length"] is not None and len(value) != meta["length"]:
            raise ValueError(f"{key}: expected {meta['length']} numbers, got {len(value)}")
        return tuple(_check_number(f"{key}[{i}]", v, meta, False) for i, v in enumerate(value))
    return _check_number(key, value, meta, isinstance(default, int))


def _check_number(key: str, value: Any, meta: Mapping[str, Any], integer: bool) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key}: expected a number, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"{key}: expected an integer, got {value!r}")
    v = int(value) if integer else float(value)
    if v != v:
        raise ValueError(f"{key}: NaN is not allowed")
    if meta["lo"] is not None and v < meta["lo"]:
        raise ValueError(f"{key}: {v} is below the minimum {meta['lo']}")
    if meta["hi"] is not None and v > meta["hi"]:
        raise ValueError(f"{key}: {v} is above the maximum {meta['hi']}")
    return v


@dataclass(frozen=True)
class SimConfig:
    """All plant parameters, grouped.

    Build the defaults with ``SimConfig()``, or apply nested overrides with
    :meth:`from_overrides`.
    """

    rig: RigConfig = field(default_factory=RigConfig)
    gas: GasConfig = field(default_factory=GasConfig)
    valve: ValveConfig = field(default_factory=ValveConfig)
    cylinder: CylinderConfig = field(default_factory=CylinderConfig)
    bench: BenchConfig = field(default_factory=BenchConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    patient: PatientConfig = field(default_factory=PatientConfig)
    integration: IntegrationConfig = field(default_factory=IntegrationConfig)

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any] | None = None,
                       base: SimConfig | None = None) -> SimConfig:
        """Apply nested overrides, ``{"rig": {"supply_kpa": 600}, "patient": {...}}``.

        Parameters
        ----------
        overrides
            Group name -> {field name -> value}. Values are checked against the field's
            type (number, integer, bool, string choice, fixed-length list) and range.
        base
            Configuration to start from (defaults when omitted).

        Returns
        -------
        SimConfig
            A new, frozen configuration.

        Raises
        ------
        ValueError
            Naming the dotted key, for an unknown key or a bad value.
        """
        cfg = base if base is not None else cls()
        if not overrides:
            return cfg
        if not isinstance(overrides, Mapping):
            raise ValueError(f"overrides: expected a mapping, got {type(overrides).__name__}")
        groups: dict[str, Any] = {}
        for gname, gval in overrides.items():
            if gname not in _GROUPS:
                raise ValueError(f"{gname}: unknown parameter group (one of {sorted(_GROUPS)})")
            if not isinstance(gval, Mapping):
                raise ValueError(f"{gname}: expected a mapping of parameters")
            fields = {f.name: f for f in dataclasses.fields(_GROUPS[gname])}
            changes = {}
            for key, value in gval.items():
                dotted = f"{gname}.{key}"
                if key not in fields:
                    raise ValueError(f"{dotted}: unknown parameter")
                changes[key] = _check_value(dotted, fields[key], value)
            group = dataclasses.replace(getattr(cfg, gname), **changes)
            _check_group(gname, group)
            groups[gname] = group
        return dataclasses.replace(cfg, **groups)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict of every value (for logs and scenario records)."""
        return {g: dataclasses.asdict(getattr(self, g)) for g in _GROUPS}


def _check_group(gname: str, group: Any) -> None:
    """Cross-field checks a single range cannot express."""
    if gname == "arm":
        for i, (lo, hi) in enumerate(zip(group.q_min_rad, group.q_max_rad, strict=True)):
            if lo >= hi:
                raise ValueError(f"arm.q_min_rad[{i}]: must be below arm.q_max_rad[{i}]")
    if gname == "bench" and group.rod_m >= group.bore_m:
        raise ValueError("bench.rod_m: the rod must be thinner than the bore")


def parameter_table() -> str:
    """Markdown tables of every parameter: key, default, unit, source, meaning."""
    lines: list[str] = []
    for gname, gcls in _GROUPS.items():
        lines.append(f"### `{gname}`: {gcls.__doc__.splitlines()[0]}")
        lines.append("")
        lines.append("| key | default | unit | source | meaning |")
        lines.append("|---|---|---|---|---|")
        for f in dataclasses.fields(gcls):
            m = f.metadata
            default = f.default
            if isinstance(default, tuple):
                shown = "[" + ", ".join(f"{v:g}" for v in default) + "]"
            elif isinstance(default, float):
                shown = f"{default:g}"
            else:
                shown = str(default)
            extra = m["doc"]
            if m["choices"]:
                extra = (extra + "; " if extra else "") + " / ".join(m["choices"])
            lines.append(f"| `{gname}.{f.name}` | {shown} | {m['unit']} | {m['source']} "
                         f"| {extra} |")
        lines.append("")
    return "\n".join(lines)
