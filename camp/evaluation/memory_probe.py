"""What does a trained memory hold? Linear probes, codebook use, reconstruction, and handover.

Two analyses of the paper's "what the memory holds" section, for any task and any model:

:func:`probe_memory`
    Runs the memory over demonstrations, teacher-forced on their own observations and executed
    actions exactly as in training, and fits least-squares linear probes from the LSTM state
    ``h_t``, the memory code ``m_t``, the observation alone, and code plus observation (what the
    head sees) to the task's hidden state (:func:`memory_targets`). Even episodes fit a probe,
    odd ones score it. For a VQ memory the code index alone is scored by a lookup table (each
    code predicts the majority flags of the training steps it quantized: the most any head can
    read from the discrete code), and the codebook's use is reported (perplexity, dead codes).
    ``L_rec`` of the model on the demonstrations is measured, and the training's own record of
    it before finetuning is read from the run's history where the folder has one.
:func:`handover`
    Feeds the policy an expert demonstration step by step up to a decision point (the hidden
    flags have changed ``after`` times: Multi-Goals' second region done, Find-Track's first
    blocked track tried), then lets it drive from the demonstration's exact state. The only right
    move depends on what happened before, so a policy whose memory holds the expert's history
    picks it; a memoryless one is guessing.

``camp-cli probe`` and ``camp-cli handover`` run them.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

#: steps after a hidden flag turns on that count as a "decision window" (the next sub-goal is
#: chosen there, so that is when the memory has to be right)
DECISION_STEPS = 40
#: the probes' accuracy over an episode is reported in this many equal parts of its length
EPISODE_PARTS = 10
#: fresh demonstrations for the handover: far from training (seeds 0 up) and evaluation (10^6 up)
HANDOVER_SEED = 200_000


# --- what is hidden -----------------------------------------------------------------------------
def memory_targets(task_id: str, env_states: Sequence[Any], hidden: str | None = None,
                   lengths: Sequence[int] | None = None) -> dict[str, np.ndarray]:
    """Per-step hidden state to probe for, ``{name: (S, k)}`` over the episodes' steps.

    ``hidden`` (``"START:STOP"``) takes those columns of flat ``env_states`` (any task);
    without it the task says what its memory has to hold (``env.memory_targets``: Multi-Goals'
    done flags, Find-Track's tried tracks, Swap's start positions). With ``lengths`` each
    episode contributes its first ``lengths[i]`` rows (a recording's ``T + 1`` states cut to the
    ``T`` before each action, the steps the memory sees), else all of them.
    """
    if lengths is not None:
        if len(lengths) != len(env_states):
            raise ValueError(f"{len(lengths)} lengths for {len(env_states)} episodes")
        env_states = [_flat_states(s)[:int(n)] for s, n in zip(env_states, lengths)]
    if hidden is not None:
        try:
            lo, hi = (int(v) for v in hidden.split(":"))
        except ValueError:
            raise ValueError(f"--hidden {hidden!r}: give START:STOP, e.g. 10:13") from None
        rows = [_flat_states(s)[:, lo:hi] for s in env_states]
        if not rows or rows[0].shape[1] == 0:
            raise ValueError(f"--hidden {hidden!r} selects no columns of env_states")
        return {f"env_states[{lo}:{hi}]": np.concatenate(rows)}
    from camp import envs

    env = envs.make_env(task_id)
    try:
        env.reset(seed=0)  # (the layout of a state is known once there is one)
        read = getattr(env.unwrapped, "memory_targets", None)
        if read is None:
            raise ValueError(f"{task_id} does not say what its memory holds; give the columns "
                             f"of its env_states to probe with --hidden START:STOP")
        parts: dict[str, list[np.ndarray]] = {}
        for states in env_states:
            for name, values in read(_flat_states(states)).items():
                parts.setdefault(name, []).append(values)
    finally:
        env.close()
    if not parts:
        raise ValueError(f"{task_id} has nothing hidden for a memory to hold (Push-T needs no "
                         f"memory); probe a memory task, or give --hidden START:STOP")
    return {k: np.concatenate(v) for k, v in parts.items()}


def state_row(state: Any) -> np.ndarray:
    """One live ``env.get_state()`` as the flat row a recording stores: a Memory-T state is a
    vector already; a Memory-Manip state is a tree, whose leaves a recording lists in h5py's name
    order (sorted), which is the order ``memory_targets`` of those envs reads."""
    if isinstance(state, dict):
        return np.concatenate([state_row(state[k]) for k in sorted(state)])
    return np.asarray(state, dtype=np.float64).reshape(-1)


def _flat_states(states: Any) -> np.ndarray:
    if states is None:
        raise ValueError("the demonstrations have no env_states; collect them with camp-cli "
                         "collect (it records them) to probe for the hidden state")
    if isinstance(states, dict):
        return np.concatenate([_flat_states(v) for v in states.values()], 1)
    return np.asarray(states, dtype=np.float64).reshape(len(states), -1)


# --- the memory over demonstrations -------------------------------------------------------------
@dataclass
class MemoryTrace:
    """The memory's view of every demonstration step (teacher-forced, as in training)."""

    h: np.ndarray            # (S, d_h) LSTM state, top layer
    code: np.ndarray         # (S, d_m) memory code m_t (after VQ)
    index: np.ndarray | None  # (S,) code index, None without VQ
    obs: np.ndarray          # (S, d_o) normalized low-dim observation
    episode: np.ndarray      # (S,) episode number
    rec_loss: float          # mean L_rec over the steps
    num_codes: int | None
    #: how precisely the readout recalls the past, in action units (px on Memory-T):
    #: :func:`recall_errors`
    recall: dict[str, float] | None = None


