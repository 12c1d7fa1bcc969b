"""Servovalve flow maps (eqs. 20-25, section 3.4): mass flow and pressure to spool voltage.

The paper fits two surfaces to bench data of a Festo MPYE-5-1/8-LF servovalve, each
giving the spool-voltage offset from the 5 V centre that a required mass flow needs at
the present chamber pressure:

- inflow (eq. 20), supply -> chamber, offset ``u - 5``::

      u_off = c1 m^2 / (1 - p^2.8)^q1 + c2 m^(1/5) / (1 - p^2.8)^q2 + c3 m^(1/5)

- outflow (eq. 24), chamber -> exhaust, offset ``5 - u``::

      u_off = d1 m / (1 - p^1.4)^r1 + d2 m^2 / (1 - p^1.4)^r2 + d3 m^2 / (1 - p^2.8)^r3
              + d4 m / (1 - p^2.8)^r4 + d5 m + d6 m^(1/2) + d7 m^(1/4)

The paper does not state the units of ``m`` and ``p``. Each :class:`FlowSurface` carries
them: the flow unit (``"g/s"``, ``"SLPM"`` or ``"kg/s"``) and the pressure argument, a
ratio of absolute pressures, ``"p_c/p_supply"`` (inflow: downstream over upstream) or
``"p_atm/p_c"`` (outflow: exhaust over chamber).

Everything here works in SI at its boundary (kg/s, Pa absolute, V). The hot-path function
:func:`spool_voltages` is compiled with numba and reads a map packed into one float64
array (:meth:`ValveMap.pack`); the fitting of eqs. 21-22 is plain NumPy/SciPy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np
from scipy.optimize import minimize

from control.params.physical import (
    KG_S_PER_SLPM,
    P_ATM_PA,
    P_SUPPLY_PA,
    U_CENTRE_V,
    U_MAX_V,
    U_MIN_V,
)

__all__ = [
    "DEFAULT_EXPONENT_GUESS",
    "FLOW_UNITS",
    "INFLOW_TERMS",
    "OUTFLOW_TERMS",
    "PRESSURE_RATIOS",
    "PUBLISHED_FESTO_MPYE_LF",
    "FlowSurface",
    "SurfaceFit",
    "ValveMap",
    "bench_cases",
    "fit_surface",
    "map_from_points",
    "offset_voltage",
    "predict_voltage",
    "published_festo_mpye_lf",
    "rms_voltage_error",
    "spool_voltages",
]

#: Flow units a surface may use: name -> units per kg/s.
FLOW_UNITS: dict[str, float] = {
    "kg/s": 1.0,
    "g/s": 1.0e3,
    "SLPM": 1.0 / KG_S_PER_SLPM,
}

#: Pressure arguments a surface may use (absolute pressures): name -> packed code.
PRESSURE_RATIOS: dict[str, int] = {
    "p_c/p_supply": 0,
    "p_atm/p_c": 1,
}

#: Term structure of eq. 20: (flow power, pressure power or 0 for no denominator,
#: index of the exponent q or -1).
INFLOW_TERMS: tuple[tuple[float, float, int], ...] = (
    (2.0, 2.8, 0),
    (0.2, 2.8, 1),
    (0.2, 0.0, -1),
)

#: Term structure of eq. 24, as :data:`INFLOW_TERMS` (exponents r1-r4).
OUTFLOW_TERMS: tuple[tuple[float, float, int], ...] = (
    (1.0, 1.4, 0),
    (2.0, 1.4, 1),
    (2.0, 2.8, 2),
    (1.0, 2.8, 3),
    (1.0, 0.0, -1),
    (0.5, 0.0, -1),
    (0.25, 0.0, -1),
)

_TERMS = {"in": INFLOW_TERMS, "out": OUTFLOW_TERMS}
_EQUATION = {"in": 20, "out": 24}
_SYMBOLS = {"in": ("c", "q"), "out": ("d", "r")}
_DEFAULT_RATIO = {"in": "p_c/p_supply", "out": "p_atm/p_c"}

#: Largest pressure ratio a map evaluates; above it the ratio is clamped so that the
#: divergent denominators (1 - p^b)^e stay finite and the voltage saturates instead.
_RATIO_MAX_DEFAULT = 0.999
#: Flow magnitude beyond which the map is not evaluated (far above any valve; keeps
#: m^2 finite so that terms of opposite sign cannot make inf - inf), kg/s.
_MDOT_MAX_KG_S = 1.0

# Packed layout (float64, see ValveMap.pack).
_PACK_VERSION = 1.0
_HEADER = 8
_MAX_TERMS = 8
_BLOCK = 3 + 4 * _MAX_TERMS
_PACK_LEN = _HEADER + 2 * _BLOCK


@dataclass(frozen=True)
class FlowSurface:
    """One direction of a valve map: eq. 20 (``"in"``) or eq. 24 (``"out"``).

    Attributes
    ----------
    direction
        ``"in"`` (supply -> chamber, eq. 20) or ``"out"`` (chamber -> exhaust, eq. 24).
    coef
        The linear constants: c1-c3 (eq. 20) or d1-d7 (eq. 24), in volts per the
        flow unit raised to each term's power.
    expo
        The nonlinear exponents: q1-q2 (eq. 20) or r1-r4 (eq. 24).
    flow_unit
        Unit of the mass flow ``m`` inside the formula, a key of :data:`FLOW_UNITS`.
    pressure_ratio
        The pressure argument ``p``, a key of :data:`PRESSURE_RATIOS`.
    """

    direction: str
    coef: tuple[float, ...]
    expo: tuple[float, ...]
    flow_unit: str
    pressure_ratio: str

    def __post_init__(self) -> None:
        if self.direction not in _TERMS:
            raise ValueError(f"direction must be 'in' or 'out', not {self.direction!r}")
        terms = _TERMS[self.direction]
        n_expo = 1 + max(t[2] for t in terms)
        if len(self.coef) != len(terms) or len(self.expo) != n_expo:
            raise ValueError(
                f"eq. {_EQUATION[self.direction]} needs {len(terms)} coefficients and "
                f"{n_expo} exponents, got {len(self.coef)} and {len(self.expo)}"
            )
        if self.flow_unit not in FLOW_UNITS:
            raise ValueError(f"flow_unit must be one of {sorted(FLOW_UNITS)}")
        if self.pressure_ratio not in PRESSURE_RATIOS:
            raise ValueError(f"pressure_ratio must be one of {sorted(PRESSURE_RATIOS)}")
        object.__setattr__(self, "coef", tuple(float(v) for v in self.coef))
        object.__setattr__(self, "expo", tuple(float(v) for v in self.expo))

    @property
    def equation(self) -> int:
        """The paper's equation number of this surface (20 or 24)."""
        return _EQUATION[self.direction]

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form, with the paper's symbols as keys (c, q or d, r)."""
        k_name, e_name = _SYMBOLS[self.direction]
        return {
            "equation": self.equation,
            "flow_unit": self.flow_unit,
            "pressure_ratio": self.pressure_ratio,
            k_name: list(self.coef),
            e_name: list(self.expo),
        }

    @classmethod
    def from_dict(cls, direction: str, data: dict[str, Any]) -> FlowSurface:
        """Inverse of :meth:`to_dict`."""
        k_name, e_name = _SYMBOLS[direction]
        return cls(
            direction=direction,
            coef=tuple(data[k_name]),
            expo=tuple(data[e_name]),
            flow_unit=data["flow_unit"],
            pressure_ratio=data["pressure_ratio"],
        )


