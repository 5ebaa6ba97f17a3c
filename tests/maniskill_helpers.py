"""Helpers shared by the ManiSkill task tests: expert rollouts and hand-written trajectory files."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

import maniskill_tasks
from camp.data import stack_steps


def rollout(env, seed, steps, options=None, expert_seed=None) -> dict:
    """Up to ``steps`` expert steps from ``reset(seed, options)``: observations, actions, states,
    infos and the expert's current waypoint label before each action."""
    obs, info = env.reset(seed=seed, options=options)
    expert = maniskill_tasks.make_expert(env)
    expert.reset(seed=expert_seed)
    out = {"obs": [obs], "act": [], "state": [env.unwrapped.get_state()], "info": [info], "label": []}
    for _ in range(steps):
        a = expert.act(obs, info)
        out["label"].append(getattr(expert, "current_label", None))
        obs, _, term, trunc, info = env.step(a)
        out["obs"].append(obs)
        out["act"].append(a)
        out["state"].append(env.unwrapped.get_state())
        out["info"].append(info)
        if term or trunc:
            break
    return out


def flat_state(state) -> np.ndarray:
    """A nested state dict as one float64 vector (keys in sorted order)."""
    if isinstance(state, dict):
        return np.concatenate([flat_state(state[k]) for k in sorted(state)])
    return np.asarray(state, dtype=np.float64).reshape(-1)


def write_tree(group: h5py.Group, tree: dict) -> None:
    for k, v in tree.items():
        if isinstance(v, dict):
            write_tree(group.create_group(k), v)
        else:
            group.create_dataset(k, data=v)


def read_tree(group: h5py.Group) -> dict:
    return {k: read_tree(v) if isinstance(v, h5py.Group) else v[()] for k, v in group.items()}


def record_demo(env, seed, path: Path) -> dict:
    """One expert episode written in ManiSkill's trajectory layout (h5 + json) by hand, so that the
    replay tests check ManiSkill's tool against its own layout, not against our recorder."""
    obs, info = env.reset(seed=seed)
    expert = maniskill_tasks.make_expert(env)
    expert.reset()
    states, actions, succ = [env.unwrapped.get_state()], [], []
    while True:
        a = expert.act(obs, info)
        obs, _, term, trunc, info = env.step(a)
        actions.append(a)
        states.append(env.unwrapped.get_state())
        succ.append(info["is_success"])
        if term or trunc:
            break
    assert succ[-1]
    with h5py.File(path, "w") as f:
        g = f.create_group("traj_0")
        g.create_dataset("actions", data=np.stack(actions).astype(np.float32))
        write_tree(g.create_group("env_states"), stack_steps(states))
        g.create_dataset("success", data=np.array(succ))
        g.create_dataset("terminated", data=np.array(succ))
        g.create_dataset("truncated", data=np.zeros(len(succ), bool))
    meta = {
        "env_info": env.unwrapped.recording_env_info(),
        "episodes": [{"episode_id": 0, "episode_seed": seed, "reset_kwargs": {"seed": seed},
                      "control_mode": "pd_ee_pose", "elapsed_steps": len(actions), "success": True}],
    }
    path.with_suffix(".json").write_text(json.dumps(meta))
    return meta