@torch.no_grad()
def trace_memory(est: Any, episodes: Sequence[Any], data: Any = None) -> MemoryTrace:
    """Run ``est``'s memory over ``episodes`` (a fitted CAMP with a memory); ``data``: their
    flat data (:func:`camp.data.flat.build_flat_data` with ``est``'s network), if already built."""
    from camp.data.flat import build_flat_data
    from camp.nn.memory import reconstruction_loss

    est._check_fitted()
    net, cfg, spec = est.model_, est.config_, est.spec_
    if getattr(net, "memory", None) is None:
        raise ValueError(f"this model ({type(est).__name__}) has no memory to probe; probe a "
                         f"CAMP model (a memoryless one still runs camp-cli handover)")
    was = net.training
    net.eval()
    if data is None:
        data = build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                               est.normalizer_, cfg["horizon"], cfg["n_obs_steps"], net,
                               torch.device("cpu"))
    hs, ms, idxs, obs, which = [], [], [], [], []
    rec_sum, rec_n = 0.0, 0
    mem = net.memory
    scale = torch.as_tensor(est.normalizer_.affine("action")[0])[net.target_dims]
    sq = {"model": [], "basis": [], "early": []}
    for i in range(data.n_episodes):
        s, n = int(data.starts[i]), int(data.lengths[i])
        pos = torch.arange(s, s + n)
        images = {k: data.images[k][pos] for k in net.memory_image_keys}
        enc = net.encode(data.lowdim[pos], images)
        h = mem(net.memory_input(enc, data.actions[pos])[None])[0]
        m, _, idx = net.memory_code(h)
        coefficients = mem.coefficients(h)
        rec = reconstruction_loss(coefficients, data.targets[pos], mem.basis.weights)
        rec_sum += float(rec) * n
        rec_n += n
        for key, err in recall_errors(mem.basis, coefficients,
                                      data.actions[pos][:, net.target_dims], scale).items():
            sq[key].append(err)
        hs.append(h.numpy())
        ms.append(m.numpy())
        if idx is not None:
            idxs.append(idx.reshape(-1).numpy())
        obs.append(data.lowdim[pos].numpy())
        which.append(np.full(n, i))
    net.train(was)
    vq = getattr(net, "vq", None)
    return MemoryTrace(np.concatenate(hs), np.concatenate(ms),
                       np.concatenate(idxs) if idxs else None, np.concatenate(obs),
                       np.concatenate(which), rec_sum / max(rec_n, 1),
                       None if vq is None else int(vq.num_codes),
                       {k: float(torch.cat(v).mean().sqrt()) if sum(map(len, v)) else float("nan")
                        for k, v in sq.items()})


