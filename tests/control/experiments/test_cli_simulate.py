"""``pneuwrex simulate``: refuses a bad file before running, prints metrics as JSON."""

import json

import numpy as np
import pytest

from control import cli
from control.experiments import report


def test_bad_scenario_exits_2_naming_the_key(tmp_path, capsys, monkeypatch):
    import control.experiments.runner as runner

    def boom(*a, **k):  # the runner must not be reached
        raise AssertionError("ran a scenario that failed validation")

    monkeypatch.setattr(runner, "run_scenario", boom)
    p = tmp_path / "bad.toml"
    p.write_text("[controller]\nestimator = 'kalman'\nkp = 3\n", encoding="utf-8")
    assert cli.main(["simulate", str(p)]) == 2
    err = capsys.readouterr().err
    assert "controller.kp: unknown key" in err


@pytest.mark.slow
def test_simulate_prints_metrics_and_writes_outputs(tmp_path, capsys):
    p = tmp_path / "hold.toml"
    p.write_text("[run]\nduration_s = 1.0\n[task]\nkind = 'force_hold'\nforce_n = 15\n",
                 encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["simulate", str(p), "--json", "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line
    data = json.loads(line)
    m = data["metrics"]
    for key in ("realtime_factor", "air_used_g", "mean_chamber_pressure_kpa",
                "supervisor_trips", "mean_force_error_n", "leak_estimates_kg_s"):
        assert key in m
    assert data["scenario"]["task"]["force_n"] == 15.0
    assert data["scenario"]["rig"]["kind"] == "cylinder"
    assert (out / "overview.png").stat().st_size > 1000
    series = np.load(out / "series.npz")
    assert series["t_s"].shape[0] == 1000  # one row per 1 ms tick
    assert json.loads((out / "metrics.json").read_text())["metrics"]["air_used_g"] > 0


def test_jsonable_replaces_non_finite_numbers():
    data = {"a": float("nan"), "b": [np.float64(1.5), float("inf")], "c": np.arange(2)}
    assert report.jsonable(data) == {"a": None, "b": [1.5, None], "c": [0, 1]}
    json.dumps(report.jsonable(data), allow_nan=False)


def test_quick_plan_is_shorter_and_skips_the_harsh_sweep():
    q, f = report.plan(True), report.plan(False)
    assert not q.harsh and f.harsh
    assert f.sine_s == 90.0 and f.minjerk_s == 90.0 and f.reach_s == 300.0
    assert set(f.fig13_hz) == {1.0, 2.0, 4.0, 10.0, 20.0, 40.0}
    assert q.sine_s < f.sine_s and q.reach_s < f.reach_s
    # the quick windows still fit: 10 s + 2 s for Fig. 14, 20 s + 20 s for Fig. 15
    assert q.sine_s >= 12.0 and q.minjerk_s >= 40.0


def test_full_plan_also_runs_figs_14_and_15_from_the_papers_start():
    full = {key: sc for key, sc, _keep in report._jobs(report.plan(False))}
    quick = {key for key, _sc, _keep in report._jobs(report.plan(True))}
    zero = sorted(k for k in full if k.endswith(report.FROM_ZERO))
    assert zero == ["fig14_0.5hz_from_zero", "fig14_1hz_from_zero", "fig14_2hz_from_zero",
                    "fig15_arm_from_zero", "fig15_no_arm_from_zero"]
    for key in zero:
        base = full[key.removesuffix(report.FROM_ZERO)]
        assert full[key].controller["prior"] == "none"
        assert base.controller["prior"] == "device+arm"
        assert full[key].task == base.task and full[key].patient == base.patient
    assert not any(k.endswith(report.FROM_ZERO) for k in quick)


def test_the_papers_force_law_runs_beside_ours_in_both_plans():
    for quick in (False, True):
        jobs = {key: sc for key, sc, _keep in report._jobs(report.plan(quick))}
        paper = sorted(k for k in jobs if k.endswith(report.PAPER_LAW))
        assert paper == ["fig11_butterworth_paper_law", "fig11_kalman_paper_law",
                         "fig13_20hz_paper_law", "fig13_40hz_paper_law"]
        for key in paper:
            c = jobs[key].controller
            assert c["p_filter_hz"] == 0.0 and c["exhaust_handover"] == 0.0
        assert jobs["fig11_kalman"].controller["p_filter_hz"] is None  # the default
