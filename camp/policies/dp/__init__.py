"""Diffusion Policy: its network (:mod:`.modeling`), head training (:mod:`.training`), presets
(:mod:`.configuration`) and the estimators (:mod:`.policy`); CAMP and the history baselines
build on these."""


def __getattr__(name: str):
    # lazy, like camp.policies.camp (the two packages import each other's modules)
    if name in ("DiffusionPolicy", "DiffusionEstimator"):
        from camp.policies.dp import policy

        return getattr(policy, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
