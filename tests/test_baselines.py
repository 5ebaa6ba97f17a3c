"""The baselines ACT, PTP and history-conditioned DP: fit, streaming == training path, save/load,
the cue POMDP, and the bench and CLI taking them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

import camp
from camp.data.flat import build_flat_data
from camp.policies import make_policy
from camp.synthetic import cue_dataset, cue_image_dataset, cue_observations, cue_success_rate

FAST = {"ptp": dict(warmup_steps=30, finetune_steps=30),
        "ptp-input": dict(warmup_steps=30, finetune_steps=30, past_action_input=True,
                          verify_samples=3),
        "dp-history": dict(warmup_steps=30, finetune_steps=30),
        "act": dict(steps=60),
        "act-ensemble": dict(steps=60, temporal_ensemble_coeff=0.01, n_action_steps=1)}
LOSS = {"ptp": "train/loss_dp", "dp-history": "train/loss_dp", "act": "train/loss_l1"}


def _make(name: str, **kw) -> camp.base.BasePolicy:
    method = name.split("-input")[0].split("-ensemble")[0]
    return make_policy(method, preset="smoke", seed=0, verbose=False, **{**FAST[name], **kw})


@pytest.fixture(scope="module")
def data():
    return cue_dataset(12, 16, seed=0)


@pytest.fixture(scope="module")
def fitted(data):
    """One fit of each configuration in :data:`FAST` (one thread: the numbers do not depend on
    the machine's load)."""
    torch.set_num_threads(1)
    models = {}
    for name in FAST:
        models[name] = _make(name).fit(data)
    return models


def _flat(est, episodes):
    cfg, spec = est.config_, est.spec_
    return build_flat_data(episodes, spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                           est.normalizer_, cfg["horizon"], cfg["n_obs_steps"], est.model_)


def _training_path_first_actions(est, ep) -> np.ndarray:
    """What the policy plans at each step of ``ep``, computed from the training tensors (the
    flat data's histories and chunks), with the inference noise of that step."""
    net, cfg = est.model_, est.config_
    data = _flat(est, [ep])
    out = []
    with torch.no_grad():
        for t in range(ep.length):
            pos = torch.tensor([t])
            images = {k: data.images[k][pos] for k in data.images}
            if isinstance(est, camp.ACT):
                z = torch.zeros(1, net.latent_dim)
                first = net(data.lowdim[pos], images, z)[:, 0]
            else:
                hist = data.history[pos]
                flat = hist.reshape(-1)
                enc = net.encode(data.lowdim[flat], {k: v[flat] for k, v in data.images.items()})
                feats = net.obs_features(enc).unflatten(0, hist.shape)
                context, past = None, getattr(net, "past_steps", 0)
                if isinstance(est, camp.PTP) and cfg["past_action_input"]:
                    context = net.past_context(data.actions[hist[:, :-1]],
                                               net.past_valid(pos))
                noise = est._noise(np.zeros(1, int), np.array([t]), np.zeros(1, int), True)
                first = net.head.sample(net.condition(feats, context), noise)[:, past]
            out.append(est.normalizer_.unnormalize("action", first)[0].numpy())
    return np.stack(out)


@pytest.mark.parametrize("name", ["ptp", "dp-history", "act"])
def test_fits_and_its_loss_falls(fitted, name):
    est = fitted[name]
    losses = [r[LOSS[name]] for r in est.history_["metrics"] if LOSS[name] in r]
    assert losses[-1] < losses[0], losses
    a, state = est.predict({"state": cue_observations(1)[0]})
    assert a.shape == (2,) and np.all(np.isfinite(a))
    acts, _ = est.predict({"state": np.stack([cue_observations(1)[0], cue_observations(-1)[0]])})
    assert acts.shape == (2, 2)


def test_a_checkpoint_names_its_variant(fitted, tmp_path):
    """``config.json`` says ``dp-history``, not the class's ``dp`` (the shipped folders are
    named by it); a plain DP and the ablations keep their names."""
    from camp.policies import method_of

    for name in ("dp-history", "ptp", "act"):
        folder = fitted[name].save(tmp_path / name)
        assert json.loads((folder / "config.json").read_text())["method"] == name
    assert method_of("DiffusionPolicy", {"n_obs_steps": None}) == "dp"
    assert method_of("CAMP", {"vq": False, "schedule": None}) == "camp-novq"
    assert method_of("CAMP", {"vq": None, "schedule": "joint"}) == "camp-joint"
    assert method_of("CAMP", {}) == "camp"


def test_history_lengths(fitted):
    assert fitted["dp-history"].config_["n_obs_steps"] == 17
    assert type(fitted["dp-history"]) is camp.DiffusionPolicy
    ptp = fitted["ptp"]
    assert ptp.config_["n_obs_steps"] == 17 and ptp.model_.past_steps == 16
    assert ptp.model_.head.horizon == 16 + ptp.config_["horizon"]  # past and future slots


@pytest.mark.parametrize("name", ["ptp", "ptp-input", "dp-history", "act"])
def test_streaming_predict_equals_the_training_path(fitted, data, tmp_path, name):
    """Driven through a demonstration by ``observe`` (the executed actions, as in training),
    the plan at every step equals the one the training tensors give: the inference histories
    (observations, past actions) line up with the training ones, padding at the start included."""
    est, ep = fitted[name], data[1]
    if name == "ptp-input":  # the same network planning with one sample, as the training path
        est = camp.load(est.save(tmp_path / "copy"))
        est.config_["verify_samples"] = 1
    state, streamed = None, []
    for t in range(ep.length):
        obs = {"state": ep.obs["state"][t]}
        streamed.append(est.predict(obs, state)[0])
        state = est.observe(obs, ep.actions[t], state)
    np.testing.assert_allclose(np.stack(streamed), _training_path_first_actions(est, ep),
                               atol=2e-5)


@pytest.mark.parametrize("name", list(FAST))
def test_save_load_round_trip(fitted, tmp_path, name):
    est = fitted[name]
    loaded = camp.load(est.save(tmp_path / name))
    assert type(loaded) is type(est) and loaded.get_params() == est.get_params()
    obs = cue_observations(-1)[:16]
    runs = []
    for e in (est, loaded):
        pol = e.as_policy()
        pol.reset(seed=3)
        runs.append(np.stack([pol.act({"state": o}) for o in obs]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_act_temporal_ensemble_is_the_weighted_mean_of_every_chunk(fitted):
    """Each step executes the mean of the chunks planned so far for it, weighted exp(-0.01 i)
    with i = 0 the oldest (ACT's temporal ensembling)."""
    est = fitted["act-ensemble"]
    obs = cue_observations(1)[:16]
    net, h = est.model_, est.config_["horizon"]
    with torch.no_grad():
        low = torch.as_tensor(est.normalizer_.normalize("state", obs))
        chunks = est.normalizer_.unnormalize(
            "action", net(low, {}, torch.zeros(len(obs), net.latent_dim))).numpy()
    state, got = None, []
    for t in range(len(obs)):
        a, state = est.predict({"state": obs[t]}, state)
        got.append(a)
    for t in range(len(obs)):
        preds = np.stack([chunks[s, t - s] for s in range(max(0, t - h + 1), t + 1)])
        w = np.exp(-0.01 * np.arange(len(preds)))
        np.testing.assert_allclose(got[t], (w[:, None] * preds).sum(0) / w.sum(), atol=1e-5)
    with pytest.raises(ValueError, match="n_action_steps=1"):
        camp.ACT(preset="smoke", temporal_ensemble_coeff=0.01).fit(cue_dataset(2))


def test_ptp_verification_keeps_the_sample_that_explains_the_past(fitted, data):
    """With several samples per plan, the chunk kept is the one whose past slots are nearest to
    the executed actions; with one, it is the plain DDIM sample."""
    est = fitted["ptp-input"]
    ep = data[0]
    state = None
    for t in range(6):
        state = est.observe({"state": ep.obs["state"][t]}, ep.actions[t], state)
    obs = {"state": ep.obs["state"][6][None]}
    low, images, _, _ = est._obs_tensors(obs)
    net = est.model_
    with torch.no_grad():
        st = est._start(state, 1, None)
        feats = net.obs_features(net.encode(low, images))
        prev = torch.as_tensor(st["obs_hist"])
        cond = net.condition(torch.cat([prev, feats[:, None]], 1), est._context({}, st, st["t"]))
        cands = [net.head.sample(cond, est._noise(np.zeros(1, int), st["t"], st["noise_key"],
                                                  True, i)) for i in range(3)]
        executed = torch.as_tensor(st["act_hist"])
        valid = net.past_valid(torch.as_tensor(st["t"]))[0]
        err = [float(((c[0, :16][valid] - executed[0][valid]) ** 2).mean()) for c in cands]
        best = cands[int(np.argmin(err))][:, 16]
    a, _ = est.predict(obs, state)
    np.testing.assert_allclose(a[0], est.normalizer_.unnormalize("action", best)[0].numpy(),
                               atol=2e-5)


def test_act_and_ptp_on_images():
    ds = cue_image_dataset(4, 8, size=32, wrist=True, seed=1)
    for est in (camp.ACT(preset="smoke", seed=0, verbose=False, steps=4, image_crop=0.9,
                         batch_size=8),
                camp.PTP(preset="smoke", seed=0, verbose=False, warmup_steps=2, finetune_steps=2,
                         n_obs_steps=3, batch_size=8)):
        est.fit(ds)
        pol = est.as_policy()
        acts = np.stack([pol.act({k: v[t] for k, v in ds[0].obs.items()}) for t in range(8)])
        assert acts.shape == (8, 2) and np.all(np.isfinite(acts))


def test_cue_pomdp_history_solves_it_and_act_is_at_chance():
    """The cue (t = 0 only) is inside a 17-step history for the whole 16-step episode: DP with
    that history and PTP solve it; ACT, which sees the current observation only, is at chance."""
    torch.set_num_threads(1)
    data = cue_dataset(40, 16, seed=0)
    budget = dict(preset="smoke", seed=0, verbose=False)
    rates = {}
    for method, kw in (("dp-history", dict(warmup_steps=150, finetune_steps=150)),
                       ("ptp", dict(warmup_steps=150, finetune_steps=150)),
                       ("act", dict(steps=300))):
        est = make_policy(method, **budget, **kw).fit(data)
        rates[method] = cue_success_rate(est.as_policy(), n_episodes=20)
    assert rates["dp-history"] >= 0.9 and rates["ptp"] >= 0.9, rates
    assert rates["act"] <= 0.7, rates


def test_bench_and_cli_take_the_baselines(tmp_path):
    from camp.evaluation.bench import BenchConfig, run_bench
    from cli.main import cli

    over = {"lr": 0.002, "warmup_steps": 3, "finetune_steps": 3, "steps": 6}
    cfg = BenchConfig(suite="memory-t", preset="smoke", out=tmp_path / "bench",
                      tasks=["MemoryT/MultiGoals-v0"], methods=["act", "ptp", "dp-history"],
                      n_demos=2, eval_episodes=1, train_seeds=[0], obs_mode="keypoints",
                      overrides=over)
    summary = run_bench(cfg, progress=False)
    for method in cfg.methods:
        row = summary["tasks"]["MemoryT/MultiGoals-v0"][method]
        ev = json.loads((tmp_path / "bench" / "evals" / f"MemoryT_MultiGoals-v0__{method}__2__s0.json").read_text())
        assert row["success_rate"] == ev["n_success"] / ev["n_episodes"] and ev["n_episodes"] == 1
        est = camp.load(tmp_path / "bench" / "models" / f"MemoryT_MultiGoals-v0__{method}__2__s0")
        assert est.config_["lr"] == 0.002
    act = camp.load(tmp_path / "bench" / "models" / "MemoryT_MultiGoals-v0__act__2__s0")
    assert act.config_["steps"] == 6 and "warmup_steps" not in act.config_
    with pytest.raises(ValueError, match="no method"):
        run_bench(BenchConfig(suite="memory-t", preset="smoke", out=tmp_path / "b2",
                              methods=["act"], overrides={"warmup_steps": 3}), progress=False)
    demos = tmp_path / "bench" / "demos" / "MemoryT_MultiGoals-v0__keypoints__2.h5"
    res = CliRunner().invoke(cli, ["train", "--task", "MemoryT/MultiGoals-v0", "--demos",
                                   str(demos), "--method", "act", "--preset", "smoke", "--out",
                                   str(tmp_path / "runs"), "--quiet", "--set", "steps=3"])
    assert res.exit_code == 0, res.output
    (run,) = list((tmp_path / "runs").iterdir())
    assert run.name.startswith("MemoryT_MultiGoals-v0__act__0__")
    assert type(camp.load(run)) is camp.ACT


@pytest.mark.parametrize("name,step", [("act", 30), ("ptp", 20)])
def test_interrupted_fit_resumes_bit_for_bit(data, tmp_path, monkeypatch, name, step):
    """ACT's dropout stream and PTP's head training are in the saved state: stopped and resumed,
    the fit ends with the weights and metrics of an unstopped one."""
    from test_train_state import _metrics, _sigint_after_log

    from camp.train_state import FILE_NAME

    torch.set_num_threads(1)
    ref = _make(name).fit(data, run_dir=tmp_path / "ref")
    _sigint_after_log(monkeypatch, "train", step)
    with pytest.raises(KeyboardInterrupt, match="same run folder"):
        _make(name).fit(data, run_dir=tmp_path / "run")
    assert (tmp_path / "run" / FILE_NAME).exists()
    monkeypatch.undo()
    resumed = _make(name).fit(data, run_dir=tmp_path / "run")
    for key, value in ref.model_.state_dict().items():
        assert torch.equal(value, resumed.model_.state_dict()[key]), key
    assert _metrics(tmp_path / "run") == _metrics(tmp_path / "ref")
