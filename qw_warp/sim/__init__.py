"""The G1 on MuJoCo Warp: the model built from the menagerie file (``model``), thousands of
quiet-walking worlds stepped from jitted JAX (``env``) with one manager per concern, as mjlab has them
(``commands``: commands and K; ``events``: pushes and randomisation; ``observations``; ``rewards``:
rewards and termination; ``episodes``: resets), what one step returns (``transition``), what
``policy.json`` says of the simulation (``metadata``) and the foot-event constants every measurement
shares (``metrics``)."""
