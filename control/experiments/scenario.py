"""Scenario files: the TOML schema, its validation, and the mapping onto the stack.

A scenario is a TOML file of six optional tables (``[run]``, ``[rig]``, ``[patient]``,
``[controller]``, ``[task]``) plus optional top-level ``name`` and ``description``.
Every key is optional; an omitted key takes the paper's setup (see ``docs/scenarios.md``).
Validation happens in full before anything runs: an unknown table or key, or a value
of the wrong type or outside its range, raises :class:`ScenarioError` whose message
starts with the dotted key (``"rig.leak_scale: ..."``).

Positions are task coordinates in metres relative to the centre of the RBF grid
(``control.params.geometry.RBF_GRID_CENTRE_M``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_DURATION_S",
    "SCHEMA",
    "TASK_KINDS",
    "Key",
    "Scenario",
    "ScenarioError",
    "controller_options",
    "load_scenario",
    "parse_scenario",
    "rig_overrides",
    "schema_table",
    "task_spec",
]


class ScenarioError(ValueError):
    """A scenario is malformed; the message starts with the dotted key at fault."""


@dataclass(frozen=True)
class Key:
    """One schema key: its type, default, admissible values and meaning.

    ``kind`` is one of ``"float"``, ``"int"``, ``"bool"``, ``"str"``, ``"vec3"`` (three
    numbers), ``"vec3_or_4"`` or ``"targets"`` (a list of [x, y, z] positions).
    ``default`` of ``None`` means "decided by the task" (see :data:`DEFAULT_DURATION_S`
    and :func:`controller_options`).
    """

    kind: str
    default: Any
    doc: str
    unit: str = "-"
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    lo_open: bool = False  #: ``lo`` itself is not allowed


TASK_KINDS = ("position_sine", "min_jerk", "oscillate", "force_sine", "force_hold",
              "reach_game", "zero_force", "push")

#: Default run length per task kind, s (the paper's durations where it gives them).
DEFAULT_DURATION_S: dict[str, float] = {
    "position_sine": 90.0,  # Fig. 14: 90 s
    "min_jerk": 90.0,  # Fig. 15: seconds 70-90 shown
    "oscillate": 10.0,
    "force_sine": 4.0,
    "force_hold": 20.0,
    "reach_game": 300.0,  # issue 5: five minutes of reaching
    "zero_force": 10.0,
    "push": 8.0,
}

#: Tasks that run on the cylinder bench (paper, section 4.2); the rest need the arm.
BENCH_TASKS = ("force_sine", "force_hold")

SCHEMA: dict[str, dict[str, Key]] = {
    "run": {
        "duration_s": Key("float", None, "simulated run length (default per task)", "s",
                          0.0, 3600.0, lo_open=True),
        "rate_hz": Key("float", 1000.0, "controller loop rate", "Hz", 50.0, 10000.0),
        "seed": Key("int", 0, "seed of the rig's leakage spread, sensor errors and noise",
                    "-", 0, 2**31 - 1),
    },
    "rig": {
        "kind": Key("str", None, "simulated rig (default: cylinder for force tasks, "
                    "else arm)", choices=("arm", "cylinder")),
        "supply_kpa": Key("float", 690.0, "supply pressure", "kPa gauge", 0.0, 1000.0),
        "tube_length_m": Key("float", 1.5, "valve-to-chamber tube length", "m", 0.0, 20.0),
        "leak_scale": Key("float", 1.0, "multiplies every valve's leakage", "-", 0.0, 100.0),
        "sensor_noise_scale": Key("float", 1.0, "multiplies every sensor's noise", "-",
                                  0.0, 100.0),
        "accel_offset_v": Key("float", 0.0, "offset added to every accelerometer channel",
                              "V", -2.0, 2.0),
        "valve_map": Key("str", "characterized", "valve map the controller uses",
                         choices=("characterized", "published")),
    },
    "patient": {
        "attached": Key("bool", None, "a patient's arm is in the orthosis (default: "
                        "true for oscillate, reach_game, zero_force and push)"),
        "arm_weight_n": Key("float", 40.0, "weight of the relaxed arm at the cuff", "N",
                            0.0, 300.0),
        "upper_arm_in": Key("float", 11.0, "upper arm length ua (Appendix B)", "in",
                            5.0, 20.0),
        "shoulder_offset_in": Key("float", 6.0, "shoulder offset v (Appendix B)", "in",
                                  0.0, 15.0),
        "impairment": Key("str", "none", "shape of the patient's deficit",
                          choices=("none", "gravity", "weak_spot")),
        "strength": Key("float", 1.0, "1 = healthy; the deficit scales with 1 - strength",
                        "-", 0.0, 1.0),
        "weak_spot_m": Key("vec3", (0.0, 0.0, 0.0), "centre of the weak spot", "m",
                           -1.0, 1.0),
        "effort": Key("str", None, "what the patient does (default: oscillate for the "
                      "oscillate task, reach for reach_game, else relaxed)",
                      choices=("relaxed", "reach", "oscillate")),
    },
    "controller": {
        "estimator": Key("str", "kalman", "state estimator the controller uses",
                         choices=("kalman", "butterworth")),
        "smoothing": Key("bool", True, "smoothing term of eq. (13); false gives eq. (26)"),
        "leak_adaptation": Key("bool", True, "leakage adaptation of eq. (18)"),
        "adaptation": Key("bool", True, "impairment adaptation of eq. (5)"),
        "forgetting_s": Key("float", None, "forgetting time constant tau_f, 0 = off "
                            "(default: the controller's)", "s", 0.0, 1e6),
        "kp_n_m": Key("float", None, "position gain K_P on x, y, z (default: the "
                      "controller's)", "N/m", 0.0, 1e5),
        "kd_n_s_m": Key("float", None, "velocity gain K_D on x, y, z", "N s/m", 0.0, 1e4),
        "lambda_1_s": Key("float", None, "sliding-surface gain Lambda on x, y, z", "1/s",
                          0.0, 1e4),
        "gamma": Key("float", None, "adaptation rate Gamma^-1 of eq. (5) on x, y, z",
                     "N/(m s^-1 s)", 0.0, 1e7),
        "p0_margin_kpa": Key("float", None, "least chamber pressure above atmosphere, the "
                             "f_0 of eq. (13) (default: the controller's)", "kPa", 0.0, 500.0),
        "p_filter_hz": Key("float", None, "cut-off of the low-pass on the chamber pressures "
                           "the force law uses, 0 = raw readings as in the paper (default: "
                           "the controller's)", "Hz", 0.0, 500.0),
        "exhaust_handover": Key("float", None, "share of a chamber's shortfall, while its "
                                "valve is pinned at full exhaust, that both chamber targets "
                                "are raised by, 0 = eq. (13) as printed (default: the "
                                "controller's)", "-", 0.0, 1.0),
        "prior": Key("str", "device+arm", "where a_hat starts: the device's calibration plus "
                     "the arm weight, the device's alone, or zero (the paper)",
                     choices=("device+arm", "device", "none")),
    },
    "task": {
        "kind": Key("str", "position_sine", "what the run does", choices=TASK_KINDS),
        "axis": Key("str", "x", "task axis of a sine, minimum-jerk move or push",
                    choices=("x", "y", "z")),
        "amplitude_m": Key("float", 0.025, "sine amplitude (half of peak-to-peak)", "m",
                           0.0, 0.5, lo_open=True),
        "frequency_hz": Key("float", 1.0, "sine frequency (position or force)", "Hz",
                            0.0, 200.0, lo_open=True),
        "fade_in_s": Key("float", 5.0, "gradual start of the position sine", "s", 0.0, 600.0),
        "from_m": Key("float", -0.20, "minimum-jerk start along the axis", "m", -1.0, 1.0),
        "to_m": Key("float", 0.20, "minimum-jerk end along the axis", "m", -1.0, 1.0),
        "peak_speed_m_s": Key("float", 0.148, "peak speed of minimum-jerk moves", "m/s",
                              0.0, 2.0, lo_open=True),
        "force_amplitude_n": Key("float", 25.0, "force sine amplitude (half of "
                                 "peak-to-peak)", "N", 0.0, 500.0),
        "force_n": Key("float", None, "force offset (force_sine, default 0) or held force "
                       "(force_hold, default 20)", "N", -500.0, 500.0),
        "push_n": Key("float", None, "sudden push on the hand (default: the arm's weight)",
                      "N", 0.0, 500.0),
        "targets": Key("targets", None, "reaching targets, a list of [x, y, z] (default: "
                       "the runtime's centre-out set)", "m", -1.0, 1.0),
    },
}

_TOP_LEVEL = {"name": "str", "description": "str"}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario with every default filled in.

    Attributes
    ----------
    name, description
        Free text.
    run, rig, patient, controller, task
        One plain dict per table, every schema key present (task-dependent defaults
        resolved).
    given
        The keys the file set explicitly, per table (what the run overrides).
    """

    name: str
    description: str
    run: dict[str, Any]
    rig: dict[str, Any]
    patient: dict[str, Any]
    controller: dict[str, Any]
    task: dict[str, Any]
    given: dict[str, set[str]] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        """The task kind."""
        return self.task["kind"]

    def as_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON-ready) of the resolved scenario."""
        return {"name": self.name, "description": self.description,
                **{t: dict(getattr(self, t)) for t in SCHEMA}}

    def replace(self, **tables: Mapping[str, Any]) -> Scenario:
        """A new scenario with keys of some tables changed (validated again)."""
        raw = {t: {k: getattr(self, t)[k] for k in self.given.get(t, set())} for t in SCHEMA}
        for t, changes in tables.items():
            raw.setdefault(t, {}).update(changes)
        raw["name"] = self.name
        raw["description"] = self.description
        return parse_scenario(raw)


def _check(dotted: str, spec: Key, value: Any) -> Any:
    """Coerce and check one value; raise naming ``dotted``."""
    k = spec.kind
    if k == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{dotted}: expected true or false, got {value!r}")
        return value
    if k == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{dotted}: expected a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(f"{dotted}: {value!r} is not one of "
                                f"{', '.join(repr(c) for c in spec.choices)}")
        return value
    if k in ("float", "int"):
        return _number(dotted, spec, value, integer=(k == "int"))
    if k == "vec3":
        return tuple(_vector(dotted, spec, value, 3))
    if k == "targets":
        if not isinstance(value, list) or not value:
            raise ScenarioError(f"{dotted}: expected a non-empty list of [x, y, z]")
        return [list(_vector(f"{dotted}[{i}]", spec, v, 3)) for i, v in enumerate(value)]
    raise AssertionError(k)  # pragma: no cover - the schema is fixed


def _vector(dotted: str, spec: Key, value: Any, n: int) -> list[float]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ScenarioError(f"{dotted}: expected a list of {n} numbers, got {value!r}")
    return [_number(f"{dotted}[{i}]", spec, v, integer=False) for i, v in enumerate(value)]


def _number(dotted: str, spec: Key, value: Any, integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{dotted}: expected a number, got {value!r}")
    if integer and int(value) != value:
        raise ScenarioError(f"{dotted}: expected an integer, got {value!r}")
    v: float | int = int(value) if integer else float(value)
    if not math.isfinite(v):
        raise ScenarioError(f"{dotted}: expected a finite number, got {value!r}")
    if spec.lo is not None and (v < spec.lo or (spec.lo_open and v == spec.lo)):
        rel = "above" if spec.lo_open else "at least"
        raise ScenarioError(f"{dotted}: {v} is out of range; must be {rel} {spec.lo:g}")
    if spec.hi is not None and v > spec.hi:
        raise ScenarioError(f"{dotted}: {v} is out of range; must be at most {spec.hi:g}")
    return v


def parse_scenario(data: Mapping[str, Any]) -> Scenario:
    """Validate a scenario given as nested mappings (a parsed TOML document).

    Parameters
    ----------
    data
        ``{"run": {...}, "rig": {...}, ...}`` plus optional ``name``/``description``.

    Returns
    -------
    Scenario
        With every default filled in.

    Raises
    ------
    ScenarioError
        Naming the dotted key, for an unknown table or key, a bad value, or a
        combination that cannot run (e.g. a force task on the arm).
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f"scenario: expected a table, got {type(data).__name__}")
    resolved: dict[str, dict[str, Any]] = {}
    given: dict[str, set[str]] = {}
    top: dict[str, str] = {"name": "", "description": ""}
    for tname, tval in data.items():
        if tname in _TOP_LEVEL:
            if not isinstance(tval, str):
                raise ScenarioError(f"{tname}: expected a string, got {tval!r}")
            top[tname] = tval
            continue
        if tname not in SCHEMA:
            known = ", ".join([*SCHEMA, *_TOP_LEVEL])
            raise ScenarioError(f"{tname}: unknown table or key (known: {known})")
        if not isinstance(tval, Mapping):
            raise ScenarioError(f"{tname}: expected a table [{tname}]")
        for key in tval:
            if key not in SCHEMA[tname]:
                raise ScenarioError(f"{tname}.{key}: unknown key (known in [{tname}]: "
                                    f"{', '.join(SCHEMA[tname])})")
    for tname, keys in SCHEMA.items():
        tval = data.get(tname, {})
        out: dict[str, Any] = {}
        for key, spec in keys.items():
            if key in tval:
                out[key] = _check(f"{tname}.{key}", spec, tval[key])
            else:
                out[key] = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        resolved[tname] = out
        given[tname] = set(tval)
    _resolve_defaults(resolved)
    _cross_checks(resolved)
    return Scenario(top["name"], top["description"], resolved["run"], resolved["rig"],
                    resolved["patient"], resolved["controller"], resolved["task"], given)


