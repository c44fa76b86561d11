"""Yaw profiles. Ground: the heading of travel (no side slip), held while stopped. Air: a smooth,
rate-limited profile through the waypoint yaws, ending on the next ground heading at touchdown.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import PchipInterpolator

from tadreamer.frames import FloatArray, wrap_angle

__all__ = ["air_yaw", "ground_yaw", "rate_limit", "unwrap_to"]


def unwrap_to(reference: float, angles: FloatArray) -> FloatArray:
    """Angles shifted by multiples of 2π to lie within π of ``reference``, then of each other."""
    a = np.asarray(angles, dtype=np.float64)
    if a.size == 0:
        return a
    first = reference + float(wrap_angle(a[0] - reference))
    return np.unwrap(np.concatenate([[first], a[1:]]))


def ground_yaw(
    velocity: FloatArray, moving_speed: float, initial: float | None = None
) -> tuple[FloatArray, bool]:
    """atan2(v_y, v_x) where the planar speed >= ``moving_speed``, else the last heading held.

    Before the first moving sample the yaw is ``initial`` when given, else the first heading.
    Returns the yaw (m,) rad, unwrapped, and whether the piece moves at all.
    """
    v = np.asarray(velocity, dtype=np.float64)
    moving = np.hypot(v[:, 0], v[:, 1]) >= moving_speed
    if not moving.any():
        return np.full(len(v), 0.0 if initial is None else initial), False
    heading = np.arctan2(v[:, 1], v[:, 0])
    idx = np.where(moving, np.arange(len(v)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(moving))
    held = heading[idx]
    held[:first] = heading[first] if initial is None else initial
    if initial is not None:
        held[first:] = unwrap_to(initial, held[first:])
    return np.unwrap(held), True


def rate_limit(times: FloatArray, yaw: FloatArray, rate_max: float) -> FloatArray:
    """Follow ``yaw`` (m,) as closely as a yaw rate <= ``rate_max`` allows (forward pass)."""
    out = np.array(yaw, dtype=np.float64)
    dt = np.diff(times)
    for i in range(1, len(out)):  # sequential by nature; m is a few hundred samples
        step = rate_max * dt[i - 1]
        out[i] = min(max(out[i], out[i - 1] - step), out[i - 1] + step)
    return out


def air_yaw(
    times: FloatArray,
    anchor_times: FloatArray,
    anchor_yaws: FloatArray,
    rate_max: float,
) -> FloatArray:
    """Smooth yaw (m,) through anchors (PCHIP on unwrapped angles), then rate-limited.

    The first anchor is the current yaw at the piece start; the last, the required yaw at its
    end. Anchors with NaN yaw are skipped. Shape-preserving interpolation never overshoots an
    anchor. When the last anchor is given, the profile is first kept inside the funnel of yaws
    from which it is still reachable at ``rate_max`` (|y(t) − y_end| <= ω_max·(T − t)), so the
    forward rate limit ends on it whenever |y_start − y_end| <= ω_max·T; otherwise it ends as
    close as the rate allows (the caller turns the rest in place).
    """
    t = np.asarray(times, dtype=np.float64)
    at = np.asarray(anchor_times, dtype=np.float64)
    ay = np.asarray(anchor_yaws, dtype=np.float64)
    end_given = len(ay) > 1 and np.isfinite(ay[-1])
    ok = np.isfinite(ay)
    at, ay = at[ok], ay[ok]
    order = np.argsort(at, kind="stable")
    at, ay = at[order], ay[order]
    keep = np.concatenate([[True], np.diff(at) > 1e-6])
    at, ay = at[keep], ay[keep]
    ay = unwrap_to(ay[0], ay)
    if len(at) == 1:
        return np.full(len(t), ay[0])
    prof = PchipInterpolator(at, ay, extrapolate=False)(np.clip(t, at[0], at[-1]))
    if end_given:
        reach = rate_max * np.maximum(at[-1] - t, 0.0)
        prof = np.clip(prof, ay[-1] - reach, ay[-1] + reach)
        prof[t <= at[0]] = ay[0]  # it starts where it is, even outside the funnel
    return rate_limit(t, prof, rate_max)


def yaw_rate(times: FloatArray, yaw: FloatArray) -> FloatArray:
    """Finite-difference yaw rate (m,) rad/s of an unwrapped yaw profile."""
    if len(times) < 2:
        return np.zeros(len(times))
    return np.gradient(np.unwrap(yaw), times)


def turn_duration(delta: float, rate_max: float) -> float:
    """Seconds for an in-place minimum-jerk turn of ``delta`` rad whose peak rate is ``rate_max``."""
    return 1.875 * abs(delta) / rate_max if abs(delta) > math.radians(0.5) else 0.0