@dataclass(frozen=True)
class ValveMap:
    """A servovalve flow map: both surfaces, their units and where the map came from.

    Attributes
    ----------
    name
        Short name (``"Festo MPYE-5-1/8-LF, as published"``, ``"characterized: sim"``).
    inflow, outflow
        The surfaces of eq. 20 and eq. 24.
    p_exhaust_pa
        Exhaust pressure used by the ``"p_atm/p_c"`` ratio, Pa absolute.
    ratio_max
        Pressure ratios are clamped to ``[0, ratio_max]`` before evaluation.
    metadata
        Free JSON: provenance, residuals, raw points, notes.
    """

    name: str
    inflow: FlowSurface
    outflow: FlowSurface
    p_exhaust_pa: float = P_ATM_PA
    ratio_max: float = _RATIO_MAX_DEFAULT
    metadata: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.inflow.direction != "in" or self.outflow.direction != "out":
            raise ValueError("inflow must be an 'in' surface and outflow an 'out' surface")
        if not 0.0 < self.ratio_max < 1.0:
            raise ValueError("ratio_max must lie in (0, 1)")

    def surface(self, direction: str) -> FlowSurface:
        """The surface of ``direction`` (``"in"`` or ``"out"``)."""
        return self.inflow if direction == "in" else self.outflow

    def pack(self) -> np.ndarray:
        """The map as one float64 array for :func:`spool_voltages`.

        Layout: a header ``[version, u_centre, u_min, u_max, p_exhaust_pa, ratio_max,
        mdot_max_kg_s, 0]`` and one block per direction (inflow, then outflow):
        ``[units per kg/s, ratio code, n_terms]`` followed by ``_MAX_TERMS`` rows of
        ``(coefficient, flow power, pressure power (0: no denominator), exponent)``.
        """
        packed = np.zeros(_PACK_LEN)
        packed[:7] = [
            _PACK_VERSION,
            U_CENTRE_V,
            U_MIN_V,
            U_MAX_V,
            self.p_exhaust_pa,
            self.ratio_max,
            _MDOT_MAX_KG_S,
        ]
        for i, surf in enumerate((self.inflow, self.outflow)):
            base = _HEADER + i * _BLOCK
            terms = _TERMS[surf.direction]
            packed[base] = FLOW_UNITS[surf.flow_unit]
            packed[base + 1] = PRESSURE_RATIOS[surf.pressure_ratio]
            packed[base + 2] = len(terms)
            for j, (a, b, e_idx) in enumerate(terms):
                row = base + 3 + 4 * j
                packed[row] = surf.coef[j]
                packed[row + 1] = a
                packed[row + 2] = b
                packed[row + 3] = surf.expo[e_idx] if e_idx >= 0 else 0.0
        return packed

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form of the map."""
        return {
            "format": "pneuwrex.valve_map/1",
            "name": self.name,
            "p_exhaust_pa": self.p_exhaust_pa,
            "ratio_max": self.ratio_max,
            "inflow": self.inflow.to_dict(),
            "outflow": self.outflow.to_dict(),
            "metadata": self.metadata,
        }

    def to_json(self, indent: int | None = 2) -> str:
        """The map as JSON text (see :meth:`from_json`)."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ValveMap:
        """Inverse of :meth:`to_dict`."""
        if data.get("format") != "pneuwrex.valve_map/1":
            raise ValueError("not a pneuwrex valve map (format 'pneuwrex.valve_map/1')")
        return cls(
            name=str(data["name"]),
            inflow=FlowSurface.from_dict("in", data["inflow"]),
            outflow=FlowSurface.from_dict("out", data["outflow"]),
            p_exhaust_pa=float(data.get("p_exhaust_pa", P_ATM_PA)),
            ratio_max=float(data.get("ratio_max", _RATIO_MAX_DEFAULT)),
            metadata=dict(data.get("metadata", {})),
        )

    @classmethod
    def from_json(cls, text: str) -> ValveMap:
        """Read a map written by :meth:`to_json`."""
        return cls.from_dict(json.loads(text))


