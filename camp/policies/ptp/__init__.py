"""Past-Token Prediction (Torne et al., 2025): Diffusion Policy over the last ``k``
observations whose head also denoises the past actions of that window (:mod:`.modeling`,
:mod:`.training`, :mod:`.configuration`, :mod:`.policy`). The history-conditioned DP baseline
(``--method dp-history``) is :class:`camp.DiffusionPolicy` with ``n_obs_steps = k``."""


def __getattr__(name: str):
    if name == "PTP":
        from camp.policies.ptp.policy import PTP

        return PTP
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
