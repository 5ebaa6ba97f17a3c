"""ACT (Zhao et al., 2023): a CVAE transformer encoder-decoder that predicts an action chunk from
the current observation (:mod:`.modeling`, :mod:`.training`, :mod:`.configuration`,
:mod:`.policy`)."""


def __getattr__(name: str):
    if name == "ACT":
        from camp.policies.act.policy import ACT

        return ACT
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