#: the "early" recall: the first this many actions of an episode, recalled from a third of it on
EARLY_ACTIONS = 40


def recall_errors(basis: Any, coefficients: torch.Tensor, actions: torch.Tensor,
                  scale: torch.Tensor) -> dict[str, torch.Tensor]:
    """Squared position errors of the recalled past of one episode, in action units.

    ``basis`` the memory's :class:`camp.nn.memory.TrajectoryBasis`, ``coefficients``
    ``(T, n_coef, d_a')`` its readout at every step, ``actions`` ``(T, d_a')`` the normalized
    actions of the reconstructed dims, ``scale`` their normalizer scales (the error sums over
    those dims, so on a task whose actions mix units it mixes them too). Over every slot of every step's
    window that holds a real action (not the edge padding): ``"model"`` the readout's recall,
    ``"basis"`` what the exact coefficients give (the floor that truncating to ``K`` basis
    vectors leaves), ``"early"`` the readout's recall of the episode's first
    :data:`EARLY_ACTIONS` actions from the steps past a third of the episode (what Swap's
    memory has to hold about where the blocks started). Each entry: the squared Euclidean error
    per slot, flat.
    """
    from camp.nn.memory import past_windows

    length = basis.window
    windows = past_windows(actions, length)
    t = torch.arange(len(actions))[:, None]
    age = t - 1 - torch.arange(length)[None, :]  # index of the action in each slot
    real = age >= 0
    units = lambda x: ((x - windows) / scale).pow(2).sum(-1)  # noqa: E731
    model = units(basis.reconstruct(coefficients))
    floor = units(basis.reconstruct(basis.coefficients(windows)))
    early = real & (age < EARLY_ACTIONS) & (t >= len(actions) // 3)
    return {"model": model[real], "basis": floor[real], "early": model[early]}


# --- probes -------------------------------------------------------------------------------------
def _is_flags(y: np.ndarray) -> bool:
    return bool(np.isin(y, (0.0, 1.0)).all())


def decision_windows(y: np.ndarray, episode: np.ndarray, steps: int = DECISION_STEPS
                     ) -> np.ndarray:
    """Steps within ``steps`` after any flag of their episode turns on."""
    out = np.zeros(len(y), bool)
    for i in np.unique(episode):
        rows = np.flatnonzero(episode == i)
        for t in np.flatnonzero((np.diff(y[rows], axis=0) > 0.5).any(1)) + 1:
            out[rows[t:t + steps]] = True
    return out


def fit_predict(X_fit: np.ndarray, y_fit: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Least-squares ``[X, 1] -> y`` fitted on ``X_fit, y_fit``; its predictions for ``X``."""
    ones = lambda a: np.concatenate([a, np.ones((len(a), 1))], 1)  # noqa: E731
    w, *_ = np.linalg.lstsq(ones(X_fit), y_fit, rcond=None)
    return ones(X) @ w


def linear_probe(X: np.ndarray, y: np.ndarray, train: np.ndarray) -> np.ndarray:
    """A probe fitted on the ``train`` rows; its predictions for the others."""
    return fit_predict(X[train], y[train], X[~train])


def code_lookup(codes: np.ndarray, y: np.ndarray, train: np.ndarray) -> np.ndarray:
    """Held-out predictions from the code index alone: each code predicts the mean target of the
    training steps it quantized (majority flags once rounded; the base rate for a code never
    seen there)."""
    base = y[train].mean(0)
    table = {int(c): y[train & (codes == c)].mean(0) for c in np.unique(codes[train])}
    return np.array([table.get(int(c), base) for c in codes[~train]]).reshape(-1, y.shape[1])


@dataclass
class ProbeRow:
    """One feature set's probe of one hidden target."""

    features: str
    target: str
    kind: str                 # "flags" (accuracy) or "values" (R^2)
    per_dim: list[float]      # accuracy per flag, or R^2 per value
    all_right: float | None   # flags: share of steps with every flag right
    in_decision: float | None  # flags: the same within decision windows
    #: flags: "all right" in each of EPISODE_PARTS equal parts of the episodes (first to last)
    over_episode: list[float] | None = None


@dataclass
class ProbeReport:
    """Everything :func:`probe_memory` measured (``to_dict`` for JSON)."""

    model: str
    steps: int
    episodes: int
    rows: list[ProbeRow]
    base_rates: dict[str, list[float]]
    rec_loss: float
    rec_loss_before_finetune: float | None
    perplexity: float | None
    codes_used: int | None
    num_codes: int | None
    rollout: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    #: steps quantized to each code (code order; VQ memories only)
    code_counts: list[int] | None = None
    #: rms error of the recalled past in action units (px on Memory-T): the readout's, the
    #: basis truncation's floor, the readout's of the first actions (:func:`recall_errors`)
    recall: dict[str, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)


def episode_part(episode: np.ndarray, parts: int = EPISODE_PARTS) -> np.ndarray:
    """Which of ``parts`` equal parts of its episode each step lies in (0 first)."""
    out = np.zeros(len(episode), int)
    for i in np.unique(episode):
        rows = np.flatnonzero(episode == i)
        out[rows] = np.minimum(np.arange(len(rows)) * parts // len(rows), parts - 1)
    return out


def _score(pred: np.ndarray, truth: np.ndarray, kind: str, decision: np.ndarray | None,
           part: np.ndarray | None = None
           ) -> tuple[list[float], float | None, float | None, list[float] | None]:
    if kind == "flags":
        hit = (pred > 0.5) == (truth > 0.5)
        dec = float(hit[decision].all(1).mean()) if decision is not None and decision.any() else None
        over = None if part is None else [
            float(hit[part == k].all(1).mean()) if (part == k).any() else float("nan")
            for k in range(EPISODE_PARTS)]
        return [float(v) for v in hit.mean(0)], float(hit.all(1).mean()), dec, over
    var = truth.var(0)
    r2 = 1.0 - ((pred - truth) ** 2).mean(0) / np.where(var > 0, var, np.nan)
    return [float(v) for v in r2], None, None, None


def probe_memory(est: Any, episodes: Sequence[Any], targets: dict[str, np.ndarray],
                 model_name: str = "", trace: MemoryTrace | None = None) -> ProbeReport:
    """Probe ``est``'s memory over ``episodes`` for ``targets`` (:func:`memory_targets`);
    ``trace``: its :func:`trace_memory` over them, if already run."""
    from camp.nn.vq import perplexity, usage

    trace = trace if trace is not None else trace_memory(est, episodes)
    n = len(trace.episode)
    train = trace.episode % 2 == 0
    if train.all() or not train.any():
        raise ValueError("probing needs at least two demonstrations (even ones fit the probe, "
                         "odd ones score it)")
    feats = {"lstm h_t": trace.h, "code m_t": trace.code, "observation": trace.obs,
             "code m_t + observation": np.concatenate([trace.code, trace.obs], 1)}
    rows, base = [], {}
    for name, y in targets.items():
        if len(y) != n:
            raise ValueError(f"target {name!r} has {len(y)} rows for {n} demonstration steps: the "
                             f"env_states do not belong to these demonstrations")
        kind = "flags" if _is_flags(y) else "values"
        truth = y[~train]
        decision = decision_windows(y, trace.episode)[~train] if kind == "flags" else None
        part = episode_part(trace.episode)[~train]
        base[name] = [float(v) for v in (y.mean(0) if kind == "flags" else y.std(0))]
        for fname, X in feats.items():
            rows.append(ProbeRow(fname, name, kind,
                                 *_score(linear_probe(X, y, train), truth, kind, decision, part)))
        if trace.index is not None:
            rows.append(ProbeRow("code index (lookup)", name, kind,
                                 *_score(code_lookup(trace.index, y, train), truth, kind,
                                         decision, part)))
    perp = used = counts = None
    if trace.index is not None and trace.num_codes:
        idx = torch.as_tensor(trace.index)
        perp = float(perplexity(idx, trace.num_codes))
        used = int(round(usage(idx, trace.num_codes) * trace.num_codes))
        counts = np.bincount(trace.index, minlength=trace.num_codes).tolist()
    return ProbeReport(model_name, n, len(np.unique(trace.episode)), rows, base, trace.rec_loss,
                       _rec_before_finetune(est), perp, used, trace.num_codes,
                       code_counts=counts, recall=trace.recall)


def _rec_before_finetune(est: Any) -> float | None:
    """``L_rec`` on the training demos at the end of the memory's warm-up, as the training
    recorded it (in the run's history; an inference-only folder has none)."""
    hist = getattr(est, "history_", None) or {}
    summary = hist.get("summary", {}) if isinstance(hist, dict) else {}
    v = summary.get("rec_loss_before_finetune", summary.get("pretrain_final_loss_rec"))
    return None if v is None else float(v)


def probe_rollouts(est: Any, report: ProbeReport, trace: MemoryTrace,
                   targets: dict[str, np.ndarray], task_id: str, rollouts: int,
                   obs_mode: str, hidden: str | None = None) -> None:
    """Score the ``h_t`` probe (fitted on all the demonstrations of ``trace``) on the policy's
    own closed-loop episodes (evaluation seeds): a memory that knows the flags on
    demonstrations but not on its own rollouts was driven off its training distribution. Adds
    ``report.rollout``."""
    from camp import envs
    from camp.evaluation import EVAL_SEED_OFFSET

    env = envs.make_env(task_id, obs_mode=obs_mode)
    policy = est.as_policy()
    feats, states = [], []
    for k in range(rollouts):
        seed = EVAL_SEED_OFFSET + k
        obs, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        while True:
            states.append(state_row(env.unwrapped.get_state()))
            action = policy.act(obs)
            feats.append(policy.state["h"][0, -1].copy())  # top layer: what this step's code saw
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    env.close()
    live = memory_targets(task_id, [np.array(states)], hidden)
    X = np.array(feats)
    out = {"episodes": rollouts, "steps": len(X), "targets": {}}
    for name, y in targets.items():
        kind = "flags" if _is_flags(y) else "values"
        per, allr, _, _ = _score(fit_predict(trace.h, y, X), live[name], kind, None)
        out["targets"][name] = {"kind": kind, "per_dim": per, "all_right": allr}
    report.rollout = out


def format_probe(report: ProbeReport) -> str:
    """The report as a readable table."""
    lines = [f"{report.model}: {report.steps} steps of {report.episodes} demonstrations (even "
             f"episodes fit each probe, odd ones score it)"]
    before = ("" if report.rec_loss_before_finetune is None
              else f"; at the end of the warm-up {report.rec_loss_before_finetune:.3f}")
    lines.append(f"reconstruction loss L_rec on these demos: {report.rec_loss:.3f}{before}")
    if report.recall:
        r = report.recall
        lines.append(f"the recalled past, rms position error in action units: {r['model']:.3g} "
                     f"(the first {EARLY_ACTIONS} actions, recalled after a third of the episode: "
                     f"{r['early']:.3g}; the K-coefficient basis alone: {r['basis']:.3g})")
    if report.num_codes:
        lines.append(f"codebook: perplexity {report.perplexity:.1f} of {report.num_codes} codes, "
                     f"{report.codes_used} used, {report.num_codes - report.codes_used} dead")
    for target, base in report.base_rates.items():
        rows = [r for r in report.rows if r.target == target]
        kind = rows[0].kind
        if kind == "flags":
            commoner = [max(b, 1 - b) for b in base]
            lines.append(f"\n{target} (flags; base rate {np.round(base, 2).tolist()}, always "
                         f"guessing the commoner value scores {np.round(commoner, 2).tolist()})")
            lines.append(f"  {'features':<24} {'accuracy per flag':<26} {'all right':>9} "
                         f"{'in decision windows':>20}")
            for r in rows:
                dec = "-" if r.in_decision is None else f"{r.in_decision:.3f}"
                lines.append(f"  {r.features:<24} {str(np.round(r.per_dim, 3).tolist()):<26} "
                             f"{r.all_right:>9.3f} {dec:>20}")
        else:
            lines.append(f"\n{target} (values; R^2 of the held-out prediction, 1 is perfect, 0 "
                         f"is the mean)")
            for r in rows:
                lines.append(f"  {r.features:<24} {np.round(r.per_dim, 3).tolist()}")
    if report.rollout:
        ro = report.rollout
        lines.append(f"\nh_t probe on the policy's own {ro['episodes']} closed-loop episodes "
                     f"({ro['steps']} steps):")
        for name, t in ro["targets"].items():
            extra = "" if t["all_right"] is None else f", all right {t['all_right']:.3f}"
            metric = "accuracy" if t["kind"] == "flags" else "R^2"
            lines.append(f"  {name}: {metric} {np.round(t['per_dim'], 3).tolist()}{extra}")
    return "\n".join(lines)


# --- handover -----------------------------------------------------------------------------------
def _hidden_now(env) -> np.ndarray:
    """What the memory has to hold right now (the task's ``memory_targets``), as one vector."""
    targets = env.unwrapped.memory_targets(state_row(env.unwrapped.get_state())[None])
    return np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1)
                           for v in targets.values()] or [np.zeros(0)])


