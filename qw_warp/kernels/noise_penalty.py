"""The paper's noise penalty, Eq. 12, as a differentiable Warp kernel.

    penalty = -|v_max|^2 * w_weight * K,    w_weight = (1 - h_foot / h_max)^2

``v_max`` (m/s) is the descending speed of the fastest-descending sole corner (or, for the ablation,
of the foot's centre of mass), ``h_foot`` (m) the foot height above the ground, ``h_max`` (m) the
clearance above which the foot may descend freely (weight 0), and ``K`` in [0, 1] the virtual
compliance command. Heights below zero (penetration) count as zero, so the weight never exceeds 1.
The kernel returns the positive cost ``|v_max|^2 * w * K`` summed over both feet; the reward table
applies the negative scale (-4 in Table 1).
"""

import warp as wp


@wp.func
def height_weight(h_foot: float, h_max: float) -> float:
    """w_weight = (1 - h/h_max)^2 for 0 <= h < h_max, 1 below the ground, 0 at or above h_max."""
    h = wp.max(h_foot, 0.0)
    if h >= h_max:
        return 0.0
    x = 1.0 - h / h_max
    return x * x


@wp.func
def noise_cost(v_max: float, h_foot: float, k: float, h_max: float) -> float:
    """|v_max|^2 * w_weight(h_foot) * K for one foot (m^2/s^2)."""
    return v_max * v_max * height_weight(h_foot, h_max) * k


@wp.kernel
def noise_penalty_cost(
    k: wp.array[float],
    v_max: wp.array2d[float],
    h_foot: wp.array2d[float],
    h_max: float,
    cost_out: wp.array[float],
):
    """Per world: sum over feet of ``|v_max|^2 (1 - h_foot/h_max)^2 K``. One thread per world.

    Inputs are ``k [nworld]`` and ``[nworld, 2]`` (left, right) for the feet; differentiable (Warp adjoint) in
    ``v_max``, ``h_foot`` and ``k``.
    """
    worldid = wp.tid()
    total = float(0.0)
    for foot in range(2):
        total += noise_cost(v_max[worldid, foot], h_foot[worldid, foot], k[worldid], h_max)
    cost_out[worldid] = total


def noise_penalty_jax(num_envs: int):
    """Eq. 12's cost as a differentiable JAX function of ``(v_max [B,2], h_foot [B,2], k [B], h_max)``.

    Returns a callable ``f(v_max, h_foot, k, h_max) -> cost [B]`` backed by ``noise_penalty_cost``;
    ``jax.grad`` through it runs the kernel's Warp adjoint (``enable_backward=True``).
    """
    kernel = wp.jax_kernel(noise_penalty_cost, num_outputs=1, launch_dims=(num_envs,), enable_backward=True)

    def cost(v_max, h_foot, k, h_max: float):
        (out,) = kernel(k, v_max, h_foot, float(h_max))
        return out

    return cost
