"""Benchmark: raw ``mujoco_warp.step`` under named physics settings, where its time goes, and how many
contacts and constraint rows each world really needs.

The states come from the real environment: ``QuietWalkEnv`` runs ``--warmup-steps`` control steps
(resets, commands, pushes and randomisation as in training) under one of two action streams, then
``--window-steps`` more whose start state and PD targets are recorded:

  * ``walk``: the shipped policy (``--policy``, its ONNX weights through ``qw_warp.policy.jax_policy``)
  walking
    under the env's random commands;
  * ``random``: actions drawn from N(0, ``--random-action-std``^2) per joint and step, the exploration
    of a policy at the start of training (``PPOConfig.init_action_std``): robots flail and fall, which
    is what sets the contact and constraint budgets.

For every setting (``--settings``), world count and state stream, the model is rebuilt with that
setting's ``SimConfig``, loaded with the recorded start state (positions, velocities, warm start,
targets, randomised friction and masses) and stepped with the recorded targets (``--window-steps`` x
``substeps`` physics steps):

  1. budgets: after every physics step, contacts per world, constraint rows (``nefc``) per world, the
     batch's contacts and broadphase candidates over the world count (what ``nconmax`` bounds: MuJoCo
     Warp pools ``nconmax x nworld`` contact slots), solver iterations and every overflow;
  2. throughput: physics steps/s of bare ``mjw.step`` over ``--repeats`` windows, each control step
     one CUDA graph replay on the GPU (as ``bench_env.py`` measures its raw column);
  3. phases (CUDA only): MuJoCo Warp's own event timers (``warp_util.EventTracer`` over the functions
     it marks with ``event_scope``) around ``--trace-steps`` graph replays: broadphase, narrowphase,
     constraint build, solver, integration. Under the solver's graph-conditional loop MuJoCo Warp
     times no iteration, so a second trace runs the fixed-count loop (``graph_conditional`` off) for
     the line search's share of the solver iterations.

Settings are presets of ``configs.physics`` (``old``: the physics the shipped policies were trained
with, ``new``: the walking collision set with budgets from the measured maxima, training's default)
or a preset with ``SimConfig`` fields overridden, ``PRESET:field=value,field=value``
(``new:cone=elliptic``, ``new:tolerance=1e-6,iterations=6``). The
table ends with the ``nconmax``/``njmax`` each collision set and cone needs: the largest measured need
over every state stream and world count, times ``--recommend-margin``.

    python scripts/bench_physics.py --device cuda --num-envs 8192 --out bench_physics.json
    python scripts/bench_physics.py --device cpu --num-envs 4 --warmup-steps 4 --window-steps 2 --repeats 1
"""

from __future__ import annotations

import os

# JAX only runs the warm-up here; without this it would take 75 % of the GPU's memory from Warp.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import dataclasses
import math
import pathlib
import time
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from configs.env import EnvConfig, SimConfig
from configs.physics import parse_setting
from configs.serialize import to_dict
from configs.validation import COUNT, NAMES, NON_NEGATIVE, Each, Number, check_fields
from qw_warp.checks import check_output_file
from qw_warp.cli import run
from qw_warp.files import write_json
from qw_warp.policy.folder import check_policy_folder
from qw_warp.provenance import machine

# JAX, Warp, MuJoCo Warp and the env load in seconds: each function imports what it needs, so that bad
# input is refused (``validate_args``) before any of them loads.
if TYPE_CHECKING:
    import mujoco_warp as mjw
    import warp as wp

    from qw_warp.policy.jax_policy import ShippedPolicy
    from qw_warp.sim.env import QuietWalkEnv

ROOT = pathlib.Path(__file__).resolve().parents[1]

