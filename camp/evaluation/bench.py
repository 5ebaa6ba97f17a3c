"""The reproduction pipeline: demonstrations -> training -> evaluation -> table and plot.

``run_bench`` works through a grid of (task, method, training seed) with one folder per step, so
an interrupted run picks up where it stopped: a step whose output exists is not redone
(demonstrations: the ``.json`` beside the ``.h5``; a model: its saved folder; an evaluation: its
JSON). Methods are names in :data:`camp.policies.METHODS`, each a policy class and the
hyperparameters that make it that variant, so ablations and data-scaling runs use the same
machinery.

Several workers. The (task, method, seed) jobs are independent: ``shard=(i, n)`` runs the jobs
``j`` with ``j % n == i`` of the grid (in its order), so ``n`` workers, on one machine or on
several sharing the run folder, split the grid between them; ``run_sharded`` starts ``n`` local
workers and writes the table when they are done, and ``table_only`` writes it from whatever the
workers wrote so far. Demonstrations a task's jobs share are collected once per machine: the
first worker that needs them leaves a marker with its host and pid, the others on that host wait
for the file while that process lives; a worker on another machine collects them itself
(collection is deterministic). Each collects into a file of its own, moved into place whole, so
that no worker reads a half-written file.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from camp.data import json_path_for, load_dataset
from camp.evaluation.rollouts import contrast_interval, difference_interval, wilson_interval
from camp.policies import check_methods, make_policy, method_params

SUITES: dict[str, list[str]] = {
    "memory-t": ["MemoryT/PushT-v0", "MemoryT/MultiGoals-v0", "MemoryT/SwapDirect-v0",
                 "MemoryT/SwapShuffle-v0", "MemoryT/FindTrack-v1"],
    # maniskill_tasks.TASK_IDS, spelled out: importing SAPIEN to list them would slow every bench
    "memory-manip": ["MemoryManip/FindSoda-v1", "MemoryManip/OpenDoor-v1", "MemoryManip/BlockSwap-v1",
                     "MemoryManip/UncoverBlocks-v1", "MemoryManip/ButtonLightbulb-v1",
                     "MemoryManip/ProbeInsert-v1", "MemoryManip/StackLego-v1"],
    # the paper's analyses, on Multi-Goals (its Table 3 and its data-scaling figure)
    "ablations": ["MemoryT/MultiGoals-v0"],
    "data-scaling": ["MemoryT/MultiGoals-v0"],
}

#: The paper's Table 3 rows, in its order: full CAMP, then each switch, then DP.
ABLATION_METHODS = ["camp", "camp-freeze", "camp-raw", "camp-joint", "camp-dft", "camp-novq",
                    "camp-finetune", "dp"]

#: What an analysis suite runs where a bench would run the preset's: its methods, its training
#: seeds and (data scaling) its demonstration counts. The command's options still win.
SUITE_DEFAULTS: dict[str, dict[str, list]] = {
    "ablations": {"methods": ABLATION_METHODS, "train_seeds": [0, 1]},
    "data-scaling": {"methods": ["camp", "dp"], "train_seeds": [0, 1],
                     "demo_counts": [80, 160, 240, 320]},
}

#: The paper's data-scaling figure, as its text gives it (Multi-Goals, success %): CAMP at 80
#: and 320 demonstrations; DP "fluctuating between 26% and 56%" over the same range.
PAPER_SCALING: dict[str, dict[int, float]] = {"camp": {80: 42.0, 320: 94.0}}
PAPER_DP_SCALING_RANGE = (26.0, 56.0)

#: A suite's default observation mode where the preset's does not apply: the presets' ``keypoints``
#: is Memory-T-Bench's T corners; Memory-Manip-Bench's low-dimensional mode is ``state``
#: (proprioception and the visible object poses, never the hidden variable).
SUITE_OBS_MODE: dict[str, str] = {"memory-manip": "state"}

#: The paper's success rates (%), 50 trials per task (Table 1 and the ablation table).
PAPER_RESULTS: dict[str, dict[str, float]] = {
    "MemoryT/PushT-v0": {"dp": 94.0, "camp": 98.0},
    "MemoryT/MultiGoals-v0": {"dp": 56.0, "camp": 94.0, "camp-raw": 66.0, "camp-dft": 64.0,
                              "camp-novq": 60.0, "camp-joint": 66.0, "camp-freeze": 80.0,
                              "camp-finetune": 46.0},
    "MemoryT/SwapDirect-v0": {"dp": 74.0, "camp": 94.0},
    "MemoryT/SwapShuffle-v0": {"dp": 48.0, "camp": 92.0},
    "MemoryT/FindTrack-v1": {"dp": 62.0, "camp": 90.0},
    "MemoryT/FindTrack-v0": {"dp": 62.0, "camp": 90.0},  # the superseded version's results
    # Table 2 (Memory-Manip-Bench; the paper's policies see images): averages ACT 17.1, DP 40.9, CAMP 64.3
    "MemoryManip/BlockSwap-v1": {"act": 0.0, "dp": 18.0, "camp": 86.0},
    "MemoryManip/ButtonLightbulb-v1": {"act": 26.0, "dp": 6.0, "camp": 36.0},
    "MemoryManip/UncoverBlocks-v1": {"act": 8.0, "dp": 66.0, "camp": 90.0},
    "MemoryManip/StackLego-v1": {"act": 40.0, "dp": 54.0, "camp": 72.0},
    "MemoryManip/ProbeInsert-v1": {"act": 42.0, "dp": 40.0, "camp": 54.0},
    "MemoryManip/FindSoda-v1": {"act": 4.0, "dp": 48.0, "camp": 62.0},
    "MemoryManip/OpenDoor-v1": {"act": 0.0, "dp": 54.0, "camp": 50.0},
}


@dataclass
class BenchPreset:
    """How much of everything one bench run spends."""

    n_demos: int
    eval_episodes: int
    train_seeds: list[int]
    policy_preset: str
    workers: int = 1
    # Memory-T-Bench state runs use the T's corners (gym-pusht's ``environment_state``, as in
    # Diffusion Policy's low-dim Push-T): the raw ``state`` angle wraps at 2 pi and, on Multi-Goals
    # with the cpu budget, DP reached 2% on ``state`` (100 demos) and 16% on ``keypoints`` (200)
    obs_mode: str = "state"


BENCH_PRESETS: dict[str, BenchPreset] = {
    # minutes on 2 cores: the README's end-to-end run
    "smoke": BenchPreset(n_demos=10, eval_episodes=5, train_seeds=[0], policy_preset="smoke",
                         obs_mode="keypoints"),
    # the CPU reproduction: under an hour per model; 320 demos, as the paper's Multi-Goals
    # headline (its data-scaling curve tops out at 320 with 94%)
    "cpu": BenchPreset(n_demos=320, eval_episodes=50, train_seeds=[0, 1, 2], policy_preset="cpu",
                       workers=2, obs_mode="keypoints"),
    # the paper's scale (a GPU machine)
    "paper": BenchPreset(n_demos=320, eval_episodes=50, train_seeds=[0, 1, 2], policy_preset="paper",
                         workers=4, obs_mode="keypoints"),
}

DEMO_SEED = 0  # demonstrations use seeds DEMO_SEED, DEMO_SEED + 1, ...; evaluation starts at 10^6


@dataclass
class BenchConfig:
    suite: str
    preset: str
    out: Path
    tasks: list[str] = field(default_factory=list)
    # None: the suite's (SUITE_DEFAULTS), else camp and dp
    methods: list[str] | None = None
    n_demos: int | None = None
    # several demonstration counts (a data-scaling run); None: n_demos, else the suite's or preset's
    demo_counts: list[int] | None = None
    train_seeds: list[int] | None = None
    eval_episodes: int | None = None
    obs_mode: str | None = None
    workers: int | None = None
    # estimator hyperparameters on top of the preset's (``{"finetune_steps": 8000}``); a run
    # folder holds one setting: resuming with other overrides would mix models (refused: a
    # trained model's recorded configuration must be the one asked for), so use a new --out
    overrides: dict = field(default_factory=dict)
    # DART-style noise in the demonstrations (camp.demos.ActionNoise); its demos get their own file
    action_noise: float = 0.0
    # write the table from the evaluations already in ``out`` and run nothing (a long run's
    # results so far, or a table over tasks that have different numbers of seeds done)
    table_only: bool = False
    # evaluation episodes recorded as videos per model (a ManiSkill frame costs ~0.2 s on a CPU)
    n_videos: int = 2
    # (i, n): run only the jobs j of the grid with j % n == i (one of n workers)
    shard: tuple[int, int] | None = None
    # another bench's folder: each CAMP job takes its memory pretraining from the job of the same
    # name there (runs/<name>/pretrained_memory.pt) when it has one; the result is the same as
    # pretraining here (camp.policies.camp.pretrained), so it is not part of the setting
    memory_from: Path | None = None


def _noise_tag(action_noise: float) -> str:
    """File-name part of a noise-injected setting (none for clean demonstrations)."""
    return f"__noise{action_noise:g}" if action_noise > 0 else ""


def _obs_mode(cfg: BenchConfig) -> str:
    """The observation mode of a run: the command's, else the suite's, else the preset's."""
    return cfg.obs_mode or SUITE_OBS_MODE.get(cfg.suite, BENCH_PRESETS[cfg.preset].obs_mode)


