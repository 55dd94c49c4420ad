"""A flight localised against a map of markers: the map `cfvision map --sim` builds of
scenarios/markers.toml, flown in lockstep on each backend. The core uses the other mapped
markers as well as the target (the log's `markers_used` column says so), and the landing is
judged on the simulator's ground truth as any other."""

from __future__ import annotations

import contextlib
import csv
import io
from collections import Counter
from pathlib import Path

import pytest

from cfvision.cli import main
from cfvision.flights.lockstep import fly_lockstep
from cfvision.mission.config import load_config
from cfvision.sim.world.scenario import Scenario
from cfvision.vision.marker_map import MarkerMap
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "markers.toml"
TOLERANCE_M = 0.05


@pytest.fixture(scope="module")
def map_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("map") / "map.yaml"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["map", "--sim", str(SCENARIO), "--out", str(path)]) == 0
    return path


@pytest.mark.parametrize("backend", ["rust", "python"])
def test_a_flight_with_the_map_uses_every_marker_in_view_and_lands(
    map_file: Path, tmp_path: Path, backend: str
) -> None:
    scenario = Scenario.from_file(SCENARIO)
    assert set(MarkerMap.load(map_file).ids) == {24, 7, 12, 3}
    config = load_config(None).replace("marker", map_file=str(map_file))
    flight = fly_lockstep(
        scenario,
        config,
        seed=3,
        backend=backend,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp_path,
    )
    assert not flight.crashed
    assert flight.landing is not None, flight.result.reason
    assert flight.landing.distance_m < TOLERANCE_M
    with (tmp_path / "flight.csv").open(newline="") as fh:
        used = Counter(int(r["markers_used"] or 0) for r in csv.DictReader(fh))
    # the target alone for the last stretch; the others with it (or without it) on the way
    assert used[1] > 0
    assert sum(n for k, n in used.items() if k >= 2) > 20, used
