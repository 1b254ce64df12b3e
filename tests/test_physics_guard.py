"""scripts/physics_guard.py: figures are compared with the reference's within the tolerance (falls as a
share of the episodes), a setting reaches both simulators, and a short CPU run writes its verdict."""

from __future__ import annotations

import json
import math

from script_runs import ROOT, SCRIPTS, import_script, run

from configs.physics import parse_setting
from configs.serialize import to_dict
from qw_warp.policy.jax_policy import load_policy

guard = import_script("physics_guard")

REFERENCE = {"impact_velocity_left": 0.3, "peak_force_left": 400.0, "vx": 0.4, "falls": 0.0, "episodes": 20.0}


def test_a_figure_passes_within_the_tolerance_and_fails_beyond_it():
    within = {**REFERENCE, "impact_velocity_left": 0.30 * 1.04, "peak_force_left": 400.0 * 0.96}
    rows = guard.compare(REFERENCE, within, 0.05)
    assert set(rows) == {"impact_velocity_left", "peak_force_left", "vx", "falls"}
    assert all(row["passed"] for row in rows.values())
    assert math.isclose(rows["impact_velocity_left"]["difference"], 0.04)
    assert math.isclose(rows["peak_force_left"]["difference"], -0.04)

    beyond = {**REFERENCE, "vx": 0.40 * 0.94}
    rows = guard.compare(REFERENCE, beyond, 0.05)
    assert not rows["vx"]["passed"] and rows["impact_velocity_left"]["passed"]
    assert math.isclose(rows["vx"]["difference"], -0.06)


def test_falls_count_as_a_share_of_the_episodes_and_a_missing_figure_fails():
    assert guard.compare(REFERENCE, {**REFERENCE, "falls": 1.0}, 0.05)["falls"]["passed"]  # 1 of 20
    assert not guard.compare(REFERENCE, {**REFERENCE, "falls": 2.0}, 0.05)["falls"]["passed"]  # 2 of 20
    assert not guard.compare(REFERENCE, {**REFERENCE, "vx": math.nan}, 0.05)["vx"]["passed"]


def test_the_setting_replaces_the_policys_training_physics_only():
    policy = load_policy(ROOT / "policies" / "quiet")
    sim = parse_setting("new:cone=elliptic,njmax=128")
    changed = guard.with_physics(policy, sim)
    assert changed.env_config.sim == sim
    assert changed.env_config.noise_penalty == policy.env_config.noise_penalty
    assert policy.env_config.sim != sim  # the loaded policy is left as it was
    assert to_dict(changed.env_config.sim)["cone"] == "elliptic"


def test_a_short_cpu_run_compares_two_settings_and_writes_its_verdict(tmp_path):
    out = tmp_path / "guard.json"
    result = run(
        SCRIPTS / "physics_guard.py",
        "--settings", "old", "new:cone=elliptic",
        "--episodes", "2", "--warmup-s", "0.5", "--duration-s", "1.5",
        "--out", out,
        cwd=ROOT,
    )  # fmt: skip
    assert result.returncode in (0, 1), result.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report["reference"] == "old" and report["machine"]["card"]
    assert report["settings"]["new:cone=elliptic"]["sim"]["cone"] == "elliptic"
    rows = report["comparisons"]["new:cone=elliptic"]["quiet K=1"]
    # The elliptic cone reaches the simulator: the walk is not the reference's to the last bit.
    assert any(row["difference"] != 0.0 for row in rows.values() if not math.isnan(row["difference"]))
    assert report["passed"] == (result.returncode == 0)
    assert ("guard: passed" in result.stdout) == report["passed"]
    assert set(report["settings"]["old"]["sim2sim"]) == {"quiet K=0", "quiet K=1"}