def _short_name(task: str) -> str:
    """``MemoryManip/FindSoda-v1`` (or the folder tag ``MemoryManip_FindSoda-v1``) -> ``FindSoda``."""
    return re.sub(r"-v\d+$", "", task.replace("_", "/").split("/")[-1])


def _log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _methods(cfg: BenchConfig) -> list[str]:
    return list(cfg.methods or SUITE_DEFAULTS.get(cfg.suite, {}).get("methods", ["camp", "dp"]))


def _seeds(cfg: BenchConfig) -> list[int]:
    if cfg.train_seeds is not None:
        return list(cfg.train_seeds)
    return list(SUITE_DEFAULTS.get(cfg.suite, {}).get("train_seeds",
                                                       BENCH_PRESETS[cfg.preset].train_seeds))


def _demo_counts(cfg: BenchConfig) -> list[int]:
    if cfg.demo_counts:
        return list(cfg.demo_counts)
    if cfg.n_demos:
        return [cfg.n_demos]
    return list(SUITE_DEFAULTS.get(cfg.suite, {}).get("demo_counts",
                                                       [BENCH_PRESETS[cfg.preset].n_demos]))


def plan(cfg: BenchConfig) -> list[tuple[int, str, str, int]]:
    """The run's grid of jobs, ``(n_demos, task, method, training seed)``, in the order they run
    (``shard=(i, n)`` takes the jobs ``j % n == i`` of it)."""
    tasks = cfg.tasks or SUITES[cfg.suite]
    return [(n, task, method, seed) for n in _demo_counts(cfg) for task in tasks
            for method in _methods(cfg) for seed in _seeds(cfg)]


