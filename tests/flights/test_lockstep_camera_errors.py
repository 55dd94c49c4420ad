"""The camera-side error sources in whole flights: what the mission is given (calibration,
frame stamps, marker size) is what the scenario's errors make of the truth, in lockstep and in
real time alike."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from cfvision.flights import realtime
from cfvision.flights.lockstep import fly_lockstep
from cfvision.flights.simulated import told_calibration
from cfvision.mission.config import load_config
from cfvision.sim.camera import miscalibration
from cfvision.sim.world.scenario import Scenario
from tests.helpers.lockstep_flights import FIXED_PROCESSING_S

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "camera-errors.toml"
SEED = 5


def test_a_flight_with_the_camera_errors_gives_the_mission_what_a_real_one_would(
    tmp_path: Path,
) -> None:
    scenario = Scenario.from_file(SCENARIO)
    config = load_config(None).replace("flight", mission_timeout_s=10.0)
    flight = fly_lockstep(
        scenario,
        config,
        seed=SEED,
        charge_processing=False,
        fixed_processing_s=FIXED_PROCESSING_S,
        log_dir=tmp_path,
    )
    # told the printed marker's nominal size, not the 1 % larger truth
    assert flight.config.marker.length_m == 0.2
    assert scenario.scene().marker.size_m == 0.202
    # the calibration errors drawn for the flight's seed, in its summary
    drawn = miscalibration.draw(scenario.camera.calibration_error, SEED)
    assert flight.summary["sim"]["calibration_error"] == drawn.as_dict()
    assert drawn.focal_rel != 0.0
    # receiver stamps: every frame's capture time is its arrival less the assumed 0.1 s,
    # though the link's true latency jitters by up to 10 ms
    with open(tmp_path / "flight.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["t_capture_s"] not in ("", "nan")]
    assert len(rows) > 50
    for r in rows:
        latency_ms = float(r["video_latency_ms"])
        assert latency_ms == pytest.approx(1000.0 * config.camera.video_latency_s, abs=1e-3)


class _StopError(Exception):
    pass


def test_real_time_gives_the_mission_the_told_calibration(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`cfvision fly` in the simulator hands the detector the calibration with the drawn
    errors (the same as lockstep's for the seed), while the camera renders the true lens."""
    scenario = Scenario.from_file(SCENARIO)
    seen = {}

    def detector(config: object, calibration: object, backend: str) -> None:
        seen["calibration"] = calibration
        raise _StopError

    monkeypatch.setattr(realtime, "VisionDetector", detector)
    rigs = []
    with pytest.raises(_StopError):
        realtime.fly(
            realtime.FlightOptions(
                scenario_obj=scenario,
                seed=SEED,
                log_dir=tmp_path / "log",
                on_sim_start=rigs.append,
            )
        )
    lens = rigs[0].calibration
    told, _ = told_calibration(scenario, lens, SEED)
    got = seen["calibration"]
    assert (got.camera_matrix == told.camera_matrix).all()
    assert (got.dist_coeffs == told.dist_coeffs).all()
    assert not (got.camera_matrix == lens.camera_matrix).all()


def test_real_time_stamps_frames_as_a_receiver_does(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With `frame_timestamps = "receiver"` the real-time flight's frames reach the mission
    stamped arrival less its assumed latency, as lockstep stamps them: the true latency (0.1 s
    plus up to 10 ms of jitter, plus the delivery thread's own delay) does not show."""
    import time

    scenario = Scenario.from_file(SCENARIO)
    put: list[object] = []

    class RecordingSlot(realtime.LatestFrameSlot):
        def put(self, frame: object) -> None:  # type: ignore[override]
            put.append(frame)
            super().put(frame)  # type: ignore[arg-type]

    def detector(config: object, calibration: object, backend: str) -> None:
        time.sleep(0.6)  # frames arrive meanwhile
        raise _StopError

    monkeypatch.setattr(realtime, "LatestFrameSlot", RecordingSlot)
    monkeypatch.setattr(realtime, "VisionDetector", detector)
    with pytest.raises(_StopError):
        realtime.fly(
            realtime.FlightOptions(scenario_obj=scenario, seed=SEED, log_dir=tmp_path / "log")
        )
    assert len(put) >= 5
    for frame in put:
        assert frame.latency_s == pytest.approx(0.1, abs=1e-9)  # type: ignore[attr-defined]


def test_lockstep_gives_the_mission_the_config_s_own_calibration_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A mission config that names a calibration file flies with that file in lockstep as in
    real time (a user's own calibration of the lens), not with the scenario's drawn errors;
    a file that cannot be read is a clear error before anything flies."""
    import numpy as np

    from cfvision.flights import lockstep
    from cfvision.vision.calibration import CalibrationError, CameraCalibration

    lens = CameraCalibration.thesis_default()
    K = lens.camera_matrix.copy()
    K[0, 0] *= 1.02  # a 2 % focal error of the user's own
    own = CameraCalibration(K, lens.dist_coeffs, lens.image_size, name="own")
    path = tmp_path / "own.yaml"
    own.save(path)
    seen = {}

    def detector(config: object, calibration: CameraCalibration, backend: str) -> None:
        seen["calibration"] = calibration
        raise _StopError

    monkeypatch.setattr(lockstep, "VisionDetector", detector)
    scenario = Scenario.from_file(SCENARIO)
    config = load_config(None).replace("camera", calibration_file=str(path))
    with pytest.raises(_StopError):
        fly_lockstep(scenario, config, seed=SEED, charge_processing=False)
    assert np.allclose(seen["calibration"].camera_matrix, K)
    with pytest.raises(CalibrationError, match=r"missing\.yaml"):
        fly_lockstep(
            scenario,
            load_config(None).replace("camera", calibration_file=str(tmp_path / "missing.yaml")),
            seed=SEED,
            charge_processing=False,
        )