def _hidden_changes(env, ep) -> bool:
    """Whether the hidden state changes at all over demonstration ``ep`` (Multi-Goals' done
    flags do; Swap's start positions never do, so there is no moment to hand over at)."""
    env.reset(seed=ep.seed)
    first = _hidden_now(env)
    for a in ep.actions:
        env.step(a)
        if not np.array_equal(_hidden_now(env), first):
            return True
    return False


def handover_step(env, ep, after: int) -> int | None:
    """Steps of ``ep`` after which its hidden state has changed ``after`` times (None if never
    within the episode, or only at its last step, where nothing is left to decide)."""
    env.reset(seed=ep.seed)
    before = _hidden_now(env)
    changes = 0
    for t, a in enumerate(ep.actions[:-1]):
        env.step(a)
        now = _hidden_now(env)
        if not np.array_equal(now, before):
            changes += 1
            before = now
            if changes == after:
                return t + 1
    return None


def fresh_state(est: Any, seed: int) -> dict:
    """The policy's state at the start of episode ``seed``, its sampling noise keyed as
    ``RolloutPolicy.reset(seed)`` keys it, so an episode run from here is the one
    ``camp-cli eval`` ran on that seed (ACT samples no noise and has no key)."""
    state = est.initial_state(1)
    if "noise_key" in state:
        state["noise_key"][:] = seed
    return state


