"""Settings of every service: defaults, then ``NEEDLEGUIDE_*`` environment variables, then CLI flags.

One settings class for the whole system so that the launcher and each service process agree; a
service reads only the fields it needs. Values are validated on load (pydantic-settings).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.bus.endpoints import DEFAULT_ROUTER_ENDPOINT, check_endpoints
from app.bus.errors import SessionError
from app.bus.keys import FRAMED_KEY_NAMES, AppKeys, BusKeys, FramedKeyName, RobotKeys
from app.kinematics.se3 import matrix_from_quaternion_xyzw

__all__ = ["DEFAULT_ROUTER", "DVRK_FRAMES", "Settings"]

DEFAULT_ROUTER = DEFAULT_ROUTER_ENDPOINT
MIN_SECRET_CHARS = 32  # a dashboard secret (app.dashboard.gate): the launcher's have 43

# Where a real dVRK 2.x differs from RobotKeys.frame_of's rules (what the simulator publishes). Its
# measured_cp carries ReferenceFrame "<arm>_base" (sawIntuitiveResearchKit mtsIntuitiveResearchKitArm.cpp),
# as the rules expect; but the arm never names the reference frame of body/measured_cf, and cisst-ros copies
# ReferenceFrame into header.frame_id, so that wrench arrives with an empty frame_id: accepted there, in the
# dvrk profile only. (A console that sets a base frame makes measured_cp arrive in that frame, e.g. "Cart";
# the services compute in the arm's base frame, so those poses are refused, not reinterpreted.)
DVRK_FRAMES: dict[str, str] = {"mtm_body_measured_cf": ""}


class Settings(BaseSettings):
    """System settings (environment prefix ``NEEDLEGUIDE_``, e.g. ``NEEDLEGUIDE_SCENARIO=sh26-port``)."""

    model_config = SettingsConfigDict(env_prefix="NEEDLEGUIDE_", extra="forbid", frozen=True)

    connect: str = Field(default=DEFAULT_ROUTER, description="Zenoh endpoint the services connect to")
    profile: Literal["sim", "dvrk"] = Field(default="sim", description="sim: the simulated dVRK; dvrk: a real one")
    scenario: str = "sh26-port"
    robot_prefix: str = Field(default="", description="zenoh-bridge-ros2dds namespace, e.g. 'dvrk'")
    psm: str = "PSM1"
    mtm: str = "MTMR"
    guidance_rate_hz: float = Field(default=1000.0, gt=0.0, le=2000.0)
    state_rate_hz: float = Field(default=1000.0, gt=0.0, le=2000.0, description="rate of the (simulated) MTM state")
    psm_state_rate_hz: float = Field(
        default=100.0, gt=0.0, le=2000.0, description="rate of the PSM state (the dVRK's default ROS rate)"
    )
    sim_psm_rate_hz: float = Field(
        default=250.0,
        gt=0.0,
        le=1000.0,
        description="rate at which the simulated dVRK runs teleoperation and its PSM (app.sim.dvrk "
        "DEFAULT_PSM_RATE_HZ); the MTM plant runs at 1 kHz whatever this is; 1000 runs all of it every period",
    )
    teleoperation_scale: float = Field(default=0.2, gt=0.0, le=1.0)
    teleoperation_registration_xyzw: tuple[float, float, float, float] | None = Field(
        default=None,
        description="rotation from the PSM base to the MTM base the teleoperation maps through (R_c of eq. 18, "
        "a unit quaternion x, y, z, w; on a dVRK the console's registration); unset: the guidance learns it "
        "from the arms' orientations at its first coupling and keeps it",
    )
    guidance_mode: Literal["servo_jf", "body/servo_cf"] = "servo_jf"
    stale_periods: int = Field(default=3, ge=1, le=100)
    realtime: bool = Field(
        default=True,
        description="the 1 kHz services (sim, guidance) ask for SCHED_FIFO, else a higher priority (nice); "
        "each reports what it got (app.services.runtime.place_process)",
    )
    cpu_layout: Literal["split", "isolated", "off"] = Field(
        default="split",
        description="split: guidance and sim each on a CPU of their own, the rest anywhere; isolated: both on "
        "the last CPU, the rest on the others; off: no CPU affinity",
    )
    recording_path: Path | None = Field(
        default=None, description="MCAP file the recorder writes; default recordings/needleguide-<time>.mcap"
    )
    zenoh_config: str | None = Field(
        default=None, description="JSON5 base config (TLS, credentials), e.g. docker/zenoh/client.json5"
    )
    frames: dict[str, str] = Field(
        default_factory=dict,
        description="header frame_id a robot key must carry, by RobotKeys table name (e.g. "
        '{"psm_measured_cp": "PSM1_base"}), where the robot differs from the defaults (app.bus.keys '
        "RobotKeys.frame_of; the dvrk profile adds DVRK_FRAMES)",
    )
    dashboard_rate_hz: float = Field(
        default=60.0,
        ge=10.0,
        le=240.0,
        description="scene updates per second the dashboard sends each browser (app.dashboard.service "
        "DEFAULT_RATE_HZ; 30 or more for five viewers); below 30 for software-rendered browsers on loaded CPUs",
    )
    dashboard_port: int = Field(
        default=8080, ge=1, le=65535, description="port of the 3D dashboard (viser) on 127.0.0.1 the front door proxies"
    )
    dashboard_secret: SecretStr | None = Field(
        default=None,
        description="what the front door presents to the dashboard on every proxied request (app.dashboard.gate); "
        "`needleguide up` makes a fresh one per run; set it only where the two are started apart (containers)",
    )

    @field_validator("connect")
    @classmethod
    def _explicit(cls, endpoint: str) -> str:
        try:
            check_endpoints("connect", endpoint)
        except SessionError as exc:
            raise ValueError(str(exc)) from exc
        return endpoint

    @field_validator("dashboard_secret")
    @classmethod
    def _long_secret(cls, secret: SecretStr | None) -> SecretStr | None:
        if secret is not None and len(secret.get_secret_value()) < MIN_SECRET_CHARS:
            raise ValueError(f"dashboard_secret needs at least {MIN_SECRET_CHARS} characters (32 random bytes)")
        return secret

    @field_validator("teleoperation_registration_xyzw")
    @classmethod
    def _unit_quaternion(cls, q: tuple[float, float, float, float] | None) -> tuple[float, float, float, float] | None:
        if q is None:
            return q
        norm = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else math.nan
        if not abs(norm - 1.0) < 1e-3:
            raise ValueError(f"teleoperation_registration_xyzw must be a finite unit quaternion, got {list(q)}")
        return q

    @field_validator("frames")
    @classmethod
    def _framed_keys(cls, frames: dict[str, str]) -> dict[str, str]:
        unknown = sorted(set(frames) - set(FRAMED_KEY_NAMES))
        if unknown:
            raise ValueError(f"frames names unknown robot keys {unknown}; one of {', '.join(FRAMED_KEY_NAMES)}")
        return frames

    def teleoperation_registration(self) -> np.ndarray | None:
        """R_c of eq. (18) from ``teleoperation_registration_xyzw`` (3x3), or None when it is to be learned."""
        q = self.teleoperation_registration_xyzw
        if q is None:
            return None
        v = np.asarray(q, dtype=float)
        return matrix_from_quaternion_xyzw(v / np.linalg.norm(v))

    def robot_frames(self) -> tuple[tuple[FramedKeyName, str], ...]:
        """The frame overrides of this profile: DVRK_FRAMES for a real dVRK, then ``frames``."""
        chosen = {**(DVRK_FRAMES if self.profile == "dvrk" else {}), **self.frames}
        return tuple((name, chosen[name]) for name in FRAMED_KEY_NAMES if name in chosen)

    def bus_keys(self) -> BusKeys:
        robot = RobotKeys(prefix=self.robot_prefix, psm=self.psm, mtm=self.mtm, frames=self.robot_frames())
        return BusKeys(robot, AppKeys())
