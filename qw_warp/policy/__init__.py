"""A trained policy once it leaves training: the ONNX graph and ``policy.json`` it is shipped as
(``export``), stepped with numpy and onnxruntime as a robot runs it (``onnx_policy``), read back as a
JAX function for the batched evaluation (``jax_policy``), and its folder checked (``folder``). Beside
them, a policy trained elsewhere: a ``unitree_rl_lab`` deploy folder, read and stepped (``unitree``).

Nothing imported by ``onnx_policy`` may need JAX, Warp or MuJoCo: the robot runner stands on it.
"""
