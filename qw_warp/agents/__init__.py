"""PPO learner of paper Section 2.2: networks, observation normaliser, losses and the training iteration.

``networks`` (Estimator Encoder, actor, critic), ``normalizer`` (running mean/variance), ``losses``
(Eqs. 4 and 6-11 as pure functions) and ``ppo`` (one jit-able training iteration).
"""
