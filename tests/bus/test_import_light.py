"""``import app.bus`` (keys, schemas, codecs) loads no zenoh: tools that only read or write messages, and
the pure rooms below the services, can use the wire's definitions without the transport."""

from __future__ import annotations

import subprocess
import sys


def test_importing_the_bus_package_loads_no_transport_or_ui() -> None:
    probe = (
        "import sys, app.bus, app.bus.keys, app.bus.schemas, app.bus.codec; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'viser', 'fastapi', 'uvicorn')))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_session_module_does_load_zenoh() -> None:
    """The probe above can fail: the one module that opens sessions pulls zenoh in."""
    probe = "import sys, app.bus.session; print('zenoh' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "True"
