"""The estimator contract: params, fit/predict, streaming == training, resets, save/load, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import camp
from camp import CAMP, DiffusionPolicy, NotFittedError
from camp.data import DatasetWriter
from camp.synthetic import cue_dataset, cue_observations

FAST = dict(preset="smoke", verbose=False, pretrain_steps=30, warmup_steps=20, finetune_steps=20)


@pytest.fixture(scope="module")
def data():
    return cue_dataset(12, 16, seed=0)


@pytest.fixture(scope="module")
def fitted(data):
    torch.set_num_threads(1)
    return CAMP(seed=0, **FAST).fit(data)


def test_params_protocol():
    est = CAMP(preset="smoke", seed=3, recon_target="dft", vq=False)
    p = est.get_params()
    assert p["seed"] == 3 and p["recon_target"] == "dft" and p["vq"] is False
    assert p["hidden_dim"] is None  # None = the preset's value
    clone = CAMP(**p)
    assert clone.get_params() == p
    assert est.set_params(seed=5) is est and est.seed == 5
    with pytest.raises(ValueError, match="no parameter"):
        est.set_params(hiden_dim=3)
    assert set(DiffusionPolicy().get_params()) == set(p)
    assert not hasattr(est, "model_")  # __init__ does no work


def test_bad_hyperparameters_fail_in_fit(data):
    with pytest.raises(ValueError, match="schedule"):
        CAMP(schedule="sometimes", **FAST).fit(data)
    with pytest.raises(ValueError, match="recon_target"):
        CAMP(recon_target="wavelet", **FAST).fit(data)
    with pytest.raises(ValueError, match="preset"):
        CAMP(preset="huge").fit(data)


def test_predict_before_fit():
    with pytest.raises(NotFittedError, match="fit"):
        CAMP().predict({"state": np.zeros(2)})
    assert issubclass(NotFittedError, ValueError) and issubclass(NotFittedError, AttributeError)
    with pytest.raises(NotFittedError):
        CAMP().as_policy()


def test_wrong_observation_shape(fitted):
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        fitted.predict({"state": np.zeros(3)})
    with pytest.raises(ValueError, match="lacks parts"):
        fitted.predict({"pixels": np.zeros((4, 4, 3), np.uint8)})


def test_fitted_attributes(fitted):
    assert fitted.spec_["target_dims"] == [0]  # only x varies; the memory ignores the constant dim
    assert fitted.spec_["window"] == 16
    assert fitted.config_["schedule"] == "staged"
    stages = {r["stage"] for r in fitted.history_["metrics"]}
    assert {"pretrain", "train", "summary"} <= stages
    summ = fitted.history_["summary"]
    assert "rec_loss_before_finetune" in summ and "rec_loss_after_training" in summ


def test_actions_are_raw_and_batched_predict_works(fitted, data):
    a, state = fitted.predict({"state": data[0].obs["state"][0]})
    assert a.shape == (2,) and a.dtype == np.float32
    obs = np.stack([cue_observations(1)[0], cue_observations(-1)[0], cue_observations(1)[0]])
    acts, state = fitted.predict({"state": obs})
    assert acts.shape == (3, 2)
    assert state["h"].shape[0] == 3
    # array observation for a single-part policy
    a2, _ = fitted.predict(cue_observations(1)[0])
    np.testing.assert_allclose(a2, acts[0], atol=1e-5)


def _rollout(est, obs_seq, rows=None, deterministic=True):
    state, out, hs = None, [], []
    for t in range(len(obs_seq)):
        a, state = est.predict({"state": obs_seq[t]}, state, deterministic=deterministic)
        out.append(a)
        hs.append(state["h"].copy())
    return np.stack(out), hs


def test_streaming_equals_training_forward(fitted):
    obs = cue_observations(1)[:16]
    actions, hs = _rollout(fitted, obs)
    net, norm = fitted.model_, fitted.normalizer_
    with torch.no_grad():
        low = torch.as_tensor(norm.normalize("state", obs))
        enc = net.encode(low, {})
        x = net.memory_input(enc, torch.as_tensor(norm.normalize("action", actions)))
        full = net.memory(x[None])[0]  # (T, d_h), the training path
        _, _, codes_full = net.memory_code(full)
        h_stream = torch.as_tensor(np.stack([h[0, -1] for h in hs]))  # top layer per step
        _, _, codes_stream = net.memory_code(h_stream)
    torch.testing.assert_close(h_stream, full, atol=1e-5, rtol=1e-4)
    assert torch.equal(codes_stream, codes_full)


def test_dp_streams_its_observation_history_and_action_queue(data):
    """DP's predict, step by step, is the network run on the training's windows: the previous
    step's features beside this one's (the first observation repeated at t = 0), a new chunk
    every ``n_action_steps`` steps from that step's pinned noise, its actions executed in order."""
    k = 3  # fewer than the horizon (4), so that the queue's order and refill both matter
    dp = DiffusionPolicy(seed=0, n_action_steps=k, **FAST).fit(data)
    assert dp.config_["n_obs_steps"] == 2
    obs = cue_observations(1)[:10]
    streamed, state = [], None
    for o in obs:
        a, state = dp.predict({"state": o}, state, deterministic=True)
        streamed.append(a)
    net, norm = dp.model_, dp.normalizer_
    expected = []
    with torch.no_grad():
        feats = net.obs_features(net.encode(torch.as_tensor(norm.normalize("state", obs)), {}))
        for t0 in range(0, len(obs), k):
            cond = net.condition(feats[[max(t0 - 1, 0), t0]][None], None)
            noise = dp._noise(np.zeros(1, np.int64), np.array([t0]), np.zeros(1, np.int64), True)
            chunk = net.head.sample(cond, noise, dp._head_forward())
            expected.extend(norm.unnormalize("action", chunk).numpy()[0, :k])
    np.testing.assert_allclose(np.stack(streamed), np.stack(expected[: len(obs)]), atol=1e-5)