def published_festo_mpye_lf(as_printed: bool = False) -> ValveMap:
    """Eqs. 23 and 25: the paper's constants for the Festo MPYE-5-1/8-LF, as published.

    The paper gives no units. This preset reads them as physics.md argues from a
    numerical check of every plausible reading:

    - inflow (eq. 20, constants of eq. 23): mass flow in g/s, pressure argument
      ``p_c / p_supply`` (absolute). At an atmospheric chamber and 791 kPa supply, a
      1 V offset passes about 0.70 g/s and 5 V about 1.81 g/s; the voltage diverges as
      the chamber nears supply pressure.
    - outflow (eq. 24, constants of eq. 25): mass flow in SLPM (the unit of the
      AWM720P1 flow sensor of Fig. 7), pressure argument ``p_atm / p_c`` (absolute),
      and d6 and d7 swapped (d6 = +0.157 on m^(1/2), d7 = -0.109 on m^(1/4)). As printed
      the outflow voltage turns negative and non-monotonic in every unit; with the swap
      1 V passes about 95-155 SLPM and 5 V about 320-405 SLPM over 200-780 kPa.

    Parameters
    ----------
    as_printed
        Keep d6 and d7 in the printed order (for comparison; not a usable map).

    Returns
    -------
    ValveMap
        The preset, with the reading in its metadata.
    """
    d6, d7 = (-0.109, 0.157) if as_printed else (0.157, -0.109)
    return ValveMap(
        name="Festo MPYE-5-1/8-LF, as published" + (" (d6, d7 as printed)" if as_printed else ""),
        inflow=FlowSurface("in", (1.41, 0.351, -0.0319), (1.30, 0.530), "g/s", "p_c/p_supply"),
        outflow=FlowSurface(
            "out",
            (0.0109, 6.77e-6, 3.02e-5, -0.00737, -0.0135, d6, d7),
            (0.757, 1.50, 0.233, 0.963),
            "SLPM",
            "p_atm/p_c",
        ),
        metadata={
            "source": "Wolbrecht et al., Pneu-WREX paper, eqs. 23 and 25",
            "reading": (
                "inflow: g/s, p = p_c/p_supply (absolute); outflow: SLPM, "
                "p = p_atm/p_c (absolute)"
                + ("; d6 and d7 as printed" if as_printed else "; d6 and d7 swapped")
            ),
        },
    )


