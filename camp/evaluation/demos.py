"""Demonstrations: collect them with a task's scripted expert, and replay them exactly.

Collection runs the expert on consecutive seeds ``seed, seed + 1, ...`` and keeps only the
successful episodes, recording the observation, the action and the full simulator state of every
step. Replay re-runs an episode from its seed with the recorded actions and checks, step by step,
that the simulator reaches exactly the recorded states: that is what makes a demonstration file a
faithful record (and what a teleoperation log replayed through the simulator has to satisfy).

Noise injection (``action_noise``, DART: Laskey et al., 2017). A clean expert only ever shows the
states of its own trajectories; a learned policy drifts off them and then has no data. With noise,
the executed action is the expert's plus a slowly varying offset, and the expert, acting on the
state it finds itself in, shows how to recover. The file records both: ``actions`` (executed, so
replay stays exact) and ``expert_actions`` (the labels a policy learns).
"""

from __future__ import annotations

import inspect
import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from camp import envs
from camp.data import DatasetWriter, load_dataset, read_meta, stack_steps
from camp.evaluation.video import annotate, write_video
from camp.progress import progress_bar


def _reset_expert(expert: Any, seed: int) -> None:
    """Seed the expert too where it takes a seed (its random search order must be reproducible)."""
    params = inspect.signature(expert.reset).parameters
    if "seed" in params:
        expert.reset(seed=seed)
    else:
        expert.reset()


class ExpertPolicy:
    """A task's scripted expert behind the ``reset(seed)`` / ``act(obs)`` of a rollout policy,
    so that a diagnosis measures it on the same footing as a learned policy."""

    def __init__(self, env: Any, task: str) -> None:
        self.expert, self.info = envs.make_expert(env, task), {}

    def reset(self, seed: int) -> None:
        _reset_expert(self.expert, seed)
        self.info = {}

    def act(self, obs: Any) -> np.ndarray:
        return np.asarray(self.expert.act(obs, self.info), np.float32)


def measure_rollouts(task: str, policy: Any, seeds: range,
                     measure: Callable[[Any, Any, range], list], obs_mode: str = "state") -> list:
    """``measure(rollout_policy, env, seeds)`` in a fresh env of ``task``, closed afterwards;
    ``policy`` is a saved policy's folder, an estimator, or ``"expert"`` (the task's own)."""
    from camp.evaluation.rollouts import _as_rollout_policy

    env = envs.make_env(task, obs_mode=obs_mode)
    try:
        pol = ExpertPolicy(env, task) if policy == "expert" else _as_rollout_policy(policy)
        return measure(pol, env, seeds)
    finally:
        env.close()


def _get_state(env) -> Any:
    return env.unwrapped.get_state()


def _copy_obs(obs: Any) -> Any:
    if isinstance(obs, Mapping):
        return {k: _copy_obs(v) for k, v in obs.items()}
    return np.array(obs, copy=True)


def _recording_info(env, task_id: str, obs_mode: str, env_kwargs: dict) -> tuple[str, dict, int | None]:
    """env_id / env_kwargs / max steps for the .json; ManiSkill tasks name their own (for its tools)."""
    max_steps = env.spec.max_episode_steps if env.spec is not None else None
    rec = getattr(env.unwrapped, "recording_env_info", None)
    if callable(rec):
        info = rec()
        return info["env_id"], dict(info["env_kwargs"]), info.get("max_episode_steps", max_steps)
    return task_id, {"obs_mode": obs_mode, **env_kwargs}, max_steps


@dataclass
class CollectionSummary:
    """What a collection run did: the file, the expert's tally and the kept episodes' seeds."""

    path: Path
    attempts: int
    successes: int
    kept_seeds: list[int]

    @property
    def success_rate(self) -> float:
        return self.successes / max(self.attempts, 1)


#: step-to-step correlation of the injected noise: at 10 Hz control the offset persists for about
#: a second, long enough to push the robot (and the object) off course; white noise of the same
#: size is mostly filtered out by the controllers and teaches no recovery.
NOISE_CORRELATION = 0.9


