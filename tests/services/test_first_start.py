"""`needleguide bench first-start`: it starts `needleguide up`, sees the first optimum on the state API, stops it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

SLACK_S = 600.0  # the whole benchmark's bound on a loaded machine (no timing is asserted)


@pytest.mark.slow
def test_first_start_reports_the_first_optimum_and_the_launcher_lines() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "bench", "first-start", "--json"],
        capture_output=True,
        text=True,
        timeout=SLACK_S,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    figures = json.loads(done.stdout)
    assert figures["cold"] is False and figures["cache_files_removed"] == 0
    assert figures["seconds_to_front_door"] is not None and figures["seconds_to_kernels_ready"] is not None
    # the kernel step comes first, the front door next, the optimum last (it is read through the front door)
    assert figures["seconds_to_kernels_ready"] <= figures["seconds_to_front_door"]
    assert figures["seconds_to_front_door"] <= figures["seconds_to_first_optimum"]
    output = "\n".join(figures["launcher_output"])
    assert "started optimiser" in output and "sign in as observer" in output and output.rstrip().endswith("stopped")