DEFAULT_SETTINGS: tuple[str, ...] = (
    "old",
    "new",
    "old:collisions=walking",
    "new:nconmax=48,njmax=192",
    "new:cone=elliptic",
    "new:tolerance=1e-6",
    "new:iterations=5,ls_iterations=10",
)
"""Today's physics, the new one, the collision set alone, MuJoCo Warp's G1 benchmark budgets, the
elliptic cone, a looser solver tolerance, and fewer iterations (each ``new`` with one change)."""


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    device: Literal["cuda", "cpu"] = "cuda"
    """Warp and JAX device."""
    num_envs: tuple[int, ...] = (8192,)
    """World counts to measure."""
    settings: tuple[str, ...] = DEFAULT_SETTINGS
    """Physics settings: a preset (old, new) or PRESET:field=value,... overriding SimConfig fields."""
    states: tuple[Literal["walk", "random"], ...] = ("walk", "random")
    """State streams: the shipped policy walking, or random actions (flailing and falls)."""
    policy: pathlib.Path = ROOT / "policies" / "quiet"
    """Policy folder (policy.onnx + policy.json) of the walk; its env_config is the env of both streams."""
    warmup_setting: str = "old"
    """Physics setting of the env that produces the states (the one the policy was trained in)."""
    warmup_steps: int = 100
    """Control steps before the recorded window (2 s: gaits formed, the first falls happened)."""
    window_steps: int = 16
    """Recorded control steps replayed in every measurement (x substeps physics steps)."""
    repeats: int = 3
    """Timed windows per setting (after one untimed window that captures the graph)."""
    trace_steps: int = 2
    """Control steps replayed under the event timers, for each of the two traces (CUDA only)."""
    random_action_std: float = 0.5
    """Standard deviation of the random stream's actions (PPOConfig.init_action_std)."""
    recommend_margin: float = 1.25
    """Recommended budgets: the largest measured need times this."""
    seed: int = 0
    """Seed of the env (resets, commands, pushes) and of the random actions."""
    out: pathlib.Path | None = None
    """Write every figure as JSON to this file (rewritten after each row)."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here (a device
    machine receives a copy of the working tree without git)."""


RULES = {
    "num_envs": Each(COUNT),
    "settings": NAMES,
    "states": NAMES,
    "warmup_steps": Number(low=0, integer=True),
    "window_steps": COUNT,
    "repeats": COUNT,
    "trace_steps": Number(low=0, integer=True),
    "random_action_std": NON_NEGATIVE,
    "recommend_margin": Number(low=1.0),
    "seed": Number(low=0, high=2**32 - 1, integer=True),
}
"""Range rules of ``BenchArgs`` (``configs.validation``)."""


def validate_args(args: BenchArgs) -> dict[str, SimConfig]:
    """Every argument checked before anything loads or runs; returns the settings by their text."""
    check_fields(args, RULES)
    settings = {text: parse_setting(text) for text in args.settings}
    parse_setting(args.warmup_setting)
    from qw_warp.sim.metadata import check_against_model

    check_policy_folder(args.policy, "--policy", check_against_model)
    if args.out is not None:
        check_output_file(args.out, "--out")
    return settings


# ---------------------------------------------------------------------------------------- states
@dataclasses.dataclass(frozen=True)
class StateStream:
    """What every measurement replays: a start state and the PD targets of the following steps.

    Attributes:
        start: ``QuietWalkEnv.simulator_state`` entries ``data.*`` and ``model.*`` (per world).
        ctrl: ``[T, B, nu]`` actuator targets (rad) of ``T`` recorded control steps, as the env wrote
            them (Eq. 5 for the legs, the standing pose for the held joints and for worlds just reset).
        fall_fraction: fraction of the worlds whose episode ended during the warm-up and window.
        overflow: MuJoCo Warp overflow bits of the env over the same steps (0: none).
    """

    start: dict[str, np.ndarray]
    ctrl: np.ndarray
    fall_fraction: float
    overflow: int


def record_states(args: BenchArgs, kind: str, env: QuietWalkEnv, policy: ShippedPolicy) -> StateStream:
    """Reset ``env``, run ``warmup_steps`` control steps, then record ``window_steps`` more (see module
    doc)."""
    import jax
    import warp as wp

    from qw_warp.sim.env import INFO_FIELDS

    num_envs = env.num_envs
    history = env.reset().history
    if kind == "walk":
        step = jax.jit(lambda history, key: env.step(policy.actions(history)))
    else:
        step = jax.jit(
            lambda history, key: env.step(args.random_action_std * jax.random.normal(key, (num_envs, 12)))
        )
    key = jax.random.PRNGKey(args.seed)
    ended = np.zeros(num_envs, dtype=bool)
    overflow = 0
    start: dict[str, np.ndarray] = {}
    ctrl = []
    for t in range(args.warmup_steps + args.window_steps):
        if t == args.warmup_steps:
            start = {k: v for k, v in env.simulator_state().items() if k.startswith(("data.", "model."))}
        key, subkey = jax.random.split(key)
        out = step(history, subkey)
        history = out.history
        info = np.asarray(out.info)
        ended |= np.asarray(out.done) > 0
        overflow |= int(np.bitwise_or.reduce(info[:, INFO_FIELDS.index("overflow")].astype(np.int64)))
        if t >= args.warmup_steps:
            wp.synchronize_device(env.device)
            ctrl.append(env.d.ctrl.numpy().copy())
    return StateStream(
        start=start, ctrl=np.asarray(ctrl), fall_fraction=float(ended.mean()), overflow=overflow
    )


