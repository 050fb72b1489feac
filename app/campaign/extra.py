"""What ``needleguide campaign`` needs beyond a plain install: the ``campaign`` extra of pyproject.toml.

The ``fuzz`` item drives hypothesis and the ``api_fuzz`` item schemathesis; neither is a dependency of the
system itself. :func:`require_campaign_extra` imports each (the way the items will) before any item starts, so
a plain ``pip install -e .`` gets one clear error naming the extra, at once, instead of items that fail on
an import half an hour in.
"""

from __future__ import annotations

import importlib

from app.errors import NeedleGuideError

__all__ = [
    "CAMPAIGN_EXTRA",
    "CAMPAIGN_PACKAGES",
    "MissingCampaignExtra",
    "install_hint",
    "missing_packages",
    "require_campaign_extra",
]

CAMPAIGN_EXTRA = "campaign"  # [project.optional-dependencies] campaign in pyproject.toml
CAMPAIGN_PACKAGES = ("hypothesis", "schemathesis")  # import names of what the extra installs


class MissingCampaignExtra(NeedleGuideError):
    """The campaign's own dependencies are not installed."""


def missing_packages() -> list[str]:
    """The packages of :data:`CAMPAIGN_PACKAGES` that cannot be imported here."""
    missing = []
    for name in CAMPAIGN_PACKAGES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def install_hint(missing: list[str]) -> str:
    return (
        f"needleguide campaign needs the '{CAMPAIGN_EXTRA}' extra ({', '.join(missing)} not installed): "
        f"pip install -e '.[{CAMPAIGN_EXTRA}]'"
    )


def require_campaign_extra() -> None:
    """Raise :class:`MissingCampaignExtra`, naming the extra, unless every campaign package imports."""
    missing = missing_packages()
    if missing:
        raise MissingCampaignExtra(install_hint(missing))
