"""Running policies and experts in the tasks: evaluation, demonstrations, the bench, videos.

* :mod:`camp.evaluation.rollouts`: rollouts and success rates (:func:`evaluate_policy`).
* :mod:`camp.evaluation.demos`: collecting demonstrations with the scripted experts, replay.
* :mod:`camp.evaluation.bench`: the reproduction pipeline (demos -> training -> evaluation ->
  table).
* :mod:`camp.evaluation.video`: mp4 writing.
"""

from camp.evaluation.rollouts import (EVAL_SEED_OFFSET, EpisodeResult, EvalResult,
                                      contrast_interval, difference_interval, evaluate_policy, rollout,
                                      wilson_interval)

__all__ = ["EVAL_SEED_OFFSET", "EpisodeResult", "EvalResult", "contrast_interval",
           "difference_interval",
           "evaluate_policy", "rollout", "wilson_interval"]
