"""Stamps as integer nanoseconds, and the step grid they lie on.

The nodes and the offline runner stamp step k with the same integer, so equal sim times compare exactly (floats of
k / rate need not), and turn a stamp back into the very float time the offline runner uses for that step.
"""

NS_PER_S = 1_000_000_000


def step_stamp_ns(k: int, rate_hz: float) -> int:
    """Stamp of step k, t_k = k / rate, in integer ns: the one expression every node uses, so stamps agree."""
    return round(k * (1e9 / rate_hz))


def step_index(ns: int, rate_hz: float) -> int:
    """The step whose stamp is nearest to ``ns``."""
    return round(ns * rate_hz / 1e9)


def stamp_time(ns: int, rate_hz: float) -> float:
    """Time (s) of a stamp: k * (1 / rate) for a stamp of step k, the very float the offline runner uses for t_k
    (``ns / 1e9`` may differ in the last bit), else ``ns / 1e9``."""
    k = step_index(ns, rate_hz)
    return k * (1.0 / rate_hz) if step_stamp_ns(k, rate_hz) == ns else ns / 1e9

