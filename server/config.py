"""One settings object for the service, read from ``PNEUWREX_*`` variables or ``.env``."""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["DEFAULT_SECRET_KEY", "Settings", "get_settings"]

#: The development secret. Refused whenever ``PNEUWREX_ENV`` is not ``development``.
DEFAULT_SECRET_KEY = "pneuwrex-development-secret-change-me"


class Settings(BaseSettings):
    """Service settings.

    Every field can be set as ``PNEUWREX_<FIELD>`` in the environment or in a ``.env``
    file in the working directory, e.g. ``PNEUWREX_DATABASE_URL=postgresql+psycopg://...``.
    Outside development mode (``PNEUWREX_ENV`` other than ``development``) the default
    secret key is refused, so a clinic install cannot run with a published secret.
    """

    model_config = SettingsConfigDict(
        env_prefix="PNEUWREX_", env_file=".env", extra="ignore", frozen=True
    )

    env: str = Field("development", description="development | production | test")
    database_url: str = Field(
        "sqlite:///./data/pneuwrex.db",
        description="SQLAlchemy URL; SQLite files run in WAL mode with foreign keys on",
    )
    host: str = "127.0.0.1"
    api_port: int = Field(8000, ge=1, le=65535)
    viewer_port: int = Field(8080, ge=1, le=65535)
    rig: str = Field("sim", description="'sim' or 'udp://host:port'")
    loop_process: bool = Field(
        True, description="run the 1 kHz loop in a process of its own (docs/architecture.md)"
    )
    secret_key: str = DEFAULT_SECRET_KEY
    token_lifetime_s: float = Field(8 * 3600.0, gt=0.0, description="access token lifetime")
    max_body_bytes: int = Field(1 << 20, gt=0, description="larger request bodies get 413")
    recorder_period_s: float = Field(1.0, gt=0.0, description="telemetry drain period")
    map_snapshot_period_s: float = Field(10.0, gt=0.0, description="map snapshot period")

    @field_validator("rig")
    @classmethod
    def _check_rig(cls, value: str) -> str:
        if value == "sim":
            return value
        if value.startswith("udp://"):
            host, _, port = value[len("udp://") :].rpartition(":")
            if host and port.isdigit() and 0 < int(port) < 65536:
                return value
        raise ValueError("rig must be 'sim' or 'udp://host:port'")

    @model_validator(mode="after")
    def _refuse_default_secret(self) -> Settings:
        if self.env != "development" and self.secret_key == DEFAULT_SECRET_KEY:
            raise ValueError(
                "PNEUWREX_SECRET_KEY must be set when PNEUWREX_ENV is not 'development'"
            )
        if len(self.secret_key) < 16:
            raise ValueError("PNEUWREX_SECRET_KEY must be at least 16 characters")
        return self


def get_settings(**overrides: object) -> Settings:
    """Read the settings from the environment (and ``.env``), with explicit overrides."""
    return Settings(**overrides)  # type: ignore[arg-type]