#: The published map with the reading of physics.md (d6 and d7 swapped).
PUBLISHED_FESTO_MPYE_LF: ValveMap = published_festo_mpye_lf()


# --------------------------------------------------------------------------- hot path


@numba.njit(cache=True, error_model="numpy")
def _offset_packed(
    packed: np.ndarray, block: int, mdot_abs_kg_s: float, p_c: float, p_s: float
) -> float:
    """Offset voltage of one surface of a packed map (eq. 20 or 24), V."""
    ratio_max = packed[5]
    base = _HEADER + block * _BLOCK
    m = min(mdot_abs_kg_s, packed[6]) * packed[base]
    if packed[base + 1] == 0.0:
        ratio = p_c / p_s if p_s > 0.0 else ratio_max
    else:
        ratio = packed[4] / p_c if p_c > 0.0 else ratio_max
    # Clamp: at p -> 1 the denominators vanish and the voltage would diverge; a clamped
    # ratio keeps it finite and the caller saturates it at the valve's limit.
    if ratio > ratio_max:
        ratio = ratio_max
    elif ratio < 0.0:
        ratio = 0.0
    total = 0.0
    for j in range(int(packed[base + 2])):
        row = base + 3 + 4 * j
        term = packed[row] * _pow(m, packed[row + 1])
        b = packed[row + 2]
        if b > 0.0:
            term /= _pow(1.0 - _pow(ratio, b), packed[row + 3])
        total += term
    return total


@numba.njit(cache=True, error_model="numpy")
def _pow(x: float, e: float) -> float:
    """``x ** e`` with the fitted maps' common exponents (1, 2, 1/2) without ``pow``."""
    if e == 1.0:
        return x
    if e == 2.0:
        return x * x
    if e == 0.5:
        return math.sqrt(x)
    return x**e


@numba.njit(cache=True, error_model="numpy")
def spool_voltages(
    mdot_kg_s: np.ndarray, p_chamber_pa: np.ndarray, p_supply_pa: float, packed_map: np.ndarray
) -> np.ndarray:
    """Eqs. 20 and 24: spool voltages that pass the required mass flows.

    Parameters
    ----------
    mdot_kg_s
        Required mass flow into each chamber, kg/s, shape ``(n,)``; positive fills
        (supply -> chamber), negative exhausts.
    p_chamber_pa
        Chamber pressures, Pa absolute, shape ``(n,)``.
    p_supply_pa
        Supply pressure, Pa absolute.
    packed_map
        A map packed by :meth:`ValveMap.pack`.

    Returns
    -------
    numpy.ndarray
        Spool voltages, V, shape ``(n,)``: ``5 + inflow offset`` for positive flow,
        ``5 - outflow offset`` for negative flow, 5 V for zero, saturated to 0-10 V.
    """
    n = mdot_kg_s.shape[0]
    u_v = np.empty(n)
    u_c = packed_map[1]
    for i in range(n):
        md = mdot_kg_s[i]
        if md > 0.0:
            off = _offset_packed(packed_map, 0, md, p_chamber_pa[i], p_supply_pa)
            # A fit may dip slightly below zero near m = 0 (the published outflow does,
            # by 0.02 V); a negative offset would drive the wrong way, so floor it at 0.
            u = u_c + max(off, 0.0)
        elif md < 0.0:
            off = _offset_packed(packed_map, 1, -md, p_chamber_pa[i], p_supply_pa)
            u = u_c - max(off, 0.0)
        else:
            u = u_c
        if u != u:
            # Only a map with non-finite constants gets here: hold the spool centred.
            u = u_c
        u_v[i] = min(max(u, packed_map[2]), packed_map[3])
    return u_v


