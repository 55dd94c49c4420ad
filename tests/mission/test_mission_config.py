"""Mission configuration: defaults, overrides, and refusals that name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from cfvision.mission.config import ConfigError, load_config, render_markdown

DOC = Path(__file__).resolve().parents[2] / "docs" / "mission-config.md"


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "mission.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_defaults_follow_the_thesis() -> None:
    cfg = load_config()
    assert cfg.flight.hover_height_m == 0.3
    # (the lock time is not the thesis's 1.0 s: AlignConfig.lock_time_s says why)
    assert cfg.approach.standoff_m == 0.15
    assert cfg.marker.id == 24
    assert cfg.marker.dictionary == "DICT_ARUCO_MIP_36H12"
    assert cfg.explicit == frozenset()


def test_a_file_overrides_and_records_what_it_set(tmp_path: Path) -> None:
    cfg = load_config(
        write(tmp_path, "[flight]\nhover_height_m = 0.5\n[marker]\nid = 3\nlength_m = 0.15\n")
    )
    assert cfg.flight.hover_height_m == 0.5
    assert cfg.marker.id == 3 and cfg.marker.length_m == 0.15
    assert cfg.flight.land_duration_s == load_config().flight.land_duration_s
    assert cfg.explicit == {"flight.hover_height_m", "marker.id", "marker.length_m"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[flight]\nhover_hieght_m = 0.3\n", r"flight\.hover_hieght_m: unknown key"),
        ("[fligth]\n", r"fligth: unknown section"),
        ("[flight]\nhover_height_m = 5.0\n", r"flight\.hover_height_m: 5\.0 is out of range"),
        ("[flight]\nhover_height_m = 'high'\n", r"flight\.hover_height_m: expected a number"),
        ("[flight]\nhover_height_m = true\n", r"flight\.hover_height_m: expected a number"),
        ("[flight]\nhover_height_m = nan\n", r"flight\.hover_height_m: must be finite"),
        ("[search]\nconfirm_frames = 2.5\n", r"search\.confirm_frames: expected an integer"),
        ("[marker]\ndictionary = 7\n", r"marker\.dictionary: expected a string"),
        ("flight = 3\n", r"flight: expected a table"),
        ("[safety]\nbattery_land_v = 3.8\n", r"safety\.battery_land_v: 3\.8 must be below"),
        (
            "[approach]\nstandoff_m = 0.06\nblind_final_m = 0.0\n",
            r"safety\.min_forward_m: .* approach\.standoff_m",
        ),
        ("[flight\n", r"not valid TOML"),
        ("[control]\nyaw_kp2 = 1.0\n", r"control\.yaw_kp2: unknown key"),
        ("[control]\nmax_speed_mps = 3.0\n", r"control\.max_speed_mps: 3\.0 is out of range"),
        ("[control]\nn_max = 2.5\n", r"control\.n_max: expected an integer"),
        ("[control]\nstandoff_m = 0.2\n", r"control\.standoff_m: set approach\.standoff_m"),
    ],
)
def test_bad_files_are_refused_naming_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_control_keys_pass_through_to_the_core(tmp_path: Path) -> None:
    from cfvision.mission.build import frame_core_config

    cfg = load_config(
        write(tmp_path, "[control]\nmax_speed_mps = 0.08\n[approach]\nstandoff_m = 0.2\n")
    )
    core = frame_core_config(cfg)
    assert core.max_speed_mps == 0.08
    assert core.standoff_m == pytest.approx(0.2 + cfg.approach.blind_final_m)


def test_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: no such file"):
        load_config(tmp_path / "nope.toml")


def test_replace_is_checked_like_a_file() -> None:
    cfg = load_config().replace("search", timeout_s=5.0)
    assert cfg.search.timeout_s == 5.0
    with pytest.raises(ConfigError, match=r"search\.timeout_s: 0\.0 is out of range"):
        cfg.replace("search", timeout_s=0.0)
    with pytest.raises(ConfigError, match="nosuch: unknown section"):
        cfg.replace("nosuch", x=1)


def test_the_documentation_lists_every_key_with_its_default() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert render_markdown() in text, "docs/mission-config.md is stale: regenerate its tables"


def test_the_blind_stretch_integral_must_leave_the_proportional_part_room() -> None:
    with pytest.raises(ConfigError, match=r"approach\.final_integral_max_mps: 0\.1 must be below"):
        load_config().replace("approach", final_integral_max_mps=0.1, final_speed_mps=0.1)
    ok = load_config().replace("approach", final_integral_max_mps=0.05, final_speed_mps=0.1)
    assert ok.approach.final_integral_max_mps == 0.05
