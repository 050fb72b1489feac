"""Playing a "Run stitch" preview in the scene, and the flag text it ends on (pure: no viser, no bus).

A preview outcome carries the stitch's joints at 101 instants (``StitchOutcome.trace``). The tick asks
:meth:`StitchPlayback.frame` for the pose at its own time: the joints interpolated linearly between the two
samples around the playback's position, over :data:`PLAYBACK_S` of wall time (the stitch itself lasts the
scenario's ``duration_s``, 1-2 s: slowed so the eye can follow the wrist), then the last pose held for
:data:`HOLD_S`; after that ``frame`` returns None and the scene goes back to the live PSM. The needle moves
with the jaws: the stitch's path parameter s(t) is the minimum-jerk law the stitch was executed with
(:func:`app.sim.clik.min_jerk_at`). Nothing here waits: a tick reads one frame and returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.bus.schemas import StitchOutcome
from app.dashboard.errors import DashboardError
from app.kinematics.se3 import Array
from app.sim.clik import min_jerk_at

__all__ = ["HOLD_S", "PLAYBACK_S", "PlaybackFrame", "StitchPlayback", "stitch_flag"]

PLAYBACK_S = 4.0  # [s] wall time the stitch is played over (240 ticks at 60 Hz for 101 samples)
HOLD_S = 1.0  # [s] the last pose stays this long before the live pose returns


@dataclass(frozen=True)
class PlaybackFrame:
    index: int  # the trace sample at or before this instant (0 ... samples - 1)
    t_s: float  # stitch time [s] (the trace's clock)
    s: float  # path parameter of the stitch in [0, 1] at t_s (min-jerk)
    q: Array  # (6,) joints [rad, rad, m, rad, rad, rad]


class StitchPlayback:
    """One preview played from ``started_s`` (monotonic [s]): :meth:`frame` at any later time."""

    def __init__(
        self,
        outcome: StitchOutcome,
        *,
        started_s: float,
        stitch_duration_s: float,
        playback_s: float = PLAYBACK_S,
        hold_s: float = HOLD_S,
    ) -> None:
        trace = outcome.trace
        if trace is None:
            raise DashboardError("a stitch outcome without a trace cannot be played (older sender?)")
        if not (np.isfinite(playback_s) and playback_s > 0.0 and np.isfinite(hold_s) and hold_s >= 0.0):
            raise DashboardError(f"playback_s must be > 0 and hold_s >= 0, got {playback_s!r}, {hold_s!r}")
        if not (np.isfinite(stitch_duration_s) and stitch_duration_s > 0.0):
            raise DashboardError(f"stitch_duration_s must be > 0, got {stitch_duration_s!r}")
        self.outcome = outcome
        self.flag = stitch_flag(outcome)
        self.started_s = started_s
        self.playback_s = playback_s
        self.hold_s = hold_s
        self.stitch_duration_s = stitch_duration_s
        self.t_s = np.asarray(trace.t_s, dtype=float)
        self.q = np.asarray(trace.q, dtype=float)
        self.samples = len(self.t_s)

    def finished(self, now_s: float) -> bool:
        return now_s - self.started_s >= self.playback_s + self.hold_s

    def frame(self, now_s: float) -> PlaybackFrame | None:
        """The pose at ``now_s``; None once the playback and the hold are over."""
        if self.finished(now_s):
            return None
        fraction = float(np.clip((now_s - self.started_s) / self.playback_s, 0.0, 1.0))
        t_first, t_last = float(self.t_s[0]), float(self.t_s[-1])
        t = t_first + fraction * (t_last - t_first)
        index = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, self.samples - 1))
        if index == self.samples - 1:
            q = self.q[-1].copy()
        else:
            span = self.t_s[index + 1] - self.t_s[index]
            w = 0.0 if span <= 0.0 else (t - self.t_s[index]) / span
            q = (1.0 - w) * self.q[index] + w * self.q[index + 1]
        s, _ = min_jerk_at(t, self.stitch_duration_s)
        return PlaybackFrame(index=index, t_s=t, s=s, q=q)


def stitch_flag(outcome: StitchOutcome) -> str:
    """What the operator is told about a stitch: limit contact, near-singular speed, or clear with its figures."""
    flags = []
    if outcome.joint_limit_hit:
        joint = outcome.min_limit_margin_joint
        flags.append(f"joint-limit contact at joint {joint}" if joint is not None else "joint-limit contact")
    if outcome.near_singular and outcome.near_singular_speed_rad_s is not None:
        limit = outcome.near_singular_limit_rad_s
        flags.append(
            f"near-singular speed {outcome.near_singular_speed_rad_s:.2f} rad/s at joint {outcome.near_singular_joint}"
            + (f" (dVRK maximum {limit:.2f} rad/s)" if limit is not None else "")
        )
    if flags:
        return "; ".join(flags)
    margin = "?" if outcome.min_limit_margin is None else f"{outcome.min_limit_margin:.1%}"
    speed = "?" if outcome.peak_joint_speed_rad_s is None else f"{outcome.peak_joint_speed_rad_s:.2f} rad/s"
    return f"clear: min margin {margin}, peak speed {speed}"
