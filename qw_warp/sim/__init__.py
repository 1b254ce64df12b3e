"""The G1 on MuJoCo Warp: the model built from the menagerie file (``model``), thousands of
quiet-walking worlds stepped from jitted JAX (``env``), what one step returns (``transition``) and the
foot-event constants every measurement shares (``metrics``)."""
