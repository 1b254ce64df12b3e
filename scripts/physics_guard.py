"""The faithfulness guard of a physics change: one shipped policy walked under a reference setting and
under each other setting, with the evaluation's own metrics; every figure must agree.

    python scripts/physics_guard.py --policy policies/quiet --settings old new:nconmax=48,njmax=192 \\
        --out docs/benchmarks/physics_guard.json

Each setting (``configs.physics``: ``PRESET`` or ``PRESET:field=value,...``) replaces the physics the
policy was trained with (its ``policy.json``'s ``env_config.sim``) in the evaluation's main settings
(``scripts/evaluate.py --quick``: vx = 0.4 m/s at every K the policy was trained for), in MuJoCo Warp
and in the C MuJoCo sim-to-sim check, which builds its model from the same setting. Per main setting
and foot the guard compares, against the first setting:

* the pooled impact velocity over every contact onset and the pooled touchdown velocity (m/s),
* the mean peak contact force of the impacts (N),
* the forward speed (m/s),

each within ``--tolerance`` (5 %) relative, and the falls within ``--tolerance`` of the episodes; and
under every setting the C MuJoCo sim-to-sim check must pass (the evaluation's 2 %). The verdict and
every figure go to ``--out`` (JSON with machine, date, commit and command); the exit status is 1 when
the guard fails.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import TYPE_CHECKING, Any, Literal

from configs.env import SimConfig
from configs.physics import parse_setting
from configs.serialize import to_dict
from configs.validation import NAMES, Number, check_fields
from qw_warp.checks import check_output_file
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.files import write_json
from qw_warp.policy.folder import check_policy_folder
from qw_warp.sim.metrics import FEET, relative_difference

if TYPE_CHECKING:
    from qw_warp.policy.jax_policy import ShippedPolicy

ROOT = pathlib.Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class GuardArgs:
    policy: pathlib.Path = ROOT / "policies" / "quiet"
    """Policy folder (policy.onnx + policy.json)."""
    settings: tuple[str, ...] = ("old", "new:nconmax=48,njmax=192")
    """Physics settings; the first is the reference the others are compared with."""
    episodes: int = 16
    """Independent episodes per main setting and per C MuJoCo run."""
    warmup_s: float = 2.0
    """Seconds left out before the statistics (gait start-up)."""
    duration_s: float = 10.0
    """Seconds of steady walking measured."""
    tolerance: float = 0.05
    """Largest relative difference of a figure from the reference's (and of falls, as a fraction of
    the episodes)."""
    device: Literal["cuda", "cpu"] = "cpu"
    """Warp and JAX device of the Warp evaluation (C MuJoCo runs on the CPU)."""
    seed: int = 0
    """Seed of the episodes' initial noise, observation noise and random streams."""
    out: pathlib.Path | None = None
    """Write the verdict and every figure as JSON to this file."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here."""


RULES = {
    "settings": NAMES,
    "episodes": Number(low=2, high=100000, integer=True),
    "warmup_s": Number(low=0.0, high=600.0),
    "duration_s": Number(low=0.0, high=3600.0, low_open=True),
    "tolerance": Number(low=0.0, high=1.0, low_open=True),
    "seed": Number(low=0, high=2**31 - 1, integer=True),
}
"""Range rules of ``GuardArgs`` (``configs.validation``)."""


def validate(args: GuardArgs) -> dict[str, SimConfig]:
    """Every argument checked before anything loads or runs; returns the settings by their text."""
    if len(args.settings) < 2:
        raise ConfigError("--settings needs a reference and at least one setting to compare with it")
    check_fields(args, RULES)
    settings = {text: parse_setting(text) for text in args.settings}
    from qw_warp.sim.metadata import check_against_model

    check_policy_folder(args.policy, "--policy", check_against_model)
    if args.out is not None:
        check_output_file(args.out, "--out")
    return settings


def guard_figures(main: dict[str, Any]) -> dict[str, float]:
    """The figures the guard compares, from one main setting's summary
    (``qw_warp.evaluation.evaluate.summarize``)."""
    figures: dict[str, float] = {}
    for foot in FEET:
        events = main["impacts"][foot]
        figures[f"impact_velocity_{foot}"] = events["impacts"]["velocity_pooled"]
        figures[f"touchdown_velocity_{foot}"] = events["touchdown"]["velocity_pooled"]
        figures[f"peak_force_{foot}"] = events["impacts"]["peak_force"]["mean"]
    figures["vx"] = main["tracking"]["vx"]["mean"]
    figures["falls"] = float(main["falls"])
    figures["episodes"] = float(main["episodes"])
    return figures


