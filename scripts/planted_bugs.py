"""Plant the bugs of issue 22's table one at a time in a scratch copy and see which tests catch them.

Each bug is one textual replacement in one file (the same places as the issue's table, in the
current layout). For each, a fresh copy of the working tree (``--work``, default
``/tmp/camp-planted``) gets the replacement and runs the given default-suite test files; the
report lists the tests that failed, so "caught" means a named test of the default suite fails.

    nice -n 15 python scripts/planted_bugs.py            # all bugs -> docs/planted_bugs.md
    nice -n 15 python scripts/planted_bugs.py --bug vq_straight_through
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "docs" / "planted_bugs.md"

#: name -> (what, file, old text, new text, test files to run)
BUGS: dict[str, tuple[str, str, str, str, list[str]]] = {
    "dct_loss_plus": (
        "DCT reconstruction loss with `(pred + target)`", "camp/nn/memory.py",
        "per_step = (((pred - target) ** 2)", "per_step = (((pred + target) ** 2)",
        ["tests/test_camp_memory.py", "tests/test_camp_learning.py"]),
    "ema_not_copied": (
        "`ema.copy_to` skipped in `fit` (inference on the raw weights)", "camp/policies/dp/policy.py",
        "        ema.copy_to(net.parameters())\n", "",
        ["tests/test_camp_learning.py"]),
    "n_success_zero": (
        "evaluation reports `n_success = 0`", "camp/evaluation/rollouts.py",
        "n_success = sum(r.success for r in results)", "n_success = 0",
        ["tests/test_evaluation.py"]),
    "repeated_goal_removed": (
        "Multi-Goals `repeated_goal` failure removed", "pusht_tasks/multi_goals.py",
        'failure = "repeated_goal"', "pass",
        ["tests/test_pusht_task_rules.py", "tests/test_evaluation.py"]),
    "stack_lego_unreleased": (
        "Stack-Lego success counted without releasing the block",
        "memory_manip/stack_lego.py",
        "up_cos(pose[3:7]) > UPRIGHT_COS and gripper_width >= RELEASED_WIDTH)",
        "up_cos(pose[3:7]) > UPRIGHT_COS)",
        ["tests/test_manip_task_rules.py", "tests/test_maniskill_task_rules_sim.py"]),
    "rec_loss_negated": (
        "reconstruction loss negated", "camp/nn/memory.py",
        "return (per_step * m).sum() / m.sum().clamp(min=1.0)",
        "return -(per_step * m).sum() / m.sum().clamp(min=1.0)",
        ["tests/test_camp_memory.py", "tests/test_camp_learning.py"]),
    "vq_straight_through": (
        "VQ straight-through replaced by the code", "camp/nn/vq.py",
        "h_q = h + (z - h).detach()", "h_q = z",
        ["tests/test_camp_vq.py", "tests/test_camp_learning.py"]),
    "memory_code_zeroed": (
        "memory code zeroed in the head's conditioning", "camp/policies/camp/modeling.py",
        "return self.code(hq), loss, idx", "return self.code(hq) * 0.0, loss, idx",
        ["tests/test_camp_estimator.py"]),
    "raw_weights_saved": (
        "raw weights saved as `model.safetensors`", "camp/base.py",
        "save_file({k: v.detach().cpu().contiguous() for k, v in self.model_.state_dict().items()},",
        "save_file({k: v.detach().cpu().contiguous() for k, v in self.raw_state_.items()},",
        ["tests/test_camp_learning.py"]),
    "episode_start_keeps_lstm": (
        "`episode_start` does not reset the LSTM state", "camp/policies/dp/policy.py",
        '_kept_on_reset = ("noise_key",)', '_kept_on_reset = ("noise_key", "h", "c")',
        ["tests/test_camp_estimator.py"]),
}


def _copy_tree(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           check=True, capture_output=True).stdout.decode().split("\0")
    for f in filter(None, files):
        if (ROOT / f).is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, dst / f)


def plant(name: str, work_root: Path) -> dict:
    what, path, old, new, tests = BUGS[name]
    work = work_root / name
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    _copy_tree(work)
    text = (work / path).read_text()
    if text.count(old) != 1:
        raise SystemExit(f"{name}: {path} holds {text.count(old)} copies of the text to replace")
    (work / path).write_text(text.replace(old, new))
    env = {**{k: v for k, v in os.environ.items() if k != "CI"}, "PYTHONPATH": str(work),
           "OMP_NUM_THREADS": "1"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-rf", *tests], cwd=work, env=env, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    failed = sorted(set(re.findall(r"^FAILED (\S+)", proc.stdout, re.M)))
    summary = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:]
    return {"bug": name, "what": what, "file": path, "tests_run": tests, "failed": failed,
            "summary": summary, "cpu_s": round(after.ru_utime - before.ru_utime
                                               + after.ru_stime - before.ru_stime, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bug", action="append", choices=sorted(BUGS))
    p.add_argument("--work", type=Path, default=Path("/tmp/camp-planted"))
    args = p.parse_args(argv)
    # the results live beside the report, so that a run of one bug keeps the others' rows
    results_path = REPORT.with_suffix(".json")
    args.work.mkdir(parents=True, exist_ok=True)
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    for name in args.bug or list(BUGS):
        print(f"[planted] {name} ...", flush=True)
        results[name] = plant(name, args.work)
        print(f"[planted] {name}: {len(results[name]['failed'])} tests fail", flush=True)
        results_path.write_text(json.dumps(results, indent=2))
    lines = ["# Issue 22's planted bugs against the default suite", "",
             "Each bug planted alone in a scratch copy by `scripts/planted_bugs.py`, then the "
             "listed default-suite test files run (`nice -n 15 python scripts/planted_bugs.py`).",
             "", "| planted bug | where | tests that fail | CPU |", "|---|---|---|---|"]
    for name in BUGS:
        r = results.get(name)
        if r is None:
            continue
        caught = "<br>".join(f"`{t}`" for t in r["failed"]) or "**none: not caught**"
        lines.append(f"| {r['what']} | `{r['file']}` | {caught} | {r['cpu_s']:.0f} s |")
    REPORT.write_text("\n".join(lines) + "\n")
    print(f"[planted] wrote {REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
