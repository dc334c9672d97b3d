"""Time stamps of the loop: integer nanoseconds, so that equal sim times compare exactly.

Step k is stamped t_k = k / rate (``step_stamp_ns``, the one expression every node and the offline runner use) and
its time in seconds is k * (1 / rate) (``stamp_time``), the very float the offline runner computes for t_k.
"""

NS_PER_S = 1_000_000_000


def step_stamp_ns(k: int, rate_hz: float) -> int:
    """Stamp of step k, t_k = k / rate, in integer ns."""
    return round(k * (1e9 / rate_hz))


def step_index(ns: int, rate_hz: float) -> int:
    """The step whose stamp is nearest to ``ns``."""
    return round(ns * rate_hz / 1e9)


def on_grid(ns: int, rate_hz: float) -> bool:
    """True when ``ns`` is exactly the stamp of a step of the control rate."""
    return ns == step_stamp_ns(step_index(ns, rate_hz), rate_hz)


def stamp_time(ns: int, rate_hz: float) -> float:
    """Time (s) of a stamp: k * (1 / rate) for a stamp of step k (``ns / 1e9`` may differ in the last bit), else
    ``ns / 1e9``."""
    k = round(ns * rate_hz / 1e9)
    return k * (1.0 / rate_hz) if round(k * (1e9 / rate_hz)) == ns else ns / 1e9
