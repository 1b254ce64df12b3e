"""qw-warp: quiet, compliant G1 walking trained with PPO on MuJoCo Warp.

The package is layered, each layer importing only those below it (``lint-imports`` checks the
contracts in ``pyproject.toml``):

    robot | viewer          the G1 runner over DDS and its simulated robot; the interactive viewer
    training | evaluation   PPO training runs; the paper's evaluation, sim-to-sim and the report
    policy                  a trained policy once it leaves training: ONNX, policy.json, reading them
    agents                  the PPO learner (networks, normaliser, losses, one training iteration)
    sim                     the G1 on MuJoCo Warp: model, batched env, foot-event constants
    kernels                 Warp kernels on MuJoCo Warp's state buffers

beside the ground every layer stands on: ``cli``, ``checks``, ``errors``, ``files`` and
``provenance`` here, and the typed configs in the top-level package ``configs``.
"""