def compare(reference: dict[str, float], other: dict[str, float], tolerance: float) -> dict[str, Any]:
    """Each figure's relative difference from the reference's and whether it is within ``tolerance``;
    falls differ by at most ``tolerance`` of the episodes. A figure missing in one (NaN) fails."""
    rows: dict[str, Any] = {}
    for name, value in reference.items():
        if name == "episodes":
            continue
        if name == "falls":
            difference = abs(other[name] - value) / reference["episodes"]
        else:
            difference = relative_difference(other[name], value)
        rows[name] = {
            "reference": value,
            "value": other[name],
            "difference": difference,
            "passed": bool(abs(difference) <= tolerance),
        }
    return rows


def with_physics(policy: ShippedPolicy, sim: SimConfig) -> ShippedPolicy:
    """The policy with its training physics replaced by ``sim`` (``policy.json`` untouched)."""
    metadata = json.loads(json.dumps(policy.metadata))
    metadata["env_config"]["sim"] = to_dict(sim)
    return dataclasses.replace(policy, metadata=metadata)


def main(args: GuardArgs) -> None:
    settings = validate(args)
    from qw_warp.evaluation.report import Protocol, run_report
    from qw_warp.policy.jax_policy import load_policy
    from qw_warp.provenance import machine

    policy = load_policy(args.policy)
    protocol = Protocol(
        episodes=args.episodes,
        warmup_s=args.warmup_s,
        duration_s=args.duration_s,
        full=False,
        mujoco=True,
        device=args.device,
        seed=args.seed,
    )
    evaluated: dict[str, Any] = {}
    for text, sim in settings.items():
        print(f"[{text}]")
        results, _ = run_report([with_physics(policy, sim)], protocol, log=lambda line: print(f"  {line}"))
        evaluated[text] = {
            "sim": to_dict(sim),
            "figures": {name: guard_figures(s) for name, s in results["main"].items()},
            "sim2sim": {
                name: {key: check[key] for key in check if key not in ("warp", "mujoco")}
                for name, check in results["sim2sim"].items()
            },
        }
    reference_text, *others = settings
    reference = evaluated[reference_text]
    comparisons: dict[str, Any] = {}
    passed = all(c["passed"] for e in evaluated.values() for c in e["sim2sim"].values())
    for text in others:
        comparisons[text] = {
            name: compare(figures, evaluated[text]["figures"][name], args.tolerance)
            for name, figures in reference["figures"].items()
        }
        passed &= all(row["passed"] for rows in comparisons[text].values() for row in rows.values())

    print(f"\nagainst {reference_text} (tolerance {args.tolerance:.0%}; falls as a share of the episodes)")
    names = list(next(iter(reference["figures"].values())))
    names.remove("episodes")
    print(f"{'setting':<28} {'main':<12} " + " ".join(f"{n:>22}" for n in names))
    for text, by_main in comparisons.items():
        for label, rows in by_main.items():
            cells = [
                f"{rows[n]['value']:8.3f} {rows[n]['difference']:+7.1%}{' ' if rows[n]['passed'] else '!'}"
                for n in names
            ]
            print(f"{text:<28} {label:<12} " + " ".join(f"{c:>22}" for c in cells))
    for text, entry in evaluated.items():
        for label, check in entry["sim2sim"].items():
            print(f"C MuJoCo sim-to-sim {text} {label}: {'passed' if check['passed'] else 'FAILED'}")
    print(f"guard: {'passed' if passed else 'FAILED'}")
    if args.out is not None:
        report = {
            "machine": machine(args.commit),
            "policy": str(args.policy),
            "protocol": dataclasses.asdict(protocol),
            "tolerance": args.tolerance,
            "reference": reference_text,
            "settings": evaluated,
            "comparisons": comparisons,
            "passed": passed,
        }
        write_json(args.out, report)
        print(f"results: {args.out}")
    if not passed:
        raise SystemExit(1)


if __name__ == "__main__":
    run(main, GuardArgs, description=__doc__)