def run_bench(cfg: BenchConfig, progress: bool = True) -> dict:
    """Run (or resume) the whole pipeline; returns the summary that is also written as JSON."""
    from camp.evaluation.demos import collect_demonstrations
    from camp.evaluation.rollouts import evaluate_policy

    if cfg.suite not in SUITES:
        raise ValueError(f"unknown suite {cfg.suite!r}; choose from {sorted(SUITES)}")
    if cfg.preset not in BENCH_PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; choose from {sorted(BENCH_PRESETS)}")
    check_methods(_methods(cfg), cfg.overrides)
    p = BENCH_PRESETS[cfg.preset]
    tasks = cfg.tasks or SUITES[cfg.suite]
    seeds = _seeds(cfg)
    episodes = cfg.eval_episodes or p.eval_episodes
    workers = cfg.workers or p.workers
    obs_mode = _obs_mode(cfg)
    out = Path(cfg.out)
    for sub in ("demos", "models", "evals"):
        (out / sub).mkdir(parents=True, exist_ok=True)

    if cfg.shard is not None and not 0 <= cfg.shard[0] < cfg.shard[1]:
        raise ValueError(f"shard {cfg.shard[0]}/{cfg.shard[1]}: the worker index must be in "
                         f"[0, {cfg.shard[1] - 1}]")
    grid = [] if cfg.table_only else plan(cfg)
    mine = [g for j, g in enumerate(grid) if cfg.shard is None or j % cfg.shard[1] == cfg.shard[0]]
    noise_tag = _noise_tag(cfg.action_noise)
    demo_seeds: dict[tuple[int, str], list] = {}
    for n_demos, task, method, seed in mine:
        tag = task.replace("/", "_")
        demos = out / "demos" / f"{tag}__{obs_mode}__{n_demos}{noise_tag}.h5"
        if (n_demos, task) not in demo_seeds:
            if json_path_for(demos).exists():
                _log(f"{task}: demonstrations exist ({demos})")
            else:
                _collect_once(demos, lambda path: collect_demonstrations(
                    task, n_demos, DEMO_SEED, path, obs_mode=obs_mode, progress=progress,
                    action_noise=cfg.action_noise, workers=workers),
                    f"{task}: {n_demos} demonstrations")
            demo_seeds[(n_demos, task)] = [ep.seed for ep in load_dataset(demos)]
        name = f"{tag}__{method}__{n_demos}{noise_tag}__s{seed}"
        model_dir = out / "models" / name
        est = make_policy(method, preset=p.policy_preset, seed=seed, verbose=progress,
                          **method_params(method, cfg.overrides))
        if (model_dir / "config.json").exists():
            _check_same_setting(model_dir, est, cfg)
            _log(f"{name}: trained model exists")
        else:
            _log(f"{name}: training ({cfg.preset})")
            est.fit(str(demos), run_dir=str(out / "runs" / name),
                    memory_from=_pretrained_memory(cfg, name, method))
            est.save(str(model_dir))
        eval_path = out / "evals" / f"{name}.json"
        if eval_path.exists():
            _log(f"{name}: evaluation exists")
            continue
        _log(f"{name}: evaluating on {episodes} episodes")
        res = evaluate_policy(str(model_dir), task, episodes=episodes, seed=seed,
                              obs_mode=obs_mode, exclude_seeds=demo_seeds[(n_demos, task)],
                              workers=workers, progress=progress,
                              video_dir=out / "videos" / name if cfg.n_videos else None,
                              n_videos=cfg.n_videos)
        res.config["n_demos"] = n_demos
        res.config["action_noise"] = cfg.action_noise
        rec = _rec_losses(model_dir)
        if rec:  # so that the table keeps the column where only the evaluations are copied
            res.config["rec_loss"] = rec
        res.save(eval_path)
        _log(f"{name}: success {100 * res.success_rate:.0f}%")
    if cfg.shard is not None:  # the table is written once, from every worker's results
        _log(f"worker {cfg.shard[0]}/{cfg.shard[1]} done; the table: camp-cli bench "
             f"{' '.join(command_args(cfg))} --table-only")
        return {"tasks": {}}
    counts = _demo_counts(cfg)
    if len(counts) > 1:
        summary = summarize_scaling(out, tasks, _methods(cfg), seeds, counts, cfg)
        found = any(r for t in summary["scaling"].values() for r in t.values())
    else:
        summary = summarize(out, tasks, _methods(cfg), seeds, counts[0], cfg)
        found = any(summary["tasks"].values())
    if cfg.table_only and not found:
        raise ValueError(f"{out / 'evals'} holds no evaluation of this setting (methods "
                         f"{_methods(cfg)}, {counts} demos, seeds {seeds}); run the same command "
                         "without --table-only to produce them")
    return summary


def _collect_whole(demos: Path, collect: Any) -> None:
    """Collect into a file of this process's own, then move it into place (the ``.h5`` first,
    then the ``.json`` that marks it complete)."""
    import os
    import socket

    # a name of this process's own, also among workers of several machines sharing the folder
    tmp = demos.with_name(f".{demos.stem}.{socket.gethostname()}.{os.getpid()}.h5")
    collect(tmp)
    os.replace(tmp, demos)
    os.replace(json_path_for(tmp), json_path_for(demos))


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True


def _check_same_setting(model_dir: Path, est: Any, cfg: BenchConfig) -> None:
    """Refuse to count a model of this run folder that was trained with another setting (other
    ``--set`` values or preset) as this bench's: its evaluation would go into the wrong table."""
    # torch: imported once a model is at hand
    from camp.base import describe_differences, setting_differences

    differ = setting_differences(model_dir, est)
    if differ:
        shown = describe_differences(differ)
        raise ValueError(f"{model_dir} was trained with another setting ({shown}): rerun this "
                         f"folder's own command (the --preset and --set it was made with; "
                         f"{cfg.out}/summary.json records it) or use a new --out")


def _collect_once(demos: Path, collect: Any, what: str, poll_s: float = 5.0) -> None:
    """Collect ``demos`` unless another worker on this machine is collecting them: then wait
    for its file (and collect them here if that worker dies first). A worker on another machine
    sharing the folder cannot be watched, so its marker does not stop this one."""
    import os
    import socket

    host = socket.gethostname()
    marker = demos.with_name(f".{demos.stem}.collecting")
    demos.parent.mkdir(parents=True, exist_ok=True)
    waited = False
    while not json_path_for(demos).exists():
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                owner_host, owner_pid = marker.read_text().split(":")
                owner_pid = int(owner_pid)
            except (OSError, ValueError):  # being written, or just removed: look again
                time.sleep(0.1)
                continue
            if owner_host != host:
                break  # cannot tell whether it lives: collect here as well
            if not _alive(owner_pid):
                marker.unlink(missing_ok=True)  # left by a worker that died
                continue
            if not waited:
                _log(f"{what}: worker {owner_pid} is collecting them; waiting for {demos.name}")
                waited = True
            time.sleep(poll_s)
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{host}:{os.getpid()}")
        try:
            if not json_path_for(demos).exists():  # finished between the check and the marker
                _log(f"{what}: collecting")
                _collect_whole(demos, collect)
        finally:
            marker.unlink(missing_ok=True)
        return
    if not json_path_for(demos).exists():
        _log(f"{what}: collecting (a worker of another machine is at it too)")
        _collect_whole(demos, collect)
    else:
        _log(f"{what}: collected by another worker ({demos})")


def _pretrained_memory(cfg: BenchConfig, name: str, method: str) -> Path | None:
    """The pretrained memory of job ``name`` in ``cfg.memory_from``: that job's own, else that of
    the ``camp`` job of the same task, demos and seed when ``method`` differs from CAMP in the
    head training alone (``camp-freeze``, ``camp-finetune``, ``camp-novq``); None when there is
    none or the method has no pretraining (it is then pretrained here, to the same result)."""
    from camp.policies import METHODS
    from camp.policies.camp.pretrained import FILE_NAME, HEAD_TRAINING_ONLY

    cls, params = METHODS[method]
    if cfg.memory_from is None or cls != "CAMP" or params.get("schedule") == "joint":
        return None
    runs = Path(cfg.memory_from) / "runs"
    names = [name]
    if method != "camp" and set(params) <= HEAD_TRAINING_ONLY:
        names.append(name.replace(f"__{method}__", "__camp__", 1))
    for n in names:
        if (runs / n / FILE_NAME).exists():
            _log(f"{name}: memory pretraining taken from {runs / n / FILE_NAME}")
            return runs / n / FILE_NAME
    _log(f"{name}: no pretrained memory in {runs} ({' or '.join(names)}); pretraining here")
    return None


