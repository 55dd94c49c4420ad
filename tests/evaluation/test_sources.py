"""`cfvision eval --sweep-sources FILE`: a scenario's error sources, none, each alone and all,
as points of a sweep whose overrides reach the flights."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from cfvision import cli
from cfvision.evaluation.overrides import scenario
from cfvision.evaluation.sources import ALL, GROUPS, NONE, sources
from cfvision.sim.world.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
REALISTIC = ROOT / "scenarios" / "realistic.toml"


def test_every_key_of_the_file_is_in_one_source_and_all_is_the_file() -> None:
    found = sources(REALISTIC)
    names = list(found)
    assert names[0] == NONE and names[-1] == ALL and found[NONE] == ()
    each = [k for n in names[1:-1] for k, _ in found[n]]
    assert len(each) == len(set(each))  # no key in two sources
    assert {"calibration", "camera mount", "air", "flow drift"} <= set(names)
    # the goal the landings are held to is no error: in `all` only
    assert not [n for n in names if n.startswith("goal")]
    assert sorted(each + [k for k, _ in found[ALL] if k.startswith("goal.")]) == sorted(
        k for k, _ in found[ALL]
    )
    assert any(k.startswith("goal.") for k, _ in found[ALL])
    # on the thesis scenario, all of them is the realistic scenario itself
    everything = scenario(None, found[ALL])
    assert dataclasses.replace(everything, name="x", source_dir=None) == dataclasses.replace(
        Scenario.from_file(REALISTIC), name="x", source_dir=None
    )
    # and one source alone changes only its own keys
    mount = scenario(None, found["camera mount"])
    assert mount.camera.mount_yaw_deg == Scenario.from_file(REALISTIC).camera.mount_yaw_deg
    assert mount.camera.noise_sigma == Scenario().camera.noise_sigma
    assert mount.marker == Scenario().marker


def test_a_key_no_group_names_is_a_source_of_its_own(tmp_path: Path) -> None:
    path = tmp_path / "two.toml"
    path.write_text('name = "x"\nphysics_rate_hz = 1000\n[camera]\nmount_yaw_deg = 2.0\n')
    found = sources(path)
    assert list(found) == [NONE, "camera mount", "physics_rate_hz", ALL]
    assert found["physics_rate_hz"] == (("physics_rate_hz", 1000),)
    assert all(n in dict(GROUPS) or n in (NONE, ALL, "physics_rate_hz") for n in found)


def test_each_source_reaches_its_flights(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two sources that show in a flight that times out early: the camera's frame rate, and
    the mission timeout's own clock unchanged at every point."""
    path = tmp_path / "errors.toml"
    path.write_text("[camera]\nframe_rate_hz = 15.0\nmount_yaw_deg = 1.0\n")
    config = tmp_path / "short.toml"
    config.write_text("[flight]\nmission_timeout_s = 5\n")
    out = tmp_path / "out"
    argv = ["eval", "--trials", "1", "--seed", "2", "--workers", "1",
            "--fixed-processing-ms", "3", "--config", str(config),
            "--sweep-sources", str(path), "--json", "--out", str(out)]  # fmt: skip
    assert cli.main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["keys"] == ["sources"]
    (axis,) = doc["axes"]
    assert axis["values"] == [NONE, "camera mount", "camera.frame_rate_hz", ALL]
    assert axis["sets"]["camera.frame_rate_hz"] == {"camera.frame_rate_hz": 15.0}
    per_point = json.loads((out / "sweep_trials.json").read_text(encoding="utf-8"))
    rates = {p["values"]["sources"]: p["trials"][0]["rate_hz_mean"] for p in per_point}
    assert rates[NONE] == pytest.approx(30.0, rel=0.03)
    assert rates["camera mount"] == pytest.approx(30.0, rel=0.03)
    assert rates["camera.frame_rate_hz"] == pytest.approx(15.0, rel=0.03)
    assert rates[ALL] == pytest.approx(15.0, rel=0.03)
    table = (out / "sweep.txt").read_text(encoding="utf-8")
    assert any(line.split()[:2] == ["camera", "mount"] for line in table.splitlines())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "sets no key"),
        ("[goal]\nmin_within_5cm_fraction = 0.9\n", "sets no error source"),
        ("[camera]\nmount_yaw_deg = 99.0\n", "the source 'camera mount'"),
        ("[camera\n", "--sweep-sources"),
    ],
)
def test_bad_source_files_are_refused_before_any_trial(
    text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "never"
    assert cli.main(["eval", "--sweep-sources", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
