"""What both front ends draw of a policy's robot: its visual model (the simulated G1 with its meshes,
``qw_warp.sim.model.build_model(visual=True)``, which has the same joints), posed from the simulation's
``qpos`` and moved sideways by the policy's offset in the viewer."""

from __future__ import annotations

import mujoco
import numpy as np

from configs.env import EnvConfig
from qw_warp.sim.model import RobotLayout, build_model


class RobotPose:
    """The visual model of one policy and its body poses for a ``qpos`` of the simulated model."""

    def __init__(self, config: EnvConfig, offset: np.ndarray):
        self.model, self.layout = build_model(config, visual=True)
        self.data = mujoco.MjData(self.model)
        self.offset = np.asarray(offset, float)

    def pose(self, qpos: np.ndarray) -> mujoco.MjData:
        """The body poses (``xpos``, ``xquat``) and geom poses of ``qpos`` with the pelvis moved by the
        offset (display only: every robot walks its own simulation)."""
        self.data.qpos[:] = qpos
        self.data.qpos[:3] += self.offset
        mujoco.mj_kinematics(self.model, self.data)
        return self.data


def mesh_geoms(model: mujoco.MjModel, body: int) -> list[int]:
    """The mesh geoms of ``body`` (the G1's visual meshes; its collision geoms are primitives)."""
    return [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    ]


MESH_REDUCTION = 0.9
"""Share of each mesh's triangles the web viewer leaves out (quadric decimation): the G1's meshes have
390,000 triangles, more than a browser without a GPU draws smoothly; a tenth keeps the shapes."""


def geom_mesh(model: mujoco.MjModel, geom: int, reduction: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``[V, 3]`` (float32, in the geom's frame) and faces ``[F, 3]`` (uint32) of a mesh geom,
    with ``reduction`` of its triangles left out by quadric decimation (``fast_simplification``)."""
    mesh = model.geom_dataid[geom]
    v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    vertices = model.mesh_vert[v0 : v0 + nv].astype(np.float32)
    faces = model.mesh_face[f0 : f0 + nf].astype(np.uint32)
    if reduction > 0.0:
        import fast_simplification

        vertices, faces = fast_simplification.simplify(vertices, faces, target_reduction=reduction)
    return vertices.astype(np.float32), faces.astype(np.uint32)


def geom_rgb(model: mujoco.MjModel, geom: int) -> tuple[int, int, int]:
    """A geom's colour (its material's where it has one), 0-255."""
    material = model.geom_matid[geom]
    rgba = model.mat_rgba[material] if material >= 0 else model.geom_rgba[geom]
    r, g, b = (int(round(255 * c)) for c in rgba[:3])
    return r, g, b


def corner_bodies(layout: RobotLayout) -> list[tuple[int, np.ndarray]]:
    """Each foot's body id and its four sole corners ``[4, 3]`` in the body frame (the points whose
    velocities define the impact velocity)."""
    return [(int(body), layout.corner_local[foot]) for foot, body in enumerate(layout.foot_body)]