def command_args(cfg: BenchConfig) -> list[str]:
    """The ``camp-cli bench`` arguments of ``cfg`` (without ``--table-only`` and ``--shard``)."""
    args = ["--suite", cfg.suite, "--preset", cfg.preset, "--out", str(cfg.out)]
    for t in cfg.tasks:
        args += ["--task", t]
    for m in cfg.methods or []:
        args += ["--method", m]
    for n in cfg.demo_counts or ([cfg.n_demos] if cfg.n_demos else []):
        args += ["--demos", str(n)]
    if cfg.train_seeds is not None:
        for s in cfg.train_seeds:
            args += ["--train-seed", str(s)]
    if cfg.eval_episodes:
        args += ["--episodes", str(cfg.eval_episodes)]
    if cfg.obs_mode:
        args += ["--obs-mode", cfg.obs_mode]
    if cfg.workers:
        args += ["--workers", str(cfg.workers)]
    if cfg.action_noise > 0:
        args += ["--action-noise", f"{cfg.action_noise:g}"]
    if cfg.n_videos != 2:
        args += ["--videos", str(cfg.n_videos)]
    if cfg.memory_from is not None:
        args += ["--memory-from", str(cfg.memory_from)]
    # JSON values, as --set parses them (a list must not carry spaces into the shell line)
    for k, v in cfg.overrides.items():
        args += ["--set", f"{k}={json.dumps(v, separators=(',', ':'))}"]
    return args


def wait_forwarding_stop(procs: list) -> list[int]:
    """Wait for the worker processes and return their exit codes. A SIGTERM to this process is
    passed on to every worker still running (each saves its training state, see
    ``camp.train_state``), then they are waited for and the stop raised as KeyboardInterrupt;
    without this a stopped ``--jobs`` bench would leave its workers running on their own.
    Ctrl-C reaches the workers from the terminal itself, so SIGINT only waits for them."""
    import signal
    import threading

    stop: list[int] = []

    def forward_term(signum: int, frame: Any) -> None:
        stop.append(signum)
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)

    if threading.current_thread() is not threading.main_thread():  # signals need the main one
        return [p.wait() for p in procs]
    old = {signal.SIGTERM: signal.signal(signal.SIGTERM, forward_term),
           signal.SIGINT: signal.signal(signal.SIGINT, lambda signum, frame: stop.append(signum))}
    try:
        codes = [p.wait() for p in procs]
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if stop:
        raise KeyboardInterrupt(f"bench stopped: its {len(procs)} workers were stopped too (a "
                                f"training saves its state first; exit codes {codes}); the same "
                                f"command resumes")
    return codes


