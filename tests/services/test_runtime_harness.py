"""The service runtime and the headless harness with real processes on a real router."""

from __future__ import annotations

import os
import signal
import sys
import time

from app.bus.schemas import GuidanceEnable, JsonCodec
from app.services.harness import HeadlessSystem


def _idle_service(name: str, connect: str) -> list[str]:
    """A real service process (runtime, session, liveliness token) whose body just waits to stop."""
    code = (
        "import sys; from app.services.runtime import run_service; from app.services.settings import Settings; "
        f"sys.exit(run_service({name!r}, Settings(connect={connect!r}), lambda ctx: ctx.stop.wait()))"
    )
    return [sys.executable, "-c", code]


def _echo_service(name: str, connect: str) -> list[str]:
    """Republishes every guidance_enable command on needleguide/test/echo (to test wait_for/publish)."""
    code = f"""
import sys
from app.bus.schemas import GuidanceEnable, JsonCodec
from app.bus.session import EVENT, declare_publisher, declare_subscriber
from app.services.runtime import run_service
from app.services.settings import Settings

def body(ctx):
    codec = JsonCodec(GuidanceEnable)
    pub = declare_publisher(ctx.session, "needleguide/test/echo", codec, qos=EVENT)
    sub = declare_subscriber(ctx.session, ctx.keys.app.command("guidance_enable"), codec,
                             lambda r: pub.put(r.message), counters=ctx.counters)
    ctx.on_close(sub.close)
    ctx.on_close(pub.close)
    ctx.stop.wait()

sys.exit(run_service({name!r}, Settings(connect={connect!r}), body))
"""
    return [sys.executable, "-c", code]


def test_services_announce_themselves_and_a_restart_shows_on_the_bus() -> None:
    with HeadlessSystem(services=("sim", "optimiser"), command=_idle_service) as system:
        assert system.alive() >= {"sim", "optimiser"}
        pid = system.launcher.services["sim"].pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        system.wait_alive(["sim"], timeout_s=15, alive=False)  # the token of a killed process vanishes
        system.wait_alive(["sim"], timeout_s=30)  # and the supervisor brings it back
        assert system.launcher.services["sim"].restarts == 1
        assert "optimiser" in system.alive()
    assert "stopped" in system.log.getvalue()


def test_sigterm_stops_a_service_cleanly() -> None:
    with HeadlessSystem(services=("sim",), command=_idle_service) as system:
        proc = system.launcher.services["sim"].process
        assert proc is not None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0  # run_service closed everything and returned 0
        system.wait_alive(["sim"], timeout_s=10, alive=False)


def test_publish_and_wait_for_round_trip_through_a_service() -> None:
    with HeadlessSystem(services=("guidance",), command=_echo_service) as system:
        codec = JsonCodec(GuidanceEnable)
        with system.expect("needleguide/test/echo", codec, lambda m: m.enabled) as echo:

            def enable() -> GuidanceEnable:
                return GuidanceEnable(stamp=time.time(), enabled=True)

            assert system.command_until(system.keys.app.command("guidance_enable"), codec, enable, echo).enabled
