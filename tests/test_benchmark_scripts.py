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
        ("bench_train.py", ["--iterations", "2"]),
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
        (row,) = json.loads(out.read_text())["rows"]
        assert row["num_envs"] == 4
        assert all(value > 0 for key, value in row.items() if key.endswith("_per_s"))
        assert "env k/s" in result.stdout