def run_sharded(cfg: BenchConfig, n: int, progress: bool = False) -> dict:
    """Run the bench on ``n`` local worker processes (``camp-cli bench ... --shard i/n``, one
    OpenMP thread and, unless ``cfg.workers`` says otherwise, one evaluation process each),
    then write the table from what they wrote."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    Path(cfg.out).mkdir(parents=True, exist_ok=True)
    # the workers are the parallelism: each evaluates in one process unless told otherwise
    worker_cfg = cfg if cfg.workers else BenchConfig(**{**cfg.__dict__, "workers": 1})
    procs = []
    for i in range(n):
        log = open(Path(cfg.out) / f"worker{i}.log", "a")
        cmd = [sys.executable, "-m", "cli.main", "bench", *command_args(worker_cfg),
               "--shard", f"{i}/{n}", *([] if progress else ["--quiet"])]
        procs.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log))
        _log(f"worker {i}/{n} started (log: {log.name})")
    codes = wait_forwarding_stop([p for p, _ in procs])
    for _, log in procs:
        log.close()
    failed = [i for i, code in enumerate(codes) if code != 0]
    summary = run_bench(BenchConfig(**{**cfg.__dict__, "table_only": True, "shard": None}),
                        progress=False) if len(failed) < n else None
    if failed:
        raise RuntimeError(f"bench workers {failed} of {n} failed (see {cfg.out}/worker<i>.log); "
                           f"the table holds what the others finished; the same command resumes")
    return summary


def summarize(out: Path, tasks: list[str], methods: list[str], seeds: list[int], n_demos: int,
              cfg: BenchConfig | None = None) -> dict:
    """Aggregate the evaluation JSONs into the summary JSON, a markdown table and a bar plot."""
    summary: dict[str, Any] = {"tasks": {}}
    noise_tag = _noise_tag(cfg.action_noise if cfg is not None else 0.0)
    for task in tasks:
        tag = task.replace("/", "_")
        row = {}
        for method in methods:
            rates, n_succ, n_eps = [], 0, 0
            done_seeds, progress, failures, rec_losses = [], [], {}, []
            per_seed_success, per_seed_episodes = [], []
            for seed in seeds:
                path = out / "evals" / f"{tag}__{method}__{n_demos}{noise_tag}__s{seed}.json"
                if not path.exists():
                    continue
                r = json.loads(path.read_text())
                rates.append(r["success_rate"])
                n_succ += r["n_success"]
                n_eps += r["n_episodes"]
                per_seed_success.append(r["n_success"])
                per_seed_episodes.append(r["n_episodes"])
                done_seeds.append(seed)
                progress.append(r.get("progress", {}))
                for kind, k in _failure_kinds(r).items():
                    failures[kind] = failures.get(kind, 0) + k
                rec = _rec_losses(out / "models" / path.stem) or r.get("config", {}).get("rec_loss")
                if rec:
                    rec_losses.append(rec)
            if not rates:
                continue
            row[method] = {"success_rate": float(np.mean(rates)),
                           "ci95": list(wilson_interval(n_succ, n_eps)),
                           "per_seed": rates, "n_demos": n_demos, "train_seeds": done_seeds,
                           "per_seed_success": per_seed_success,
                           "per_seed_episodes": per_seed_episodes,
                           "eval_episodes_per_seed": n_eps // len(rates),
                           "progress": _pool_progress(progress), "failures": failures,
                           "n_success": n_succ, "n_episodes": n_eps,
                           "rec_loss": _pool_progress(rec_losses),
                           "paper": PAPER_RESULTS.get(task, {}).get(method)}
        summary["tasks"][task] = row
    if cfg is not None:
        args = " ".join(command_args(cfg))
        summary["obs_mode"] = _obs_mode(cfg)
        summary["overrides"] = dict(cfg.overrides)
        summary["action_noise"] = cfg.action_noise
        summary["command"] = f"camp-cli bench {args}"
    if "camp" in methods and "dp" in methods:
        summary["comparison"] = compare_methods(summary, "camp", "dp")
    ablations = cfg is not None and cfg.suite == "ablations"
    if ablations:
        summary["claims"] = ablation_claims(summary, methods)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    table = markdown_table(summary, methods)
    if ablations:
        table = (ablation_table(summary, methods) + "\n" + claims_markdown(summary["claims"])
                 + "\n" + table)
    if summary.get("comparison", {}).get("tasks"):
        table += "\n" + comparison_markdown(summary["comparison"])
    (out / "summary.md").write_text(table)
    try:
        plot_summary(summary, methods, out / "summary.png")
        plot_training_curves(out, out / "training_curves.png")
    except Exception as e:  # a plot must never lose the numbers
        _log(f"plot failed: {e}")
    return summary


def _rec_losses(model_dir: Path) -> dict[str, float]:
    """A CAMP model's reconstruction loss on its demos at the end of the memory's warm-up and
    after training, as its training recorded them (``history.json``; empty for other methods;
    no ``before`` for the ``joint`` schedule, which has no warm-up)."""
    try:
        summary = json.loads((model_dir / "history.json").read_text()).get("summary", {})
    except (OSError, ValueError):
        return {}
    before = summary.get("rec_loss_before_finetune", summary.get("pretrain_final_loss_rec"))
    out = {"before": before, "after": summary.get("rec_loss_after_training")}
    return {k: float(v) for k, v in out.items() if v is not None}


def _failure_kinds(result: dict) -> dict[str, int]:
    """How an evaluation's unsuccessful episodes ended: its failure kinds, and the rest as
    ``time-out`` (an episode that ran out of steps records no failure)."""
    kinds = dict(result.get("failures", {}))
    rest = result["n_episodes"] - result["n_success"] - sum(kinds.values())
    if rest > 0:
        kinds["time-out"] = rest
    return kinds


def compare_methods(summary: dict, a: str, b: str) -> dict:
    """``a`` against ``b`` on every task both have run: the difference of their pooled success
    rates with its 95% interval (:func:`difference_interval`), whether the interval holds 0,
    and over those tasks how many ``a`` leads and both averages beside the paper's (the paper's
    claims are per-task leads and an average gap, so the table should say them, not a reader's
    arithmetic)."""
    tasks: dict[str, dict] = {}
    for task, row in summary["tasks"].items():
        ra, rb = row.get(a), row.get(b)
        if ra is None or rb is None:
            continue
        # pooled over the seeds, as the interval (the per-seed mean when they have as many episodes)
        d = ra["n_success"] / ra["n_episodes"] - rb["n_success"] / rb["n_episodes"]
        lo, hi = difference_interval(ra["n_success"], ra["n_episodes"],
                                     rb["n_success"], rb["n_episodes"])
        paper_a, paper_b = ra.get("paper"), rb.get("paper")
        tasks[task] = {"difference": d, "ci95": [lo, hi],
                       "decided": "ahead" if lo > 0 else "behind" if hi < 0 else "open",
                       "paper_difference": (None if paper_a is None or paper_b is None
                                            else (paper_a - paper_b) / 100)}
    out: dict[str, Any] = {"a": a, "b": b, "tasks": tasks}
    if tasks:
        rows = [summary["tasks"][t] for t in tasks]
        out.update(n_tasks=len(tasks), a_ahead=sum(v["difference"] > 0 for v in tasks.values()),
                   a_ahead_decided=sum(v["decided"] == "ahead" for v in tasks.values()),
                   b_ahead_decided=sum(v["decided"] == "behind" for v in tasks.values()),
                   mean_a=float(np.mean([r[a]["success_rate"] for r in rows])),
                   mean_b=float(np.mean([r[b]["success_rate"] for r in rows])))
        papers = [(r[a]["paper"], r[b]["paper"]) for r in rows
                  if r[a].get("paper") is not None and r[b].get("paper") is not None]
        if len(papers) == len(rows):
            out.update(paper_mean_a=float(np.mean([p for p, _ in papers])) / 100,
                       paper_mean_b=float(np.mean([q for _, q in papers])) / 100,
                       paper_a_ahead=sum(p > q for p, q in papers))
    return out


def comparison_markdown(cmp: dict) -> str:
    """The :func:`compare_methods` result as a per-task table of differences and a summary line."""
    a, b = cmp["a"], cmp["b"]
    lines = [f"| task | {a} - {b} (ours, 95%) | interval | paper |", "|---|---|---|---|"]
    for task, v in cmp["tasks"].items():
        lo, hi = v["ci95"]
        paper = "-" if v["paper_difference"] is None else f"{100 * v['paper_difference']:+.0f}"
        lines.append(f"| {task} | {100 * v['difference']:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}] "
                     f"| {dict(ahead=f'{a} ahead', behind=f'{b} ahead', open='holds 0')[v['decided']]}"
                     f" | {paper} |")
    n = cmp["n_tasks"]
    line = (f"\n{a} is ahead of {b} on {cmp['a_ahead']} of {n} tasks ({cmp['a_ahead_decided']} "
            f"with an interval above 0, {cmp['b_ahead_decided']} below); averages {a} "
            f"{100 * cmp['mean_a']:.1f}, {b} {100 * cmp['mean_b']:.1f} "
            f"({100 * (cmp['mean_a'] - cmp['mean_b']):+.1f})")
    if "paper_mean_a" in cmp:
        line += (f"; the paper on the same tasks: ahead on {cmp['paper_a_ahead']} of {n}, "
                 f"{100 * cmp['paper_mean_a']:.1f} against {100 * cmp['paper_mean_b']:.1f} "
                 f"({100 * (cmp['paper_mean_a'] - cmp['paper_mean_b']):+.1f})")
    return "\n".join(lines) + line + ".\n"


def ablation_table(summary: dict, methods: list[str]) -> str:
    """One row per method (the paper's Table 3 layout): ours with its interval beside the
    paper's, the seeds, how the failures ended and how far the episodes got."""
    lines = ["| method | ours | paper | per seed | failures | progress | L_rec before -> after |",
             "|---|---|---|---|---|---|---|"]
    for task, row in summary["tasks"].items():
        for m in methods:
            r = row.get(m)
            if r is None:
                lines.append(f"| {m} | - | {_paper_cell(task, m)} | - | - | - | - |")
                continue
            lo, hi = r["ci95"]
            per_seed = ", ".join(f"s{s} {100 * v:.0f}" for s, v in zip(r["train_seeds"],
                                                                        r["per_seed"]))
            fails = ", ".join(f"{k} {v}" for k, v in sorted(r.get("failures", {}).items(),
                                                            key=lambda kv: -kv[1])) or "-"
            lines.append(f"| {m} | {100 * r['success_rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] "
                         f"| {_paper_cell(task, m)} | {per_seed} | {fails} of "
                         f"{r.get('n_episodes', '?')} | {progress_cell(r.get('progress', {}))} | "
                         f"{_rec_cell(r.get('rec_loss', {}))} |")
    return "\n".join(lines) + "\n"


def ablation_claims(summary: dict, methods: list[str], reference: str = "camp") -> dict:
    """Each switch's claim in the paper, tested: the switch against full CAMP on the training
    seeds both have run (the same evaluation seeds, so the difference is the switch's and not
    the seeds'), the difference with its 95% interval beside the paper's gap, and a verdict.
    ``reproduced``: the interval excludes 0 on the paper's side; ``reversed``: it excludes 0 on
    the other; ``not reproduced``: it holds 0 and excludes the paper's gap (no effect of the
    paper's size); ``inconclusive``: it holds both."""
    claims: dict[str, dict] = {}
    for task, row in summary["tasks"].items():
        ref = row.get(reference)
        if ref is None:
            continue
        for m in methods:
            r = row.get(m)
            if m == reference or r is None:
                continue
            seeds = [s for s in r["train_seeds"] if s in ref["train_seeds"]]
            if not seeds:
                continue
            (k_a, n_a), (k_b, n_b) = _pooled_over(r, seeds), _pooled_over(ref, seeds)
            lo, hi = difference_interval(k_a, n_a, k_b, n_b)
            paper_a, paper_b = r.get("paper"), ref.get("paper")
            gap = None if paper_a is None or paper_b is None else (paper_a - paper_b) / 100
            if gap is None or gap == 0:
                verdict = "no paper gap"
            elif (hi < 0 and gap < 0) or (lo > 0 and gap > 0):
                verdict = "reproduced"
            elif hi < 0 or lo > 0:
                verdict = "reversed"
            else:
                verdict = "inconclusive" if lo <= gap <= hi else "not reproduced"
            claims.setdefault(task, {})[m] = {
                "seeds": seeds, "success": [k_a, n_a], "reference_success": [k_b, n_b],
                "difference": k_a / n_a - k_b / n_b, "ci95": [lo, hi],
                "paper_difference": gap, "verdict": verdict}
    return {"reference": reference, "tasks": claims}


def _pooled_over(row: dict, seeds: list[int]) -> tuple[int, int]:
    """A summary row's successes and episodes over these of its training seeds."""
    at = [row["train_seeds"].index(s) for s in seeds]
    return (sum(row["per_seed_success"][i] for i in at),
            sum(row["per_seed_episodes"][i] for i in at))


def claims_markdown(claims: dict) -> str:
    """The :func:`ablation_claims` result as a table, one row per switch."""
    ref = claims["reference"]
    lines = [f"| method | against {ref}, same seeds (95%) | seeds | paper | claim |",
             "|---|---|---|---|---|"]
    for row in claims["tasks"].values():
        for m, c in row.items():
            lo, hi = c["ci95"]
            (k_a, n_a), (k_b, n_b) = c["success"], c["reference_success"]
            paper = "-" if c["paper_difference"] is None else f"{100 * c['paper_difference']:+.0f}"
            lines.append(f"| {m} | {100 * c['difference']:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}] "
                         f"({k_a}/{n_a} against {k_b}/{n_b}) | "
                         f"{', '.join(str(s) for s in c['seeds'])} | {paper} | {c['verdict']} |")
    return "\n".join(lines) + "\n"


def _rec_cell(rec: dict[str, float]) -> str:
    if not rec:
        return "-"
    before = "none (no warm-up)" if rec.get("before") is None else f"{rec['before']:.2f}"
    after = "?" if rec.get("after") is None else f"{rec['after']:.2f}"
    return f"{before} -> {after}"


def _paper_cell(task: str, method: str) -> str:
    v = PAPER_RESULTS.get(task, {}).get(method)
    return "-" if v is None else f"{v:.0f}"


def summarize_scaling(out: Path, tasks: list[str], methods: list[str], seeds: list[int],
                      counts: list[int], cfg: BenchConfig | None = None) -> dict:
    """A data-scaling run's summary: per task and method, success (pooled over seeds, Wilson
    interval) at every demonstration count; ``summary.md`` and ``data_scaling.png``."""
    scaling: dict[str, dict[str, list]] = {}
    for n in counts:
        one = summarize(out, tasks, methods, seeds, n, None)
        for task, row in one["tasks"].items():
            for m, r in row.items():
                scaling.setdefault(task, {}).setdefault(m, []).append(
                    {"n_demos": n, **{k: r[k] for k in ("success_rate", "ci95", "per_seed",
                                                         "train_seeds", "failures",
                                                         "n_episodes", "progress",
                                                         "per_seed_success",
                                                         "per_seed_episodes")}})
    summary = {"scaling": scaling, "demo_counts": counts,
               "paper": {"camp": {str(k): v for k, v in PAPER_SCALING["camp"].items()},
                         "dp_range": list(PAPER_DP_SCALING_RANGE)}}
    summary["claims"] = scaling_claims(scaling)
    summary["contrast"] = scaling_contrast(scaling)
    if cfg is not None:
        summary["command"] = f"camp-cli bench {' '.join(command_args(cfg))}"
        summary["overrides"] = dict(cfg.overrides)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.md").write_text(scaling_table(summary, methods)
                                    + scaling_claims_markdown(summary["claims"])
                                    + scaling_contrast_markdown(summary["contrast"]))
    try:
        plot_scaling(summary, methods, out / "data_scaling.png")
    except Exception as e:  # a plot must never lose the numbers
        _log(f"plot failed: {e}")
    return summary


