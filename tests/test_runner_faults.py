"""Faults injected into the robot runner mid-walk, over DDS against sim_robot.py on the loopback interface
(lockstep, as ``test_sim_robot.py`` runs them): a policy that returns NaN, one that raises, one that
returns 11 actions. The runner is ``scripts/deploy_g1.py``'s own (``serve``), with JAX, Warp and MuJoCo
unimportable, around a policy that turns faulty after some walking steps; what counts is what the
simulated robot received: damping within one control period of the fault, never a non-finite number,
and after an exception a second of damping, one ``error:`` line and a non-zero exit."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from test_sim_robot import DEPLOY, FAST_WALK, NO_JAX, QUIET, domain, start_sim_robot

from qw_warp.robot.g1_runner import DAMPING_HOLD_S

DT = 0.02
FAULT_STEP = 30
"""The walking step (since A) at which the policy turns faulty: 0.6 s into the walk."""
WALK_S = 4.0
FAULTS = {
    "NaN action": ("return np.full_like(super().infer(), np.nan)", "the policy returned a non-finite action"),
    "exception": ("raise RuntimeError('the policy broke')", "an error: RuntimeError: the policy broke"),
    "11 actions": ("return super().infer()[:, :11]", "the policy returned 11 actions, not 12"),
}
"""What the faulty policy's ``infer`` does from :data:`FAULT_STEP` on, and the cause the runner gives."""


def runner_code(fault: str, test: int) -> str:
    """A Python program that runs deploy_g1.py's runner with a policy that turns faulty."""
    return (
        NO_JAX
        + f"""
import pathlib
import numpy as np
sys.path.insert(0, {str(DEPLOY.parent)!r})
import deploy_g1
from qw_warp.policy.onnx_policy import OnnxPolicy


class FaultyPolicy(OnnxPolicy):
    def infer(self):
        if self.episode_step >= {FAULT_STEP}:
            {fault}
        return super().infer()


args = deploy_g1.DeployArgs(
    policy=pathlib.Path({str(QUIET)!r}), net="lo", domain={domain(test)}, lockstep=True,
    seconds={WALK_S}, wait_s=120.0, out=pathlib.Path("deploy.json"),
)
deploy_g1.validate(args)
deploy_g1.serve(args, FaultyPolicy(args.policy))
"""
    )


@dataclasses.dataclass
class FaultRun:
    runner: subprocess.CompletedProcess[str]
    deploy: dict[str, Any]
    applied: dict[str, list[Any]]
    """What the simulated robot applied (sim_robot.py --out's ``applied``)."""


def run_fault(tmp: pathlib.Path, fault: str, test: int) -> FaultRun:
    (tmp / "remote.json").write_text(json.dumps(FAST_WALK))
    net = ("--net", "lo", "--domain", str(domain(test)))
    sim = start_sim_robot(
        tmp,
        *net,
        "--lockstep",
        "--seconds",
        "8",
        "--gantry-s",
        "2.7",
        "--remote",
        "remote.json",
        "--out",
        "sim.json",
    )
    try:
        runner = subprocess.run(
            [sys.executable, "-c", runner_code(fault, test)],
            cwd=tmp,
            capture_output=True,
            text=True,
            timeout=600,
        )
        _, err = sim.communicate(timeout=300)
        assert sim.returncode == 0, err[-3000:]
    finally:
        sim.kill()
    return FaultRun(
        runner,
        json.loads((tmp / "deploy.json").read_text()),
        json.loads((tmp / "sim.json").read_text())["applied"],
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, FaultRun]:
    with concurrent.futures.ThreadPoolExecutor(len(FAULTS)) as pool:
        futures = {
            name: pool.submit(run_fault, tmp_path_factory.mktemp("fault"), code, 9 + i)
            for i, (name, (code, _)) in enumerate(FAULTS.items())
        }
    return {name: future.result() for name, future in futures.items()}


@pytest.mark.parametrize("name", list(FAULTS))
def test_a_fault_mid_walk_is_damped_within_one_period_and_nothing_non_finite_is_sent(
    runs: dict[str, FaultRun], name: str
) -> None:
    run = runs[name]
    transitions = [(t["from"], t["to"], t["cause"]) for t in run.deploy["transitions"]]
    assert [(a, b) for a, b, _ in transitions[:4]] == [
        ("passive", "stand"),
        ("stand", "hold"),
        ("hold", "walk"),
        ("walk", "damping"),
    ], transitions
    assert transitions[3][2] == FAULTS[name][1]
    walk = run.deploy["transitions"][2]["time"]
    fault = walk + FAULT_STEP * DT
    applied = {key: np.array(value, float) for key, value in run.applied.items()}
    for key in ("q", "dq", "kp", "kd", "tau"):
        assert np.isfinite(applied[key]).all(), key  # every LowCmd_ the robot received
    damping = ~applied["kp"].any(axis=1)
    time = applied["time"]
    assert not damping[(time >= walk - 1e-9) & (time < fault - 1e-9)].any()  # walking until the fault
    first = time[damping & (time >= fault - 1e-9)][0]
    assert first - fault <= DT + 1e-9  # damping within one control period
    assert damping[time >= first].all()  # and it latches
    assert (damping & (time >= first)).sum() * DT >= DAMPING_HOLD_S  # for a second at least


def test_an_exception_ends_the_run_with_one_error_line_after_a_second_of_damping(
    runs: dict[str, FaultRun],
) -> None:
    raised, nan = runs["exception"], runs["NaN action"]
    assert raised.runner.returncode == 2 and "Traceback" not in raised.runner.stderr
    (line,) = raised.runner.stderr.splitlines()
    assert line == (
        "error: the control loop stopped on RuntimeError: the policy broke; the robot was sent damping "
        f"for {DAMPING_HOLD_S:g} s"
    )
    assert raised.deploy["error"] == "RuntimeError: the policy broke"
    # A NaN action is a fault like a tilt: damping latches, the run goes on to its end and exits 0.
    assert nan.runner.returncode == 0 and nan.deploy["error"] is None, nan.runner.stderr[-2000:]
    assert nan.deploy["steps"]["time"][-1] == pytest.approx(WALK_S - DT)