# --------------------------------------------------------------------------- NumPy side


def _pressure_argument(
    pressure_ratio: str,
    p_chamber_pa: np.ndarray,
    p_supply_pa: np.ndarray | float,
    p_exhaust_pa: float,
    ratio_max: float,
) -> np.ndarray:
    """The pressure argument p of eq. 20 or 24, clamped to ``[0, ratio_max]``."""
    p_c = np.asarray(p_chamber_pa, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        if pressure_ratio == "p_c/p_supply":
            ratio = p_c / np.asarray(p_supply_pa, dtype=float)
        else:
            ratio = p_exhaust_pa / p_c
    ratio = np.where(np.isfinite(ratio) & (ratio >= 0.0), ratio, ratio_max)
    return np.clip(ratio, 0.0, ratio_max)


def _design_matrix(direction: str, m: np.ndarray, p: np.ndarray, expo: np.ndarray) -> np.ndarray:
    """Rows A_i of eq. 22 (or its eq. 24 analogue) for flows m and pressure arguments p."""
    terms = _TERMS[direction]
    A = np.empty((m.shape[0], len(terms)))
    for j, (a, b, e_idx) in enumerate(terms):
        col = m**a
        if b > 0.0:
            col = col / (1.0 - p**b) ** expo[e_idx]
        A[:, j] = col
    return A


def offset_voltage(
    surface: FlowSurface,
    mdot_kg_s: np.ndarray,
    p_chamber_pa: np.ndarray,
    p_supply_pa: np.ndarray | float = P_SUPPLY_PA,
    p_exhaust_pa: float = P_ATM_PA,
    ratio_max: float = _RATIO_MAX_DEFAULT,
) -> np.ndarray:
    """Eq. 20 or 24 as written: the offset voltage of one surface (no floor, no clip), V.

    ``mdot_kg_s`` is a flow magnitude, kg/s; the result may be negative or above 5 V.
    """
    m = np.abs(np.atleast_1d(np.asarray(mdot_kg_s, dtype=float))) * FLOW_UNITS[surface.flow_unit]
    p = _pressure_argument(
        surface.pressure_ratio, np.atleast_1d(p_chamber_pa), p_supply_pa, p_exhaust_pa, ratio_max
    )
    m, p = np.broadcast_arrays(m, p)
    A = _design_matrix(surface.direction, m, p, np.asarray(surface.expo))
    return A @ np.asarray(surface.coef)


def predict_voltage(
    vmap: ValveMap,
    direction: str,
    mdot_kg_s: np.ndarray,
    p_chamber_pa: np.ndarray,
    p_supply_pa: np.ndarray | float,
) -> np.ndarray:
    """Eqs. 20 and 24: spool voltage the map gives for flows in a known direction, V.

    Same floor and saturation as :func:`spool_voltages`, but the direction is given, so
    zero-flow points (the dead band) are predicted on their own side of 5 V.
    """
    off = offset_voltage(
        vmap.surface(direction),
        mdot_kg_s,
        p_chamber_pa,
        p_supply_pa,
        vmap.p_exhaust_pa,
        vmap.ratio_max,
    )
    off = np.clip(off, 0.0, U_MAX_V - U_CENTRE_V)
    return U_CENTRE_V + off if direction == "in" else U_CENTRE_V - off


@dataclass(frozen=True)
class SurfaceFit:
    """Result of :func:`fit_surface`.

    Attributes
    ----------
    surface
        The fitted surface.
    rms_v
        Root-mean-square voltage residual of the fit on its own points, V.
    iterations
        Number of two-step iterations (linear solve + nonlinear minimization).
    converged
        Whether the constants settled within the tolerance before ``max_iter``.
    n_points
        Number of points fitted.
    """

    surface: FlowSurface
    rms_v: float
    iterations: int
    converged: bool
    n_points: int


#: First guess of the nonlinear exponents (q or r) when none is given: all 1.0,
#: i.e. a voltage inversely proportional to the pressure term (1 - p^b).
DEFAULT_EXPONENT_GUESS = 1.0
_EXPO_BOUNDS = (0.0, 4.0)


def fit_surface(
    direction: str,
    mdot_kg_s: np.ndarray,
    p_chamber_pa: np.ndarray,
    p_supply_pa: np.ndarray | float,
    u_offset_v: np.ndarray,
    *,
    flow_unit: str | None = None,
    pressure_ratio: str | None = None,
    expo0: Sequence[float] | None = None,
    p_exhaust_pa: float = P_ATM_PA,
    ratio_max: float = _RATIO_MAX_DEFAULT,
    max_iter: int = 500,
    tol: float = 1e-7,
    polish_after: int = 20,
) -> SurfaceFit:
    """Eqs. 21-22: fit eq. 20 (``"in"``) or eq. 24 (``"out"``) to measured points.

    The cost ``J = ||A(q) C - B||^2`` (eq. 21), with rows of eq. 22, is minimized in two
    alternating steps as in the paper: with the exponents (q or r) held, the constants
    (c or d) by linear least squares; with the constants held, the exponents by a
    bounded quasi-Newton minimization (``scipy.optimize.minimize``, L-BFGS-B, bounds
    0-4). The steps repeat until neither the constants nor the exponents move by more
    than ``tol`` (relative) and the cost stops falling. After ``polish_after``
    iterations one minimization of the same cost over the exponents with the constants
    solved inside (variable projection) is inserted, then the alternation resumes; this
    departs from the paper only in speed (the plain alternation needs 1,000 and more
    steps on eq. 24) and the result is still a point where neither step moves.

    Parameters
    ----------
    direction
        ``"in"`` or ``"out"``.
    mdot_kg_s
        Measured flow magnitudes, kg/s, shape ``(n,)``.
    p_chamber_pa, p_supply_pa
        Chamber and supply pressures, Pa absolute.
    u_offset_v
        Measured voltage offsets from 5 V (``u - 5`` inflow, ``5 - u`` outflow), V.
    flow_unit
        Unit of ``m`` in the fitted formula (default g/s inflow, SLPM outflow, the
        paper's reading); the fitted voltages do not depend on it, the constants do.
    pressure_ratio
        Pressure argument (default ``p_c/p_supply`` inflow, ``p_atm/p_c`` outflow).
    expo0
        First guess of the exponents; default all :data:`DEFAULT_EXPONENT_GUESS`.
    p_exhaust_pa, ratio_max
        As in :class:`ValveMap`.
    max_iter
        Most two-step iterations.
    polish_after
        Iteration after which the joint minimization is inserted once.
    tol
        Relative convergence tolerance on the constants, exponents and cost.

    Returns
    -------
    SurfaceFit
        The surface, RMS residual, iteration count and convergence flag.
    """
    if direction not in _TERMS:
        raise ValueError(f"direction must be 'in' or 'out', not {direction!r}")
    flow_unit = flow_unit or ("g/s" if direction == "in" else "SLPM")
    pressure_ratio = pressure_ratio or _DEFAULT_RATIO[direction]
    m = np.abs(np.asarray(mdot_kg_s, dtype=float)) * FLOW_UNITS[flow_unit]
    B = np.asarray(u_offset_v, dtype=float)
    p = _pressure_argument(pressure_ratio, p_chamber_pa, p_supply_pa, p_exhaust_pa, ratio_max)
    m, p = np.broadcast_arrays(m, p)
    n_terms = len(_TERMS[direction])
    n_expo = 1 + max(t[2] for t in _TERMS[direction])
    if m.shape[0] < n_terms + n_expo:
        raise ValueError(
            f"eq. {_EQUATION[direction]} has {n_terms + n_expo} constants; "
            f"{m.shape[0]} points cannot determine them"
        )
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(B))):
        raise ValueError("flows and voltages must be finite")

    expo = np.full(n_expo, DEFAULT_EXPONENT_GUESS) if expo0 is None else np.array(expo0, float)
    if expo.shape != (n_expo,):
        raise ValueError(f"expo0 needs {n_expo} values")
    expo = np.clip(expo, *_EXPO_BOUNDS)

    terms = _TERMS[direction]
    # -ln(1 - p^b) per term: dA_ij/de_k = -ln(1 - p^b_j) A_ij for the terms that use e_k.
    log_d = np.zeros((m.shape[0], n_terms))
    for j, (_a, b, _e) in enumerate(terms):
        if b > 0.0:
            log_d[:, j] = -np.log1p(-(p**b))
    owner = np.array([t[2] for t in terms])

    def cost_grad(e: np.ndarray, C: np.ndarray) -> tuple[float, np.ndarray]:
        A = _design_matrix(direction, m, p, e)
        r = A @ C - B
        dA = log_d * A * C  # column j: d(A_ij C_j)/d(its exponent)
        g = np.array([2.0 * (r @ dA[:, owner == k].sum(axis=1)) for k in range(n_expo)])
        return float(r @ r), g

    def solve_c(e: np.ndarray) -> np.ndarray:
        return np.linalg.lstsq(_design_matrix(direction, m, p, e), B, rcond=None)[0]

    def projected(e: np.ndarray) -> tuple[float, np.ndarray]:
        # Cost with the constants solved for the exponents e (variable projection); the
        # gradient of the projected cost equals the partial gradient at the optimal C.
        return cost_grad(e, solve_c(e))

    bounds = [_EXPO_BOUNDS] * n_expo
    C = solve_c(expo)
    J_prev = cost_grad(expo, C)[0]
    converged = False
    iterations = 0
    polished = False
    while iterations < max_iter:
        iterations += 1
        # Step 2 of the paper: the exponents with the constants held (fminunc there).
        res = minimize(
            cost_grad,
            expo,
            args=(C,),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 200},
        )
        expo_new = res.x
        # Step 1: the constants with the exponents held (Matlab's backslash there).
        C_new = solve_c(expo_new)
        J = cost_grad(expo_new, C_new)[0]
        d_expo = np.max(np.abs(expo_new - expo) / np.maximum(np.abs(expo), 1e-3))
        d_C = np.max(np.abs(C_new - C)) / max(np.max(np.abs(C)), 1e-12)
        d_J = (J_prev - J) / max(J_prev, 1e-300)
        expo, C, J_prev = expo_new, C_new, J
        if d_expo < tol and d_C < tol and d_J < tol:
            converged = True
            break
        if not polished and iterations >= polish_after:
            # Departure from the paper: plain alternation zig-zags when c and q trade
            # off (hundreds of steps); one minimization of the same cost over q with c
            # solved inside jumps to the joint minimum, and the alternation resumes
            # from there to confirm that neither step moves any more.
            polished = True
            res = minimize(
                projected,
                expo,
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500},
            )
            if res.fun < J_prev:
                expo = res.x
                C = solve_c(expo)
                J_prev = cost_grad(expo, C)[0]

    surface = FlowSurface(direction, tuple(C), tuple(expo), flow_unit, pressure_ratio)
    rms = math.sqrt(J_prev / m.shape[0])
    return SurfaceFit(surface, rms, iterations, converged, int(m.shape[0]))