def teacher_forced_state(est: Any, ep, upto: int, seed: int) -> dict:
    """The policy's state after the demonstration's first ``upto`` steps: its memory remembers
    what the expert did, not what the policy would have done."""
    state = fresh_state(est, seed)
    for t in range(upto):
        obs = {k: v[t] for k, v in ep.obs.items()}
        state = est.observe(obs["state"] if list(obs) == ["state"] else obs, ep.actions[t], state)
    return state


StepHook = Callable[[Any], None]


def replay_to_handover(est: Any, env, ep, upto: int, on_step: StepHook | None = None
                       ) -> tuple[Any, dict]:
    """Put ``env`` where demonstration ``ep`` is after ``upto`` steps and the policy's memory
    where the expert's history leaves it: ``(observation, policy state)`` to act from.
    ``on_step(env)`` is called after each replayed step (to record what the expert did)."""
    state = teacher_forced_state(est, ep, upto, seed=ep.seed)
    obs, _ = env.reset(seed=ep.seed)
    for a in ep.actions[:upto]:
        obs, *_ = env.step(a)
        if on_step is not None:
            on_step(env)
    return obs, state


def act_until_done(est: Any, env, obs: Any, state: dict, budget: int,
                   on_step: StepHook | None = None) -> str:
    """Let the policy act up to ``budget`` steps from ``obs``; how the episode ended
    (``success``, the task's failure kind, ``truncated`` or ``time-out``). ``on_step(env)`` is
    called after each step."""
    for _ in range(budget):
        action, state = est.predict(obs, state)
        obs, _, term, trunc, info = env.step(action)
        if on_step is not None:
            on_step(env)
        if term or trunc:
            return "success" if info.get("is_success") else (info.get("failure") or "truncated")
    return "time-out"