def _resolve_defaults(r: dict[str, dict[str, Any]]) -> None:
    """Task-dependent defaults (the keys whose schema default is ``None``)."""
    kind = r["task"]["kind"]
    if r["run"]["duration_s"] is None:
        r["run"]["duration_s"] = DEFAULT_DURATION_S[kind]
    if r["rig"]["kind"] is None:
        r["rig"]["kind"] = "cylinder" if kind in BENCH_TASKS else "arm"
    if r["patient"]["attached"] is None:
        r["patient"]["attached"] = kind in ("oscillate", "reach_game", "zero_force", "push")
    if r["patient"]["effort"] is None:
        r["patient"]["effort"] = {"oscillate": "oscillate", "reach_game": "reach"}.get(
            kind, "relaxed")
    if r["task"]["force_n"] is None:
        r["task"]["force_n"] = 20.0 if kind == "force_hold" else 0.0
    if r["task"]["push_n"] is None:
        r["task"]["push_n"] = r["patient"]["arm_weight_n"]


def _cross_checks(r: dict[str, dict[str, Any]]) -> None:
    kind = r["task"]["kind"]
    rig = r["rig"]["kind"]
    if kind in BENCH_TASKS and rig != "cylinder":
        raise ScenarioError(f"rig.kind: task {kind!r} runs on the cylinder bench, not {rig!r}")
    if kind not in BENCH_TASKS and rig != "arm":
        raise ScenarioError(f"rig.kind: task {kind!r} needs the arm, not {rig!r}")
    if kind == "min_jerk" and r["task"]["from_m"] == r["task"]["to_m"]:
        raise ScenarioError("task.to_m: must differ from task.from_m")
    if kind == "oscillate" and not r["patient"]["attached"]:
        raise ScenarioError("patient.attached: the oscillate task needs the patient's arm "
                            "(the patient moves the arm)")
    if kind == "oscillate" and r["patient"]["effort"] != "oscillate":
        raise ScenarioError("patient.effort: the oscillate task needs effort 'oscillate'")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        For a file that is not valid TOML (with the parser's line and column) or that
        fails :func:`parse_scenario`.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p.name}: not valid TOML: {exc}") from exc
    scenario = parse_scenario(data)
    if not scenario.name:
        scenario = Scenario(p.stem, scenario.description, scenario.run, scenario.rig,
                            scenario.patient, scenario.controller, scenario.task,
                            scenario.given)
    return scenario