def test_rows_do_not_leak_and_episode_start_resets(fitted):
    pos, neg = cue_observations(1)[:16], cue_observations(-1)[:16]
    a_pos, _ = _rollout(fitted, pos)
    a_neg, _ = _rollout(fitted, neg)
    state, both = None, []
    for t in range(16):
        a, state = fitted.predict({"state": np.stack([pos[t], neg[t]])}, state)
        both.append(a)
    both = np.stack(both)
    np.testing.assert_allclose(both[:, 0], a_pos, atol=1e-5)
    np.testing.assert_allclose(both[:, 1], a_neg, atol=1e-5)
    # restart row 0 with the negative episode mid-way; row 1 carries on undisturbed
    state, out = None, []
    for t in range(16):
        o = np.stack([pos[t], neg[t]])
        a, state = fitted.predict({"state": o}, state)
    restarted = []
    for t in range(16):
        start = np.array([t == 0, False])
        o = np.stack([neg[t], neg[t]])
        a, state = fitted.predict({"state": o}, state, episode_start=start)
        restarted.append(a[0])
    np.testing.assert_allclose(np.stack(restarted), a_neg, atol=1e-5)
    # the stateful wrapper: reset() means a fresh episode
    pol = fitted.as_policy()
    first = np.stack([pol.act({"state": o}) for o in pos])
    pol.reset()
    second = np.stack([pol.act({"state": o}) for o in pos])
    np.testing.assert_array_equal(first, second)
    np.testing.assert_allclose(first, a_pos, atol=1e-6)