#: the search tasks of Memory-Manip-Bench: each wrong alternative the expert tries changes its
#: status twice (tried, then put back), so the second change is the first one found wrong (the
#: right one stays tried: the episode ends in success before a second change)
_SEARCHES = {"FindSoda": "drawer", "UncoverBlocks": "cover", "ProbeInsert": "hole",
             "StackLego": "block"}

#: task -> (changes of the hidden state after which the policy takes over, what that moment is,
#: policy steps it gets from there: Memory-T 200, a Memory-Manip search its whole episode limit)
HANDOVER_POINTS = {
    "MemoryT/MultiGoals-v0": (2, "the second region just done: only the third is right", 200),
    "MemoryT/FindTrack-v1": (1, "the first track just tried: retrying it fails", 200),
    "MemoryT/FindTrack-v0": (1, "the first track just tried: retrying it fails", 200),
    **{f"MemoryManip/{task}-v1": (2, f"the first {what} tried and found wrong: retrying it fails",
                                  limit)
       for (task, what), limit in zip(_SEARCHES.items(), (350, 400, 450, 450))},
    # a probe (pressed, released) changes a button's status twice whichever bulb it lit
    "MemoryManip/ButtonLightbulb-v1": (2, "the first button probed and released: press it again "
                                          "only if it lit the red bulb", 350),
}