# ----------------------------------------------------------------------- onto the stack
_RIG_KEYS = ("supply_kpa", "tube_length_m", "leak_scale", "sensor_noise_scale",
             "accel_offset_v")
_PATIENT_KEYS = ("attached", "arm_weight_n", "upper_arm_in", "shoulder_offset_in",
                 "impairment", "strength", "weak_spot_m", "effort")


def rig_overrides(s: Scenario) -> dict[str, dict[str, Any]]:
    """Nested overrides for ``control.rig.sim.SimConfig.from_overrides``.

    Every rig key is passed (the schema's defaults equal the plant's nominal values);
    the patient group is passed on the arm only.
    """
    out: dict[str, dict[str, Any]] = {"rig": {k: s.rig[k] for k in _RIG_KEYS}}
    if s.rig["kind"] == "arm":
        patient = {k: s.patient[k] for k in _PATIENT_KEYS}
        patient["weak_spot_m"] = tuple(patient["weak_spot_m"])
        out["patient"] = patient
    return out


#: scenario key -> (ControllerGains field, how many leading entries it sets; 0 = scalar)
GAIN_KEYS: dict[str, tuple[str, int]] = {
    "kp_n_m": ("K_P", 3),
    "kd_n_s_m": ("K_D", 3),
    "lambda_1_s": ("Lambda", 3),
    "gamma": ("Gamma_inv", 3),
    "forgetting_s": ("tau_f_s", 0),
    "p0_margin_kpa": ("p_0_margin_pa", 0),
    "p_filter_hz": ("p_filter_hz", 0),
    "exhaust_handover": ("exhaust_handover", 0),
}
#: Scenario units -> the controller's SI units, for the keys that differ.
_GAIN_SCALE = {"p0_margin_kpa": 1e3}