class ActionNoise:
    """AR(1) noise on executed actions, ``scale`` times the action range in stationary std.

    Seeded per episode, so a collection with noise is as reproducible as one without.
    """

    def __init__(self, action_space: Any, scale: float, seed: int,
                 correlation: float = NOISE_CORRELATION) -> None:
        low = np.asarray(getattr(action_space, "low", np.nan), np.float64)
        high = np.asarray(getattr(action_space, "high", np.nan), np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("action_noise needs a bounded (Box) action space, to scale the noise "
                             "to its range; collect this task with action_noise=0")
        if low.ndim > 1 and low.shape[0] == 1:  # a batched space of one env (ManiSkill)
            low, high = low[0], high[0]
        if scale < 0:
            raise ValueError(f"action_noise must be >= 0, got {scale}")
        self.low, self.high = low, high
        self.std = scale * (high - low)
        self.rho = float(correlation)
        self.rng = np.random.default_rng([int(seed), 0xDA27])
        self.offset = self.std * self.rng.standard_normal(self.std.shape)

    def __call__(self, action: np.ndarray) -> np.ndarray:
        """The executed action for the expert's ``action`` (clipped to the action space)."""
        out = np.clip(action + self.offset, self.low, self.high).astype(action.dtype)
        self.offset = (self.rho * self.offset + np.sqrt(1.0 - self.rho ** 2) * self.std
                       * self.rng.standard_normal(self.std.shape))
        return out


def run_episode(env, expert, seed: int, reset_options: dict | None = None,
                action_noise: float = 0.0) -> dict:
    """Roll the expert out for one episode; returns the recorded arrays and the outcome.

    With ``action_noise > 0`` the executed actions carry :class:`ActionNoise` and the result also
    holds ``expert_actions`` (the expert's own commands).
    """
    obs, info = env.reset(seed=seed, options=reset_options)
    _reset_expert(expert, seed)
    noise = ActionNoise(env.action_space, action_noise, seed) if action_noise > 0 else None
    observations, states = [_copy_obs(obs)], [_get_state(env)]
    actions, labels, rewards, terms, truncs, succ = [], [], [], [], [], []
    failure = None
    while True:
        label = np.asarray(expert.act(obs, info), dtype=np.float32)
        action = label if noise is None else noise(label)
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        labels.append(label)
        observations.append(_copy_obs(obs))
        states.append(_get_state(env))
        rewards.append(float(reward))
        terms.append(bool(terminated))
        truncs.append(bool(truncated))
        succ.append(bool(info.get("is_success", False)))
        failure = info.get("failure") or failure
        if terminated or truncated:
            break
    return {"obs": stack_steps(observations), "env_states": stack_steps(states),
            "actions": np.stack(actions),
            "expert_actions": np.stack(labels) if noise is not None else None,
            "rewards": np.asarray(rewards),
            "terminated": np.asarray(terms), "truncated": np.asarray(truncs),
            "success": np.asarray(succ), "is_success": succ[-1], "failure": failure}


def collect_demonstrations(task_id: str, episodes: int, seed: int, out: str | Path,
                           obs_mode: str = "state", max_attempts: int | None = None,
                           env_kwargs: dict | None = None, progress: bool = True,
                           make_env: Callable | None = None,
                           action_noise: float = 0.0, workers: int = 1) -> CollectionSummary:
    """Collect ``episodes`` successful expert demonstrations of ``task_id`` into ``out`` (.h5).

    Parameters
    ----------
    task_id
        A registered task id, e.g. ``MemoryT/MultiGoals-v0``.
    episodes
        Number of successful episodes to keep.
    seed
        Attempt ``i`` resets the env with ``seed + i``; each kept episode records its seed.
    out
        The ``.h5`` to write (its ``.json`` goes beside it).
    obs_mode
        Observation mode recorded (``state`` is fastest; images can be re-rendered on replay).
    max_attempts
        Give up after this many attempts (default: ``2 * episodes + 20``).
    action_noise
        Inject :class:`ActionNoise` of this size (a fraction of the action range, e.g. 0.02 is
        ~10 px on Push-T) into the executed actions and record the expert's as labels; 0: none.
    workers
        Run the attempts on this many processes (one env and expert each). The file is the one a
        single process writes: episodes are kept in seed order and the tally stops at the
        ``episodes``-th success; attempts run ahead of it are discarded.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if action_noise < 0:
        raise ValueError(f"action_noise must be >= 0 (a fraction of the action range), "
                         f"got {action_noise}")
    env_kwargs = dict(env_kwargs or {})
    env = (make_env or envs.make_env)(task_id, obs_mode=obs_mode, **env_kwargs)
    expert = envs.make_expert(env, task_id)
    if action_noise > 0 and getattr(expert, "open_loop", False):
        env.close()
        raise ValueError(f"the expert of {task_id} ({type(expert).__name__}) replays a plan open "
                         f"loop: it would not correct injected noise, so the demonstrations "
                         f"would show no recoveries; collect with action_noise=0")
    max_attempts = max_attempts if max_attempts is not None else 2 * episodes + 20
    env_id, rec_kwargs, max_steps = _recording_info(env, task_id, obs_mode, env_kwargs)
    kept: list[int] = []
    attempts = 0
    source = {"task_id": task_id, "obs_mode": obs_mode, "env_kwargs": env_kwargs, "seed": seed,
              "expert": type(expert).__name__}
    if action_noise > 0:
        source["action_noise"] = {"scale": float(action_noise), "correlation": NOISE_CORRELATION}
    bar = progress_bar(total=episodes, desc=f"collect {task_id}", unit="demo", disable=not progress)
    with DatasetWriter(out, env_id, rec_kwargs, max_steps, getattr(env.unwrapped, "control_mode", None),
                       source=source) as writer:
        runs = _attempts(env, expert, task_id, obs_mode, env_kwargs, make_env,
                         range(seed, seed + max_attempts), action_noise, workers)
        try:
            for episode_seed, ep in runs:
                attempts += 1
                writer.expert = {"attempts": attempts, "successes": len(kept) + int(ep["is_success"])}
                if not ep["is_success"]:
                    bar.set_postfix(attempts=attempts, failed=attempts - len(kept) - 1)
                    continue
                writer.add_episode(ep["obs"], ep["actions"], ep["env_states"], ep["rewards"],
                                   ep["terminated"], ep["truncated"], ep["success"],
                                   seed=episode_seed, reset_kwargs={"seed": episode_seed},
                                   expert_actions=ep["expert_actions"])
                kept.append(episode_seed)
                bar.update(1)
                bar.set_postfix(attempts=attempts)
                if len(kept) == episodes:
                    break
        finally:  # stops the pool's attempts run ahead before the file is closed
            runs.close()
    bar.close()
    env.close()
    if len(kept) < episodes:
        raise RuntimeError(f"the expert succeeded in only {len(kept)} of {attempts} attempts on "
                           f"{task_id}; {out} holds those. Raise --max-attempts to collect more.")
    return CollectionSummary(Path(out), attempts, len(kept), kept)


def _attempts(env, expert, task_id: str, obs_mode: str, env_kwargs: dict,
              make_env: Callable | None, seeds: range, action_noise: float, workers: int):
    """``(seed, episode)`` of the expert's attempts, in seed order; lazily, so the caller stops
    them. With ``workers > 1`` they run on a pool of processes, each with its own env and
    expert, and are handed back in order (the caller's own env then only records the metadata)."""
    if workers == 1:
        for s in seeds:
            yield s, run_episode(env, expert, s, action_noise=action_noise)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_collect_init,
                  initargs=(task_id, obs_mode, env_kwargs, make_env)) as pool:
        # ordered: a result waits for the earlier seeds, so the kept set is the serial one
        for s, ep in zip(seeds, pool.imap(_collect_job, [(s, action_noise) for s in seeds])):
            yield s, ep
        # leaving the ``with`` (also when the caller stops early) terminates the pool


_COLLECTOR: dict[str, Any] = {}


def _collect_init(task_id: str, obs_mode: str, env_kwargs: dict, make_env: Callable | None) -> None:
    """One collecting process's env and expert. An error is kept for its first job to raise
    in the parent (a Pool whose initializer fails restarts processes forever)."""
    import torch

    try:
        torch.set_num_threads(1)
        env = (make_env or envs.make_env)(task_id, obs_mode=obs_mode, **env_kwargs)
        _COLLECTOR.update(env=env, expert=envs.make_expert(env, task_id))
    except Exception as e:
        _COLLECTOR["error"] = e


def _collect_job(job: tuple[int, float]) -> dict:
    if "error" in _COLLECTOR:
        raise _COLLECTOR["error"]
    seed, action_noise = job
    return run_episode(_COLLECTOR["env"], _COLLECTOR["expert"], seed, action_noise=action_noise)


# ---------------------------------------------------------------------------------------------
# replay


def _flatten(tree: Any, prefix: str = "") -> dict[str, np.ndarray]:
    if isinstance(tree, Mapping):
        out: dict[str, np.ndarray] = {}
        for k, v in tree.items():
            out.update(_flatten(v, f"{prefix}/{k}" if prefix else str(k)))
        return out
    return {prefix or "state": np.asarray(tree)}


def state_difference(a: Any, b: Any) -> float:
    """Largest absolute difference between two simulator states (inf if their layouts differ)."""
    fa, fb = _flatten(a), _flatten(b)
    if fa.keys() != fb.keys():
        return float("inf")
    worst = 0.0
    for k in fa:
        x, y = np.asarray(fa[k], np.float64), np.asarray(fb[k], np.float64)
        if x.shape != y.shape:
            return float("inf")
        if x.size:
            worst = max(worst, float(np.max(np.abs(x - y))))
    return worst


def _index(tree: Any, t: int) -> Any:
    if isinstance(tree, Mapping):
        return {k: _index(v, t) for k, v in tree.items()}
    return tree[t]


@dataclass
class ReplayResult:
    """Outcome of replaying one recorded episode."""

    episode: int
    steps: int
    max_state_error: float
    first_divergence: int | None
    success: bool
    recorded_success: bool
    video: Path | None = None

    @property
    def exact(self) -> bool:
        return self.max_state_error == 0.0


def replay_episode(demos: str | Path, episode: int = 0, video: str | Path | None = None,
                   fps: int = 10, progress: bool = False) -> ReplayResult:
    """Replay episode ``episode`` of a demonstration file through the simulator, step by step.

    The env is reset with the recorded seed and driven with the recorded actions; after every step
    its state is compared with the recorded one. With ``video``, the rendered frames (with a green
    border once the task is solved) are written to an mp4.
    """
    meta = read_meta(demos)
    ds = load_dataset(demos, load_env_states=True)
    if not 0 <= episode < len(ds):
        raise IndexError(f"{demos} holds {len(ds)} episodes; --episode must be in [0, {len(ds) - 1}]")
    ep = ds[episode]
    src = meta.get("source", {})
    task_id = src.get("task_id", ds.env_id)
    env_kwargs = dict(src.get("env_kwargs", {}))
    if not src and envs.is_stock_maniskill(task_id):  # a file of ManiSkill's own tools
        from camp.maniskill.stock import task_kwargs

        env_kwargs = task_kwargs(meta["env_info"].get("env_kwargs"))
        if ep.info.get("control_mode"):
            env_kwargs["control_mode"] = ep.info["control_mode"]
    env = envs.make_env(task_id, obs_mode=src.get("obs_mode", "state"),
                        render_mode="rgb_array" if video else None, **env_kwargs)
    reset_kwargs = dict(ep.info.get("reset_kwargs") or {"seed": ep.seed})
    obs, info = env.reset(**reset_kwargs)
    frames = [env.render()] if video else []
    errors = [state_difference(_get_state(env), _index(ep.env_states, 0))] if ep.env_states is not None else [0.0]
    success = False
    for t in progress_bar(range(ep.length), desc=f"replay episode {episode}", disable=not progress):
        obs, _, terminated, truncated, info = env.step(ep.actions[t])
        success = success or bool(info.get("is_success", False))
        if ep.env_states is not None:
            errors.append(state_difference(_get_state(env), _index(ep.env_states, t + 1)))
        if video:
            frames.append(annotate(env.render(), True if success else None))
    env.close()
    if video:
        frames[-1] = annotate(frames[-1], success)
        write_video(video, frames, fps=fps)
    bad = [i for i, e in enumerate(errors) if e != 0.0]
    return ReplayResult(episode, ep.length, max(errors), bad[0] if bad else None, success,
                        ep.success, Path(video) if video else None)
