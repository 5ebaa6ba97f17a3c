"""Memory-Manip-Bench without a simulator: the task definitions both 3D bindings share.

One module per task holds its layout (sizes, nominal positions), randomization
(``sample_episode(rng, options)``), hidden variable (a field of the episode dataclass, with
``HIDDEN_KEY``, ``hidden_options`` and ``target_options``), task progress, success and failure
predicates, visible state, camera placements, the objects' shapes and the expert's plan in
end-effector waypoints (``expert_plan``), and the rules mixin a binding puts before its
simulator base class. :mod:`memory_manip.common` has the frames, rotations and the waypoint
follower, :mod:`memory_manip.experts` the scripted expert and :mod:`memory_manip.checks` the
hiding and evidence checks.

Nothing here imports a simulator (only numpy), so the PyBullet twin (:mod:`pybullet_franka`) runs
where SAPIEN is not installed; the ManiSkill tasks (:mod:`maniskill_tasks`) and the twin are the
two bindings. ``maniskill_tasks.definitions.<task>`` names the same modules, for older imports.
"""

#: the task modules, in the benchmark's order
TASK_MODULES: tuple[str, ...] = ("find_soda", "open_door", "block_swap", "uncover_blocks", "button_lightbulb",
                                 "probe_insert", "stack_lego")
