"""The G1 itself: the runner's safety state machine (``g1_runner``, numpy and onnxruntime only), the
robot's DDS messages (``g1_dds``) and a simulated G1 that speaks them (``sim_robot``)."""
