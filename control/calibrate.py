"""``pneuwrex calibrate``: learn the device's own weight map, with no patient attached.

The orthosis carries its own weight; a new patient's session starts from this map
plus the patient's arm weight (``control.controller.prior_weights``) instead of from
zero. The calibration runs the reaching game for a minute with nobody in the
orthosis and saves the learned state, like the valve characterization is saved.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from control import controller as ctl
from control.runtime.api import Mode, TaskSpec

__all__ = ["add_arguments", "calibrate_device", "main"]


def calibrate_device(runtime, seconds: float = 60.0, progress: bool = True,
                     rig=None) -> dict:
    """Run the reaching game on ``runtime`` for ``seconds`` and return the learned state.

    The pressure transducers are zeroed first (``control.compose.zero_transducers``;
    ``rig``, when the simulated arm, is held at its start pose meanwhile).
    """
    from tqdm import tqdm

    from control.compose import zero_transducers

    zero_transducers(runtime, rig)
    runtime.start_task(TaskSpec("reach_game", {"peak_speed_m_s": 0.15, "rest_s": 0.3}))
    steps = max(1, int(seconds))
    for _ in tqdm(range(steps), desc="calibrating", unit="s", disable=not progress):
        runtime.run_for(seconds / steps)
        if runtime.mode is not Mode.ACTIVE:
            trip = runtime.last_trip.message if runtime.last_trip else runtime.mode.value
            raise RuntimeError(f"calibration stopped: {trip}")
    game = runtime.snapshot().game or {}
    learned = runtime.export_learned()
    learned["provenance"] = {
        "made_by": "pneuwrex calibrate",
        "seconds": seconds,
        "targets_reached": game.get("reached"),
        "targets_shown": game.get("shown"),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return learned


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", default="sim", help="'sim' (default)")
    parser.add_argument("--seconds", type=float, default=60.0, help="calibration time")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated rig")
    parser.add_argument("--out", type=Path, default=ctl.DEVICE_MAP_PATH, help="map file")


def main(args: argparse.Namespace) -> int:
    if args.rig != "sim":
        print("pneuwrex calibrate: only --rig sim is supported so far", file=sys.stderr)
        return 2
    from control.compose import build_sim_runtime

    runtime, _rig = build_sim_runtime(
        seed=args.seed,
        rig_overrides={"patient": {"attached": False}},
        controller={"prior": "none"},
    )
    try:
        learned = calibrate_device(runtime, args.seconds, rig=_rig)
    except RuntimeError as exc:
        print(f"pneuwrex calibrate: {exc}", file=sys.stderr)
        return 1
    finally:
        runtime.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(learned, indent=1) + "\n")
    print(f"wrote {args.out} ({learned['provenance']['targets_reached']} targets reached)")
    return 0
