"""Scripted experts of Memory-T-Bench (privileged: they read the env's hidden state).

``make_expert(env)`` returns the expert of the env's task; each has ``reset(seed=None)`` and
``act(obs, info) -> action``. See :mod:`pusht_tasks.experts.tasks` for how each one behaves.
"""

from __future__ import annotations

from pusht_tasks.experts.tasks import (FindTrackExpert, MultiGoalsExpert, PushTExpert,
                                       SwapExpert, make_expert)

__all__ = ["make_expert", "PushTExpert", "MultiGoalsExpert", "SwapExpert", "FindTrackExpert"]
