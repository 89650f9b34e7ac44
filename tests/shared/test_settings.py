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


def test_every_bad_field_is_one_line_naming_it(tmp_path, monkeypatch):
    monkeypatch.setenv("HUMANAV_CONTROLLER__A0", "abc")
    monkeypatch.setenv("HUMANAV_MOTOR__RATE_HZ", "-1")
    monkeypatch.setenv("HUMANAV_CONTROLLER__AO", "3")  # a typo of a field
    monkeypatch.setenv("HUMANAV_CONTROLER__B0", "3")  # a typo of a section (pydantic-settings would ignore it)
    monkeypatch.setenv("HUMANAV_LOG_LEVEL", "DEBUG")  # not a settings field: no "__", never an error
    with pytest.raises(SettingsError) as e:
        load_settings()
    lines = e.value.problems
    assert len(lines) == 4 and all("\n" not in ln for ln in lines), lines
    by = {ln.split(":")[0]: ln for ln in lines}
    assert "HUMANAV_CONTROLLER__A0='abc'" in by["controller.a0"] and "valid number" in by["controller.a0"]
    assert "greater than 0" in by["motor.rate_hz"] and "HUMANAV_MOTOR__RATE_HZ='-1'" in by["motor.rate_hz"]
    assert "unknown setting" in by["controller.ao"] and "did you mean 'a0'" in by["controller.ao"]
    assert "unknown settings section 'controler'" in by["HUMANAV_CONTROLER__B0"] and "'controller'" in by["HUMANAV_CONTROLER__B0"]
    for k in ("HUMANAV_CONTROLLER__A0", "HUMANAV_MOTOR__RATE_HZ", "HUMANAV_CONTROLLER__AO", "HUMANAV_CONTROLER__B0"):
        monkeypatch.delenv(k)
    f = tmp_path / "cfg.toml"
    f.write_text("[record]\nsplit_s = 0\n")
    monkeypatch.setenv("HUMANAV_CONFIG", str(f))
    with pytest.raises(SettingsError) as e:
        load_settings()
    (line,) = e.value.problems
    assert line.startswith("record.split_s: ") and str(f) in line


def test_record_settings_defaults():
    r = load_settings().record
    assert r.keys == ["**"] and r.continuous and r.dir is None and r.snapshot_s == 30.0
    assert set(r.snapshot_on) == {"disengaged", "degraded", "stale", "fault", "api"}