def test_episode_start_takes_any_array_of_flags(fitted):
    """``episode_start`` as a vector env gives it -- a list of 0/1, a column of bools, one flag
    for every row -- resets exactly the flagged rows; a state of another batch is refused."""
    obs = np.stack([cue_observations(1)[0], cue_observations(-1)[0]])
    _, state = fitted.predict({"state": obs})
    _, state = fitted.predict({"state": obs}, state)
    assert state["t"].tolist() == [2, 2]
    for flags, t in (([0, 1], [3, 1]), (np.array([[True], [False]]), [1, 3]), (True, [1, 1]),
                     (None, [3, 3])):
        _, after = fitted.predict({"state": obs}, state, episode_start=flags)
        assert after["t"].tolist() == t, flags
        for i in [i for i, t_ in enumerate(t) if t_ == 1]:  # a reset row's memory starts again: the same as a fresh row's
            _, one = fitted.predict({"state": obs[i:i + 1]})
            np.testing.assert_allclose(after["h"][i], one["h"][0], atol=1e-6)
    for k in ("t", "queue_len", "noise_key"):  # a float key would round seeds above 2**53
        assert state[k].dtype == np.int64, k
    with pytest.raises(ValueError, match="state holds 2 rows, the observation 1"):
        fitted.predict({"state": obs[0]}, state)


def test_noise_key_tells_episodes_apart(fitted):
    """Deterministic noise is keyed by the episode: the same seed replays, another key draws
    other chunks (else every evaluation episode would make the same multimodal choice)."""
    obs = cue_observations(1)[:8]
    pol = fitted.as_policy()
    runs = {}
    for key in (11, 11, 12):
        pol.reset(seed=key)
        runs.setdefault(key, []).append(np.stack([pol.act({"state": o}) for o in obs]))
    np.testing.assert_array_equal(runs[11][0], runs[11][1])
    assert not np.allclose(runs[11][0], runs[12][0])
    # the key survives an episode start in predict
    state = fitted.initial_state(1)
    state["noise_key"][:] = 12
    a, state = fitted.predict({"state": obs[:1]}, state, episode_start=np.ones(1, bool))
    assert state["noise_key"][0] == 12
    np.testing.assert_allclose(a[0], runs[12][0][0], atol=1e-6)


def test_a_rollout_policy_threads_its_state_through_predict(fitted, data):
    """``RolloutPolicy`` is ``predict`` with the returned state passed back, its noise keyed by
    the episode's seed: over an episode its actions equal that loop's. (A wrapper that started
    a fresh state at every step would forget the memory and replay the first chunk.)"""
    obs = data[0].obs["state"][:12]
    pol = fitted.as_policy()
    for seed in (None, 5):
        pol.reset(seed=seed)
        got = np.stack([pol.act({"state": o}) for o in obs])
        state = None
        if seed is not None:
            state = fitted.initial_state(1)
            state["noise_key"][:] = seed
        want = []
        for o in obs:
            a, state = fitted.predict({"state": o}, state)
            want.append(a)
        np.testing.assert_array_equal(got, np.stack(want))
        assert pol.state["t"][0] == len(obs) and pol.state["noise_key"][0] == (seed or 0)


def test_observe_takes_the_envs_float64_actions(fitted, data):
    """Envs act in float64 (Memory-T's experts do) and datasets store float32: ``observe`` takes
    either and teacher-forces the memory with the float32 value, as training saw it."""
    ep = data[0]
    rng = np.random.default_rng(0)
    raw = ep.actions[:10].astype(np.float64) + rng.uniform(-1e-3, 1e-3, ep.actions[:10].shape)
    states = []
    for actions in (raw, raw.astype(np.float32)):
        state = None
        for t in range(len(actions)):
            state = fitted.observe({"state": ep.obs["state"][t]}, actions[t], state)
        states.append(state)
    for k in states[0]:
        np.testing.assert_array_equal(states[0][k], states[1][k])


def test_a_stochastic_rollout_policy_samples(fitted):
    """``as_policy(deterministic=False)`` samples: the same episode seed does not replay the same
    chunk (the deterministic policy's does, see test_noise_key_tells_episodes_apart)."""
    obs = cue_observations(1)[0]
    pol = fitted.as_policy(deterministic=False)
    acts = []
    for _ in range(2):
        pol.reset(seed=3)
        acts.append(pol.act({"state": obs}))
    assert not np.allclose(acts[0], acts[1])
    assert fitted.initial_state()["t"].shape == (1,)  # one row unless asked for more


