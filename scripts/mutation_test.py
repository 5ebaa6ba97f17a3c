"""Mutation testing of the modules whose bugs would silently corrupt results; writes a kill report.

Why: a test suite that passes says little until it is shown to fail on wrong code. mutmut makes
small changes to the code (a ``<`` for a ``<=``, a ``+`` for a ``-``, a constant off by one, an
argument dropped) one at a time and runs the tests that cover the changed function; a mutant the
tests do not notice ("survived") is either equivalent to the original or a gap in the tests.

Each group below mutates a few functions (the parts whose bugs change numbers a user reports:
losses, quantization, sampling, normalization, the estimator's fit/predict, evaluation, the
tasks' success and failure predicates) and runs only the test files that cover them, so a group
finishes in minutes. A group runs in its own scratch copy of the working tree (``--work``,
default ``/tmp/camp-mutation``): mutmut writes its ``mutants/`` folder there, never here.

Not part of CI (it takes a while): run it by hand, one group at a time, at low priority::

    nice -n 15 python scripts/mutation_test.py                 # every group
    nice -n 15 python scripts/mutation_test.py --group memory_t_rules
    python scripts/mutation_test.py --report-only              # rewrite the report from the runs
    python scripts/mutation_test.py --group estimator --retest --gaps-only  # after adding tests

It writes ``docs/mutation_report.md`` (the command, the CPU time each group took, killed and
surviving mutants per group), ``<work>/<group>/results.json`` and every group's last result in
``docs/mutation_results.json`` (so the report keeps the groups not run this time). Survivors
that are equivalent to the original, and why, are listed in :data:`EQUIVALENT`; any other
survivor is a gap.
Needs mutmut (``pip install mutmut==3.8.1``, the ``mutation`` extra of ``setup.cfg``).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "docs" / "mutation_report.md"
#: every group's last result, kept beside the report: a run of one group on a fresh machine (an
#: empty ``--work``) keeps the other groups' rows
RESULTS = ROOT / "docs" / "mutation_results.json"
SOURCES = ["camp", "pusht_tasks", "maniskill_tasks", "memory_manip", "cli"]
# mutmut's names: <module>.x_<function>__mutmut_<n>, methods <module>.xǁ<Class>ǁ<method>__mutmut_<n>
C = "ǁ"


def _m(module: str, *functions: str) -> list[str]:
    """Mutant-name patterns of ``functions`` (``Class.method`` for methods) of ``module``."""
    out = []
    for f in functions:
        if "." in f:
            cls, meth = f.split(".")
            out.append(f"{module}.x{C}{cls}{C}{meth}__mutmut_*")
        else:
            out.append(f"{module}.x_{f}__mutmut_*")
    return out


_MANIP = "memory_manip"
GROUPS: dict[str, dict] = {  # in the order they run: the quick ones first
    "normalize": {
        "files": ["camp/data/normalize.py"],
        "mutants": ["camp.data.normalize.*"],
        "tests": ["tests/test_normalize.py"],
    },
    "vq": {
        "files": ["camp/nn/vq.py"],
        "mutants": ["camp.nn.vq.*"],
        "tests": ["tests/test_camp_vq.py"],
    },
    "memory_t_rules": {
        "files": ["pusht_tasks/push_t.py", "pusht_tasks/multi_goals.py", "pusht_tasks/swap_direct.py",
                  "pusht_tasks/find_track.py"],
        "mutants": _m("pusht_tasks.push_t", "PushTEnv._update_task", "PushTEnv._coverage")
        + _m("pusht_tasks.multi_goals", "MultiGoalsEnv._update_task", "MultiGoalsEnv._distances",
             "MultiGoalsEnv._reset_progress")
        + _m("pusht_tasks.swap_direct", "SwapDirectEnv._update_task", "SwapDirectEnv._errors",
             "SwapDirectEnv.targets")
        + _m("pusht_tasks.find_track", "FindTrackEnv._update_task", "FindTrackEnv.track_at_mouth",
             "FindTrackEnv.block_top", "FindTrackEnv._reset_progress"),
        "tests": ["tests/test_pusht_task_rules.py"],
    },
    "manip_rules": {
        "files": [f"memory_manip/{t}.py" for t in
                  ("find_soda", "open_door", "block_swap", "uncover_blocks", "button_lightbulb",
                   "probe_insert", "stack_lego")],
        "mutants": _m(f"{_MANIP}.find_soda", "update_status", "is_success", "soda_visible")
        + _m(f"{_MANIP}.open_door", "is_success", "door_limits", "measure_progress", "in_handles",
             "update_handle_visits", "measure_handle_visits")
        + _m(f"{_MANIP}.block_swap", "rests_on", "is_success", "is_failure", "target_slot",
             "BlockSwapEpisode.start_slot", "measure_progress")
        + _m(f"{_MANIP}.uncover_blocks", "update_status", "block_visible", "is_success")
        + _m(f"{_MANIP}.button_lightbulb", "lit_bulbs", "update_progress", "is_success",
             "ButtonLightbulbEpisode.target_button", "ButtonLightbulbRules.derived_memory_targets")
        + _m(f"{_MANIP}.probe_insert", "hole_under_peg", "peg_bottom", "update_status",
             "is_success", "hole_floors")
        + _m(f"{_MANIP}.stack_lego", "up_cos", "on_base", "update_status", "is_success"),
        "tests": ["tests/test_manip_task_rules.py"],
    },
    "memory": {
        "files": ["camp/nn/memory.py"],
        "mutants": ["camp.nn.memory.*"],
        "tests": ["tests/test_camp_memory.py"],
    },
    "diffusion": {
        "files": ["camp/nn/diffusion.py"],
        "mutants": ["camp.nn.diffusion.*"],
        "tests": ["tests/test_camp_head.py"],
    },
    "evaluation": {
        "files": ["camp/evaluation/rollouts.py"],
        "mutants": _m("camp.evaluation.rollouts", "wilson_interval", "difference_interval",
                      "EvalResult.to_dict", "rollout", "_run_seeds", "_run_job", "evaluate_policy",
                      "_as_rollout_policy"),
        "tests": ["tests/test_evaluation.py"],
        "also_copy": ["models/memory_t"],
    },
    "estimator": {
        "files": ["camp/base.py", "camp/policies/dp/policy.py", "camp/policies/camp/policy.py"],
        "mutants": _m("camp.base", "BasePolicy._start", "BasePolicy._executed",
                      "RolloutPolicy.reset", "RolloutPolicy._episode_state", "RolloutPolicy.act",
                      "RolloutPolicy.observe")
        + _m("camp.policies.dp.policy", "_seed_for", "DiffusionEstimator._ema_weights",
             "DiffusionEstimator._train", "DiffusionEstimator.initial_state",
             "DiffusionEstimator._noise", "DiffusionEstimator._sample_chunk")
        + _m("camp.policies.camp.policy", "CAMP._train", "CAMP.initial_state", "CAMP._context",
             "CAMP._remember"),
        "tests": [f"tests/test_camp_estimator.py::{t}" for t in (
            "test_actions_are_raw_and_batched_predict_works", "test_streaming_equals_training_forward",
            "test_rows_do_not_leak_and_episode_start_resets", "test_noise_key_tells_episodes_apart",
            "test_observe_teacher_forces_the_memory", "test_stochastic_predict_differs",
            "test_save_load_round_trip", "test_the_memory_code_conditions_the_head",
            "test_freeze_keeps_the_pretrained_lstm_and_staged_changes_it",
            "test_a_rollout_policy_threads_its_state_through_predict",
            "test_observe_takes_the_envs_float64_actions", "test_a_stochastic_rollout_policy_samples",
            "test_memoryless_camp_is_the_diffusion_policy", "test_schedules",
            "test_no_pretraining_steps_no_pretraining", "test_run_folder_metrics",
            "test_the_deterministic_noise_is_pinned", "test_episode_start_takes_any_array_of_flags",
            "test_sampling_noise_is_the_policys_own",
            "test_dp_streams_its_observation_history_and_action_queue",
            "test_verbose_shows_training_progress_and_quiet_shows_none")]
        + ["tests/test_camp_learning.py::test_inference_weights_are_the_ema_weights"],
    },
    # the estimator's predict step and fit: most estimator tests cover them (one to two
    # CPU-hours); a group of its own so that the one above stays short
    "estimator_core": {
        "files": ["camp/base.py", "camp/policies/dp/policy.py"],
        "mutants": _m("camp.base", "BasePolicy.fit")
        + _m("camp.policies.dp.policy", "DiffusionEstimator._advance"),
        "tests": None,  # the estimator group's selection (set below)
    },
}

# fit's run folder, resume, snapshots and process group: tested beside the estimator's own tests
GROUPS["estimator_core"]["tests"] = GROUPS["estimator"]["tests"] + [
    f"tests/test_train_state.py::{t}" for t in (
        "test_interrupted_fit_resumes_bit_for_bit", "test_state_of_another_setting_is_refused_and_kept",
        "test_unreadable_state_names_the_fix", "test_the_state_is_saved_every_save_every_minutes",
        "test_a_stop_asked_after_the_last_step_keeps_the_finished_fit")] + [
    "tests/test_learning_curves.py::test_snapshots_do_not_change_the_fit_and_the_last_is_the_final_policy",
    "tests/test_learning_curves.py::test_a_snapshot_every_step_keeps_one_per_step",
    "tests/test_distributed.py::test_two_process_training_saves_once_and_learns_like_one",
    "tests/test_distributed.py::test_a_stopped_fit_resumes_on_two_processes",
    "tests/test_distributed.py::test_a_signal_to_one_process_stops_all_at_one_step_and_they_resume_apart"]
# mutmut gives a mutant the tests it saw call the function in-process during its clean run; these
# call fit only inside their torchrun children, so they are named for fit's mutants by hand
GROUPS["estimator_core"]["always_run"] = {
    _m("camp.base", "BasePolicy.fit")[0]: [t for t in GROUPS["estimator_core"]["tests"]
                                           if t.startswith("tests/test_distributed.py::")]}

#: Survivors that are equivalent to the original code (no test can tell them apart), and why,
#: by mutant name.
EQUIVALENT: dict[str, str] = {
    "camp.data.normalize.xǁNormalizerǁvarying__mutmut_9":
        "`>= _EPS` for `> _EPS`: differs only for a range of exactly 1e-6, which the difference of "
        "two float32 statistics (exact in float64) cannot be",
    "camp.data.normalize.xǁNormalizerǁ__init____mutmut_33":
        "`<= _EPS` for `< _EPS`: as above, only a range of exactly 1e-6 tells them apart",
    "camp.data.normalize.xǁNormalizerǁ__init____mutmut_50":
        "the inner `np.where(const, 2.0, rng)` only avoids a division by zero: its value for a "
        "constant dimension is thrown away by the outer `np.where`",
    "pusht_tasks.push_t.xǁPushTEnvǁ_update_task__mutmut_13":
        "`cov >= 0.95` for `cov > 0.95`: a coverage of exactly 0.95 (a ratio of polygon areas) "
        "is not a pose a test can put the T in",
    "pusht_tasks.push_t.xǁPushTEnvǁ_update_task__mutmut_5":
        "`np.clip(.., None, 1)`: a coverage is never negative, so the lower clip never acts",
    "pusht_tasks.multi_goals.xǁMultiGoalsEnvǁ_update_task__mutmut_21":
        "`reward = 1` for `reward += 1`: two regions done in one step would need the T within "
        "30 px of two centres that are at least 240 px apart",
    "memory_manip.stack_lego.x_on_base__mutmut_10":
        "`BASE_HALF[1]` for `BASE_HALF[0]`: the base is square (both 3 cm)",
    "memory_manip.stack_lego.x_update_status__mutmut_11":
        "`pose[:4]` for `pose[:3]`: only `p[:2]` and `p[2]` are read, the same in both",
    "memory_manip.stack_lego.x_is_success__mutmut_4":
        "`pose[:4]` for `pose[:3]`: only `p[:2]` and `p[2]` are read",
    "memory_manip.stack_lego.x_is_success__mutmut_21":
        "`pose[3:8]` for `pose[3:7]`: a pose has 7 entries, the slices are the same",
    "memory_manip.uncover_blocks.x_block_visible__mutmut_15":
        "`reshape(-2, 3)`: numpy takes any negative size as the one to infer, like -1",
    "camp.nn.vq.x_perplexity__mutmut_5":
        "`bincount` without `minlength`: the unused codes' zero counts are dropped either way "
        "(the entropy sums over `p > 0`)",
    "camp.data.normalize.xǁNormalizerǁnormalize__mutmut_11":
        "equivalent on a CPU-only machine: the `device=` dropped is the CPU, where the tensor is",
    "pusht_tasks.multi_goals.xǁMultiGoalsEnvǁ_reset_progress__mutmut_16":
        "`np.full(3, -1, None)`: numpy infers int64 from the fill value -1 (on a 64-bit "
        "platform), the dtype it replaces",
    "pusht_tasks.multi_goals.xǁMultiGoalsEnvǁ_reset_progress__mutmut_19":
        "`np.full(3, -1, )`: as above, the inferred dtype is int64",
    **{f"camp.nn.diffusion.xǁDiffusionHeadǁ__init____mutmut_{i}":
       "a scheduler argument dropped whose diffusers default (0.43) is the value given: "
       "`clip_sample=True`, `prediction_type='epsilon'`, `set_alpha_to_one=True`, `steps_offset=0`"
       for i in (35, 36, 53, 54)},
    "camp.nn.diffusion.xǁDiffusionHeadǁloss__mutmut_15":
        "`torch.randint(T, size)` is `torch.randint(0, T, size)`: the low bound defaults to 0",
    **{f"camp.evaluation.rollouts.x_rollout__mutmut_{i}":
       "the initial `success` (None or True for False) is overwritten by the first step: the loop "
       "runs at least once for every valid limit (`max_steps`, the task's limit, or 10,000; "
       "`evaluate_policy` refuses a limit below 1)"
       for i in (23, 24)},
    "camp.evaluation.rollouts.x_evaluate_policy__mutmut_94":
        "`os.cpu_count() or 2` for `or 1`: only where the core count is unknown, and then both give "
        "one thread per process (`max(1, 2 // n)` and `max(1, 1 // n)` are 1 for n >= 2)",
    "camp.evaluation.rollouts.x_evaluate_policy__mutmut_102":
        "`Pool(None)` for `Pool(num_envs)`: a pool of `os.cpu_count()` processes runs the same "
        "episodes with the same seeds and threads, and the config records `num_envs` itself",
    "memory_manip.open_door.x_in_handles__mutmut_26":
        "`< IN_HANDLE_DZ` for `<=`: every hook is at the constant height HOOK_TCP_Z (0.112), and "
        "neither 0.112 + 0.02 nor 0.112 - 0.02 is a float64, so no TCP height is exactly 0.02 "
        "from it (the difference of two heights that close is exact); the two agree everywhere",
    "memory_manip.probe_insert.x_update_status__mutmut_17":
        "`bottom <= ENTERED_BOTTOM` for `<`: no float64 peg height z gives `z - 0.05` exactly "
        "`0.06 - 0.01` (that sum needs a bit z's binade does not have), so the two agree on "
        "every position",
    **{f"camp.policies.dp.policy.xǁDiffusionEstimatorǁ_train__mutmut_{i}":
       "an argument of DP's `train_head` call (`frozen_steps`, `memory_lr_scale`, `stage`) "
       "changed or dropped: DP's trainers (`HeadTrainer`, PTP's) have no memory to freeze or "
       "scale, so only CAMP's `MemoryTrainer` reads the first two, and `stage` only names the "
       "progress bar"
       for i in (5, 6, 7, 9, 10, 11, 12, 13)},
    **{f"camp.policies.camp.policy.xǁCAMPǁ_train__mutmut_{i}":
       "`frozen_steps`, `memory_lr_scale` or `stage` of the memoryless CAMP's `train_head` call "
       "changed or dropped: `MemoryTrainer` reads them only for a memory (its `_before_head` "
       "returns and its `_batch` defers to DP's without one), and `stage` names the progress "
       "bar (`test_memoryless_camp_is_the_diffusion_policy` checks it trains DP's weights)"
       for i in (7, 8, 9, 11, 12, 13, 14, 15, 16, 17)},
    "camp.base.xǁBasePolicyǁ_executed__mutmut_11":
        "`reshape(n, -2)`: numpy takes any negative size as the one to infer, like -1",
    **{f"camp.base.xǁBasePolicyǁ_start__mutmut_{i}":
       "the reset mask of a call without a state (`None` or a 0-d True for `ones(n)`): that "
       "state is `initial_state(n)` already, so resetting any of its rows to a fresh state "
       "changes nothing"
       for i in (4, 5)},
    "camp.base.xǁBasePolicyǁ_start__mutmut_13":
        "`if episode_start is None and False`: the other branch turns None into "
        "`np.asarray(None, bool)`, which is False, broadcast to n rows: no row is reset either "
        "way",
    "camp.base.xǁBasePolicyǁ_start__mutmut_15":
        "`np.zeros(None, bool)` for `np.zeros(n, bool)`: a 0-d False mask selects no row, as "
        "n Falses do",
    "camp.base.xǁBasePolicyǁ_start__mutmut_30":
        "`reshape(-2)`: numpy takes any negative size as the one to infer, like -1",
    "camp.policies.dp.policy.xǁDiffusionEstimatorǁinitial_state__mutmut_35":
        "`n_obs_steps >= 1` for `> 1`: a one-step policy's state gets an observation history "
        "that `_advance` reads only when `n_obs_steps > 1`",
    **{f"camp.policies.dp.policy.xǁDiffusionEstimatorǁ_noise__mutmut_{i}":
       "`sample` None or dropped in the `_seed_for` call: `_seed_for` adds a candidate to the "
       "entropy only when it is truthy, so None and the default 0 add nothing, as 0 does"
       for i in (14, 18)},
    **{f"camp.policies.dp.policy.xǁDiffusionEstimatorǁ_sample_chunk__mutmut_{i}":
       "the traced U-Net forward not passed (None): the head samples with its eager forward, "
       "the function the trace records, equal to it within float rounding (1e-5, "
       "`test_traced_sampling_equals_eager_for_any_batch`); the trace only makes batch-1 "
       "inference faster on CPU"
       for i in (16, 19)},
    "camp.policies.dp.policy.x__seed_for__mutmut_28":
        "`% (2 ** 63 - 2)` for `% (2 ** 63 - 1)`: numpy computes a uint64 modulo a Python int "
        "this large in float64, where both moduli are 2 ** 63 (so the seeds are multiples of "
        "2 ** 10; kept, as changing them would change every deterministic evaluation)",
    "camp.policies.dp.policy.xǁDiffusionEstimatorǁ_noise__mutmut_29":
        "equivalent on a CPU-only machine: `.to(None)` leaves the noise where torch made it, "
        "the CPU, which is the policy's device here",
    "camp.policies.dp.policy.x__seed_for__mutmut_22":
        "`generate_state(2, ..)[0]` for `generate_state(1, ..)[0]`: a SeedSequence's first "
        "word is the same however many it generates",
    "camp.policies.dp.policy.xǁDiffusionEstimatorǁ_advance__mutmut_60":
        "`self._context(None, ..)`: no policy's `_context` reads the encoded observation (DP "
        "returns None, CAMP steps its LSTM on the previous step's pending input, PTP reads its "
        "past actions); the argument is there for a policy that would",
    **{f"camp.policies.dp.policy.xǁDiffusionEstimatorǁ_advance__mutmut_{i}":
       "the empty `need` of an `observe` call made float64 or default-typed: it is only "
       "tested for length (0), never used as an index"
       for i in (78, 80)},
    "camp.base.xǁBasePolicyǁfit__mutmut_28":
        "`fingerprint(None, ..)` (no method name): the resolved configuration it also holds "
        "tells every method apart (each method's configuration has keys the others lack: CAMP "
        "and DP differ in 20, DP and PTP in 3, ACT in 29 or more; `dp-history` is DP's "
        "configuration with another `n_obs_steps`)",
    **{f"camp.base.xǁBasePolicyǁfit__mutmut_{i}":
       "the indentation of the run folder's config.json (none, 3): the same JSON to every "
       "reader; only how it looks in an editor changes"
       for i in (59, 61, 67)},
    "camp.nn.memory.x_consistency_loss__mutmut_17":
        "`n > steps` for `n >= steps`: with N = T the slices are empty, no pair is valid and the "
        "offset adds no term either way",
}
#: ``DiffusionHead.traced_forward``: mutants of the example inputs the trace runs once (their
#: batch size, the condition, which step's FiLM): the traced function takes the sample and
#: the FiLM tensors as its inputs, so the example fixes no value, and the traced graph
#: broadcasts over any batch (``test_traced_sampling_equals_eager_for_any_batch``: 1 and 3)
_TRACE_EXAMPLE = tuple(f"camp.nn.diffusion.xǁDiffusionHeadǁtraced_forward__mutmut_{i}"
                       for i in (19, 20, 21, 22, 23, 24, 34, 35, 36, 37, 41, 44, 50, 54))
#: functions whose every argument reaches a float32 conversion in ``Normalizer.__init__``: a
#: dtype dropped there (``np.asarray(v, None)``) is equivalent
_CAST_LATER = ("camp.data.normalize.xǁNormalizerǁfrom_dict__mutmut_",)

#: Kinds of equivalent mutants, recognised by their diff (a regex on the changed lines, both the
#: removed and the added line shown in the report). Each rule says why no test can fail on it.
EQUIVALENT_KINDS: list[tuple[str, str]] = [
    (r"^\+.*(device=None|dev = None$)",
     "equivalent on a CPU-only machine: `device=None` (or no device) is the CPU, where every "
     "tensor here lives; it differs only for CUDA tensors"),
    (r"^\+.*\.astype\(None\)", "equivalent: `astype(None)` is float64, the type it replaces"),
    (r'^\+\s+success = bool\(info\.get\("is_success", (None)?\)\)$',
     "equivalent: a missing `is_success` read as None instead of False is False under `bool`"),
    (r"^\+.*\b(valid|m) = .*\.to\(None\)$",
     "equivalent: `.to(None)` keeps the bool mask, and torch promotes a bool mask to the loss's "
     "float32 in the product and in the division, so the loss is the same"),
    (r"^\+.*torch\.einsum\(\"LK,\.\.\.(LD->\.\.\.KD|KD->\.\.\.LD)\"",
     "equivalent: upper-case einsum subscripts are other letters, renamed consistently"),
    (r"^\+\s+(b = np\.asarray\(block_pos, (dtype=None)?\)|for c in np\.asarray\(cover_pos, (dtype=None)?\))",
     "equivalent: the positions are float arrays (the simulator's), which numpy keeps as they are"),
    (r"^\+\s+p = np\.asarray\(peg_pos, (dtype=None)?\)$",
     "equivalent: the peg position is only compared after subtracting a float64 hole centre, "
     "which promotes any input (int, float32) to float64"),
]

STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 36: "timeout",
          -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", None: "not checked"}


def _copy_tree(dst: Path) -> None:
    """The working tree's tracked and untracked-but-not-ignored files, into ``dst``."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           check=True, capture_output=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