def handover_setting(task_id: str, after: int | None = None, budget: int | None = None
                     ) -> tuple[int | None, int, str]:
    """``(after, budget, what that moment is)`` with the task's defaults filled in (its entry
    in :data:`HANDOVER_POINTS`; 200 policy steps for a task without one)."""
    default = HANDOVER_POINTS.get(task_id)
    after = after if after is not None or default is None else default[0]
    budget = budget if budget is not None else (default[2] if default else 200)
    what = (default[1] if default and after == default[0]
            else f"after {after} changes of the hidden state")
    return after, budget, what


def handover(est: Any, task_id: str, demos: Sequence[Any], after: int | None = None,
             budget: int | None = None, obs_mode: str = "keypoints") -> Counter:
    """Outcomes of the policy taking over demonstrations at their decision point: ``after``
    changes of the hidden state, then ``budget`` policy steps (defaults: the task's entry in
    :data:`HANDOVER_POINTS`; a task without one needs ``after``, and gets 200 steps)."""
    from camp import envs

    after, budget, _ = handover_setting(task_id, after, budget)
    if after is None:
        raise ValueError(f"{task_id} has no default handover point; give --after N (hand "
                         f"over once the hidden state has changed N times)")
    env = envs.make_env(task_id, obs_mode=obs_mode, max_episode_steps=10_000)
    if getattr(env.unwrapped, "memory_targets", None) is None:
        env.close()
        raise ValueError(f"{task_id} does not say what its memory holds, so it has no "
                         f"handover point")
    env.reset(seed=0)
    if _hidden_now(env).size == 0 or (demos and not _hidden_changes(env, demos[0])):
        env.close()
        raise ValueError(f"{task_id}'s memory holds values that do not change within an episode "
                         f"(not progress), so there is no moment to hand over at")
    outcomes: Counter = Counter()
    try:
        for ep in demos:
            upto = handover_step(env, ep, after)
            if upto is None:
                outcomes["no handover point"] += 1
                continue
            obs, state = replay_to_handover(est, env, ep, upto)
            outcomes[act_until_done(est, env, obs, state, budget)] += 1
    finally:
        env.close()
    return outcomes


def fresh_demos(task_id: str, episodes: int, folder: Path, obs_mode: str = "keypoints",
                action_noise: float = 0.0) -> list:
    """``episodes`` expert demonstrations from seeds no training or evaluation uses."""
    from camp.data import load_dataset
    from camp.evaluation.demos import collect_demonstrations

    path = Path(folder) / "handover_demos.h5"
    collect_demonstrations(task_id, episodes, HANDOVER_SEED, path, obs_mode=obs_mode,
                           progress=False, action_noise=action_noise)
    return list(load_dataset(path))


def write_json(obj: Any, path: str | Path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(obj, indent=2))