def test_observe_teacher_forces_the_memory(fitted, data):
    """``observe`` advances the memory with the executed action (not the policy's own), exactly
    as the training forward sees a demonstration, and the next ``predict`` plans afresh."""
    ep = data[0]
    obs, acts = ep.obs["state"][:10], ep.actions[:10]
    state, hs = None, []
    for t in range(len(obs)):
        state = fitted.observe({"state": obs[t]}, acts[t], state)
        hs.append(state["h"][0, -1].copy())
        assert state["queue_len"][0] == 0
    net, norm = fitted.model_, fitted.normalizer_
    with torch.no_grad():
        enc = net.encode(torch.as_tensor(norm.normalize("state", obs)), {})
        x = net.memory_input(enc, torch.as_tensor(norm.normalize("action", acts)))
        full = net.memory(x[None])[0]
    torch.testing.assert_close(torch.as_tensor(np.stack(hs)), full, atol=1e-5, rtol=1e-4)
    # the policy drives on from the observed prefix; the wrapper does the same
    a, after = fitted.predict({"state": ep.obs["state"][10]}, state)
    assert after["queue_len"][0] == fitted.config_["n_action_steps"] - 1
    pol = fitted.as_policy()
    for t in range(len(obs)):
        pol.observe({"state": obs[t]}, acts[t])
    np.testing.assert_allclose(pol.act({"state": ep.obs["state"][10]}), a, atol=1e-6)
    # a memory fed other actions holds something else
    other = None
    for t in range(len(obs)):
        other = fitted.observe({"state": obs[t]}, -acts[t], other)
    assert not np.allclose(other["h"], state["h"])
    with pytest.raises(ValueError, match="acts with 2"):
        fitted.observe({"state": obs[0]}, np.zeros(3))


def test_stochastic_predict_differs(fitted):
    obs = cue_observations(1)[0]
    a1, _ = fitted.predict({"state": obs}, deterministic=False)
    a2, _ = fitted.predict({"state": obs}, deterministic=False)
    assert not np.array_equal(a1, a2)


def test_save_load_round_trip(fitted, tmp_path):
    path = fitted.save(tmp_path / "model")
    for name in ("config.json", "model.safetensors", "model_raw.safetensors", "normalizer.json",
                 "meta.json"):
        assert (path / name).exists()
    meta = json.loads((path / "meta.json").read_text())
    assert meta["format_version"] == camp.base.FORMAT_VERSION
    assert meta["camp"] == camp.__version__
    loaded = CAMP.load(path)
    assert type(loaded) is CAMP and loaded.get_params() == fitted.get_params()
    obs = cue_observations(-1)[:16]
    np.testing.assert_array_equal(_rollout(loaded, obs)[0], _rollout(fitted, obs)[0])
    # a checkpoint of another format version is refused, naming both versions
    meta["format_version"] = 99
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format version 99.*version 1"):
        CAMP.load(path)
    with pytest.raises(FileNotFoundError, match="not a saved policy"):
        CAMP.load(tmp_path / "nothing")


def test_dp_round_trip_and_fit_from_file(data, tmp_path):
    h5 = tmp_path / "cue.h5"
    with DatasetWriter(h5, "Synthetic/Cue-v0", max_episode_steps=16) as w:
        for i, ep in enumerate(data.episodes):
            w.add_episode({"state": ep.obs["state"]}, ep.actions, seed=i,
                          success=np.ones(len(ep.actions), bool))
    dp = DiffusionPolicy(seed=1, **FAST).fit(str(h5), run_dir=tmp_path / "run")
    assert dp.spec_["env_id"] == "Synthetic/Cue-v0"
    assert dp.model_.memory is None and dp.config_["n_obs_steps"] == 2
    loaded = camp.base.load(tmp_path / "run" / "checkpoint")
    assert type(loaded) is DiffusionPolicy
    obs = cue_observations(1)[:16]
    np.testing.assert_array_equal(_dp_rollout(loaded, obs), _dp_rollout(dp, obs))


def _dp_rollout(est, obs):
    pol = est.as_policy()
    return np.stack([pol.act({"state": o}) for o in obs])


