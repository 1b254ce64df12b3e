"""Which geom pairs can collide: ``SimConfig.collisions`` ``walking`` (the pairs walking needs) and
``full`` (the menagerie file's own set).

The expected pairs are written out here from geom names, independently of ``qw_warp.sim.model``'s group
table, and checked three ways: by MuJoCo's pair filter rule on the compiled model, against the pair
list MuJoCo Warp's ``put_model`` precomputes for its broadphase, and by the contacts C MuJoCo finds in
random poses pressed into the floor.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import pathlib

import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import warp as wp

import qw_warp.sim.model
from configs.env import EnvConfig, SimConfig
from configs.serialize import from_dict, to_dict
from qw_warp.errors import ConfigError, ModelError
from qw_warp.policy.jax_policy import load_policy
from qw_warp.sim.model import FLOOR_GEOM, build_model, load_robot_spec

ROOT = pathlib.Path(__file__).resolve().parents[1]

SOLES = {f"{side}_foot{i}_collision" for side in ("left", "right") for i in range(1, 8)}
LEG_PARTS = ("hip", "thigh", "shin", "linkage_brace")
LEFT_LEG = {f"left_{part}_collision" for part in LEG_PARTS} | {g for g in SOLES if g.startswith("left")}
RIGHT_LEG = {f"right_{part}_collision" for part in LEG_PARTS} | {g for g in SOLES if g.startswith("right")}
HIPS_AND_THIGHS = {f"{side}_{part}_collision" for side in ("left", "right") for part in ("hip", "thigh")}
HANDS_AND_FOREARMS = {
    f"{side}_{part}_collision" for side in ("left", "right") for part in ("elbow_yaw", "wrist", "hand")
}
TRUNK = {"pelvis_collision", "torso_collision", "head_collision"}
UPPER_ARMS = {"left_shoulder_yaw_collision", "right_shoulder_yaw_collision"}
ROBOT = LEFT_LEG | RIGHT_LEG | HANDS_AND_FOREARMS | TRUNK | UPPER_ARMS

Pair = frozenset[str]


def config(collisions: str) -> EnvConfig:
    return EnvConfig(sim=SimConfig(collisions=collisions))


def geom_name(mjm: mujoco.MjModel, geom: int) -> str:
    return mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, geom) or f"geom{geom}"


def filtered_pairs(mjm: mujoco.MjModel) -> set[Pair]:
    """Geom pairs that C MuJoCo's collision filter lets through (``mj_collision``, no explicit pairs).

    A pair passes if ``(contype1 & conaffinity2) || (contype2 & conaffinity1)``, its bodies' weld roots
    differ, are not parent and child (filterparent is on in the G1 model), are not both without
    degrees of freedom, and its bodies are not excluded by a ``<contact><exclude>``.
    """
    assert mjm.npair == 0 and not mjm.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    excluded = {int(s) for s in mjm.exclude_signature}
    pairs = set()
    for a, b in itertools.combinations(range(mjm.ngeom), 2):
        ct, ca = mjm.geom_contype, mjm.geom_conaffinity
        if not (ct[a] & ca[b] or ct[b] & ca[a]):
            continue
        body_a, body_b = mjm.geom_bodyid[a], mjm.geom_bodyid[b]
        weld_a, weld_b = mjm.body_weldid[body_a], mjm.body_weldid[body_b]
        if weld_a == weld_b or (mjm.body_dofnum[weld_a] == 0 and mjm.body_dofnum[weld_b] == 0):
            continue
        parent_a = mjm.body_weldid[mjm.body_parentid[weld_a]]
        parent_b = mjm.body_weldid[mjm.body_parentid[weld_b]]
        if weld_a and weld_b and (weld_a == parent_b or weld_b == parent_a):
            continue
        low, high = sorted((int(body_a), int(body_b)))
        if (low << 16) + high in excluded:
            continue
        pairs.add(frozenset((geom_name(mjm, a), geom_name(mjm, b))))
    return pairs


def robot_pairs(pairs: set[Pair]) -> set[Pair]:
    return {pair for pair in pairs if FLOOR_GEOM not in pair}


def expected_walking_pairs() -> set[Pair]:
    floor = {frozenset((FLOOR_GEOM, g)) for g in ROBOT}
    legs = {frozenset(p) for p in itertools.product(LEFT_LEG, RIGHT_LEG)}
    hands = {frozenset(p) for p in itertools.product(HANDS_AND_FOREARMS, HIPS_AND_THIGHS)}
    return floor | legs | hands


@pytest.fixture(scope="module")
def models() -> dict[str, mujoco.MjModel]:
    return {collisions: build_model(config(collisions))[0] for collisions in ("walking", "full")}


def test_the_robot_has_the_collision_geoms_the_tests_name(models):
    for mjm in models.values():
        names = {geom_name(mjm, g) for g in range(mjm.ngeom)}
        assert names == ROBOT | {FLOOR_GEOM}, "g1_mjlab.xml's collision geoms changed"


def test_walking_collides_the_floor_with_everything_legs_with_legs_and_hands_with_thighs(models):
    pairs = filtered_pairs(models["walking"])
    for sole in SOLES:
        assert frozenset((FLOOR_GEOM, sole)) in pairs
    for geom in ROBOT - SOLES:  # a fall: the episode must see it
        assert frozenset((FLOOR_GEOM, geom)) in pairs, geom
    assert frozenset(("left_foot4_collision", "right_foot4_collision")) in pairs
    assert frozenset(("left_shin_collision", "right_thigh_collision")) in pairs
    assert frozenset(("left_hand_collision", "left_thigh_collision")) in pairs
    assert frozenset(("right_elbow_yaw_collision", "left_hip_collision")) in pairs
    for dropped in (
        ("torso_collision", "left_hand_collision"),  # arm against trunk
        ("left_hand_collision", "right_hand_collision"),  # arm against arm
        ("head_collision", "right_wrist_collision"),
        ("pelvis_collision", "left_thigh_collision"),
        ("left_shin_collision", "left_hand_collision"),  # hands reach hips and thighs only
        ("left_foot1_collision", "left_thigh_collision"),  # a leg against itself
        ("left_shoulder_yaw_collision", "left_thigh_collision"),
    ):
        assert frozenset(dropped) not in pairs, dropped
    assert pairs == expected_walking_pairs()
    assert len(robot_pairs(pairs)) == 145


def test_full_keeps_the_files_contype_conaffinity_and_pairs(models):
    mjm = models["full"]
    spec = load_robot_spec(config("full").robot)
    original = {g.name: (g.contype, g.conaffinity) for g in spec.geoms if g.contype or g.conaffinity}
    assert set(original) == ROBOT
    for name, masks in original.items():
        geom = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert (mjm.geom_contype[geom], mjm.geom_conaffinity[geom]) == masks, name
    file_pairs = filtered_pairs(spec.compile())  # the file itself, meshes and no floor
    pairs = filtered_pairs(mjm)
    assert robot_pairs(pairs) == file_pairs
    assert len(file_pairs) == 469
    assert pairs - file_pairs == {frozenset((FLOOR_GEOM, g)) for g in ROBOT}


def test_the_pair_rule_agrees_with_mujoco_warps_broadphase_pairs(models, warp_cpu):
    for collisions, mjm in models.items():
        with wp.ScopedDevice(warp_cpu):
            m = mjw.put_model(mjm)
        warp_pairs = {frozenset(geom_name(mjm, g) for g in pair) for pair in m.nxn_geom_pair_filtered.numpy()}
        assert warp_pairs == filtered_pairs(mjm), collisions


def test_walking_finds_exactly_fulls_contacts_of_its_pairs_in_random_poses(models):
    """Random joint angles within their ranges and random base orientations, pressed into the floor:
    every contact C MuJoCo finds under ``walking`` is one that ``full`` finds, and every contact of
    ``full`` between a walking pair is found under ``walking`` too."""
    walking, full = models["walking"], models["full"]
    kept = expected_walking_pairs()
    rng = np.random.default_rng(0)
    data = {name: mujoco.MjData(m) for name, m in models.items()}
    seen: collections.Counter[str] = collections.Counter()
    limited = np.flatnonzero(walking.jnt_limited)
    for _ in range(400):
        qpos = walking.qpos0.copy()
        qpos[2] = rng.uniform(0.05, 0.8)
        qpos[3:7] = rng.normal(size=4)
        qpos[3:7] /= np.linalg.norm(qpos[3:7])
        low, high = walking.jnt_range[limited].T
        qpos[walking.jnt_qposadr[limited]] = rng.uniform(low, high)
        contacts = {}
        for name, m in models.items():
            d = data[name]
            d.qpos[:] = qpos
            mujoco.mj_forward(m, d)
            contacts[name] = collections.Counter(
                frozenset((geom_name(m, c.geom1), geom_name(m, c.geom2))) for c in d.contact[: d.ncon]
            )
        expected = collections.Counter({pair: n for pair, n in contacts["full"].items() if pair in kept})
        assert contacts["walking"] == expected
        for pair in contacts["walking"]:
            if FLOOR_GEOM in pair:
                seen["floor sole" if pair & SOLES else "floor other"] += 1
            elif pair & HANDS_AND_FOREARMS:
                seen["hand thigh"] += 1
            else:
                seen["leg leg"] += 1
        seen["dropped"] += sum(n for pair, n in contacts["full"].items() if pair not in kept)
    assert full.ngeom == walking.ngeom
    # the poses exercised every kind of kept contact and some dropped ones
    assert min(seen[k] for k in ("floor sole", "floor other", "leg leg", "hand thigh", "dropped")) > 0, seen


def test_the_default_is_walking_and_older_files_load_as_full():
    assert SimConfig().collisions == "walking"
    assert from_dict(SimConfig, {}).collisions == "full"
    assert from_dict(SimConfig, to_dict(SimConfig())).collisions == "walking"
    legacy = to_dict(EnvConfig())
    del legacy["sim"]["collisions"]
    assert from_dict(EnvConfig, legacy).sim.collisions == "full"
    # the shipped policies were trained with the file's collisions
    assert load_policy(ROOT / "policies" / "quiet").env_config.sim.collisions == "full"


def test_a_collision_geom_in_no_group_or_in_two_is_an_error(monkeypatch):
    groups = dict(qw_warp.sim.model.WALKING_COLLISION_GROUPS)
    for changed, error in (
        ({"hands": ("*_elbow_yaw_collision", "*_wrist_collision")}, "left_hand_collision.*matches 0 groups"),
        ({"trunk": (*groups["trunk"], "left_hand_collision")}, "left_hand_collision.*matches 2 groups"),
    ):
        monkeypatch.setattr(
            qw_warp.sim.model, "WALKING_COLLISION_GROUPS", tuple({**groups, **changed}.items())
        )
        with pytest.raises(ModelError, match=error):
            build_model(config("walking"))
    with pytest.raises(ConfigError, match="sim.collisions"):
        build_model(dataclasses.replace(config("full"), sim=SimConfig(collisions="none")))  # type: ignore[arg-type]


def test_solver_tolerances_come_from_config():
    mjm, _ = build_model(EnvConfig(sim=SimConfig(tolerance=1e-6, ls_tolerance=0.05)))
    assert mjm.opt.tolerance == pytest.approx(1e-6) and mjm.opt.ls_tolerance == pytest.approx(0.05)
