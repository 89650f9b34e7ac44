import json

import pytest

from shared.settings import SettingsError, load_settings, settings_markdown


def test_paper_defaults():
    s = load_settings()
    c = s.controller
    assert (c.a0, c.a1, c.b0, c.b1, c.beta_a0, c.beta_b0) == (25, 15, 15, 10, 25, 25)
    assert s.windows.n == 12 and s.windows.ds_m == 0.1
    assert s.prm.density_per_m2 == 4 and s.bmap.cell_m == 1.0 and s.classifier.latent == 5


def test_env_and_file_override(tmp_path, monkeypatch):
    f = tmp_path / "cfg.toml"
    f.write_text("[controller]\na0 = 30\nb0 = 11\n")
    monkeypatch.setenv("HUMANAV_CONFIG", str(f))
    monkeypatch.setenv("HUMANAV_CONTROLLER__B0", "12")
    monkeypatch.setenv("HUMANAV_BUS__CONNECT", json.dumps(["tcp/127.0.0.1:9999"]))
    s = load_settings()
    assert s.controller.a0 == 30  # file
    assert s.controller.b0 == 12  # env beats file
    assert s.bus.connect == ["tcp/127.0.0.1:9999"]


def test_bad_values_are_clear(tmp_path, monkeypatch):
    monkeypatch.setenv("HUMANAV_PRM__DENSITY_PER_M2", "-1")
    with pytest.raises(SettingsError, match="density_per_m2"):
        load_settings()
    monkeypatch.delenv("HUMANAV_PRM__DENSITY_PER_M2")
    f = tmp_path / "bad.json"
    f.write_text("{nope")
    monkeypatch.setenv("HUMANAV_CONFIG", str(f))
    with pytest.raises(SettingsError, match="cannot parse"):
        load_settings()


def test_markdown_table_lists_every_section():
    md = settings_markdown()
    for sec in ("bus.robot_id", "controller.a0", "windows.n", "prm.density_per_m2", "motor.watchdog_s"):
        assert f"`{sec}`" in md
