"""The normalizer stored with every model: min-max to [-1, 1], exact constants, round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from camp.data.normalize import Normalizer


def _data():
    rng = np.random.default_rng(0)
    x = np.stack([rng.uniform(-3.0, 5.0, 200), rng.uniform(10.0, 10.5, 200),
                  np.full(200, np.pi), np.full(200, -1.0)], axis=1).astype(np.float32)
    return x


def test_varying_dims_fill_minus_one_to_one_and_come_back():
    x = _data()
    n = Normalizer.fit({"action": x})
    y = n.normalize("action", x)
    assert y.dtype == np.float32
    np.testing.assert_allclose(y[:, :2].min(0), [-1, -1], atol=1e-6)
    np.testing.assert_allclose(y[:, :2].max(0), [1, 1], atol=1e-6)
    np.testing.assert_allclose(y[:, 2:], 0.0)  # a constant maps to 0
    np.testing.assert_allclose(n.unnormalize("action", y), x, rtol=1e-6, atol=1e-5)
    # affine: the midpoint of the range maps to 0, min and max to -1 and 1
    lo, hi = x.min(0), x.max(0)
    np.testing.assert_allclose(n.normalize("action", np.stack([lo, hi, (lo + hi) / 2]))[:, 0],
                               [-1, 1, 0], atol=1e-6)
    assert n.varying("action").tolist() == [0, 1]


def test_a_constant_dimension_comes_back_as_its_constant_whatever_the_model_says():
    """The head's output in a dimension the demonstrations never change (a fixed end-effector
    angle, a gripper that stays closed) must not reach the robot as an offset."""
    x = _data()
    n = Normalizer.fit({"action": x})
    y = np.array([[0.3, -0.7, 0.9, -0.4], [1.0, 1.0, -1.0, 1.0]], np.float32)
    raw = n.unnormalize("action", y)
    np.testing.assert_array_equal(raw[:, 2], np.float32(np.pi))
    np.testing.assert_array_equal(raw[:, 3], -1.0)
    lo, hi = x.min(0), x.max(0)
    np.testing.assert_allclose(raw[:, :2], lo[:2] + (y[:, :2] + 1) / 2 * (hi - lo)[:2], rtol=1e-6)
    t = n.unnormalize("action", torch.as_tensor(y))
    assert isinstance(t, torch.Tensor)
    np.testing.assert_array_equal(t.numpy(), raw)
    torch.testing.assert_close(n.normalize("action", torch.as_tensor(x)),
                               torch.as_tensor(n.normalize("action", x)))


def test_round_trip_through_json_and_the_legacy_pass_through():
    x = _data()
    n = Normalizer.fit({"action": x, "state": x[:, :2] * 2})
    d = json.loads(json.dumps(n.to_dict()))
    m = Normalizer.from_dict(d)
    assert m.exact_constants and set(m.stats) == {"action", "state"}
    for k in ("action", "state"):
        np.testing.assert_array_equal(m.stats[k]["min"], n.stats[k]["min"])
        np.testing.assert_array_equal(m.stats[k]["max"], n.stats[k]["max"])
    y = np.full((1, 4), 0.5, np.float32)
    np.testing.assert_array_equal(m.unnormalize("action", y), n.unnormalize("action", y))
    # statistics saved before constants were exact: the model's value passes through as before
    del d["_exact_constants"]
    old = Normalizer.from_dict(d)
    assert not old.exact_constants
    np.testing.assert_allclose(old.unnormalize("action", y)[0, 2:], [np.pi + 0.5, -0.5], rtol=1e-6)
    np.testing.assert_array_equal(old.unnormalize("action", y)[0, :2], n.unnormalize("action", y)[0, :2])


def test_any_input_dtype_gives_the_float32_computation():
    """Observations come as float64 from the envs: they are normalized in float32, as in
    training (the flat data are float32), bit for bit."""
    x = _data()
    n = Normalizer.fit({"action": x})
    y = n.normalize("action", x)
    np.testing.assert_array_equal(n.normalize("action", x.astype(np.float64)), y)
    np.testing.assert_array_equal(n.unnormalize("action", y.astype(np.float64)),
                                  n.unnormalize("action", y))
    assert n.normalize("action", x.astype(np.float64)).dtype == np.float32
    # what a head outputs is not the image of a float32 action: there float64 arithmetic rounds
    # differently (a tenth of these values), so only the float32 computation matches training's
    # torch path bit for bit
    out = np.random.default_rng(1).uniform(-1.0, 1.0, (5000, 4)).astype(np.float32)
    via_torch = n.unnormalize("action", torch.from_numpy(out)).numpy()
    np.testing.assert_array_equal(n.unnormalize("action", out), via_torch)
    np.testing.assert_array_equal(n.unnormalize("action", out.astype(np.float64)), via_torch)


def test_statistics_are_float32_and_a_constant_costs_no_division_by_zero():
    import warnings

    n = Normalizer({"a": {"min": np.array([0.1, 2.0]), "max": np.array([0.7, 2.0])}})
    assert n.stats["a"]["min"].dtype == np.float32 and n.stats["a"]["max"].dtype == np.float32
    np.testing.assert_array_equal(n.stats["a"]["min"], np.float32([0.1, 2.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a 2 / 0 for the constant dimension would warn
        m = Normalizer.fit({"a": _data()})
    assert np.all(np.isfinite(m._affine["a"][0]))


def test_unknown_key_is_an_error():
    n = Normalizer.fit({"action": _data()})
    with pytest.raises(KeyError):
        n.normalize("state", np.zeros(4))
