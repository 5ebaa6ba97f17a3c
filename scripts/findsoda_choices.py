"""Which drawers a Find-Soda policy opens, in what order: in its own evaluation episodes and
after a handover (the expert opened and shut one empty drawer, then the policy acts).

    python scripts/findsoda_choices.py --policy models/memory_manip/FindSoda-v1/ptp \
        --out choices_ptp.json   # collects camp-cli handover's 40 fresh demos (seeds 200,000 up)
    python scripts/findsoda_choices.py --summarize choices_ptp.json

``camp-cli handover`` counts outcomes; this says at which choice a policy went wrong. Each
episode's record is the sequence of drawers pulled out past ``OPEN_OPENING`` (a drawer counts
again once it has been pushed back within ``CLOSED_OPENING``). A *second choice* is the drawer
opened after one empty drawer, a *third choice* the one after two: right when it holds the
soda; at the third choice the only wrong one left is the first drawer, re-opened.
The evaluation episodes use the bench's seeds (1,000,000 + i) and the same sampling-noise key
as ``camp-cli eval``, so their outcomes are the committed evaluation's.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

TASK = "MemoryManip/FindSoda-v1"


class DrawerOrder:
    """A step hook that appends a drawer to ``order`` each time it has just been pulled out."""

    def __init__(self):
        from memory_manip import find_soda as D

        self.order: list[int] = []
        self._open = [False] * D.N_DRAWERS

    def __call__(self, env) -> None:
        from memory_manip import find_soda as D

        op = env.unwrapped.base_env.unwrapped.openings()
        for k in range(D.N_DRAWERS):
            if op[k] >= D.OPEN_OPENING and not self._open[k]:
                self.order.append(k)
                self._open[k] = True
            elif op[k] <= D.CLOSED_OPENING:
                self._open[k] = False


def handover_demos(demos: Path | None, handovers: int) -> list:
    """``demos`` read, or ``camp-cli handover``'s ``handovers`` fresh demonstrations collected."""
    import tempfile

    from camp.data import load_dataset
    from camp.evaluation.memory_probe import fresh_demos

    if demos is not None:
        return list(load_dataset(demos))
    if handovers == 0:
        return []
    with tempfile.TemporaryDirectory() as tmp:
        return fresh_demos(TASK, handovers, tmp, obs_mode="state")


def record(policy: str, episodes: int, demos: list) -> dict:
    """The drawer sequences of ``episodes`` evaluation episodes and of a handover from each of
    ``demos`` that has a decision point."""
    import camp
    from camp import envs
    from camp.evaluation import EVAL_SEED_OFFSET
    from camp.evaluation.memory_probe import (act_until_done, fresh_state, handover_setting,
                                              handover_step, replay_to_handover)
    from memory_manip import find_soda as D

    est = camp.load(policy)
    env = envs.make_env(TASK, obs_mode="state", max_episode_steps=10_000)
    soda = lambda: int(env.unwrapped.base_env.unwrapped.episode.soda)  # noqa: E731
    own, hand = [], []
    try:
        for i in range(episodes):
            seed = EVAL_SEED_OFFSET + i
            obs, _ = env.reset(seed=seed)
            state = fresh_state(est, seed)
            drawers = DrawerOrder()
            outcome = act_until_done(est, env, obs, state, D.MAX_EPISODE_STEPS, drawers)
            own.append({"seed": seed, "soda": soda(), "order": drawers.order, "outcome": outcome})
        after, budget, _ = handover_setting(TASK)
        for ep in demos:
            upto = handover_step(env, ep, after)
            if upto is None:
                continue
            drawers = DrawerOrder()
            obs, state = replay_to_handover(est, env, ep, upto, drawers)
            expert = list(drawers.order)
            outcome = act_until_done(est, env, obs, state, budget, drawers)
            hand.append({"seed": int(ep.seed), "soda": soda(), "expert": expert,
                         "order": drawers.order, "outcome": outcome})
    finally:
        env.close()
    return {"policy": policy, "own": own, "handover": hand}


def choices(eps: list[dict]) -> dict:
    """Second and third choices: how many were needed and how many were right."""
    second = [e for e in eps if e["soda"] not in e["order"][:1]]
    out = Counter(needed_2=len(second))
    for e in second:
        o = e["order"]
        if len(o) < 2:
            continue
        if o[1] == e["soda"]:
            out["right_2"] += 1
        elif o[1] == o[0]:
            out["reopened_at_2"] += 1
        else:
            out["needed_3"] += 1
            out["right_3"] += int(len(o) > 2 and o[2] == e["soda"])
    out["first_drawer"] = dict(sorted(Counter(e["order"][0] for e in eps if e["order"]).items()))
    out["outcomes"] = dict(Counter(e["outcome"] for e in eps))
    return dict(out)


def summarize(rec: dict) -> dict:
    return {"policy": rec["policy"], "own": choices(rec["own"]),
            "handover": choices(rec["handover"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", help="a saved Find-Soda model folder")
    ap.add_argument("--episodes", type=int, default=50, help="evaluation episodes")
    ap.add_argument("--demos", type=Path, help="demonstrations to hand over from (default: "
                    "collect --handovers fresh ones, as camp-cli handover does)")
    ap.add_argument("--handovers", type=int, default=40, help="fresh demonstrations to collect")
    ap.add_argument("--out", type=Path, help="where to write the record (JSON)")
    ap.add_argument("--summarize", type=Path, nargs="*", help="only summarize these records")
    args = ap.parse_args()
    if args.summarize:
        for f in args.summarize:
            print(json.dumps(summarize(json.loads(f.read_text()))))
        return
    if not (args.policy and args.out):
        raise SystemExit("give --policy and --out (or --summarize RECORD.json)")
    rec = record(args.policy, args.episodes, handover_demos(args.demos, args.handovers))
    rec["summary"] = summarize(rec)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rec, indent=1))
    print(json.dumps(rec["summary"]))


if __name__ == "__main__":
    main()
