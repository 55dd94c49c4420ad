"""`cfvision sim --aideck-port`: the simulated camera served as an AI-deck stream, read back
by `--camera aideck://` as a deck's would be."""

from __future__ import annotations

import re
import signal
import subprocess
import sys

import cv2
import pytest

from cfvision.camera.aideck import AideckSource
from cfvision.sim.world.scenario import Scenario

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("image_format", ["raw", "jpeg"])
def test_sim_serves_its_camera_as_an_aideck_stream(image_format: str) -> None:
    argv = [sys.executable, "-m", "cfvision.cli", "sim", "--port", "0", "--status-every", "0"]
    argv += ["--aideck-port", "0", "--aideck-format", image_format]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first, second = proc.stdout.readline(), proc.stdout.readline()
        assert "udp://127.0.0.1:" in first, first
        match = re.search(r"aideck://127\.0\.0\.1:\d+", second)
        assert match and f"({image_format})" in second, second
        source = AideckSource(match.group(0))
        frames = []
        for _ in range(40):
            image = source.read()
            if image is not None:
                frames.append(image)
            if len(frames) == 3:
                break
        stats = source.stream_stats()
        source.release()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert len(frames) == 3 and frames[0].shape == (480, 640)
    assert stats["formats"] == [image_format] and stats["packets"]["skipped"] == 0
    # the vehicle on its start spot sees the scenario's marker
    scenario = Scenario()
    dictionary = cv2.aruco.getPredefinedDictionary(
        getattr(cv2.aruco, f"DICT_{scenario.marker.dictionary}")
    )
    detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    _, ids, _ = detector.detectMarkers(frames[-1])
    assert ids is not None and scenario.marker.id in ids.ravel().tolist()


def test_a_bad_aideck_port_is_refused() -> None:
    argv = [sys.executable, "-m", "cfvision.cli", "sim", "--port", "0", "--aideck-port", "70000"]
    result = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2 and "--aideck-port" in result.stderr
