"""Settings: defaults, environment variables, and the refused default secret."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from server.config import DEFAULT_SECRET_KEY, Settings


def test_defaults(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)  # no stray .env
    for key in ("PNEUWREX_ENV", "PNEUWREX_DATABASE_URL", "PNEUWREX_SECRET_KEY"):
        monkeypatch.delenv(key, raising=False)
    s = Settings()
    assert s.database_url == "sqlite:///./data/pneuwrex.db"
    assert (s.host, s.api_port, s.viewer_port, s.rig) == ("127.0.0.1", 8000, 8080, "sim")
    assert s.env == "development" and s.secret_key == DEFAULT_SECRET_KEY


def test_environment_variables_and_dotenv(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / ".env").write_text("PNEUWREX_API_PORT=9001\n")
    monkeypatch.setenv("PNEUWREX_RIG", "udp://10.0.0.2:5005")
    monkeypatch.setenv("PNEUWREX_TOKEN_LIFETIME_S", "60")
    s = Settings()
    assert s.api_port == 9001 and s.rig == "udp://10.0.0.2:5005" and s.token_lifetime_s == 60


def test_default_secret_refused_outside_development(monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("PNEUWREX_SECRET_KEY", raising=False)
    monkeypatch.setenv("PNEUWREX_ENV", "production")
    with pytest.raises(ValidationError, match="SECRET_KEY"):
        Settings()
    monkeypatch.setenv("PNEUWREX_SECRET_KEY", "a-long-clinic-specific-secret")
    assert Settings().env == "production"


@pytest.mark.parametrize("rig", ["usb", "udp://host", "udp://:5", "udp://h:99999"])
def test_bad_rig_refused(rig: str) -> None:
    with pytest.raises(ValidationError, match="rig"):
        Settings(rig=rig)