# ---------------------------------------------------------------------------------------- physics
def make_physics(
    env_config: EnvConfig, sim: SimConfig, num_envs: int, device: wp.context.Device
) -> tuple[mjw.Model, mjw.Data]:
    """MuJoCo Warp model and data of ``sim`` with the env's per-world (randomised) model fields."""
    import mujoco_warp as mjw
    import warp as wp

    from qw_warp.sim.env import QuietWalkEnv
    from qw_warp.sim.model import build_model

    mjm, _ = build_model(dataclasses.replace(env_config, sim=sim))
    with wp.ScopedDevice(device):
        m = mjw.put_model(mjm, batch_sizes=dict.fromkeys(QuietWalkEnv.SIMULATOR_STATE_MODEL, num_envs))
        m.opt.warn_overflow = 0  # overflows are read from d.overflow and reported, not printed
        d = mjw.make_data(mjm, nworld=num_envs, nconmax=sim.nconmax, njmax=sim.njmax)
    return m, d


def load_state(m: mjw.Model, d: mjw.Data, start: dict[str, np.ndarray]) -> None:
    """Write a recorded start state (host copies of the same MuJoCo Warp buffers of another model of the
    same robot) into ``m``/``d`` and clear the overflow bits."""
    import warp as wp

    for key, value in start.items():
        owner, name = key.split(".", 1)
        getattr(d if owner == "data" else m, name).assign(value)
    d.overflow.zero_()
    wp.synchronize_device(d.qpos.device)


def iteration_limits() -> int:
    """Overflow bits that mark a solver or line search stopped by its iteration limit (counted apart: no
    contact or constraint is lost)."""
    import mujoco_warp as mjw

    return int(mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS)


def overflow_names(bits: int) -> list[str]:
    import mujoco_warp as mjw

    return [t.name for t in mjw.OverflowType if t.value and t.value & bits and t.name != "ALL"]


def measure_budgets(m: mjw.Model, d: mjw.Data, stream: StateStream, substeps: int) -> dict[str, Any]:
    """Replay the stream once (eagerly) and read, after every physics step, what the budgets bound, how
    many solver iterations each world took and which world-steps hit the solver's or the line search's
    iteration limit.

    ``nefc`` and the contact counters count every row and contact a world asked for, also beyond
    ``njmax``/``naconmax`` (MuJoCo Warp drops the excess and sets an overflow bit), so a maximum above
    the budget is the budget the setting would have needed.
    """
    import mujoco_warp as mjw
    import warp as wp

    load_state(m, d, stream.start)
    device = d.qpos.device
    per_world_contacts, nefc, pooled_contacts, pooled_candidates, niter = 0, 0, 0.0, 0.0, []
    limited, ls_limited, overflow = 0, 0, 0
    for ctrl in stream.ctrl:
        d.ctrl.assign(ctrl)
        for _ in range(substeps):
            d.overflow.zero_()
            mjw.step(m, d)
            wp.synchronize_device(device)
            nacon = int(d.nacon.numpy()[0])
            worlds = d.contact.worldid.numpy()[: min(nacon, d.naconmax)]
            per_world_contacts = max(per_world_contacts, int(np.bincount(worlds).max(initial=0)))
            nefc = max(nefc, int(d.nefc.numpy().max()))
            pooled_contacts = max(pooled_contacts, nacon / d.nworld)
            pooled_candidates = max(pooled_candidates, int(d.ncollision.numpy()[0]) / d.nworld)
            step_niter = d.solver_niter.numpy()
            niter.append(step_niter)
            bits = d.overflow.numpy()
            limited += int(np.count_nonzero(bits & mjw.OverflowType.ITERATIONS))
            ls_limited += int(np.count_nonzero(bits & mjw.OverflowType.LS_ITERATIONS))
            overflow |= int(np.bitwise_or.reduce(bits.astype(np.int64)))
    niter_all = np.concatenate(niter)
    return {
        "max_contacts_per_world": per_world_contacts,
        "max_nefc_per_world": nefc,
        "max_contacts_pooled": pooled_contacts,
        "max_candidates_pooled": pooled_candidates,
        "solver_niter_mean": float(niter_all.mean()),
        "solver_niter_max": int(niter_all.max()),
        "iteration_limit_fraction": limited / niter_all.size,
        "ls_iteration_limit_fraction": ls_limited / niter_all.size,
        "overflow": overflow_names(overflow & ~iteration_limits()),
        "nconmax_needed": math.ceil(max(pooled_contacts, pooled_candidates)),
        "njmax_needed": nefc,
    }


