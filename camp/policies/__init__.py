"""The policies, one folder each, and the registry that names them.

============== =======================================================================
``dp/``        Diffusion Policy: encoders, diffusion head, head training, and the
               estimator machinery every diffusion-head policy shares
``camp/``      CAMP: Diffusion Policy's head conditioned on a pretrained action memory
============== =======================================================================

Every policy derives from :class:`camp.base.BasePolicy`. :data:`POLICY_CLASSES` maps the class
name a checkpoint records to the module that defines it (:func:`camp.base.load` uses it);
:data:`METHODS` maps a method name of the CLI and the bench (``camp``, ``dp``, the ablations) to
a class and the parameters that make that variant. Both are fixed tables: nothing registers at
run time.
"""

from __future__ import annotations

import importlib
from typing import Any

#: class name (as recorded in checkpoints) -> module defining it (imported on first use: torch
#: and diffusers take seconds to import)
POLICY_CLASSES: dict[str, str] = {
    "CAMP": "camp.policies.camp.policy",
    "DiffusionPolicy": "camp.policies.dp.policy",
}

#: method name -> (class name, the hyperparameters that define the variant)
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "camp": ("CAMP", {}),
    "dp": ("DiffusionPolicy", {}),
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


def method_class(method: str) -> type:
    """The policy class of a method name."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {sorted(METHODS)}")
    return policy_class(METHODS[method][0])


def make_policy(method: str, **params: Any) -> Any:
    """The unfitted estimator of a method name, with ``params`` on top of the variant's."""
    cls = method_class(method)
    return cls(**{**METHODS[method][1], **params})