def _points_arrays(
    points: Sequence[tuple[str, float, float, float, float]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split points into (direction, u_v, p_chamber_pa, p_supply_pa, |mdot_kg_s|) arrays."""
    if len(points) == 0:
        raise ValueError("no points")
    direction = np.array([str(pt[0]) for pt in points])
    values = np.array([[float(v) for v in pt[1:5]] for pt in points])
    bad = ~np.isin(direction, ("in", "out"))
    if bad.any():
        raise ValueError(f"point {int(np.argmax(bad))}: direction must be 'in' or 'out'")
    return direction, values[:, 0], values[:, 1], values[:, 2], np.abs(values[:, 3])


def _well_posed(
    direction: np.ndarray,
    p_c: np.ndarray,
    p_s: np.ndarray,
    p_exhaust_pa: float,
    min_dp_pa: float,
) -> np.ndarray:
    """Points whose pressure drop across the valve is at least ``min_dp_pa``."""
    dp = np.where(direction == "in", p_s - p_c, p_c - p_exhaust_pa)
    return dp >= min_dp_pa


def rms_voltage_error(
    vmap: ValveMap,
    points: Sequence[tuple[str, float, float, float, float]],
    min_dp_pa: float = 0.0,
) -> float:
    """RMS difference between measured spool voltages and the map's, V.

    ``points`` as in :func:`map_from_points`; each point is predicted in its own
    direction with :func:`predict_voltage` (floored and saturated, as the controller
    would command it). Points with a pressure drop across their valve below
    ``min_dp_pa`` are left out, as in :func:`map_from_points`.
    """
    direction, u_v, p_c, p_s, m = _points_arrays(points)
    err = np.empty_like(u_v)
    for d in ("in", "out"):
        sel = direction == d
        if sel.any():
            err[sel] = predict_voltage(vmap, d, m[sel], p_c[sel], p_s[sel]) - u_v[sel]
    keep = _well_posed(direction, p_c, p_s, vmap.p_exhaust_pa, min_dp_pa)
    if not keep.any():
        raise ValueError(f"no point has a pressure drop of {min_dp_pa:g} Pa or more")
    return float(np.sqrt(np.mean(err[keep] ** 2)))


def map_from_points(
    points: Sequence[tuple[str, float, float, float, float]],
    *,
    name: str = "characterized",
    flow_unit_in: str = "g/s",
    flow_unit_out: str = "SLPM",
    expo0_in: Sequence[float] | None = None,
    expo0_out: Sequence[float] | None = None,
    p_exhaust_pa: float = P_ATM_PA,
    min_dp_pa: float = 0.0,
    metadata: dict[str, Any] | None = None,
) -> tuple[ValveMap, dict[str, Any]]:
    """Eqs. 20-22 and 24: fit a whole valve map (both surfaces) to measured points.

    Parameters
    ----------
    points
        ``(direction, u_v, p_chamber_pa, p_supply_pa, mdot_kg_s)`` tuples: direction
        ``"in"`` or ``"out"``, the spool voltage as sent (0-10 V, above 5 V fills),
        absolute pressures, and the measured flow (its magnitude is used).
    name
        Name of the map.
    flow_unit_in, flow_unit_out
        Flow units of the fitted formulas (see :func:`fit_surface`).
    expo0_in, expo0_out
        First guesses of q and r (default all 1.0).
    p_exhaust_pa
        Exhaust pressure of the outflow ratio, Pa absolute.
    min_dp_pa
        Leave out points whose pressure drop across the valve (``p_supply - p_c``
        inflow, ``p_c - p_exhaust`` outflow) is below this, Pa. Near zero drop the
        flow is set by the pressures, not the spool, and a transducer error of a kPa
        moves the voltage the map needs by volts; such points only add noise.
    metadata
        Extra metadata to store in the map (provenance, raw points).

    Returns
    -------
    (ValveMap, dict)
        The map and a report: per direction ``rms_v``, ``iterations``, ``converged``,
        ``n_points``, ``n_excluded``, and ``rms_v`` over all fitted points.
    """
    direction, u_v, p_c, p_s, m = _points_arrays(points)
    keep = _well_posed(direction, p_c, p_s, p_exhaust_pa, min_dp_pa)
    fits: dict[str, SurfaceFit] = {}
    excluded: dict[str, int] = {}
    for d, unit, guess in (("in", flow_unit_in, expo0_in), ("out", flow_unit_out, expo0_out)):
        excluded[d] = int(np.sum((direction == d) & ~keep))
        sel = (direction == d) & keep
        offset = u_v[sel] - U_CENTRE_V if d == "in" else U_CENTRE_V - u_v[sel]
        fits[d] = fit_surface(
            d,
            m[sel],
            p_c[sel],
            p_s[sel],
            offset,
            flow_unit=unit,
            expo0=guess,
            p_exhaust_pa=p_exhaust_pa,
        )
    report: dict[str, Any] = {
        d: {
            "rms_v": f.rms_v,
            "iterations": f.iterations,
            "converged": f.converged,
            "n_points": f.n_points,
            "n_excluded": excluded[d],
        }
        for d, f in fits.items()
    }
    report["min_dp_pa"] = min_dp_pa
    vmap = ValveMap(
        name=name,
        inflow=fits["in"].surface,
        outflow=fits["out"].surface,
        p_exhaust_pa=p_exhaust_pa,
        metadata=dict(metadata or {}),
    )
    report["rms_v"] = rms_voltage_error(vmap, points, min_dp_pa)
    vmap = replace(vmap, metadata={**vmap.metadata, "fit": report})
    return vmap, report


def bench_cases() -> list[tuple[str, Callable[[], Any]]]:
    """Benchmark cases for ``pneuwrex bench``: :func:`spool_voltages` over 8 chambers."""
    packed = PUBLISHED_FESTO_MPYE_LF.pack()
    rng = np.random.default_rng(0)
    mdot = rng.uniform(-3e-3, 3e-3, 8)
    p_c = rng.uniform(1.5e5, 7.0e5, 8)
    spool_voltages(mdot, p_c, P_SUPPLY_PA, packed)  # compile (or load the cache) first
    return [
        (
            "valve.spool_voltages (8 chambers)",
            lambda: spool_voltages(mdot, p_c, P_SUPPLY_PA, packed),
        )
    ]