def capture_control_step(m: mjw.Model, d: mjw.Data, staged: wp.array, substeps: int) -> Any:
    """One control step (targets from ``staged``, then ``substeps`` physics steps) as a CUDA graph."""
    import mujoco_warp as mjw
    import warp as wp

    with wp.ScopedCapture() as capture:
        wp.copy(d.ctrl, staged)
        for _ in range(substeps):
            mjw.step(m, d)
    return capture.graph


def replay(
    m: mjw.Model, d: mjw.Data, stream: StateStream, substeps: int, steps: int | None = None
) -> tuple[list[wp.array], wp.array, Any]:
    """Device copies of the targets and, on CUDA, the captured control step (untimed preparation)."""
    import warp as wp

    device = d.qpos.device
    with wp.ScopedDevice(device):
        targets = [wp.array(c.astype(np.float32), dtype=float) for c in stream.ctrl[:steps]]
        staged = wp.zeros_like(targets[0])
        load_state(m, d, stream.start)
        graph = capture_control_step(m, d, staged, substeps) if device.is_cuda else None
    return targets, staged, graph


def run_window(
    m: mjw.Model, d: mjw.Data, targets: list[wp.array], staged: wp.array, graph: Any, substeps: int
) -> None:
    import mujoco_warp as mjw
    import warp as wp

    for target in targets:
        wp.copy(staged, target)
        if graph is not None:
            wp.capture_launch(graph)
        else:
            wp.copy(d.ctrl, staged)
            for _ in range(substeps):
                mjw.step(m, d)


def measure_throughput(m: mjw.Model, d: mjw.Data, stream: StateStream, substeps: int, repeats: int) -> float:
    """Physics steps/s of bare ``mjw.step`` over ``repeats`` windows, each from the recorded start."""
    import warp as wp

    targets, staged, graph = replay(m, d, stream, substeps)
    device = d.qpos.device
    with wp.ScopedDevice(device):
        run_window(m, d, targets, staged, graph, substeps)  # first replay: lazy loads and allocations
        elapsed = 0.0
        for _ in range(repeats):
            load_state(m, d, stream.start)
            t0 = time.perf_counter()
            run_window(m, d, targets, staged, graph, substeps)
            wp.synchronize_device(device)
            elapsed += time.perf_counter() - t0
    return d.nworld * len(targets) * substeps * repeats / elapsed


Trace = dict[str, tuple[tuple[float, ...], "Trace"]]
"""MuJoCo Warp's event trace: function name -> (elapsed ms of each call, trace of what it called)."""


def flatten_trace(trace: Trace, prefix: str = "") -> dict[str, float]:
    """``{"step.forward.fwd_position.collision": total ms, ...}`` over every call of every node."""
    flat: dict[str, float] = {}
    for name, (times, children) in trace.items():
        flat[prefix + name] = flat.get(prefix + name, 0.0) + float(sum(times))
        for key, value in flatten_trace(children, f"{prefix}{name}.").items():
            flat[key] = flat.get(key, 0.0) + value
    return flat


def add_traces(first: dict[str, float], second: dict[str, float]) -> dict[str, float]:
    return {k: first.get(k, 0.0) + second.get(k, 0.0) for k in first.keys() | second.keys()}


def total(flat: dict[str, float], name: str) -> float:
    """Time of every node called ``name`` (ms), wherever it lies in the tree."""
    return sum(value for key, value in flat.items() if key.rsplit(".", 1)[-1] == name)


PHASES = ("broadphase", "narrowphase", "constraint", "solver", "integration", "other")
"""Named phases of one physics step, in the order they run (``other``: kinematics, inertia, velocity
and actuation stages, i.e. the step less the named phases)."""


