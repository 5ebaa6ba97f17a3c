"""The public names, the policy registry, and that each policy is its own class on one base."""

from __future__ import annotations

import subprocess
import sys

import pytest

import camp
from camp.base import BasePolicy
from camp.policies import METHODS, POLICY_CLASSES, make_policy, policy_class
from camp.synthetic import cue_dataset


def test_readme_names_resolve_after_a_plain_import():
    """The README's Python example uses these after ``import camp`` alone."""
    code = ("import camp; camp.CAMP; camp.DiffusionPolicy; camp.NotFittedError; "
            "camp.RolloutPolicy; camp.evaluation.evaluate_policy; camp.data.load_dataset; "
            "camp.envs.make_env; camp.kinematics.PandaKinematics")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_every_policy_is_its_own_class_on_the_base():
    classes = {name: policy_class(name) for name in POLICY_CLASSES}
    for name, cls in classes.items():
        assert issubclass(cls, BasePolicy) and cls.__name__ == name
    assert not issubclass(camp.DiffusionPolicy, camp.CAMP)
    assert not issubclass(camp.CAMP, camp.DiffusionPolicy)
    for method, (cls_name, params) in METHODS.items():
        est = make_policy(method, preset="smoke")
        assert type(est).__name__ == cls_name
        assert all(getattr(est, k) == v for k, v in params.items())
    with pytest.raises(ValueError, match="unknown method"):
        make_policy("act2")
    with pytest.raises(ValueError, match=r"act \(ACT\) has no parameters \['finetune_steps'\]"):
        make_policy("act", finetune_steps=5)
    with pytest.raises(ValueError, match="unknown estimator class"):
        policy_class("Nope")


def test_dp_refuses_a_memory():
    with pytest.raises(ValueError, match="use camp.CAMP"):
        camp.DiffusionPolicy(preset="smoke", use_memory=True, verbose=False).fit(cue_dataset(2))
