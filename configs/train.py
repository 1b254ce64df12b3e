"""What one training run is: the environment, the learner and the run's own settings.

The fully resolved ``TrainConfig`` is written to ``config.json`` in every run folder and read back by
``--resume`` and by the exporter (``configs.serialize``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from configs.env import EnvConfig
from configs.ppo import PPOConfig


@dataclass(frozen=True)
class TrainConfig:
    """A training run (paper Section 2.2) of one of the three variants."""

    config: Literal["quiet", "baseline", "ablation"] = "quiet"
    """The variant ``env`` starts from (``configs.variants``); field overrides apply on top of it."""
    num_envs: int = 4096
    """Parallel worlds ``B``."""
    device: Literal["cuda", "cpu"] = "cuda"
    """Warp and JAX device (``cpu``: the Warp CPU device, for laptops and CI)."""
    iterations: int = 1000
    """PPO iterations (each ``ppo.num_steps`` control steps of every world, then the update)."""
    timesteps: int | None = None
    """Alternative to ``iterations``: train until this many env steps (rounded up to whole iterations)."""
    max_minutes: float | None = None
    """Stop this invocation after this many minutes of training iterations (compilation excluded),
    with a checkpoint and the export; ``--resume`` continues. ``None``: no time limit."""
    seed: int = 0
    """Seed of the networks, of action sampling and of the simulator's random streams."""
    checkpoint_every: int = 50
    """Iterations between checkpoints (one is always written at the end)."""
    keep_checkpoints: int = 2
    """Newest checkpoints kept on disk."""
    log_every: int = 10
    """Iterations between the per-term reward lines printed above the progress bar."""
    export: bool = True
    """Write ``policy.onnx`` and ``policy.json`` when training ends."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """Environment (``configs.env``)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """Learner (``configs.ppo``)."""

    def total_iterations(self) -> int:
        """``iterations``, or enough iterations for ``timesteps`` env steps when that is given."""
        if self.timesteps is None:
            return self.iterations
        per_iteration = self.num_envs * self.ppo.num_steps
        return -(-self.timesteps // per_iteration)
