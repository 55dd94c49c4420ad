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


def test_the_map_built_from_a_flight_s_own_frames_matches_the_scenario(tmp_path: Path) -> None:
    """The frames a flight's camera rendered (a lockstep flight from the thesis start, every
    fourth frame saved as it came off the simulated camera) mapped by `cfvision map FOLDER`
    give every marker the flight saw with another one where the scenario put it: within 1 cm
    and 1 degree."""
    import json
    import math

    import cv2
    import numpy as np

    from cfvision.sim.camera.camera import SimCamera

    scenario = Scenario.from_file(SCENARIO)
    frames = tmp_path / "frames"
    frames.mkdir()
    capture = SimCamera.capture
    count = [0]

    def saving(self: SimCamera, t_s: float) -> object:
        got = capture(self, t_s)
        if got is not None:
            if count[0] % 4 == 0:
                cv2.imwrite(str(frames / f"{count[0]:05d}.png"), got[0])
            count[0] += 1
        return got

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(SimCamera, "capture", saving)
        flight = fly_lockstep(
            scenario,
            load_config(None),
            seed=4,
            charge_processing=False,
            fixed_processing_s=FIXED_PROCESSING_S,
        )
    assert flight.landing is not None
    calib = tmp_path / "calib.yaml"
    scenario.camera.calibration(scenario.source_dir).save(calib)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["map", str(frames), "--dict", "ARUCO_MIP_36h12", "--marker-length", "0.2",
                     "--length", "7=0.15", "--length", "12=0.25", "--length", "3=0.16",
                     "--calib", str(calib), "--origin", "24", "--out",
                     str(tmp_path / "map.yaml"), "--json"])  # fmt: skip
    assert code == 0
    summary = json.loads(out.getvalue())
    truth = scenario.true_marker_poses()
    mapped = {m["id"]: m for m in summary["markers"]}
    assert len(mapped) >= 3, sorted(mapped)  # the target and at least two others
    for marker_id, m in mapped.items():
        R_true, t_true = truth[marker_id]
        R, _ = cv2.Rodrigues(np.array(m["rvec"], dtype=np.float64))
        cos = (np.trace(R_true.T @ R) - 1.0) / 2.0
        angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
        assert np.linalg.norm(np.array(m["t_m"]) - t_true) < 0.01, marker_id
        assert angle < 1.0, marker_id
    assert summary["reprojection_rms_px"] < 0.5
