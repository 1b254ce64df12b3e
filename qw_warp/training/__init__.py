"""Training runs: the PPO loop on the env (``train``), its checkpoints (``checkpoint``), the K
curriculum and Eq. 12's scale ramp (``curriculum``), several GPUs (``distributed``) and the run
folder's layout (``run_folder``)."""
