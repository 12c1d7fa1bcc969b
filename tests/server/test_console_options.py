"""The console's task options reach the runtime: gains first, then the task."""

import pytest

from control.params.gains import ControllerGains
from control.runtime.api import TaskSpec
from server.compose import ConsoleRuntime, console_gains, console_task, game_targets


class Recorder:
    def __init__(self):
        self.calls = []

    def set_params(self, changes):
        self.calls.append(("params", changes))

    def start_task(self, task):
        self.calls.append(("start", task))


def test_assistance_scales_and_forgetting_become_gains():
    base = ControllerGains()
    g = console_gains({"assistance": {"kp_scale": 0.5, "kd_scale": 2.0}, "forgetting": 0.05})
    assert g["K_P"][:3] == tuple(0.5 * v for v in base.K_P[:3])
    assert g["K_P"][3] == base.K_P[3]  # theta_z keeps its own gain
    assert g["K_D"][:3] == tuple(2.0 * v for v in base.K_D[:3])
    assert g["tau_f_s"] == pytest.approx(20.0)
    assert console_gains({"forgetting": 0})["tau_f_s"] == 0.0
    with pytest.raises(ValueError):
        console_gains({"assistance": {"kp_scale": -1}})


def test_console_runtime_sets_gains_before_starting_the_task():
    rec = Recorder()
    spec = TaskSpec("reach_game", {"target_set": "grid", "reach_range_m": 0.1, "n_targets": 4,
                                   "forgetting": 0.1, "assistance": {"kp_scale": 1.0}})
    ConsoleRuntime(rec).start_task(spec)
    kinds = [c[0] for c in rec.calls]
    assert kinds == ["params", "start"]
    task = rec.calls[1][1]
    assert "forgetting" not in task.options and "assistance" not in task.options
    assert task.options["targets"] == game_targets("grid", 0.1, 4)


def test_console_task_without_gains_sends_only_the_task():
    rec = Recorder()
    ConsoleRuntime(rec).start_task(TaskSpec("zero_force", {}))
    assert [c[0] for c in rec.calls] == ["start"]
    assert console_task(TaskSpec("zero_force", {})).options == {}
