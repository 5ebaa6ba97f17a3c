"""Simulator-free task definitions of Memory-Manip-Bench, shared by the ManiSkill tasks and the PyBullet twin.

Each module holds one task's layout (sizes, nominal positions), randomization
(``sample_episode(rng, options)``), hidden variable (a field of the episode dataclass), success
predicate and the expert's plan in end-effector waypoints (``expert_plan``). Nothing here
imports a simulator.
"""