def phase_breakdown(flat: dict[str, float], fixed: dict[str, float], physics_steps: int) -> dict[str, Any]:
    """Microseconds per batched physics step in each of :data:`PHASES`, from a graph-conditional trace
    (``flat``), and the line search's share of the solver iterations from a fixed-count one (``fixed``).
    """
    broadphase = total(flat, "nxn_broadphase") + total(flat, "sap_broadphase")
    collision = total(flat, "collision")
    phases = {
        "broadphase": broadphase,
        "narrowphase": collision - broadphase,
        "constraint": total(flat, "make_constraint"),
        "solver": total(flat, "solve"),
        "integration": total(flat, "implicit") + total(flat, "euler"),
    }
    phases["other"] = total(flat, "step") - sum(phases.values())
    iterations = total(fixed, "_solver_iteration")
    return {
        "us_per_step": {name: 1e3 * phases[name] / physics_steps for name in PHASES},
        "step_us": 1e3 * total(flat, "step") / physics_steps,
        "linesearch_share_of_iterations": total(fixed, "_linesearch") / iterations if iterations else None,
        "trace_ms": flat,
        "fixed_iteration_trace_ms": fixed,
    }


def traced_replay(
    m: mjw.Model, d: mjw.Data, stream: StateStream, substeps: int, steps: int
) -> dict[str, float]:
    """The flattened event trace of ``steps`` control steps, each a graph replay from the stream."""
    import warp as wp
    from mujoco_warp._src.warp_util import EventTracer

    flat: dict[str, float] = {}
    with EventTracer() as tracer:
        targets, staged, graph = replay(m, d, stream, substeps, steps)
        with wp.ScopedDevice(d.qpos.device):
            for target in targets:
                wp.copy(staged, target)
                wp.capture_launch(graph)
                wp.synchronize_device()
                flat = add_traces(flat, flatten_trace(tracer.trace()))
    return flat


def measure_phases(
    m: mjw.Model, d: mjw.Data, stream: StateStream, substeps: int, steps: int
) -> dict[str, Any]:
    """Per-phase time of ``mjw.step`` (CUDA events; see :func:`phase_breakdown`)."""
    steps = min(steps, len(stream.ctrl))
    conditional = traced_replay(m, d, stream, substeps, steps)
    conditional_loop = m.opt.graph_conditional
    m.opt.graph_conditional = False
    try:
        fixed = traced_replay(m, d, stream, substeps, steps)
    finally:
        m.opt.graph_conditional = conditional_loop
    return phase_breakdown(conditional, fixed, steps * substeps)


# ---------------------------------------------------------------------------------------- report
def recommend(rows: list[dict[str, Any]], margin: float) -> list[dict[str, Any]]:
    """Per collision set and cone: the largest need over every row, times ``margin``.

    ``njmax`` is rounded up to a multiple of 8. The need of a pyramidal cone's contact is 4 rows (condim
    3), an elliptic one's 3, so each cone gets its own figure. A row whose broadphase overflowed counts
    too few contacts (the candidates it dropped made none); its overflow column says so.
    """
    needs: dict[tuple[str, str], dict[str, Any]] = {}
    for row in rows:
        key = (row["sim"]["collisions"], row["sim"]["cone"])
        entry = needs.setdefault(key, {"nconmax_needed": 0, "njmax_needed": 0, "rows": 0})
        entry["nconmax_needed"] = max(entry["nconmax_needed"], row["nconmax_needed"])
        entry["njmax_needed"] = max(entry["njmax_needed"], row["njmax_needed"])
        entry["rows"] += 1
    return [
        {
            "collisions": collisions,
            "cone": cone,
            **entry,
            "margin": margin,
            "nconmax": math.ceil(margin * entry["nconmax_needed"]),
            "njmax": 8 * math.ceil(margin * entry["njmax_needed"] / 8),
        }
        for (collisions, cone), entry in sorted(needs.items())
    ]


Column = tuple[str, str, float, str]
"""A printed column: header, row key, scale, format (``s``: text, left-aligned)."""

COLUMNS: tuple[Column, ...] = (
    ("state ", "state", 1, "s"),
    ("envs", "num_envs", 1, "d"),
    ("setting                          ", "setting", 1, "s"),
    ("phys M/s", "physics_steps_per_s", 1e-6, ".4f"),
    ("vs 1st", "speedup", 1, ".2f"),
    ("con/w", "max_contacts_per_world", 1, "d"),
    ("pool", "max_contacts_pooled", 1, ".1f"),
    ("cand", "max_candidates_pooled", 1, ".1f"),
    ("nefc", "max_nefc_per_world", 1, "d"),
    ("iter", "solver_niter_mean", 1, ".2f"),
    ("lim %", "iteration_limit_fraction", 100, ".1f"),
    ("ls lim %", "ls_iteration_limit_fraction", 100, ".1f"),
    ("overflow", "overflow_text", 1, "s"),
)


