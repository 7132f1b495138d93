from pathlib import Path

import pytest
from pydantic import ValidationError

from services.settings import Settings


def test_environment_and_overrides(monkeypatch):
    monkeypatch.setenv("ENACT_ZENOH_CONNECT", "tcp/10.0.0.1:7447, tcp/10.0.0.2:7447")
    monkeypatch.setenv("ENACT_API_PORT", "9001")
    monkeypatch.setenv("ENACT_CHECKPOINT_DIR", "/tmp/ck")
    settings = Settings()
    assert settings.zenoh_connect == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert settings.api_port == 9001 and settings.checkpoint_dir == Path("/tmp/ck")
    flagged = settings.with_overrides(api_port=9002, zenoh_connect=None)
    assert flagged.api_port == 9002 and flagged.zenoh_connect == settings.zenoh_connect


def test_bad_settings_are_refused(monkeypatch):
    monkeypatch.setenv("ENACT_SIM_MODE", "warp")
    with pytest.raises(ValidationError):
        Settings()