def _config(group: dict) -> str:
    lines = ["", "[mutmut]", "source_paths =", *[f"    {s}" for s in SOURCES], "only_mutate ="]
    lines += [f"    {f}" for f in group["files"]]
    lines += ["pytest_add_cli_args_test_selection ="] + [f"    {t}" for t in group["tests"]]
    lines += ["pytest_add_cli_args =", "    -p", "    no:cacheprovider", "    -q",
              "process_isolation = forkserver", "use_git_change_detection = false"]
    # data the tests read beside the code (the shipped checkpoints a test loads by folder)
    if group.get("also_copy"):
        lines += ["also_copy ="] + [f"    {p}" for p in group["also_copy"]]
    lines.append("")
    return "\n".join(lines)


def _mutmut(work: Path, group: dict, names: list[str], log_name: str, mutmut: str,
            only: set[str] | None = None) -> dict:
    """``mutmut run`` on the mutants ``names`` (patterns) in the scratch copy ``work``, one child
    at a time; its exit code, CPU and wall seconds, the group's statuses and the survivors' diffs
    (of the mutants in ``only`` where given: mutmut forgets the results of the others when the
    tests change, so a retest reads back only what it ran)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "CI")}
    env["OMP_NUM_THREADS"] = "1"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    command = [mutmut, "run", "--max-children", "1", *names]
    if group.get("always_run"):
        (work / "always_run.json").write_text(json.dumps(group["always_run"], indent=1))
        command = [sys.executable, str(Path(__file__).resolve()), "_mutmut_run",
                   str(work / "always_run.json"), "--max-children", "1", *names]
    with open(work / log_name, "w") as log:
        proc = subprocess.run(command, cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    statuses = _statuses(work, group["mutants"])
    if only is not None:
        statuses = {m: s for m, s in statuses.items() if m in only}
    survivors = {}
    for m, s in statuses.items():
        if s != "killed":
            diff = subprocess.run([mutmut, "show", m], cwd=work, env=env, capture_output=True,
                                  text=True).stdout
            survivors[m] = {"status": s, "diff": diff.strip()}
    return {"exit_code": proc.returncode, "cpu_s": cpu, "wall_s": time.time() - t0,
            "statuses": statuses, "survivors": survivors}


def mutmut_run_with_forced_tests(forced_file: str, run_args: list[str]) -> None:
    """``mutmut run run_args`` with the tests of ``forced_file`` ({mutant-name pattern: [test
    ids]}) added to every matching mutant's tests once mutmut has collected its stats: the way
    to give a mutant a test that exercises the function only in a child process, where mutmut's
    tracing does not see it. Relies on mutmut 3.8's module-level ``collect_or_load_stats`` and
    ``state()``; a mutmut without them fails here loudly."""
    import mutmut.__main__ as mm

    forced = json.loads(Path(forced_file).read_text())
    collect = mm.collect_or_load_stats

    def collect_then_force(*args, **kwargs):
        collect(*args, **kwargs)
        table = mm.state().tests_by_mangled_function_name
        for pattern, tests in forced.items():
            function = pattern.split("__mutmut_")[0]
            missing = [t for t in tests if t not in mm.state().duration_by_test]
            if missing:  # mutmut estimates each mutant's time from its tests' clean durations
                raise SystemExit(f"forced tests {missing} are not in the group's test selection")
            table[function] = set(table.get(function, set())) | set(tests)

    mm.collect_or_load_stats = collect_then_force
    sys.argv = ["mutmut", "run", *run_args]
    mm.cli()


def retest_group(name: str, work_root: Path, mutmut: str, gaps_only: bool = False) -> dict:
    """Run an earlier run's survivors again against the current tests (copied into its scratch
    copy), so that a test added for a survivor is shown to kill it; ``gaps_only`` leaves out
    the survivors listed as equivalent."""
    group = GROUPS[name]
    work = work_root / name
    old = json.loads((work / "results.json").read_text())
    names = [m for m, s in old["statuses"].items() if s != "killed"
             and not (gaps_only and equivalent_reason(m, old["survivors"].get(m, {}).get("diff", "")))]
    shutil.copytree(ROOT / "tests", work / "tests", dirs_exist_ok=True)
    # the group's current settings: a test added by name to its selection must run too
    (work / "setup.cfg").write_text((ROOT / "setup.cfg").read_text() + _config(group))
    r = _mutmut(work, group, names, "mutmut_retest.log", mutmut, only=set(names))
    survivors = {m: v for m, v in old["survivors"].items() if m not in names}
    survivors.update(r["survivors"])
    old.update(tests=group["tests"], statuses={**old["statuses"], **r["statuses"]},
               survivors=dict(sorted(survivors.items())), exit_code=r["exit_code"],
               cpu_s=round(old["cpu_s"] + r["cpu_s"], 1),
               wall_s=round(old["wall_s"] + r["wall_s"], 1), retested=len(names))
    (work / "results.json").write_text(json.dumps(old, indent=2))
    return old


def _statuses(work: Path, patterns: list[str]) -> dict[str, str]:
    out = {}
    for meta in (work / "mutants").rglob("*.meta"):
        data = json.loads(meta.read_text())
        for name, code in data.get("exit_code_by_key", {}).items():
            if any(fnmatch.fnmatchcase(name, p) for p in patterns):
                out[name] = STATUS.get(code, "suspicious")
    return dict(sorted(out.items()))


def run_group(name: str, work_root: Path, mutmut: str, resume: bool = False) -> dict:
    """Run one group in ``work_root/name`` (afresh, or with ``resume`` going on with the mutants
    an interrupted run left unchecked there) and collect its results."""
    group = GROUPS[name]
    work = work_root / name
    if not (resume and (work / "mutants").is_dir()):
        if work.exists():
            shutil.rmtree(work)
        work.mkdir(parents=True)
        _copy_tree(work)
        with open(work / "setup.cfg", "a") as f:
            f.write(_config(group))
    names = group["mutants"]
    if resume:
        # mutmut runs every mutant it is given again: give it only those left unchecked
        names = [m for m, s in _statuses(work, group["mutants"]).items() if s == "not checked"]
    r = _mutmut(work, group, names, "mutmut.log", mutmut)
    result = {"group": name, "files": group["files"], "tests": group["tests"],
              "patterns": group["mutants"], "exit_code": r["exit_code"],
              "cpu_s": round(r["cpu_s"], 1), "wall_s": round(r["wall_s"], 1),
              "statuses": r["statuses"], "survivors": r["survivors"]}
    (work / "results.json").write_text(json.dumps(result, indent=2))
    return result


def _only_drops_a_device(changed: str) -> bool:
    """A one-line change that sets one ``device=...`` argument to None or removes it, or that
    changes only how ``ActionMemory.initial_state`` picks its device (the argument or the
    module's): on a CPU-only machine every choice is the CPU."""
    removed = [line[1:] for line in changed.splitlines() if line.startswith("-")]
    added = [line[1:] for line in changed.splitlines() if line.startswith("+")]
    if len(removed) != 1 or len(added) != 1:
        return False
    if removed[0].strip().startswith("dev = device if") and added[0].strip().startswith("dev = "):
        return True
    for m in re.finditer(r"\.to\((dev|[\w.]*\.device)\)", removed[0]):
        if removed[0][:m.start()] + ".to(None)" + removed[0][m.end():] == added[0]:
            return True
    squeeze = lambda line: re.sub(r",\s*\)", ")", line).replace(" ", "")  # noqa: E731
    for m in re.finditer(r"device=[^,()]*(\([^()]*\))?", removed[0]):
        for repl in ("device=None", ""):
            if squeeze(removed[0][:m.start()] + repl + removed[0][m.end():]) == squeeze(added[0]):
                return True
    return False


def equivalent_reason(name: str, diff: str) -> str | None:
    """Why a survivor is equivalent to the original, or None (then it is a gap in the tests)."""
    if name in EQUIVALENT:
        return EQUIVALENT[name]
    if name in _TRACE_EXAMPLE:
        return ("equivalent: an example input of the trace; the traced forward takes the sample "
                "and the FiLM tensors as inputs, so the example fixes no value and the graph "
                "broadcasts over any batch (tested at batch 1 and 3)")
    if name.startswith(_CAST_LATER) and re.search(r"^\+.*np\.asarray\(v\[\"m(in|ax)\"\], (None)?\)", diff, re.M):
        return "equivalent: `Normalizer.__init__` casts the statistics to float32 anyway"
    if re.search(r"^\+.*d\.get\(\"_exact_constants\", (None)?\)", diff, re.M):
        return "equivalent: `bool(None)` is `bool(False)`, the default it replaces"
    changed = "\n".join(line for line in diff.splitlines()
                        if line[:1] in "+-" and not line.startswith(("+++", "---")))
    if _only_drops_a_device(changed):
        return EQUIVALENT_KINDS[0][1]
    for pattern, why in EQUIVALENT_KINDS:
        if re.search(pattern, changed, re.M):
            return why
    return None


def _counts(statuses: dict[str, str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for s in statuses.values():
        out[s] = out.get(s, 0) + 1
    return out


def write_report(results: list[dict], command: str) -> None:
    lines = ["# Mutation testing report", "",
             "Written by `scripts/mutation_test.py` (mutmut 3.8.1). It mutates the functions whose "
             "bugs would silently corrupt results and runs, for each mutant, the tests of the "
             "group's test files that cover the mutated function. A survivor is either "
             "equivalent to the original (listed with the reason) or a gap in the tests.", "",
             "Why mutmut and not cosmic-ray: mutmut 3 imports the project and its tests once "
             "(`process_isolation = forkserver`, the setting for torch) and forks a worker per "
             "mutant that runs only the tests a traced run saw calling the mutated function; "
             "cosmic-ray starts the test command afresh for every mutant. Here importing torch, "
             "camp and ManiSkill takes 3.7 CPU s and one pytest run of a single Memory-Manip "
             "predicate test 4.7 CPU s, while a mutant of `camp/data/normalize.py` cost mutmut "
             "0.4 CPU s on average (186 in 1.3 CPU min). mutmut also takes this layout as it is: "
             "several top-level packages (`source_paths`), the files to mutate picked by "
             "`only_mutate`, mutants picked by function name.", "",
             f"Command: `{command}`", "",
             "| group | mutated | tests | mutants | killed | survived (equivalent) | other | kill rate | CPU |",
             "|---|---|---|---|---|---|---|---|---|"]
    tot_k = tot_n = tot_eq = 0
    total_cpu = 0.0
    for r in results:
        c = _counts(r["statuses"])
        n = len(r["statuses"])
        k = c.get("killed", 0)
        surv = [m for m, s in r["statuses"].items() if s == "survived"]
        eq = sum(equivalent_reason(m, r["survivors"].get(m, {}).get("diff", "")) is not None
                 for m in surv)
        other = n - k - len(surv)
        rate = 100.0 * (k + eq) / max(n, 1)
        tot_k, tot_n, tot_eq = tot_k + k, tot_n + n, tot_eq + eq
        total_cpu += r["cpu_s"]
        files = ", ".join(f"`{f}`" for f in r["files"])
        tests = ", ".join(sorted({f"`{t.split('::')[0].split('/')[-1]}`" for t in r["tests"]}))
        lines.append(f"| {r['group']} | {files} | {tests} | "
                     f"{n} | {k} | {len(surv)} ({eq}) | {other} | {rate:.1f}% | "
                     f"{r['cpu_s'] / 60:.1f} min |")
    lines += ["", f"All groups: {tot_n} mutants, {tot_k} killed, {tot_eq} equivalent survivors: "
              f"{100.0 * (tot_k + tot_eq) / max(tot_n, 1):.1f}% killed or equivalent; "
              f"{total_cpu / 60:.1f} CPU minutes (the kill rate counts equivalent survivors as "
              f"killed: no test can tell them apart).", ""]
    for r in results:
        if not r["survivors"]:
            continue
        lines += [f"## Survivors: {r['group']}", ""]
        for m, s in r["survivors"].items():
            why = equivalent_reason(m, s["diff"]) or ("not equivalent: a gap in the tests"
                                                      if s["status"] == "survived" else s["status"])
            lines += [f"- `{m}` ({s['status']}): {why}", "", "```diff", s["diff"], "```", ""]
    REPORT.write_text("\n".join(lines).rstrip() + "\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["_mutmut_run"]:  # internal: the mutmut child of a group with always_run
        mutmut_run_with_forced_tests(argv[1], argv[2:])
        return 0
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--group", action="append", choices=sorted(GROUPS),
                   help="run this group (repeatable); default every group")
    p.add_argument("--work", type=Path, default=Path("/tmp/camp-mutation"),
                   help="scratch folder for the mutated copies")
    p.add_argument("--retest", action="store_true",
                   help="run an earlier run's survivors again with the current tests")
    p.add_argument("--gaps-only", action="store_true",
                   help="with --retest: only the survivors not listed as equivalent")
    p.add_argument("--resume", action="store_true",
                   help="go on with an interrupted group's run instead of starting it afresh")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite the report from the results.json of earlier runs")
    args = p.parse_args(argv)
    mutmut = shutil.which("mutmut", path=str(Path(sys.executable).parent)) or shutil.which("mutmut")
    if mutmut is None and not args.report_only:
        raise SystemExit("mutmut is not installed: pip install mutmut==3.8.1 "
                         "(the `mutation` extra: pip install -e '.[mutation]')")
    names = list(dict.fromkeys(args.group or GROUPS))
    if not args.report_only:
        for name in names:
            print(f"[mutation] {name} ...", flush=True)
            r = (retest_group(name, args.work, mutmut, args.gaps_only) if args.retest
                 else run_group(name, args.work, mutmut, args.resume))
            c = _counts(r["statuses"])
            print(f"[mutation] {name}: {c} in {r['cpu_s'] / 60:.1f} CPU min", flush=True)
    kept = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    for n in GROUPS:  # this run's groups (and any other found in --work) replace the kept ones
        if (args.work / n / "results.json").exists():
            kept[n] = json.loads((args.work / n / "results.json").read_text())
    kept = {n: kept[n] for n in GROUPS if n in kept}
    RESULTS.write_text(json.dumps(kept, indent=1) + "\n")
    write_report(list(kept.values()), "nice -n 15 python scripts/mutation_test.py" +
                 ("".join(f" --group {n}" for n in kept) if len(kept) < len(GROUPS) else ""))
    print(f"[mutation] wrote {REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