def table_row(row: dict[str, Any]) -> str:
    cells = []
    for header, key, scale, fmt in COLUMNS:
        value = row[key]
        if fmt == "s":
            cells.append(f"{value:<{len(header)}}")
        elif fmt == "d":
            cells.append(f"{int(value):>{len(header)}d}")
        else:
            cells.append(f"{value * scale:>{len(header)}{fmt}}")
    return " | ".join(cells)


def phase_line(row: dict[str, Any]) -> str:
    phases = row["phases"]
    parts = [f"{name} {phases['us_per_step'][name]:.0f}" for name in PHASES]
    share = phases["linesearch_share_of_iterations"]
    line_search = f", line search {100 * share:.0f} % of solver iterations" if share is not None else ""
    return f"    us per step: {', '.join(parts)} (step {phases['step_us']:.0f}){line_search}"


def write_results(path: pathlib.Path, report: dict[str, Any]) -> None:
    write_json(path, report)


def main(args: BenchArgs) -> dict[str, Any]:
    """Measure every world count x state stream x setting; rows are printed (and the JSON rewritten) as
    they are measured, so a call cut short by its time limit keeps what it finished."""
    settings = validate_args(args)
    warmup_sim = parse_setting(args.warmup_setting)
    from qw_warp.policy.jax_policy import load_policy
    from qw_warp.sim.env import QuietWalkEnv, resolve_device

    policy = load_policy(args.policy)
    env_config = dataclasses.replace(policy.env_config, sim=warmup_sim)
    report: dict[str, Any] = {
        "machine": machine(args.commit),
        "args": {
            k: str(v) if isinstance(v, pathlib.Path) else v for k, v in dataclasses.asdict(args).items()
        },
        "streams": [],
        "rows": [],
        "recommended": [],
    }
    print(" | ".join(header for header, *_ in COLUMNS), flush=True)
    device = resolve_device(args.device)
    for n in args.num_envs:
        env = QuietWalkEnv(env_config, num_envs=n, device=args.device, seed=args.seed)
        for kind in args.states:
            t0 = time.perf_counter()
            stream = record_states(args, kind, env, policy)
            report["streams"].append(
                {
                    "state": kind,
                    "num_envs": n,
                    "fall_fraction": stream.fall_fraction,
                    "env_overflow": overflow_names(stream.overflow),
                    "seconds": time.perf_counter() - t0,
                }
            )
            first_speed = None
            for text, sim in settings.items():
                t0 = time.perf_counter()
                m, d = make_physics(env_config, sim, n, device)
                row: dict[str, Any] = {"state": kind, "num_envs": n, "setting": text, "sim": to_dict(sim)}
                row.update(measure_budgets(m, d, stream, sim.substeps))
                row["physics_steps_per_s"] = measure_throughput(m, d, stream, sim.substeps, args.repeats)
                row["env_steps_per_s_limit"] = row["physics_steps_per_s"] / sim.substeps
                first_speed = first_speed or row["physics_steps_per_s"]
                row["speedup"] = row["physics_steps_per_s"] / first_speed
                row["phases"] = (
                    measure_phases(m, d, stream, sim.substeps, args.trace_steps)
                    if device.is_cuda and args.trace_steps
                    else None
                )
                row["overflow_text"] = ",".join(row["overflow"]) or "-"
                row["seconds"] = time.perf_counter() - t0
                report["rows"].append(row)
                print(table_row(row), flush=True)
                if row["phases"] is not None:
                    print(phase_line(row), flush=True)
                report["recommended"] = recommend(report["rows"], args.recommend_margin)
                if args.out is not None:
                    write_results(args.out, report)
                del m, d
        del env
    print(
        "con/w: most contacts of one world; pool / cand: most contacts / broadphase candidates of the batch"
        " over the world count (what nconmax bounds); nefc: most constraint rows of one world (njmax);"
        " iter: mean solver iterations; lim % / ls lim %: world-steps that hit the solver's / a line search's"
        " iteration limit; overflow: contacts or rows lost; vs 1st: against"
        " the first setting of the same states and world count"
    )
    for entry in report["recommended"]:
        print(
            f"recommended for {entry['collisions']} / {entry['cone']}: nconmax {entry['nconmax']}, njmax"
            f" {entry['njmax']} (needed {entry['nconmax_needed']} / {entry['njmax_needed']} over"
            f" {entry['rows']} rows, margin {entry['margin']})"
        )
    return report


if __name__ == "__main__":
    run(main, BenchArgs, description=__doc__)
