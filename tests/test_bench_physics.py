"""scripts/bench_physics.py: settings parse into SimConfigs, MuJoCo Warp's event trace folds into the named
phases, budgets are recommended from measured needs, and a CPU run with a few worlds writes its JSON
(timings are measured, not tested)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import subprocess
import sys

import pytest
from script_runs import ROOT, import_script

from configs import physics
from configs.env import SimConfig
from qw_warp.errors import ConfigError

bench = import_script("bench_physics")


def test_settings_are_presets_with_simconfig_fields_overridden():
    assert physics.parse_setting("old") == physics.OLD
    assert physics.OLD.collisions == "full" and (physics.OLD.nconmax, physics.OLD.njmax) == (64, 400)
    assert physics.parse_setting("new").collisions == "walking"
    assert physics.parse_setting("new") == SimConfig()  # training's defaults
    variant = physics.parse_setting("new:cone=elliptic,njmax=128,tolerance=1e-6")
    assert variant == dataclasses.replace(physics.PRESETS["new"], cone="elliptic", njmax=128, tolerance=1e-6)
    for bad, message in (
        ("newest", "unknown preset"),
        ("new:colour=red", "not FIELD=VALUE"),
        ("new:njmax", "not FIELD=VALUE"),
        ("new:cone=round", "must be one of"),
        ("new:njmax=many", "is not a int"),
    ):
        with pytest.raises(ConfigError, match=message):
            physics.parse_setting(bad)


def test_the_event_trace_folds_into_the_named_phases():
    # MuJoCo Warp's trace of two mjw.step calls (ms per call), shaped as EventTracer.trace() returns it
    collision = (
        (1.0, 1.0),
        {"nxn_broadphase": ((0.25, 0.25), {}), "primitive_narrowphase": ((0.5, 0.5), {})},
    )
    position = ((1.5, 1.5), {"collision": collision, "make_constraint": ((0.3, 0.3), {})})
    forward = ((3.0, 3.0), {"fwd_position": position, "solve": ((1.2, 1.2), {})})
    trace = {"step": ((4.0, 4.0), {"forward": forward, "implicit": ((0.5, 0.5), {})})}
    flat = bench.flatten_trace(trace)
    assert flat["step.forward.fwd_position.collision.nxn_broadphase"] == pytest.approx(0.5)
    iteration = ((0.2, 0.2, 0.2), {"_linesearch": ((0.15, 0.15, 0.15), {})})
    fixed = bench.flatten_trace({"step": ((5.0,), {"solve": ((1.0,), {"_solver_iteration": iteration})})})
    phases = bench.phase_breakdown(bench.add_traces(flat, {}), fixed, physics_steps=2)
    us = phases["us_per_step"]
    assert list(us) == list(bench.PHASES)
    expected = {"broadphase": 250, "narrowphase": 750, "constraint": 300, "solver": 1200, "integration": 500}
    for name, value in expected.items():
        assert us[name] == pytest.approx(value)
    assert us["other"] == pytest.approx(4000 - sum(expected.values()))
    assert phases["step_us"] == pytest.approx(4000)
    assert phases["linesearch_share_of_iterations"] == pytest.approx(0.75)


def test_budgets_are_the_largest_need_times_the_margin():
    def row(collisions: str, cone: str, nconmax: int, njmax: int) -> dict:
        return {
            "sim": {"collisions": collisions, "cone": cone},
            "nconmax_needed": nconmax,
            "njmax_needed": njmax,
        }

    rows = [
        row("walking", "pyramidal", 20, 112),
        row("walking", "pyramidal", 30, 150),
        row("full", "elliptic", 9, 50),
    ]
    full, walking = bench.recommend(rows, margin=1.25)
    assert (full["collisions"], full["cone"], full["nconmax"], full["njmax"]) == ("full", "elliptic", 12, 64)
    assert (walking["nconmax_needed"], walking["njmax_needed"], walking["rows"]) == (30, 150, 2)
    assert (walking["nconmax"], walking["njmax"]) == (38, 192)  # 37.5 -> 38; 187.5 -> 192 (multiple of 8)


def test_a_cpu_run_with_a_few_worlds_writes_every_figure(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "bench_physics.json"
    command = [sys.executable, str(ROOT / "scripts" / "bench_physics.py"), "--device", "cpu"]
    command += ["--num-envs", "2", "--warmup-steps", "3", "--window-steps", "2", "--repeats", "1"]
    command += ["--settings", "old", "new:tolerance=1e-6", "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report["machine"]["card"] == "cpu" and report["machine"]["commit"]
    assert "--settings" in report["machine"]["command"]
    assert [(s["state"], s["num_envs"]) for s in report["streams"]] == [("walk", 2), ("random", 2)]
    rows = report["rows"]
    assert [(r["state"], r["setting"]) for r in rows] == [
        ("walk", "old"),
        ("walk", "new:tolerance=1e-6"),
        ("random", "old"),
        ("random", "new:tolerance=1e-6"),
    ]
    for row in rows:
        assert row["num_envs"] == 2 and row["physics_steps_per_s"] > 0
        assert row["max_contacts_per_world"] > 0 and row["max_nefc_per_world"] > 0  # feet on the floor
        assert row["njmax_needed"] == row["max_nefc_per_world"]
        assert row["overflow"] == [] and row["phases"] is None  # phases need CUDA events
        assert 1 <= row["solver_niter_mean"] <= row["solver_niter_max"] <= row["sim"]["iterations"]
    assert rows[1]["sim"]["tolerance"] == 1e-6 and rows[1]["sim"]["collisions"] == "walking"
    recommended = {(r["collisions"], r["cone"]): r for r in report["recommended"]}
    assert set(recommended) == {("full", "pyramidal"), ("walking", "pyramidal")}
    for entry in recommended.values():
        assert entry["njmax"] >= 1.25 * entry["njmax_needed"] and entry["njmax"] % 8 == 0
        assert entry["nconmax"] >= 1.25 * entry["nconmax_needed"]
    assert "recommended for walking / pyramidal" in result.stdout
