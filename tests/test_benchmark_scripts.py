"""The benchmark scripts run on the CPU and write their tables (numbers are not asserted: timings are
measured, not tested)."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_bench_env_and_bench_train_write_their_results(tmp_path: pathlib.Path) -> None:
    for script, extra in (
        ("bench_env.py", ["--rollout-steps", "4", "--repeats", "1"]),
        ("bench_train.py", ["--iterations", "2", "--settings", "old", "new", "--rollouts", "host_loop"]),
    ):
        out = tmp_path / f"{script}.json"
        result = subprocess.run(
            [
                sys.executable,
                str(ROOT / "scripts" / script),
                "--device",
                "cpu",
                "--num-envs",
                "4",
                *extra,
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert result.returncode == 0, result.stderr[-3000:]
        report = json.loads(out.read_text())
        assert report["machine"]["card"] == "cpu" and report["machine"]["commit"]
        rows = report["rows"]
        for row in rows:
            assert row["num_envs"] == 4
            assert all(value > 0 for key, value in row.items() if key.endswith("_per_s"))
        if script == "bench_env.py":  # the JAX-interface columns: the Python loop, Warp alone
            assert "loop/raw" in result.stdout
            assert {"env_loop_steps_per_s", "loop_fraction_of_physics", "warp_env_steps_per_s"} <= rows[
                0
            ].keys()
        else:  # one training run per physics setting, each against the first
            assert "train k/s" in result.stdout
            assert [(row["setting"], row["sim"]["collisions"]) for row in rows] == [
                ("old", "full"),
                ("new", "walking"),
            ]
            assert rows[0]["speedup"] == 1.0
            assert (
                abs(rows[1]["speedup"] - rows[1]["train_steps_per_s"] / rows[0]["train_steps_per_s"]) < 1e-12
            )


def test_bench_train_compares_a_batch_with_processes_side_by_side(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "batch.json"
    command = [sys.executable, str(ROOT / "scripts" / "bench_train.py"), "--device", "cpu", "--num-envs", "2"]
    command += [
        "--iterations",
        "3",
        "--settings",
        "new",
        "--rollouts",
        "host_loop",
        "--runs",
        "2",
        "--out",
        str(out),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    (row,) = [row for row in json.loads(out.read_text())["rows"] if "runs" in row]
    assert row["runs"] == 2 and row["entries"] == ["quiet_s0=quiet:0", "baseline_s0=baseline:0"]
    assert row["batch_steps_per_s"] > 0 and row["processes_steps_per_s"] > 0
    assert row["batch_vs_processes"] == row["batch_steps_per_s"] / row["processes_steps_per_s"]
    assert row["simulator_bytes_measured"] == row["simulator_bytes_formula"]  # 2 x 2 worlds, measured


def test_bench_scaling_writes_one_row_per_process_count(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "scaling.json"
    command = [sys.executable, str(ROOT / "scripts" / "bench_scaling.py"), "--device", "cpu"]
    command += ["--num-gpus", "1", "2", "--envs-per-gpu", "2", "--iterations", "2", "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    one, two = json.loads(out.read_text())["rows"]
    assert (one["num_envs"], two["num_envs"]) == (2, 4)
    assert one["speedup"] == one["efficiency"] == 1.0
    assert abs(two["speedup"] - two["train_steps_per_s"] / one["train_steps_per_s"]) < 1e-12
    assert abs(two["efficiency"] - two["speedup"] / 2) < 1e-12
    assert "efficiency %" in result.stdout


def test_bench_play_writes_one_row_per_configuration(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "play.json"
    command = [
        sys.executable,
        str(ROOT / "scripts" / "bench_play.py"),
        "--compare",
        str(ROOT / "policies" / "baseline"),
    ]
    result = subprocess.run(
        [*command, "--seconds", "0.4", "--warmup-s", "0", "--no-browser", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report["machine"]["card"] == "cpu" and "web RTF" in result.stdout
    rows = report["rows"]
    assert [row["policies"] for row in rows] == ["quiet", "quiet + baseline"]
    for row in rows:
        assert abs(row["max_real_time_factor"] - 20.0 / row["step_ms"]) < 1e-9  # 50 Hz control steps
        assert row["web_real_time_factor"] > 0 and row["frames_per_s"] > 0 and row["plots_per_s"] > 0
