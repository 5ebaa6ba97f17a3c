"""The policies, one folder each, and the registry that names them.

============== =======================================================================
``dp/``        Diffusion Policy: encoders, diffusion head, head training, and the
               estimator machinery every diffusion-head policy shares
``camp/``      CAMP: Diffusion Policy's head conditioned on a pretrained action memory
``act/``       ACT: a CVAE transformer encoder-decoder predicting an action chunk from
               the current observation (the paper's other baseline)
``ptp/``       Past-Token Prediction: Diffusion Policy over the last k observations,
               denoising the past actions of that window too
============== =======================================================================

``dp-history`` is Diffusion Policy with the same k observations as PTP (no past actions):
the closest baseline to "just give the policy its history".

Every policy derives from :class:`camp.base.BasePolicy`. :data:`POLICY_CLASSES` maps the class
name a checkpoint records to the module that defines it (:func:`camp.base.load` uses it);
:data:`METHODS` maps a method name of the CLI and the bench (``camp``, ``dp``, the ablations) to
a class and the parameters that make that variant. Both are fixed tables: nothing registers at
run time.
"""

from __future__ import annotations

import importlib
from typing import Any

from camp.policies.ptp.configuration import HISTORY_STEPS

#: class name (as recorded in checkpoints) -> module defining it (imported on first use: torch
#: and diffusers take seconds to import)
POLICY_CLASSES: dict[str, str] = {
    "CAMP": "camp.policies.camp.policy",
    "DiffusionPolicy": "camp.policies.dp.policy",
    "PTP": "camp.policies.ptp.policy",
    "ACT": "camp.policies.act.policy",
}

#: method name -> (class name, the hyperparameters that define the variant)
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "camp": ("CAMP", {}),
    "dp": ("DiffusionPolicy", {}),
    "dp-history": ("DiffusionPolicy", {"n_obs_steps": HISTORY_STEPS}),
    "ptp": ("PTP", {}),
    "act": ("ACT", {}),
    "camp-raw": ("CAMP", {"recon_target": "raw"}),
    "camp-dft": ("CAMP", {"recon_target": "dft"}),
    "camp-novq": ("CAMP", {"vq": False}),
    "camp-joint": ("CAMP", {"schedule": "joint"}),
    "camp-freeze": ("CAMP", {"schedule": "freeze"}),
    "camp-finetune": ("CAMP", {"schedule": "finetune"}),
}


def policy_class(name: str) -> type:
    """The policy class named ``name`` in a checkpoint."""
    if name not in POLICY_CLASSES:
        raise ValueError(f"unknown estimator class {name!r}; this camp knows "
                         f"{sorted(POLICY_CLASSES)}")
    return getattr(importlib.import_module(POLICY_CLASSES[name]), name)


def method_of(class_name: str, params: dict[str, Any]) -> str | None:
    """The method name of an estimator of class ``class_name`` with ``params``: the most
    specific variant of :data:`METHODS` whose defining parameters it has (``dp-history`` for a
    ``DiffusionPolicy`` with 17 observations, ``camp-novq`` for a ``CAMP`` without VQ), so that a
    checkpoint names the variant it is; None for a class with no method."""
    best: str | None = None
    for name, (cls, variant) in METHODS.items():
        if cls == class_name and all(params.get(k) == v for k, v in variant.items()):
            if best is None or len(variant) > len(METHODS[best][1]):
                best = name
    return best


def method_class(method: str) -> type:
    """The policy class of a method name."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {sorted(METHODS)}")
    return policy_class(METHODS[method][0])


def make_policy(method: str, **params: Any) -> Any:
    """The unfitted estimator of a method name, with ``params`` on top of the variant's.

    An unknown parameter name raises ``ValueError`` listing the valid ones."""
    cls = method_class(method)
    unknown = sorted(set(params) - set(cls._param_names()))
    if unknown:
        raise ValueError(f"{method} ({cls.__name__}) has no parameters {unknown}; it takes "
                         f"{sorted(cls._param_names())}")
    return cls(**{**METHODS[method][1], **params})


def method_params(method: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The overrides that ``method``'s class takes (one ``--set`` for a comparison of methods
    whose parameters differ: ACT has no diffusion steps, DP ignores CAMP's memory settings)."""
    names = set(method_class(method)._param_names())
    return {k: v for k, v in overrides.items() if k in names}


def check_methods(methods: list[str], overrides: dict[str, Any]) -> None:
    """Raise ``ValueError`` for an unknown method or an override that no method takes."""
    taken: set[str] = set()
    for method in methods:
        taken |= set(method_class(method)._param_names())
    unused = sorted(set(overrides) - taken)
    if unused:
        raise ValueError(f"no method of {methods} takes {unused}; check the names against "
                         f"each method's parameters (e.g. camp.CAMP().get_params())")
