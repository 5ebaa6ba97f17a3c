"""The dataset format: round trips, the zarr importer, and clear errors on bad files."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from camp.data import (FORMAT_VERSION, DatasetError, DatasetWriter, Episode, import_diffusion_policy_zarr,
                       json_path_for, load_dataset, read_meta)


def _write_demo(path, n_episodes=3, dict_obs=False, rng=None):
    rng = rng or np.random.default_rng(0)
    written = []
    with DatasetWriter(path, "MemoryT/PushT-v0", {"obs_mode": "state"}, 300, None) as w:
        for i in range(n_episodes):
            t = 5 + i
            actions = rng.uniform(0, 512, (t, 2)).astype(np.float32)
            if dict_obs:
                obs = {"pixels": rng.integers(0, 255, (t + 1, 8, 8, 3), dtype=np.uint8),
                       "agent_pos": rng.normal(size=(t + 1, 2)).astype(np.float32)}
            else:
                obs = rng.normal(size=(t + 1, 5))
            states = {"bodies": {"block": rng.normal(size=(t + 1, 3))}, "progress": np.arange(t + 1)}
            success = np.zeros(t, bool)
            success[-1] = True
            w.add_episode(obs, actions, states, success=success, seed=100 + i)
            written.append((obs, actions, states))
        w.expert = {"attempts": n_episodes + 1, "successes": n_episodes}
    return written


def test_round_trip_array_observations(tmp_path):
    path = tmp_path / "demos.h5"
    written = _write_demo(path)
    ds = load_dataset(path, load_env_states=True)
    assert len(ds) == 3 and ds.env_id == "MemoryT/PushT-v0" and ds.action_dim == 2
    for ep, (obs, actions, states) in zip(ds, written):
        assert list(ep.obs) == ["state"]
        np.testing.assert_array_equal(ep.obs["state"], obs)
        np.testing.assert_array_equal(ep.actions, actions)
        np.testing.assert_array_equal(ep.env_states["bodies"]["block"], states["bodies"]["block"])
        assert ep.success and ep.step_obs()["state"].shape[0] == ep.length
    assert [ep.seed for ep in ds] == [100, 101, 102]
    meta = read_meta(path)
    assert meta["format"]["version"] == FORMAT_VERSION
    assert meta["expert"] == {"attempts": 4, "successes": 3}
    assert meta["episodes"][1]["reset_kwargs"] == {"seed": 101}


def test_round_trip_dict_observations_and_subsets(tmp_path):
    path = tmp_path / "demos.h5"
    written = _write_demo(path, dict_obs=True)
    ds = load_dataset(path, episodes=2, obs_keys=["pixels"])
    assert len(ds) == 2 and list(ds[0].obs) == ["pixels"]
    np.testing.assert_array_equal(ds[1].obs["pixels"], written[1][0]["pixels"])
    assert ds[0].env_states is None  # not read unless asked for
    with pytest.raises(DatasetError, match="no observation parts"):
        load_dataset(path, obs_keys=["wrist_rgb"])
    with pytest.raises(DatasetError, match="holds 3"):
        load_dataset(path).subset(5)


def test_missing_json_names_the_fix(tmp_path):
    path = tmp_path / "demos.h5"
    _write_demo(path)
    json_path_for(path).unlink()
    with pytest.raises(DatasetError, match="camp-cli collect"):
        load_dataset(path)


def test_corrupt_files_give_clear_errors(tmp_path):
    path = tmp_path / "demos.h5"
    _write_demo(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])  # a truncated download / interrupted copy
    with pytest.raises(DatasetError, match="corrupt"):
        load_dataset(path)
    json_path_for(path).write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        load_dataset(path)


def test_other_format_version_is_refused(tmp_path):
    path = tmp_path / "demos.h5"
    _write_demo(path)
    meta = json.loads(json_path_for(path).read_text())
    meta["format"]["version"] = FORMAT_VERSION + 1
    json_path_for(path).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=f"v{FORMAT_VERSION + 1}"):
        load_dataset(path)


def test_mismatched_h5_and_json(tmp_path):
    path = tmp_path / "demos.h5"
    _write_demo(path)
    with h5py.File(path, "a") as f:
        del f["traj_2"]
    with pytest.raises(DatasetError, match="traj_2"):
        load_dataset(path)
    _write_demo(path)
    meta = json.loads(json_path_for(path).read_text())
    meta["episodes"][0]["elapsed_steps"] = 99
    json_path_for(path).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="99 steps"):
        load_dataset(path)


def test_episode_checks_row_counts():
    with pytest.raises(DatasetError, match="expected 4 or 5"):
        Episode(obs={"state": np.zeros((7, 5))}, actions=np.zeros((4, 2)))
    with pytest.raises(DatasetError, match=r"\(T, A\)"):
        Episode(obs={"state": np.zeros((4, 5))}, actions=np.zeros(4))


def _write_zarr(path, ends, n=None, with_action=True):
    import zarr

    n = n if n is not None else ends[-1]
    root = zarr.open(str(path), mode="w")
    data = root.create_group("data")
    rng = np.random.default_rng(1)
    data["img"] = rng.uniform(0, 255, (n, 96, 96, 3)).astype(np.float32)
    data["state"] = rng.normal(size=(n, 5)).astype(np.float32)
    if with_action:
        data["action"] = rng.normal(size=(n, 2)).astype(np.float32)
    root.create_group("meta")["episode_ends"] = np.asarray(ends, dtype=np.int64)
    return data


def test_zarr_import(tmp_path):
    path = tmp_path / "pusht_cchi_v7_replay.zarr"
    data = _write_zarr(path, [4, 10, 13])
    ds = import_diffusion_policy_zarr(path)
    assert [ep.length for ep in ds] == [4, 6, 3]
    ep = ds[1]
    assert set(ep.obs) == {"pixels", "state", "agent_pos"}
    assert ep.obs["pixels"].dtype == np.uint8 and ep.obs["pixels"].shape == (6, 96, 96, 3)
    np.testing.assert_array_equal(ep.actions, data["action"][4:10])
    np.testing.assert_array_equal(ep.obs["agent_pos"], data["state"][4:10, :2])
    assert len(load_dataset(path)) == 3  # the generic loader recognises a zarr buffer


def test_zarr_import_rejects_bad_buffers(tmp_path):
    _write_zarr(tmp_path / "a.zarr", [4, 3, 13], n=13)
    with pytest.raises(DatasetError, match="episode_ends"):
        import_diffusion_policy_zarr(tmp_path / "a.zarr")
    _write_zarr(tmp_path / "b.zarr", [4, 10], n=13)
    with pytest.raises(DatasetError, match="episode_ends"):
        import_diffusion_policy_zarr(tmp_path / "b.zarr")
    _write_zarr(tmp_path / "c.zarr", [4, 10], with_action=False)
    with pytest.raises(DatasetError, match="data/action"):
        import_diffusion_policy_zarr(tmp_path / "c.zarr")
    (tmp_path / "d.zarr").mkdir()
    with pytest.raises(DatasetError, match="replay buffer"):
        import_diffusion_policy_zarr(tmp_path / "d.zarr")


def test_expert_actions_round_trip_and_v1_files_still_load(tmp_path):
    path = tmp_path / "demos.h5"
    rng = np.random.default_rng(1)
    executed = rng.uniform(0, 512, (6, 2)).astype(np.float32)
    labels = executed + 3.0
    with DatasetWriter(path, "MemoryT/PushT-v0", {"obs_mode": "state"}, 300, None) as w:
        w.add_episode(rng.normal(size=(7, 5)), executed, expert_actions=labels, seed=0)
        w.add_episode(rng.normal(size=(5, 5)), executed[:4], seed=1)
    ds = load_dataset(path)
    np.testing.assert_array_equal(ds[0].expert_actions, labels)
    np.testing.assert_array_equal(ds[0].label_actions, labels)
    np.testing.assert_array_equal(ds[0].actions, executed)
    assert ds[1].expert_actions is None and ds[1].label_actions is ds[1].actions
    # a v1 file (written before expert_actions existed) reads as before
    meta = json.loads(json_path_for(path).read_text())
    meta["format"]["version"] = 1
    json_path_for(path).write_text(json.dumps(meta))
    assert len(load_dataset(path)) == 2
    with pytest.raises(DatasetError, match="must match"):
        Episode(obs={"state": np.zeros((3, 5))}, actions=np.zeros((3, 2)),
                expert_actions=np.zeros((2, 2)))