def test_run_folder_metrics(data, tmp_path):
    est = CAMP(seed=0, **{**FAST, "log_every": 5}).fit(data, run_dir=tmp_path / "run")
    lines = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    keys = set().union(*lines)
    for k in ("pretrain/loss_rec", "pretrain/loss_cons", "train/loss_dp", "train/loss_vq",
              "train/perplexity", "train/codebook_usage", "summary/rec_loss_before_finetune",
              "summary/rec_loss_after_training"):
        assert k in keys, k
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["config"]["hidden_dim"] == 32 and cfg["method"] == "camp"
    assert cfg["spec"] == json.loads(json.dumps(est.spec_))  # the data it was fitted on
    summary = [r for r in lines if r["stage"] == "summary"][-1]
    assert est.history_["summary"] == {k.removeprefix("summary/"): v for k, v in summary.items()
                                       if k.startswith("summary/")}
    assert (tmp_path / "run" / "checkpoint" / "model.safetensors").exists()
    assert est.run_dir_ == tmp_path / "run"
    # the memory learns: reconstruction falls during pretraining
    rec = [r["pretrain/loss_rec"] for r in lines if "pretrain/loss_rec" in r]
    assert rec[-1] < rec[0]


@pytest.mark.parametrize("verbose", [False, True])
def test_verbose_shows_training_progress_and_quiet_shows_none(data, capfd, verbose):
    """verbose: the training bars and the memory's reconstruction losses; quiet: nothing."""
    est = CAMP(seed=0, **{**FAST, "verbose": verbose, "pretrain_steps": 5, "warmup_steps": 5,
                          "finetune_steps": 5}).fit(data)
    out, err = capfd.readouterr()
    if verbose:
        assert "train head" in err and "pretrain memory" in err, err[-500:]
        after = est.history_["summary"]["rec_loss_after_training"]
        assert "[camp] reconstruction loss before finetuning: " in out
        mean = est.history_["summary"]["rec_loss_mean_past"]
        assert out.strip().endswith(f"after: {after:.4f} (predicting the mean past: {mean:.4f})"), out
    else:
        assert out == "" and err == ""


def test_same_seed_same_model_other_seed_other_model(data):
    a = CAMP(seed=0, **FAST).fit(data)
    b = CAMP(seed=0, **FAST).fit(data)
    c = CAMP(seed=1, **FAST).fit(data)
    for k, v in a.model_.state_dict().items():
        assert torch.equal(v, b.model_.state_dict()[k]), k
    assert any(not torch.equal(v, c.model_.state_dict()[k])
               for k, v in a.model_.state_dict().items() if v.is_floating_point())


def _lstm(state):
    return {k: v.clone() for k, v in state.items() if k.startswith("memory.lstm.")}


@pytest.mark.parametrize("schedule", ["staged", "joint", "freeze", "finetune"])
def test_schedules(data, schedule):
    """Each schedule's stages, step by step (``log_every=1``): pretraining except for `joint`;
    the memory frozen for the warm-up's steps (`staged`), all steps (`freeze`) or none; its
    learning rate ``alpha * lr`` except for `joint` (``lr``: the memory learns with the head)."""
    est = CAMP(seed=0, schedule=schedule, alpha=0.25, log_every=1, **FAST)
    est.fit(data)
    rows = est.history_["metrics"]
    stages = [r["stage"] for r in rows]
    assert stages.count("pretrain") == (0 if schedule == "joint" else 30 + 1)  # + dataset loss
    frozen = [r["train/frozen"] for r in rows if "train/frozen" in r]
    assert frozen == {"staged": [1.0] * 20 + [0.0] * 20, "freeze": [1.0] * 40,
                      "joint": [0.0] * 40, "finetune": [0.0] * 40}[schedule]
    head = [r for r in rows if "train/lr" in r]
    assert len(head) == 40
    scale = 1.0 if schedule == "joint" else 0.25
    for r in head:
        assert r["train/lr_memory"] == pytest.approx(scale * r["train/lr"], rel=1e-6)
    summary = next(r for r in rows if r["stage"] == "summary")
    assert ("summary/rec_loss_before_finetune" in summary) == (schedule != "joint")
    assert ("summary/pretrain_final_loss_rec" in summary) == (schedule != "joint")
    assert "summary/rec_loss_after_training" in summary