def scaling_claims(scaling: dict[str, dict[str, list]]) -> dict:
    """The paper's data-scaling claims, tested per task and method: the change of success from
    the fewest demonstrations to the most, on the training seeds both points ran, with its 95%
    interval and whether it ``rises``, ``falls`` or ``holds 0``. The paper: CAMP rises (42 ->
    94 from 80 to 320 demos) while DP stays within 26-56%, so CAMP's verdict should be
    ``rises`` and DP's should not be."""
    claims: dict[str, dict] = {}
    for task, per_method in scaling.items():
        for m, points in per_method.items():
            pts = sorted(points, key=lambda p: p["n_demos"])
            if len(pts) < 2:
                continue
            few, most = pts[0], pts[-1]
            seeds = [s for s in few["train_seeds"] if s in most["train_seeds"]]
            if not seeds:
                continue
            (k_a, n_a), (k_b, n_b) = _pooled_over(most, seeds), _pooled_over(few, seeds)
            lo, hi = difference_interval(k_a, n_a, k_b, n_b)
            claims.setdefault(task, {})[m] = {
                "from_demos": few["n_demos"], "to_demos": most["n_demos"], "seeds": seeds,
                "success": [[k_b, n_b], [k_a, n_a]], "difference": k_a / n_a - k_b / n_b,
                "ci95": [lo, hi], "decided": "rises" if lo > 0 else "falls" if hi < 0 else "holds 0"}
    return claims


