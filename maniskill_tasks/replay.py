"""ManiSkill's own ``replay_trajectory`` tool with the Memory-Manip-Bench tasks registered.

ManiSkill's tool only imports ``mani_skill.envs``, so it does not know our ids. Run it through
this module instead; every option is ManiSkill's::

    python -m maniskill_tasks.replay --traj-path demos.h5 --use-env-states --save-video

What the tool reads: from ``FILE.json`` ``env_info.env_id``, ``env_info.env_kwargs`` (passed to
``gym.make``, with ``obs_mode``/``control_mode``/``sim_backend``/``render_mode``/``num_envs``
overridden from its flags), ``env_info.max_episode_steps`` (GPU replays only) and, per episode,
``episode_id``, ``episode_seed``, ``reset_kwargs`` (its ``seed`` must equal ``episode_seed``),
``control_mode`` (and ``elapsed_steps`` on GPU); from ``FILE.h5`` ``traj_<episode_id>/actions``
and, with ``--use-env-states`` / ``--use-first-env-state``, ``traj_<episode_id>/env_states``
(nested groups in ``get_state_dict`` layout; ours carry the hidden variable under ``task``). A
replay counts as successful when ``info["success"]`` is true after the last action.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Sequence

import maniskill_tasks  # noqa: F401  (registers the tasks, also in spawned worker processes)


def main(argv: Sequence[str] | None = None) -> None:
    """Parse ManiSkill's replay arguments from ``argv`` and run its replay."""
    from mani_skill.trajectory import replay_trajectory

    replay_trajectory.main(replay_trajectory.parse_args(list(argv) if argv is not None else None))


if __name__ == "__main__":
    mp.set_start_method("spawn")  # as ManiSkill's own entry point does
    main()