def test_no_pretraining_steps_no_pretraining(data):
    """``pretrain_steps=0`` skips the pretraining stage (nothing logged, no pretrained loss);
    one step runs one."""
    for n in (0, 1):
        est = CAMP(seed=0, **{**FAST, "pretrain_steps": n, "log_every": 1}).fit(data)
        rows = est.history_["metrics"]
        assert sum(r["stage"] == "pretrain" and "pretrain/loss_rec" in r for r in rows) == n
        summary = next(r for r in rows if r["stage"] == "summary")
        assert ("summary/pretrain_final_loss_rec" in summary) == (n > 0)


def test_a_memory_that_learned_nothing_is_flagged_and_one_that_learned_is_not(data):
    """One pretraining step leaves L_rec at the mean past's: the fit warns and names the fix;
    200 steps learn the cue task's past (far below the mean's) and stay quiet."""
    import warnings

    short = {**FAST, "warmup_steps": 5, "finetune_steps": 0}
    with pytest.warns(RuntimeWarning, match="not learned to reconstruct.*pretrain_steps=2"):
        est = CAMP(seed=0, **{**short, "pretrain_steps": 1}).fit(data)
    summary = est.history_["summary"]
    assert summary["pretrain_final_loss_rec"] >= 0.9 * summary["rec_loss_mean_past"] > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        est = CAMP(seed=0, **{**short, "pretrain_steps": 200}).fit(data)
    summary = est.history_["summary"]
    assert summary["pretrain_final_loss_rec"] < 0.5 * summary["rec_loss_mean_past"]


def test_freeze_keeps_the_pretrained_lstm_and_staged_changes_it(data):
    """Pretraining is deterministic for a seed, so the pretrained LSTM of two fits is the same;
    `freeze` must end with exactly that LSTM and `staged` must move it."""
    short = {**FAST, "warmup_steps": 1, "finetune_steps": 0}
    pre = _lstm(CAMP(seed=0, schedule="freeze", **short).fit(data).raw_state_)
    frz = _lstm(CAMP(seed=0, schedule="freeze", **FAST).fit(data).raw_state_)
    stg = _lstm(CAMP(seed=0, schedule="staged", **FAST).fit(data).raw_state_)
    for k in pre:
        assert torch.equal(pre[k], frz[k]), k
    assert any(not torch.equal(pre[k], stg[k]) for k in pre)


def test_memoryless_camp_is_the_diffusion_policy(data):
    """``CAMP(use_memory=False)`` is the paper's memoryless baseline: with DP's observation
    horizon it trains the same weights as ``DiffusionPolicy`` and acts the same."""
    a = CAMP(seed=0, use_memory=False, **FAST).fit(data)
    b = DiffusionPolicy(seed=0, n_obs_steps=1, **FAST).fit(data)
    assert a.model_.memory is None and b.initial_state()["t"].shape == (1,)
    sa, sb = a.model_.state_dict(), b.model_.state_dict()
    assert set(sb) <= set(sa)
    for k, v in sb.items():
        assert torch.equal(sa[k], v), k
    acts = []
    for est in (a, b):
        pol = est.as_policy()
        pol.reset(seed=4)
        acts.append(np.stack([pol.act({"state": o}) for o in cue_observations(1)[:6]]))
    np.testing.assert_array_equal(acts[0], acts[1])
    assert a.history_["metrics"][-1]["step"] == 40 and "pretrain" not in {
        r["stage"] for r in a.history_["metrics"]}


@pytest.mark.parametrize("over", [{"recon_target": "dft"}, {"recon_target": "raw"},
                                  {"vq": False}, {"lowdim_encoder": "mlp"}])