def scaling_contrast(scaling: dict[str, dict[str, list]], a: str = "camp",
                     b: str = "dp") -> dict:
    """The paper's comparison of the two curves, tested per task: ``a``'s change from the fewest
    to the most demonstrations minus ``b``'s, on the training seeds all four points ran (so the
    same evaluation seeds stand behind each rate), with its 95% interval
    (:func:`contrast_interval`) and which of the two ``rises more`` (or ``holds 0``). The
    paper's CAMP gains 52 points from 80 to 320 demos where its DP stays within 26-56%."""
    contrast: dict[str, dict] = {}
    for task, per_method in scaling.items():
        if a not in per_method or b not in per_method:
            continue
        ends = {}
        for m in (a, b):
            pts = sorted(per_method[m], key=lambda p: p["n_demos"])
            ends[m] = (pts[0], pts[-1])
        (few_a, most_a), (few_b, most_b) = ends[a], ends[b]
        if (few_a["n_demos"], most_a["n_demos"]) != (few_b["n_demos"], most_b["n_demos"]) \
                or few_a["n_demos"] == most_a["n_demos"]:
            continue
        seeds = [s for s in few_a["train_seeds"]
                 if all(s in p["train_seeds"] for p in (most_a, few_b, most_b))]
        if not seeds:
            continue
        rises = {}
        for m, (few, most) in ends.items():
            (k_m, n_m), (k_f, n_f) = _pooled_over(most, seeds), _pooled_over(few, seeds)
            rises[m] = {"success": [[k_f, n_f], [k_m, n_m]], "difference": k_m / n_m - k_f / n_f,
                        "ci95": list(difference_interval(k_m, n_m, k_f, n_f))}
        lo, hi = contrast_interval(rises[a]["difference"], tuple(rises[a]["ci95"]),
                                   rises[b]["difference"], tuple(rises[b]["ci95"]))
        contrast[task] = {
            "methods": [a, b], "from_demos": few_a["n_demos"], "to_demos": most_a["n_demos"],
            "seeds": seeds, "rises": rises,
            "difference": rises[a]["difference"] - rises[b]["difference"], "ci95": [lo, hi],
            "decided": f"{a} rises more" if lo > 0 else f"{b} rises more" if hi < 0 else "holds 0"}
    return contrast


def scaling_contrast_markdown(contrast: dict) -> str:
    """The :func:`scaling_contrast` result, one line per task."""
    lines = []
    for task, c in contrast.items():
        a, b = c["methods"]
        lo, hi = c["ci95"]
        ra, rb = c["rises"][a]["difference"], c["rises"][b]["difference"]
        lines.append(f"- {task}, {c['from_demos']} -> {c['to_demos']} demos, seeds "
                     f"{', '.join(str(s) for s in c['seeds'])}: {a}'s change minus {b}'s = "
                     f"{100 * ra:+.0f} - ({100 * rb:+.0f}) = **{100 * c['difference']:+.0f} "
                     f"[{100 * lo:+.0f}, {100 * hi:+.0f}]**: {c['decided']}")
    if not lines:
        return ""
    return "\nThe two curves against each other (the paper: CAMP gains 52 points, DP stays " \
           "flat):\n\n" + "\n".join(lines) + "\n"


def scaling_claims_markdown(claims: dict) -> str:
    """The :func:`scaling_claims` result as a table under the data-scaling table."""
    lines = ["| task | method | demos | change on the same seeds (95%) | seeds | verdict |",
             "|---|---|---|---|---|---|"]
    for task, row in claims.items():
        for m, c in row.items():
            lo, hi = c["ci95"]
            (k_b, n_b), (k_a, n_a) = c["success"]
            lines.append(f"| {task} | {m} | {c['from_demos']} -> {c['to_demos']} | "
                         f"{100 * c['difference']:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}] "
                         f"({k_b}/{n_b} -> {k_a}/{n_a}) | {', '.join(str(s) for s in c['seeds'])} "
                         f"| {c['decided']} |")
    if len(lines) == 2:
        return ""
    return ("\n" + "\n".join(lines) + "\n\n(the paper: CAMP rises, 42 -> 94 from 80 to 320 demos; DP "
            "stays within 26-56%)\n")


def scaling_table(summary: dict, methods: list[str]) -> str:
    """Rows: demonstration counts; columns: each method's success [interval] (seeds)."""
    lines = []
    for task, per_method in summary["scaling"].items():
        lines += [f"{task}", "", "| demos | " + " | ".join(methods) + " | paper CAMP |",
                  "|---|" + "---|" * (len(methods) + 1)]
        for n in summary["demo_counts"]:
            cells = []
            for m in methods:
                pt = next((p for p in per_method.get(m, []) if p["n_demos"] == n), None)
                if pt is None:
                    cells.append("-")
                    continue
                lo, hi = pt["ci95"]
                cells.append(f"{100 * pt['success_rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] "
                             f"({len(pt['train_seeds'])} seeds)")
            paper = PAPER_SCALING["camp"].get(n)
            lines.append(f"| {n} | " + " | ".join(cells) + f" | {'-' if paper is None else f'{paper:.0f}'} |")
        lo, hi = PAPER_DP_SCALING_RANGE
        lines += ["", f"(paper: DP between {lo:.0f} and {hi:.0f}% over 80-320 demos)", ""]
    return "\n".join(lines)


def plot_scaling(summary: dict, methods: list[str], path: Path) -> Path:
    """Success against demonstrations per method (intervals as bands), the paper's points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(summary["scaling"])
    fig, axes = plt.subplots(1, max(len(tasks), 1), figsize=(4.6 * max(len(tasks), 1), 3.4),
                             squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for m in methods:
            pts = summary["scaling"][task].get(m, [])
            if not pts:
                continue
            x = [p["n_demos"] for p in pts]
            y = [100 * p["success_rate"] for p in pts]
            ax.plot(x, y, marker="o", label=f"{m} (ours)")
            ax.fill_between(x, [100 * p["ci95"][0] for p in pts],
                            [100 * p["ci95"][1] for p in pts], alpha=0.2)
        px = sorted(PAPER_SCALING["camp"])
        ax.plot(px, [PAPER_SCALING["camp"][k] for k in px], "k*", ms=10, label="paper CAMP")
        ax.axhspan(*PAPER_DP_SCALING_RANGE, color="grey", alpha=0.12, label="paper DP range")
        ax.set_xlabel("demonstrations")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(0, 100)
        ax.set_title(_short_name(task), fontsize=10)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _pool_progress(per_seed: list[dict]) -> dict[str, float]:
    """Means over seeds of the evaluations' progress measures (each seed has as many episodes)."""
    keys = sorted({k for p in per_seed for k in p})
    return {k: float(np.mean([p[k] for p in per_seed if k in p])) for k in keys}


