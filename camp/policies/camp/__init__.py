"""CAMP: the memory (:mod:`.modeling`), its pretraining and schedules (:mod:`.training`), its
parameters and presets (:mod:`.configuration`) and the estimator (:mod:`.policy`), on
Diffusion Policy's encoders, head and training (:mod:`camp.policies.dp`)."""


def __getattr__(name: str):
    # lazy: the configuration imports without torch, and DP imports it while this loads
    if name == "CAMP":
        from camp.policies.camp.policy import CAMP

        return CAMP
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