def test_variants_fit_and_predict(data, over):
    est = CAMP(seed=0, **FAST, **over).fit(data)
    a, _ = est.predict({"state": cue_observations(1)[0]})
    assert a.shape == (2,) and np.all(np.isfinite(a))
    if over.get("vq") is False:
        assert est.model_.vq is None


def test_code_norm_scales_the_code_and_old_checkpoints_load(data, tmp_path):
    """``code_norm`` puts the memory code at unit scale per row; a checkpoint saved before the
    switch existed (no ``code_norm`` in its config) loads as the un-normalised network."""
    est = CAMP(seed=0, code_norm=True, **FAST).fit(data)
    with torch.no_grad():
        code, _, _ = est.model_.memory_code(torch.randn(5, est.config_["hidden_dim"]) * 0.05)
    assert isinstance(est.model_.code[-1], torch.nn.LayerNorm)
    torch.testing.assert_close(code.std(dim=1, unbiased=False), torch.ones(5), atol=0.1, rtol=0)
    plain = CAMP(seed=0, **FAST).fit(data)
    path = plain.save(tmp_path / "old")
    cfg = json.loads((path / "config.json").read_text())
    del cfg["config"]["code_norm"], cfg["params"]["code_norm"]
    (path / "config.json").write_text(json.dumps(cfg))
    old = CAMP.load(path)
    assert not isinstance(old.model_.code[-1], torch.nn.LayerNorm)
    obs = cue_observations(1)[:8]
    np.testing.assert_array_equal(_rollout(old, obs)[0], _rollout(plain, obs)[0])


def test_the_memory_code_conditions_the_head(fitted):
    """Same observation, step and noise, two memory states with different codes: the planned
    actions differ (the head listens to the memory), and the same state replans the same."""
    obs = {"state": cue_observations(1)[8]}
    rng = np.random.default_rng(0)
    runs = []
    for _ in range(20):
        state = fitted.initial_state(1)
        state["t"][:] = 8
        for k in ("h", "c", "pending"):
            state[k][:] = rng.normal(0.0, 1.0, state[k].shape)
        action, after = fitted.predict(obs, state)
        with torch.no_grad():
            _, _, code = fitted.model_.memory_code(torch.as_tensor(after["h"][:, -1]))
        runs.append((int(code[0]), action, state))
        if len({c for c, _, _ in runs}) >= 2:
            break
    (code_a, act_a, state_a), (code_b, act_b, _) = runs[0], next(r for r in runs if r[0] != runs[0][0])
    assert code_a != code_b
    assert not np.allclose(act_a, act_b, atol=1e-4)
    np.testing.assert_array_equal(fitted.predict(obs, state_a)[0], act_a)


def test_the_deterministic_noise_is_pinned():
    """A deterministic policy's initial diffusion noise is seeded from (model seed, step,
    episode key, candidate) by ``_seed_for``: every committed success rate of a sampling policy
    is reproducible only while that derivation stays as it is, so its values are pinned here.
    Key 0 and candidate 0 add nothing to the entropy (what checkpoints from before the episode
    key saw), the model seed counts modulo 2**32, and the result fits a torch seed."""
    from camp.policies.dp.policy import _seed_for

    pinned = {(0, 0, 0, 0): 6569863346532939776, (0, 1, 0, 0): 5836529245451711488,
              (1, 0, 0, 0): 7434755675892715520, (2 ** 32 + 5, 3, 0, 0): 8065153966420768768,
              (5, 3, 0, 0): 8065153966420768768, (0, 0, 7, 0): 7085766310014909440,
              (0, 0, 0, 1): 7591503575448616960, (3, 5, 1000016, 2): 668497821484577536,
              (0, 7, -1, 0): 8880126620114271232}
    for args, value in pinned.items():
        assert _seed_for(*args) == value, args
    assert _seed_for(0, 0) == int(np.random.SeedSequence([0, 0]).generate_state(1, np.uint64)[0]
                                  % (2 ** 63 - 1))


