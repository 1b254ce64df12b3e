"""The evaluation report of ``scripts/evaluate.py``: which settings each policy walks, what is computed of
them, and the targets they are checked against (its tables: ``qw_warp.evaluation.tables``; its figures:
``qw_warp.evaluation.figures``).

Per policy, in one Warp batch (``qw_warp.evaluation.evaluate.record``):

* the main setting, vx = 0.4 m/s at the nominal height (the paper's Tables 2-5), at every K the policy
  was trained for: the K sweep 0, 0.25, ..., 1 for ``quiet``, 0 for ``baseline``, 1 for ``ablation``;
* with the full protocol: a heat map of impact velocity over vx in {0.2, ..., 1.0} x K (``quiet``),
  the paper's Table 6 speeds, base-height tracking over 0.62-0.76 m, lateral and yaw-rate tracking, and
  100 N, 0.5 s lateral pushes from either side.

Then, in C MuJoCo (``qw_warp.evaluation.sim2sim``): the main setting at the training's physics (the sim-to-sim
check against the Warp figures) and on the stiff-contact reference (peak force, impulse and the sound
proxies). Sound levels are relative to the ``baseline`` policy of the same seed (or the first given).

A policy of Unitree's ``unitree_rl_lab`` (``qw_warp.policy.unitree``) walks the same plan in C MuJoCo at
the training's physics instead of the Warp batch (so it has no paired sim-to-sim check), and the
stiff-contact reference likewise. It takes no K, so it walks each setting once, labelled by its
folder's name; it takes no base-height command, so the height settings are not applicable to it, and
neither is a velocity setting outside the command ranges its deploy code clamps the command to.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from qw_warp.errors import ConfigError
from qw_warp.evaluation.evaluate import PUSH_FORCE_N, Recording, Setting, record, summarize
from qw_warp.evaluation.stats import fmt, mean_ci, relative_level_db
from qw_warp.policy.jax_policy import ShippedPolicy
from qw_warp.policy.unitree import SOURCE
from qw_warp.policy.unitree_env import UnitreePolicy
from qw_warp.sim.metrics import (
    FEET,
    NO_K,
    SIM2SIM_TOLERANCE,
    policy_seed,
    relative_difference,
    trained_ks,
)

HEATMAP_SPEEDS = (0.2, 0.4, 0.6, 0.8, 1.0)
TABLE6_SPEEDS = (0.2, 0.3, 0.4, 0.5, 0.6)
HEIGHTS = (0.62, 0.66, 0.70, 0.74, 0.76)
LATERAL = (("vy +0.3", Setting(vx=0.0, vy=0.3)), ("vy -0.3", Setting(vx=0.0, vy=-0.3)))
YAW = (("yaw +0.5", Setting(vx=0.0, yaw_rate=0.5)), ("yaw -0.5", Setting(vx=0.0, yaw_rate=-0.5)))
PUSHES = (("leftward", PUSH_FORCE_N), ("rightward", -PUSH_FORCE_N))


@dataclasses.dataclass(frozen=True)
class Protocol:
    """How much of the evaluation to run and with how many episodes."""

    episodes: int = 16
    """Episodes per main setting (vx = 0.4 m/s, each trained K) and per C MuJoCo run."""
    sweep_episodes: int = 8
    """Episodes per setting of the heat map, Table 6, height and velocity tracking."""
    push_trials: int = 20
    """Pushed episodes per side and K."""
    warmup_s: float = 2.0
    """Seconds left out of the statistics (the gait's start)."""
    duration_s: float = 10.0
    """Seconds measured after the warm-up."""
    full: bool = True
    """Run the heat map, Table 6, height, velocity and push settings (else the main settings only)."""
    mujoco: bool = True
    """Run the C MuJoCo sim-to-sim check and the stiff-contact reference."""
    device: str = "cpu"
    seed: int = 0
    randomize: bool = False
    """Randomise sole friction and added mass per episode, as in training."""


EvaluatedPolicy = ShippedPolicy | UnitreePolicy
"""A policy the report evaluates: qw-warp's own, or one of ``unitree_rl_lab``."""


def policy_ks(policy: EvaluatedPolicy) -> tuple[float | None, ...]:
    """The K values a policy walks at: ``trained_ks`` for qw-warp's, ``(None,)`` (no K command) for a
    ``unitree_rl_lab`` policy."""
    return (None,) if isinstance(policy, UnitreePolicy) else trained_ks(policy.metadata)


def k_text(k: float | None) -> str:
    """A K as the report's keys write it: ``0.25``, or :data:`NO_K`."""
    return NO_K if k is None else f"{k:g}"


def policy_labels(policies: list[EvaluatedPolicy]) -> list[str]:
    """``quiet``, ``baseline``...; with ``sN`` appended where a variant is given with several seeds; a
    ``unitree_rl_lab`` policy by its folder's name."""
    variants = [p.variant for p in policies if isinstance(p, ShippedPolicy)]
    return [
        p.name
        if isinstance(p, UnitreePolicy)
        else f"{p.variant} s{policy_seed(p.metadata)}"
        if variants.count(p.variant) > 1
        else p.variant
        for p in policies
    ]


def k_label(label: str, policy: EvaluatedPolicy, k: float | None) -> str:
    """``"quiet K=1"`` for a policy trained on a K range, the bare label for one trained at a fixed K
    or taking none."""
    return f"{label} K={k:g}" if len(policy_ks(policy)) > 1 else label


def leg_joints(policy: EvaluatedPolicy) -> tuple[str, ...]:
    """The 12 leg joints whose extremes the evaluation reports (Tables 4 and 5), in the model's order."""
    if isinstance(policy, UnitreePolicy):
        return policy.env_config.robot.leg_joints
    return tuple(policy.metadata["joint_names"])


def outside_command_range(policy: EvaluatedPolicy, setting: Setting) -> str | None:
    """Why ``setting`` is not applicable to ``policy`` (``None`` where it is): a ``unitree_rl_lab``
    policy takes no base height, and its deploy code clamps the velocity command to its ranges, so a
    command beyond them never reaches the network."""
    if not isinstance(policy, UnitreePolicy):
        return None
    if setting.height is not None:
        return "no base-height command"
    ranges = policy.deploy.command_ranges
    for name, value, (low, high), unit in zip(
        ("vx", "vy", "yaw rate"),
        (setting.vx, setting.vy, setting.yaw_rate),
        ranges,
        ("m/s", "m/s", "rad/s"),
        strict=True,
    ):
        if not low <= value <= high:
            return f"{name} beyond its range [{low:g}, {high:g}] {unit}"
    return None


def plan(
    policy: EvaluatedPolicy, protocol: Protocol
) -> tuple[list[Setting], list[int], list[tuple[str, Any]]]:
    """The settings one policy walks, the episodes of each, and what each one is for (none that is
    not applicable to it: ``outside_command_range``)."""
    ks = policy_ks(policy)
    nominal_k = ks[-1]
    settings: list[tuple[Setting, int, tuple[str, Any]]] = []
    for k in ks:
        settings.append((Setting(vx=0.4, k=k), protocol.episodes, ("main", k)))
    if protocol.full:
        if len(ks) > 1:
            for vx in HEATMAP_SPEEDS:
                if vx != 0.4:
                    settings += [
                        (Setting(vx=vx, k=k), protocol.sweep_episodes, ("heat", (vx, k))) for k in ks
                    ]
            extra = [vx for vx in TABLE6_SPEEDS if vx not in HEATMAP_SPEEDS]
            settings += [
                (Setting(vx=vx, k=k), protocol.sweep_episodes, ("heat", (vx, k)))
                for vx in extra
                for k in (ks[0], ks[-1])
            ]
        else:
            settings += [
                (Setting(vx=vx, k=nominal_k), protocol.sweep_episodes, ("heat", (vx, nominal_k)))
                for vx in TABLE6_SPEEDS
                if vx != 0.4
            ]
        settings += [
            (Setting(vx=0.4, height=h, k=nominal_k), protocol.sweep_episodes, ("height", h)) for h in HEIGHTS
        ]
        settings += [
            (dataclasses.replace(s, k=nominal_k), protocol.sweep_episodes, ("velocity", name))
            for name, s in (*LATERAL, *YAW)
        ]
        push_ks = (ks[0], ks[-1]) if len(ks) > 1 else ks
        settings += [
            (Setting(vx=0.4, k=k, push_y=force), protocol.push_trials, ("push", (side, k)))
            for k in push_ks
            for side, force in PUSHES
        ]
        settings = [entry for entry in settings if outside_command_range(policy, entry[0]) is None]
    return [s for s, _, _ in settings], [n for _, n, _ in settings], [w for _, _, w in settings]


def record_plan(policy: EvaluatedPolicy, protocol: Protocol) -> tuple[list[Recording], list[tuple[str, Any]]]:
    """Walk the plan, grouped into batches of settings with equal episode counts (one ``record`` call
    each, or one C MuJoCo walk for a ``unitree_rl_lab`` policy); returns one ``Recording`` per
    setting-group and, per setting, its purpose."""
    settings, episodes, purposes = plan(policy, protocol)
    seconds = protocol.warmup_s + protocol.duration_s
    batches: dict[int, list[int]] = {}
    for i, n in enumerate(episodes):
        batches.setdefault(n, []).append(i)
    recordings, order = [], []
    for n, indices in batches.items():
        group = [settings[i] for i in indices]
        if isinstance(policy, UnitreePolicy):
            from qw_warp.evaluation.sim2sim import walk_mujoco

            if protocol.randomize:
                raise ConfigError(f"{policy.name}: C MuJoCo walks randomise no friction or mass")
            recording, _ = walk_mujoco(policy.folder, group, n, seconds, seed=protocol.seed)
        else:
            recording = record(policy, group, n, seconds, protocol.device, protocol.seed, protocol.randomize)
        recordings.append(recording)
        order += [(recording, j, purposes[i]) for j, i in enumerate(indices)]
    return recordings, order


def slim(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary for ``report.json``: the per-episode energy rates reduced to their mean and CI."""
    out = dict(summary)
    out["impacts"] = {
        where: {
            kind: {k: (mean_ci(v) if isinstance(v, np.ndarray) else v) for k, v in figures.items()}
            for kind, figures in kinds.items()
        }
        for where, kinds in summary["impacts"].items()
    }
    return out


def impact_velocity(summary: dict[str, Any], where: str = "both", kind: str = "impacts") -> float:
    """The mean over episodes of the per-episode mean impact velocity (m/s)."""
    return summary["impacts"][where][kind]["velocity"]["mean"]


def evaluate_policy(policy: EvaluatedPolicy, label: str, protocol: Protocol) -> dict[str, Any]:
    """Every figure of one policy's plan, keyed by purpose, plus the recordings of its main settings."""
    joints = leg_joints(policy)
    h_max = policy.env_config.noise_penalty.h_max
    _, order = record_plan(policy, protocol)
    out: dict[str, Any] = {"main": {}, "heat": {}, "height": {}, "velocity": {}, "push": {}, "recordings": {}}
    for recording, index, (purpose, key) in order:
        summary = summarize(recording, index, protocol.warmup_s, joints, h_max)
        if purpose == "main":
            name = k_label(label, policy, key)
            out["main"][name] = summary
            out["recordings"][name] = (recording, index)
            out["heat"][(0.4, key)] = summary
        else:
            out[purpose][key] = summary
    return out


def mujoco_figures(policy: EvaluatedPolicy, label: str, protocol: Protocol) -> dict[str, Any]:
    """C MuJoCo against MuJoCo Warp, and the stiff-contact reference, at the ends of the trained K range.

    The sim-to-sim check is paired: both simulators walk one trajectory from the standing pose itself
    with noise-free observations (``noise=False``), so that what differs is the simulator alone, not the
    draw of episodes (whose own spread, several per cent for a baseline's impacts over 16 episodes, would
    swamp a 2 % check). The stiff-contact reference walks ``protocol.episodes`` independent episodes. A
    ``unitree_rl_lab`` policy, which walks in C MuJoCo only, has the stiff-contact reference alone.
    """
    from qw_warp.evaluation.sim2sim import walk_mujoco

    joints = leg_joints(policy)
    h_max = policy.env_config.noise_penalty.h_max
    seconds = protocol.warmup_s + protocol.duration_s
    ks = policy_ks(policy)
    ks = (ks[0], ks[-1]) if len(ks) > 1 else ks
    settings = [Setting(vx=0.4, k=k) for k in ks]
    names = [k_label(label, policy, k) for k in ks]

    def summaries(recording: Recording) -> dict[str, dict[str, Any]]:
        return {
            name: summarize(recording, i, protocol.warmup_s, joints, h_max) for i, name in enumerate(names)
        }

    def stiff_contact() -> Recording:
        recording, _ = walk_mujoco(
            policy.folder, settings, protocol.episodes, seconds, seed=protocol.seed, stiff=True
        )
        return recording

    if isinstance(policy, UnitreePolicy):
        return {"warp": {}, "training": {}, "stiff": summaries(stiff_contact()), "series": {}}
    warp = record(
        policy, settings, 1, seconds, protocol.device, protocol.seed, protocol.randomize, noise=False
    )
    mujoco, series = walk_mujoco(
        policy.folder, settings, 1, seconds, seed=protocol.seed, series=True, noise=False
    )
    stiff = stiff_contact()
    return {
        "warp": summaries(warp),
        "training": summaries(mujoco),
        "stiff": summaries(stiff),
        "series": series,
    }


def sim2sim_check(warp: dict[str, Any], mujoco: dict[str, Any]) -> dict[str, Any]:
    """C MuJoCo against MuJoCo Warp on the same setting: the relative difference of the mean impact
    velocity (pooled, and touchdowns alone) per foot, and ``passed`` when every pooled one lies within
    ``SIM2SIM_TOLERANCE`` and C MuJoCo has no more falls."""
    rel = {
        kind: {
            side: relative_difference(impact_velocity(mujoco, side, kind), impact_velocity(warp, side, kind))
            for side in FEET
        }
        for kind in ("impacts", "touchdown")
    }
    within = all(abs(d) <= SIM2SIM_TOLERANCE for d in rel["impacts"].values())  # False for NaN
    return {
        "relative_impact_velocity": rel["impacts"],
        "relative_touchdown_velocity": rel["touchdown"],
        "falls": {"warp": warp["falls"], "mujoco": mujoco["falls"], "episodes": mujoco["episodes"]},
        "passed": bool(within and mujoco["falls"] <= warp["falls"]),
    }


def sound_levels(summary: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any]:
    """Relative sound levels (dB, with 95 % intervals) of ``summary``'s walk against ``reference``'s,
    from two proxies of the acoustic energy per second, both pooled over every impact event:

    * ``velocity``: amplitude proportional to the square root of the landing foot's kinetic energy,
      so energy proportional to ``sum v^2`` (``v`` the impact velocity; quiet-legged-robot work and the
      paper's Section 2 take the sound to follow touchdown velocity);
    * ``impulse``: amplitude proportional to the impact's 20 ms impulse ``J``, energy to ``sum J^2``.

    Neither is a microphone: both assume equal radiation per unit of their quantity, and the floor,
    sole and structure that turn an impact into sound are not modelled."""
    both, ref = summary["impacts"]["both"]["impacts"], reference["impacts"]["both"]["impacts"]
    return {
        "velocity": relative_level_db(both["velocity_sq_per_s"], ref["velocity_sq_per_s"]),
        "impulse": relative_level_db(both["impulse_sq_per_s"], ref["impulse_sq_per_s"]),
    }


def across_seeds(values: list[float]) -> dict[str, Any]:
    """Per-seed values with their mean and 95 % interval across seeds."""
    return {"seeds": [float(v) for v in values], **mean_ci(np.asarray(values))}


def policy_entry(policy: EvaluatedPolicy) -> dict[str, Any]:
    """``report.json``'s record of a policy: its folder, variant, seed, trained K and training budget
    (a ``unitree_rl_lab`` policy: its source, no seed, no K, budget unknown, and where it walked)."""
    if isinstance(policy, UnitreePolicy):
        return {
            "folder": str(policy.folder),
            "variant": SOURCE,
            "seed": None,
            "trained_k": [],
            "iteration": None,
            "env_steps": None,
            "simulator": "C MuJoCo",
        }
    training = policy.metadata.get("training", {})
    return {
        "folder": str(policy.folder),
        "variant": policy.variant,
        "seed": policy_seed(policy.metadata),
        "trained_k": list(trained_ks(policy.metadata)),
        "iteration": training.get("iteration"),
        "env_steps": training.get("env_steps"),
    }


def not_applicable(reason: str) -> dict[str, str]:
    """A report entry for a setting a policy cannot walk (``outside_command_range``)."""
    return {"not_applicable": reason}


def run_report(
    policies: list[EvaluatedPolicy], protocol: Protocol, log: Any = print
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate every policy; returns ``report.json``'s contents and what the figures need."""
    labels = policy_labels(policies)
    results: dict[str, Any] = {
        "protocol": dataclasses.asdict(protocol),
        "policies": {},
        "main": {},
        "k_sweep": {},
    }
    figures: dict[str, Any] = {"recordings": {}, "heat": {}, "series": {}}
    full: dict[str, dict[str, Any]] = {}
    for policy, label in zip(policies, labels, strict=True):
        results["policies"][label] = policy_entry(policy)
        figures_of = evaluate_policy(policy, label, protocol)
        full[label] = figures_of
        figures["recordings"].update(figures_of["recordings"])
        for name, summary in figures_of["main"].items():
            log(
                f"{name}: impact velocity {impact_velocity(summary):.3f} m/s, vx "
                f"{summary['tracking']['vx']['mean']:.3f} m/s, falls {summary['falls']}/{summary['episodes']}"
            )
        ks = policy_ks(policy)
        if len(ks) > 1:
            results["k_sweep"][label] = {
                f"{k:g}": {
                    "impact_velocity": figures_of["heat"][(0.4, k)]["impacts"]["both"]["impacts"]["velocity"],
                    "touchdown_velocity": figures_of["heat"][(0.4, k)]["impacts"]["both"]["touchdown"][
                        "velocity"
                    ],
                    "vx": figures_of["heat"][(0.4, k)]["tracking"]["vx"],
                    "work_per_m": figures_of["heat"][(0.4, k)]["work_per_m"],
                }
                for k in ks
            }
        if protocol.full:
            heat = {
                f"{vx:g}": {
                    k_text(k): impact_velocity(s) for (v, k), s in figures_of["heat"].items() if v == vx
                }
                for vx in sorted({v for v, _ in figures_of["heat"]})
            }
            results.setdefault("heatmap", {})[label] = heat
            figures["heat"][label] = heat
            if figures_of["height"]:
                results.setdefault("height", {})[label] = {
                    f"{h:g}": {
                        "height": s["tracking"]["height"],
                        "rmse": s["tracking"]["height_rmse"],
                        "falls": s["falls"],
                    }
                    for h, s in figures_of["height"].items()
                }
                errors = [s["tracking"]["height_rmse"]["mean"] for s in figures_of["height"].values()]
                results["height"][label]["rmse_over_range"] = float(np.sqrt(np.mean(np.square(errors))))
            else:
                reason = outside_command_range(policy, Setting(height=HEIGHTS[0]))
                results.setdefault("height", {})[label] = not_applicable(str(reason))
            velocity = figures_of["velocity"]
            results.setdefault("velocity", {})[label] = {
                name: {
                    "ratio": velocity[name]["tracking"][
                        "vy_ratio" if name.startswith("vy") else "yaw_rate_ratio"
                    ],
                    "falls": velocity[name]["falls"],
                }
                if name in velocity
                else not_applicable(str(outside_command_range(policy, setting)))
                for name, setting in (*LATERAL, *YAW)
            }
            results.setdefault("pushes", {})[label] = {
                (side if k is None else f"{side} K={k:g}"): {"falls": s["falls"], "trials": s["episodes"]}
                for (side, k), s in figures_of["push"].items()
            }
    for figures_of in full.values():
        for name, summary in figures_of["main"].items():
            results["main"][name] = slim(summary)
    if protocol.mujoco:
        results["sim2sim"], results["stiff"] = {}, {}
        stiff_summaries: dict[str, dict[str, Any]] = {}
        for policy, label in zip(policies, labels, strict=True):
            figures_of = mujoco_figures(policy, label, protocol)
            if figures_of["series"] and policy.variant == "baseline" and "baseline" not in figures["series"]:
                figures["series"]["baseline"] = figures_of["series"]
            for name, summary in figures_of["training"].items():
                check = sim2sim_check(figures_of["warp"][name], summary)
                results["sim2sim"][name] = {
                    "warp": slim(figures_of["warp"][name])["impacts"],
                    "mujoco": slim(summary)["impacts"],
                    **check,
                }
                log(
                    f"{name}: C MuJoCo {'passed' if check['passed'] else 'FAILED'} "
                    f"{check['relative_impact_velocity']}"
                )
            for name, summary in figures_of["stiff"].items():
                stiff_summaries[name] = summary
                results["stiff"][name] = {
                    "impacts": slim(summary)["impacts"],
                    "falls": summary["falls"],
                    "episodes": summary["episodes"],
                }
        sound_reference(results, policies, labels, full, stiff_summaries)
    results["seeds"] = seed_table(results)
    results["targets"] = check_targets(results)
    return results, figures


def sound_reference(
    results: dict[str, Any],
    policies: list[EvaluatedPolicy],
    labels: list[str],
    full: dict[str, dict[str, Any]],
    stiff: dict[str, dict[str, Any]],
) -> None:
    """``results["sound"]``: each main setting against the baseline of the same seed (or the first; a
    ``unitree_rl_lab`` policy, which has no seed, against the first)."""
    baselines = {
        policy_seed(p.metadata): label
        for p, label in zip(policies, labels, strict=True)
        if p.variant == "baseline"
    }
    if not baselines:
        return
    results["sound"] = {}
    for policy, label in zip(policies, labels, strict=True):
        seed = policy_seed(policy.metadata) if isinstance(policy, ShippedPolicy) else None
        reference = baselines.get(seed, next(iter(baselines.values())))
        for name, summary in full[label]["main"].items():
            entry = {
                "reference": reference,
                "training": sound_levels(summary, full[reference]["main"][reference]),
            }
            if name in stiff and reference in stiff:
                entry["stiff"] = sound_levels(stiff[name], stiff[reference])
                levels = entry["stiff"]
                proxy = max(levels, key=lambda key: levels[key]["db"])  # the smaller reduction
                entry["headline"] = {"proxy": proxy, **entry["stiff"][proxy]}
            results["sound"][name] = entry


def seed_table(results: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of every main setting by variant and K, one value per seed, with the mean
    and interval across seeds."""
    groups: dict[str, list[str]] = {}
    for name in results["main"]:
        label, _, k = name.partition(" K=")
        variant = label.split(" s")[0]
        groups.setdefault(f"{variant} K={k}" if k else variant, []).append(name)
    table = {}
    for group, names in groups.items():
        mains = [results["main"][n] for n in names]
        table[group] = {
            "runs": names,
            "impact_velocity_left": across_seeds(
                [m["impacts"]["left"]["impacts"]["velocity"]["mean"] for m in mains]
            ),
            "impact_velocity_right": across_seeds(
                [m["impacts"]["right"]["impacts"]["velocity"]["mean"] for m in mains]
            ),
            "touchdown_velocity": across_seeds(
                [m["impacts"]["both"]["touchdown"]["velocity"]["mean"] for m in mains]
            ),
            "vx": across_seeds([m["tracking"]["vx"]["mean"] for m in mains]),
            "falls": [m["falls"] for m in mains],
        }
        if "sound" in results:
            table[group]["impulse_db_stiff"] = across_seeds(
                [results["sound"][n].get("stiff", {}).get("impulse", {}).get("db", math.nan) for n in names]
            )
    return table


def check_targets(results: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """Every target of the issues as ``(target, measured, met)`` for the policies present; a seeded
    label is checked per seed. ``met`` is a Python bool (``json`` cannot write numpy's)."""
    main, checks = results["main"], []
    for name, s in main.items():
        ratio = s["tracking"]["vx"]["mean"] / 0.4
        checks.append(
            (
                f"{name} walks: >= 90 % of 0.4 m/s, no falls",
                f"{ratio:.2f}, {s['falls']}/{s['episodes']} falls",
                ratio >= 0.9 and s["falls"] == 0,
            )
        )
    baselines = {n: s for n, s in main.items() if n.split(" s")[0] == "baseline"}
    for name, s in main.items():
        if not name.endswith("K=1") or not name.startswith("quiet"):
            continue
        seed = name.split(" K=")[0].partition(" s")[2]
        baseline = next(
            (b for n, b in baselines.items() if n.partition(" s")[2] == seed),
            next(iter(baselines.values()), None),
        )
        v = [impact_velocity(s, side) for side in FEET]
        checks.append(
            (
                f"{name} impact velocity <= 0.25 m/s, both feet (every impact)",
                f"{fmt(v[0])} / {fmt(v[1])} m/s",
                all(x <= 0.25 for x in v),
            )
        )
        if baseline is not None:
            drop = 1.0 - impact_velocity(s) / impact_velocity(baseline)
            checks.append(
                (
                    f"{name} impact velocity >= 60 % below the baseline's",
                    f"{100 * drop:.0f} % below",
                    drop >= 0.6,
                )
            )
        vx = s["tracking"]["vx"]["mean"]
        checks.append((f"{name} actual speed >= 0.36 m/s", f"{fmt(vx)} m/s", vx >= 0.36))
        sound = results.get("sound", {}).get(name, {}).get("stiff")
        if sound is not None:
            db = sound["impulse"]["db"]
            checks.append(
                (
                    f"{name} impulse sound proxy (stiff contact) >= 5 dB under the baseline",
                    f"{db:+.2f} dB [{sound['impulse']['low']:+.2f}, {sound['impulse']['high']:+.2f}]",
                    db <= -5.0,
                )
            )
    for label, sweep in results.get("k_sweep", {}).items():
        values = [sweep[k]["impact_velocity"] for k in sorted(sweep, key=float)]
        strictly = all(
            b["mean"] + b["ci95"] < a["mean"] - a["ci95"] for a, b in zip(values, values[1:], strict=False)
        )
        checks.append(
            (
                f"{label}: impact velocity falls over K = 0, 0.25, ..., 1, each step beyond its CI",
                " > ".join(fmt(v["mean"]) for v in values),
                strictly,
            )
        )
        drop = 1.0 - values[-1]["mean"] / values[0]["mean"]
        checks.append(
            (
                f"{label}: impact velocity at K = 1 >= 30 % below K = 0",
                f"{100 * drop:.0f} % below",
                drop >= 0.3,
            )
        )
    for label, heights in results.get("height", {}).items():
        if "not_applicable" in heights:
            continue
        rmse = heights["rmse_over_range"]
        checks.append(
            (
                f"{label}: base height RMSE <= 0.02 m over 0.62-0.76 m at 0.4 m/s",
                f"{rmse:.3f} m",
                rmse <= 0.02,
            )
        )
    for label, velocity in results.get("velocity", {}).items():
        for axis, name in (("vy", "lateral"), ("yaw", "yaw rate")):
            ratios = [
                v["ratio"]["mean"] for key, v in velocity.items() if key.startswith(axis) and "ratio" in v
            ]
            if not ratios:
                continue
            worst = min(ratios)
            checks.append(
                (
                    f"{label}: {name} >= 90 % of the command, both ways",
                    f"{fmt(worst, 2)} (worse way)",
                    worst >= 0.9,
                )
            )
    pushes = results.get("pushes", {})
    for label, trials in pushes.items():
        if not label.startswith("quiet"):
            continue
        worst = max(t["falls"] for t in trials.values())
        n = next(iter(trials.values()))["trials"]
        checks.append(
            (
                f"{label}: falls under 100 N x 0.5 s pushes <= 1 of {n}, each side and K",
                ", ".join(f"{k} {t['falls']}" for k, t in trials.items()),
                worst <= 1,
            )
        )
        seed = label.partition(" s")[2]
        baseline = next(
            (t for b, t in pushes.items() if b.startswith("baseline") and b.partition(" s")[2] == seed), None
        )
        if baseline is not None:
            quiet_falls = sum(t["falls"] for t in trials.values()) / len(trials)
            base_falls = sum(t["falls"] for t in baseline.values()) / len(baseline)
            checks.append(
                (
                    f"{label}: no less push-robust than the baseline",
                    f"{quiet_falls:.1f} vs {base_falls:.1f} falls per {n}",
                    quiet_falls <= base_falls,
                )
            )
    for name, check in results.get("sim2sim", {}).items():
        rel = check["relative_impact_velocity"]
        checks.append(
            (
                f"{name}: C MuJoCo within {100 * SIM2SIM_TOLERANCE:.0f} % of Warp, no more falls",
                " / ".join(f"{100 * rel[s]:+.1f} %" for s in FEET),
                check["passed"],
            )
        )
    return [(target, measured, bool(met)) for target, measured, met in checks]
