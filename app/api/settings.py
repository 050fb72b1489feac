"""Settings of the front door (environment prefix ``NEEDLEGUIDE_API_``) and the embedded default's tokens.

Tokens map to a role and a user name: ``NEEDLEGUIDE_API_TOKENS='{"<token>": {"role": "trainee", "user": "alice"}}'``.
With none configured, :func:`generate_tokens` makes one fresh random token per role, as Jupyter does, and
:func:`sign_in_links` gives the links the launcher prints.
"""

from __future__ import annotations

import secrets
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.permissions import Role

__all__ = ["DEFAULT_PORT", "ROLES", "ApiSettings", "Role", "TokenGrant", "generate_tokens", "sign_in_links"]

ROLES: tuple[Role, ...] = tuple(Role)  # what each may do: app.permissions
DEFAULT_PORT = 8470
MIN_TOKEN_CHARS = 16  # a guessable token is no token; generated ones have 43 (32 random bytes)
WEB_DIR = Path(__file__).resolve().parents[2] / "web"


class TokenGrant(BaseModel):
    """Who holds a token: a role and the user name the training records carry."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    role: Role
    user: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")]


class ApiSettings(BaseSettings):
    """The front door's own settings; the bus endpoint and scenario come from the system's ``Settings``."""

    model_config = SettingsConfigDict(env_prefix="NEEDLEGUIDE_API_", extra="forbid", frozen=True)

    host: str = Field(
        default="127.0.0.1",
        pattern=r"^[0-9A-Za-z.:\-]{1,253}$",
        description="address to bind; only a container that publishes the port on the host's loopback sets 0.0.0.0",
    )
    port: int = Field(default=DEFAULT_PORT, ge=1, le=65535, description="TCP port")
    tokens: dict[str, TokenGrant] = Field(default_factory=dict, description="token -> role and user")
    database_url: str = Field(default="sqlite:///records/needleguide.sqlite3", description="sqlite:///PATH")
    allowed_origins: list[str] = Field(
        default_factory=list, description="origins allowed to change state; default: the front door's own"
    )
    cors_origins: list[str] = Field(default_factory=list, description="CORS is closed unless origins are listed")
    max_body_bytes: int = Field(default=64 * 1024, ge=1024, le=16 * 1024 * 1024)
    command_rate_per_s: float = Field(default=20.0, gt=0.0, le=1000.0, description="commands per token per second")
    command_burst: int = Field(default=20, ge=1, le=1000)
    recordings_dir: Path = Path("recordings")
    web_dir: Path = WEB_DIR
    accept_timeout_s: float = Field(default=5.0, gt=0.0, le=60.0, description="wait for grasp/taken")
    stitch_timeout_s: float = Field(default=30.0, gt=0.0, le=300.0, description="wait for stitch/outcome")
    confirm_timeout_s: float = Field(default=3.0, gt=0.0, le=30.0, description="wait for a service to confirm")
    dashboard_timeout_s: float = Field(
        default=10.0, gt=0.0, le=60.0, description="wait for the proxied 3D dashboard to answer (else 504)"
    )
    costmap_max_grid: int = Field(default=128, ge=2, le=256)
    costmap_cache_size: int = Field(default=8, ge=1, le=64)

    @field_validator("tokens")
    @classmethod
    def _long_enough(cls, tokens: dict[str, TokenGrant]) -> dict[str, TokenGrant]:
        for token in tokens:
            if len(token) < MIN_TOKEN_CHARS:
                raise ValueError(f"every token needs at least {MIN_TOKEN_CHARS} characters")
        return tokens

    @field_validator("database_url")
    @classmethod
    def _sqlite(cls, url: str) -> str:
        if not url.startswith("sqlite:///") or len(url) <= len("sqlite:///"):
            raise ValueError("database_url must be sqlite:///PATH (the embedded records database)")
        return url

    @property
    def database_path(self) -> Path:
        return Path(self.database_url.removeprefix("sqlite:///"))

    @property
    def origins(self) -> tuple[str, ...]:
        """Origins whose pages may change state: the configured ones, else the front door's own."""
        if self.allowed_origins:
            return tuple(self.allowed_origins)
        return (f"http://127.0.0.1:{self.port}", f"http://localhost:{self.port}")

    def with_generated_tokens(self) -> ApiSettings:
        """These settings, with fresh tokens if none are configured (the embedded default)."""
        return self if self.tokens else self.model_copy(update={"tokens": generate_tokens()})


def generate_tokens() -> dict[str, TokenGrant]:
    """One fresh random token per role (32 random bytes each, URL-safe); the user is named after the role."""
    return {secrets.token_urlsafe(32): TokenGrant(role=role, user=role) for role in ROLES}


def sign_in_links(settings: ApiSettings) -> dict[str, str]:
    """``{role: http://127.0.0.1:PORT/?token=...}``, the first token of each role."""
    links: dict[str, str] = {}
    for token, grant in settings.tokens.items():
        links.setdefault(grant.role, f"http://127.0.0.1:{settings.port}/?token={token}")
    return links