def test_sampling_noise_is_the_policys_own(fitted, tmp_path):
    """The initial noise of step ``t`` of episode ``key`` is ``randn`` seeded by
    ``_seed_for(seed, t, key)`` (deterministic), or drawn from the policy's own generator
    (stochastic, seeded by its seed at load): torch's global RNG, which other code draws from,
    changes neither."""
    from camp.policies.dp.policy import _seed_for

    shape = (fitted.model_.head.horizon, fitted.spec_["action_dim"])
    noise = fitted._noise(np.arange(2), np.array([3, 5]), np.array([7, 0]), True)
    for r, (t, key) in enumerate(((3, 7), (5, 0))):
        want = torch.randn(shape, generator=torch.Generator().manual_seed(
            _seed_for(fitted.seed, t, key)))
        torch.testing.assert_close(noise[r], want, atol=0, rtol=0)
    path = fitted.save(tmp_path / "p")
    obs = cue_observations(1)[0]
    draws = []
    for global_seed in (0, 1):
        loaded = CAMP.load(path)
        torch.manual_seed(global_seed)
        draws.append(loaded.predict({"state": obs}, deterministic=False)[0])
    np.testing.assert_array_equal(draws[0], draws[1])


def _head_codes(monkeypatch, est, data):
    """Fit ``est`` and return the memory codes its head training steps were conditioned on."""
    from camp.policies.camp.training import MemoryTrainer

    codes, real = [], MemoryTrainer._batch

    def recording(self, step, frozen_steps):
        batch = real(self, step, frozen_steps)
        codes.append(batch.context.detach().clone())
        return batch

    monkeypatch.setattr(MemoryTrainer, "_batch", recording)
    est.fit(data)
    return torch.cat(codes)


def test_code_dropout_zeroes_that_share_of_the_head_codes(data, monkeypatch, fitted):
    """``code_dropout=p`` trains the head on a zero code for about a share ``p`` of its samples;
    0 (the default) zeroes none and trains the very same weights as before the switch existed."""
    dropped = _head_codes(monkeypatch, CAMP(seed=0, code_dropout=0.5, **FAST), data)
    share = float((dropped.abs().sum(1) == 0).float().mean())
    assert 0.35 < share < 0.65, share
    plain = CAMP(seed=0, code_dropout=0.0, **FAST)
    kept = _head_codes(monkeypatch, plain, data)
    assert bool((kept.abs().sum(1) > 0).all())
    for name, value in fitted.model_.state_dict().items():
        torch.testing.assert_close(plain.model_.state_dict()[name], value, rtol=0, atol=0)
    with pytest.raises(ValueError, match="code_dropout"):
        CAMP(code_dropout=1.0, **FAST).fit(data)


def test_rec_weight_keeps_the_reconstruction_loss_while_the_memory_trains(data):
    """``rec_weight > 0`` trains the readout and logs ``L_rec`` in the steps where the memory
    trains (none while it is frozen) and holds the memory closer to its pretraining task than
    the paper's finetuning; 0 keeps the readout as pretraining left it."""
    cfg = dict(FAST, warmup_steps=10, finetune_steps=60, log_every=10)
    plain = CAMP(seed=0, **cfg).fit(data)
    kept = CAMP(seed=0, rec_weight=1.0, **cfg).fit(data)
    rows = [r for r in kept.history_["metrics"] if "train/loss_dp" in r]
    assert all(("train/loss_rec" in r) == (r["train/frozen"] == 0.0) for r in rows)
    assert not any("train/loss_rec" in r for r in plain.history_["metrics"])
    ids = {id(p) for p in kept.model_.readout_parameters()}
    readout = [n for n, p in kept.model_.named_parameters() if id(p) in ids]
    assert readout
    assert any(not torch.equal(kept.model_.state_dict()[n], plain.model_.state_dict()[n])
               for n in readout), "the readout did not train"
    rec = [e.history_["summary"]["rec_loss_after_training"] for e in (plain, kept)]
    assert rec[1] < rec[0], rec
    with pytest.raises(ValueError, match="rec_weight"):
        CAMP(rec_weight=-1.0, **FAST).fit(data)
