"""wbmpc_sim: the pybullet robot the wbmpc engine commands (server.py), its world files (config.py, physics.py) and
the forward-kinematics reference for the engine's tests (fk_reference.py)."""
