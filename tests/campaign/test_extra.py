"""Without the ``campaign`` extra, ``needleguide campaign`` stops at once with status 2 and names the extra, and
no item ends in ``raised`` for a missing package. The plain install is simulated in a fresh interpreter whose
import system refuses hypothesis and schemathesis (a meta path finder), as if they were not installed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from app.campaign.extra import CAMPAIGN_PACKAGES, missing_packages, require_campaign_extra

ROOT = Path(__file__).resolve().parents[2]
# Prepended to the child's code: hypothesis and schemathesis (and their submodules) cannot be imported.
WITHOUT_THE_EXTRA = f"""
import importlib.abc, sys
BLOCKED = {CAMPAIGN_PACKAGES!r}
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, NotInstalled())
"""


def _child(code: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", WITHOUT_THE_EXTRA + code],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=300,
    )


def test_without_the_extra_the_campaign_stops_at_once_with_status_2_naming_it() -> None:
    done = _child("from app.cli import main\nsys.exit(main(['campaign', '--minutes', '1', '--json']))")
    assert done.returncode == 2, done.stderr
    assert "needs the 'campaign' extra (hypothesis, schemathesis not installed)" in done.stderr
    assert "pip install -e '.[campaign]'" in done.stderr
    assert "[campaign] " not in done.stderr and done.stdout == ""  # no item started, nothing printed as a result


def test_an_item_that_misses_a_package_names_the_extra_and_does_not_end_in_raised() -> None:
    code = (
        "import json\nfrom app.campaign.runner import run_campaign\n"
        "print(json.dumps(run_campaign(minutes=1, short=True, only=['fuzz'])['items']))"
    )
    done = _child(code)
    assert done.returncode == 0, done.stderr
    (item,) = json.loads(done.stdout.splitlines()[-1])
    assert item["failed_checks"] == ["campaign_extra_installed"] and "raised" not in item["checks"]
    assert "pip install -e '.[campaign]'" in item["notes"][0]


def test_with_the_extra_nothing_is_missing() -> None:
    assert missing_packages() == []
    require_campaign_extra()


def test_the_extra_is_declared_and_kept_in_dev() -> None:
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    pinned = {requirement.split("==")[0] for requirement in extras["campaign"]}
    assert pinned == set(CAMPAIGN_PACKAGES)
    assert set(extras["campaign"]) <= set(extras["dev"])  # the tests use them too, at the same pins