#: progress measures the table shows, with their label and how they print
_PROGRESS_CELLS = (("coverage_max", "max coverage", "{:.2f}"),
                   ("success_coverage_0.9", "coverage > 0.9", "{:.0%}"),
                   ("goals_done_final", "goals", "{:.1f}/3"),
                   ("red_in_buffer_max", "red parked", "{:.0%}"),
                   ("blocks_placed_final", "placed", "{:.1f}/2"),
                   ("tracks_tried_final", "tracks tried", "{:.1f}"),
                   ("near_wall_final", "ends at a wall", "{:.0%}"),
                   # Memory-Manip-Bench
                   ("parked_max", "first cube parked", "{:.0%}"),
                   ("drawers_opened_final", "drawers opened", "{:.1f}/3"),
                   ("covers_lifted_final", "covers lifted", "{:.1f}/3"),
                   ("buttons_probed_final", "buttons probed", "{:.1f}/3"),
                   ("holes_probed_final", "holes probed", "{:.1f}/3"),
                   ("blocks_tried_final", "blocks tried", "{:.1f}/2"),
                   ("door_opening_max", "unlocked door opened", "{:.0%} of the way"),
                   ("locked_tried_final", "locked handles pulled", "{:.1f}/2"),
                   ("locked_rehooks_final", "re-pulls of a locked handle", "{:.2f} an episode"))


def progress_cell(progress: dict[str, float]) -> str:
    """A short text of how far the episodes got (``-`` where the task measures nothing)."""
    parts = [f"{label} {fmt.format(progress[k])}" for k, label, fmt in _PROGRESS_CELLS
             if k in progress]
    return ", ".join(parts) or "-"


def markdown_table(summary: dict, methods: list[str]) -> str:
    """Success rates (ours, with the 95% interval, beside the paper's) as a markdown table, with
    the training seeds each of ours pools (a run may have more seeds done on some tasks)."""
    head = ("| task | " + " | ".join(f"{m} (ours) | {m} (paper)" for m in methods)
            + " | training seeds | " + " | ".join(f"{m} progress" for m in methods) + " |")
    sep = "|---|" + "---|---|" * len(methods) + "---|" + "---|" * len(methods)
    lines = [head, sep]
    for task, row in summary["tasks"].items():
        seeds = {m: ", ".join(str(s) for s in row[m].get("train_seeds", [])) for m in methods
                 if m in row}
        seed_cell = (next(iter(seeds.values())) if len(set(seeds.values())) == 1
                     else "; ".join(f"{m}: {s}" for m, s in seeds.items())) or "-"
        cells = []
        for m in methods:
            r = row.get(m)
            if r is None:  # not run yet: the paper's number still belongs beside it
                cells += ["-", _paper_cell(task, m)]
                continue
            lo, hi = r["ci95"]
            cells.append(f"{100 * r['success_rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]")
            cells.append("-" if r["paper"] is None else f"{r['paper']:.0f}")
        prog = [progress_cell(row[m].get("progress", {})) if m in row else "-" for m in methods]
        lines.append(f"| {task} | " + " | ".join(cells) + f" | {seed_cell} | "
                     + " | ".join(prog) + " |")
    return "\n".join(lines) + "\n"


def plot_summary(summary: dict, methods: list[str], path: Path) -> Path:
    """Grouped bars per task: our success rate per method (with its interval), paper as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(summary["tasks"])
    x = np.arange(len(tasks))
    width = 0.8 / max(len(methods), 1)
    # wide enough for every method's bar when there are few tasks (the ablation table: 8 on 1)
    fig, ax = plt.subplots(figsize=(max(1.8 * len(tasks), 0.6 * len(methods)) + 2, 3.6))
    for i, m in enumerate(methods):
        rates = [summary["tasks"][t].get(m, {}).get("success_rate", np.nan) * 100 for t in tasks]
        cis = [summary["tasks"][t].get(m, {}).get("ci95", [np.nan, np.nan]) for t in tasks]
        err = np.array([[r - 100 * c[0], 100 * c[1] - r] for r, c in zip(rates, cis)]).T
        err = np.clip(err, 0.0, None)  # intervals read from older files may miss by rounding
        pos = x + (i - (len(methods) - 1) / 2) * width
        ax.bar(pos, rates, width, yerr=list(map(list, err)), capsize=3, label=f"{m} (ours)")
        paper = [PAPER_RESULTS.get(t, {}).get(m, np.nan) for t in tasks]
        ax.scatter(pos, paper, marker="_", s=300, color="k", zorder=3,
                   label="paper" if i == 0 else None)
    ax.set_xticks(x, [_short_name(t) for t in tasks])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    # at most 4 entries a row above the axes; the saved box grows to hold them (never cut)
    ax.legend(fontsize=8, ncols=min(len(methods) + 1, 4), loc="lower center",
              bbox_to_anchor=(0.5, 1.0), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


#: the head's training loss in a run's metrics.jsonl, per method kind, and its legend suffix
_HEAD_LOSSES = (("train/loss_dp", ""), ("train/loss_l1", " (L1)"))


def plot_training_curves(out: Path, path: Path) -> Path | None:
    """One panel per task: the head's training loss (diffusion; ACT's L1) over training, for
    every run in ``out/runs`` (a curve still falling at the end says the budget is short)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs: dict[str, list[tuple[str, list[dict]]]] = {}
    for metrics in sorted((out / "runs").glob("*/metrics.jsonl")):
        task, _, rest = metrics.parent.name.partition("__")
        rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
        runs.setdefault(task, []).append((rest, rows))
    if not runs:
        return None
    fig, axes = plt.subplots(1, len(runs), figsize=(4 * len(runs), 3.2), squeeze=False)
    for ax, (task, items) in zip(axes[0], runs.items()):
        for label, rows in items:
            for key, suffix in _HEAD_LOSSES:
                head = [(r["step"], r[key]) for r in rows if key in r]
                if head:
                    ax.plot(*zip(*head), label=label + suffix, lw=1)
                    break
        ax.set_yscale("log")
        ax.set_xlabel("head step")
        ax.set_ylabel("head loss")
        ax.set_title(_short_name(task), fontsize=10)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