def controller_options(s: Scenario) -> dict[str, Any]:
    """Options for ``control.controller.ControllerParams.build``.

    The gains a scenario sets replace the x, y, z entries of the controller's default
    vectors (the theta_z axis has other units and keeps its default).
    """
    c = s.controller
    opts: dict[str, Any] = {
        "estimator": c["estimator"],
        "smoothing": c["smoothing"],
        "adaptation": c["adaptation"],
        "leak_adaptation": c["leak_adaptation"],
        "valve_map": s.rig["valve_map"],
        "prior": c["prior"],
    }
    set_gains = {k: c[k] for k in GAIN_KEYS if c[k] is not None}
    if set_gains:
        from control.params.gains import ControllerGains

        base = ControllerGains()
        gains: dict[str, Any] = {}
        for key, value in set_gains.items():
            fname, n = GAIN_KEYS[key]
            if n == 0:
                gains[fname] = float(value) * _GAIN_SCALE.get(key, 1.0)
            else:
                vec = [float(v) for v in getattr(base, fname)]
                vec[:n] = [float(value)] * n
                gains[fname] = tuple(vec)
        opts["gains"] = gains
    return opts


def task_spec(s: Scenario) -> tuple[str, dict[str, Any]] | None:
    """The runtime task ``(kind, options)`` a scenario starts, or ``None``.

    ``oscillate`` runs no task (the runtime stays INACTIVE, estimator only); ``push``
    holds the hand (the push itself is applied by the runner).
    """
    t = s.task
    kind = t["kind"]
    if kind == "position_sine":
        return kind, {k: t[k] for k in ("axis", "amplitude_m", "frequency_hz", "fade_in_s")}
    if kind == "min_jerk":
        return kind, {k: t[k] for k in ("axis", "from_m", "to_m", "peak_speed_m_s")}
    if kind == "force_sine":
        return kind, {k: t[k] for k in ("force_amplitude_n", "frequency_hz", "force_n")}
    if kind == "force_hold":
        return kind, {"force_n": t["force_n"]}
    if kind == "reach_game":
        opts: dict[str, Any] = {"peak_speed_m_s": t["peak_speed_m_s"]}
        if t["targets"] is not None:
            opts["targets"] = t["targets"]
        return kind, opts
    if kind == "zero_force":
        return kind, {}
    if kind == "push":
        return "hold", {}
    return None  # oscillate


def schema_table() -> str:
    """Markdown tables of the schema (for ``docs/scenarios.md``)."""
    lines: list[str] = []
    for tname, keys in SCHEMA.items():
        lines += [f"### `[{tname}]`", "", "| key | type | default | unit | allowed | meaning |",
                  "|---|---|---|---|---|---|"]
        for key, spec in keys.items():
            if spec.choices:
                allowed = " / ".join(f'"{c}"' for c in spec.choices)
            elif spec.lo is not None:
                lo = f"({spec.lo:g}" if spec.lo_open else f"[{spec.lo:g}"
                allowed = f"{lo}, {spec.hi:.10g}]"
            else:
                allowed = ""
            d = spec.default
            shown = "task-dependent" if d is None else (
                str(d).lower() if isinstance(d, bool) else
                f'"{d}"' if isinstance(d, str) else
                "[" + ", ".join(f"{v:g}" for v in d) + "]" if isinstance(d, tuple) else f"{d:g}")
            lines.append(f"| `{key}` | {spec.kind} | {shown} | {spec.unit} | {allowed} "
                         f"| {spec.doc} |")
        lines.append("")
    return "\n".join(lines)
