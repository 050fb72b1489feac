"""What every request reaches through ``request.app.state.ctx``: settings, bus view, records, caches."""

from __future__ import annotations

from dataclasses import dataclass

from app.api.attempts import AttemptTracker
from app.api.auth import CommandRateLimiter, TokenTable
from app.api.busview import BusView
from app.api.costmaps import CostmapCache
from app.api.records import RecordsDB
from app.api.settings import ApiSettings
from app.services.settings import Settings

__all__ = ["ApiContext"]


@dataclass
class ApiContext:
    settings: Settings
    api: ApiSettings
    tokens: TokenTable
    limiter: CommandRateLimiter
    bus: BusView
    db: RecordsDB
    attempts: AttemptTracker
    costmaps: CostmapCache
    scenario: str
    interrupted_at_start: int = 0  # unfinished attempts found (and marked interrupted) at start-up
