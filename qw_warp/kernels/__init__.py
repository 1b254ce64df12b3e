"""Warp kernels that run on MuJoCo Warp's state buffers, one module per idea."""
