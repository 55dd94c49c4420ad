"""Every command, every bad input, through the real command line (a subprocess): one line on
stderr naming what is wrong, exit 2, no traceback, nothing written."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from cfvision.config_files import MAX_FILE_BYTES

# Generous: the machine may be busy, and a FIFO that is opened blocks until this runs out.
TIMEOUT_S = 120.0


def cfvision(
    cwd: Path, *args: str, env: dict[str, str] | None = None, prelude: str = ""
) -> subprocess.CompletedProcess[str]:
    """`cfvision ARGS` in `cwd`; `prelude` is Python run first in the same process."""
    code = f"{prelude}\nimport sys\nfrom cfvision.cli import main\nsys.exit(main(sys.argv[1:]))"
    full_env = {k: v for k, v in os.environ.items() if k != "CFVISION_DEBUG"}
    full_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env=full_env,
    )


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def png_claiming(path: Path, width: int, height: int) -> None:
    """A PNG whose header claims width x height (and holds almost no data)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0" * 16))
        + chunk(b"IEND", b"")
    )


@pytest.fixture
def bad(tmp_path: Path) -> Path:
    """A folder of bad inputs; the tests run the command line in it."""
    (tmp_path / "adir").mkdir()
    os.mkfifo(tmp_path / "fifo.toml")
    (tmp_path / "huge.toml").write_bytes(b"# " + b"x" * MAX_FILE_BYTES + b"\n")
    (tmp_path / "deep.toml").write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00name = 1\n")
    (tmp_path / "malformed.toml").write_text("[start\n")
    (tmp_path / "unknown_key.toml").write_text("[start]\nx_mm = 1.0\n")
    (tmp_path / "bad_value.toml").write_text("[flight]\nhover_height_m = 'high'\n")
    (tmp_path / "bad_dict.toml").write_text("[marker]\ndictionary = 'NOPE'\n")
    (tmp_path / "bad_calib_ref.toml").write_text("[camera]\ncalibration_file = 'nope.yaml'\n")
    (tmp_path / "bad_fault.toml").write_text("[[faults]]\nkind = 'gust'\nat_s = [1]\n")
    (tmp_path / "malformed.yaml").write_text("camera_matrix: [[1, 2], [3\n")
    (tmp_path / "deep.json").write_text('{"camera_matrix": ' + "[" * 3000 + "]" * 3000 + "}")
    (tmp_path / "not_an_image.png").write_bytes(b"hello")
    png_claiming(tmp_path / "huge_header.png", 100_000, 100_000)
    png_claiming(tmp_path / "big_header.png", 20_000, 20_000)  # under OpenCV's own limit
    cv2.imwrite(str(tmp_path / "tiny_10x10.png"), np.zeros((10, 10), np.uint8))
    return tmp_path


# (arguments, a piece of the one stderr line): each must exit 2 and write nothing.
CASES = [
    # fly: the README's own example with a missing file, then every kind of bad file
    (["fly", "--scenario", "my.toml"], "--scenario my.toml: no such file"),
    (["fly", "--scenario", "adir"], "--scenario adir: is a directory"),
    (["fly", "--scenario", "fifo.toml"], "--scenario fifo.toml: is a FIFO"),
    (["fly", "--scenario", "/dev/zero"], "--scenario /dev/zero: is a device"),
    (["fly", "--scenario", "huge.toml"], "--scenario huge.toml: too large"),
    (["fly", "--scenario", "deep.toml"], "--scenario deep.toml: not valid TOML: nested too deeply"),
    (["fly", "--scenario", "binary.toml"], "--scenario binary.toml: not UTF-8"),
    (["fly", "--scenario", "malformed.toml"], "--scenario malformed.toml: not valid TOML"),
    (["fly", "--scenario", "unknown_key.toml"], "scenario.start.x_mm: unknown key"),
    (["fly", "--scenario", "bad_fault.toml"], "scenario.faults[0].at_s: must be a number"),
    (["fly", "--config", "unknown_key.toml"], "--config unknown_key.toml: start: unknown section"),
    (["fly", "--config", "bad_value.toml"], "flight.hover_height_m: expected a number"),
    (["fly", "--config", "bad_dict.toml"], "marker.dictionary: unknown dictionary 'NOPE'"),
    (["fly", "--config", "bad_calib_ref.toml"], "camera.calibration_file: calibration file"),
    (["fly", "--uri", "bogus://x"], "--uri: 'bogus://x' is not a Crazyflie URI"),
    (["fly", "--uri", "radio://0/300/2M"], "radio channel must be in [0, 125]"),
    (["fly", "--uri", "udp://localhost"], "--uri: 'udp://localhost' is not a UDP URI"),
    (["fly", "--uri", "radio://0/80/2M", "--scenario", "x.toml"], "--scenario: only for the sim"),
    (["fly", "--uri", "radio://0/80/2M", "--camera", "none.avi"], "--camera: 'none.avi'"),
    (["fly", "--camera", "0"], "--camera: needs --uri"),
    (
        ["fly", "--uri", "radio://0/80/2M", "--sim-in-process"],
        "--sim-in-process: only for the simulator",
    ),
    (["fly", "--seed", "-1"], "--seed: must be in"),
    (["fly", "--cycles", "0"], "--cycles: must be at least 1, got 0"),
    # sim
    (["sim", "--port", "70000"], "--port: must be in [0, 65535]"),
    (["sim", "--status-every", "nan"], "--status-every: must be a finite number"),
    (["sim", "--seed", "-5"], "--seed: must be in"),
    (["sim", "--scenario", "deep.toml"], "--scenario deep.toml: not valid TOML"),
    # eval: everything is checked before the first trial
    (["eval", "--scenario", "unknown_key.toml"], "scenario.start.x_mm: unknown key"),
    (["eval", "--scenario", "malformed.toml"], "--scenario malformed.toml: not valid TOML"),
    (["eval", "--scenario", "fifo.toml"], "--scenario fifo.toml: is a FIFO"),
    (["eval", "--config", "bad_value.toml"], "--config bad_value.toml: flight.hover_height_m"),
    (["eval", "--config", "/dev/zero"], "--config /dev/zero: is a device"),
    (["eval", "--config", "bad_dict.toml"], "marker.dictionary: unknown dictionary"),
    (["eval", "--trials", "0"], "--trials: must be in"),
    (["eval", "--workers", "0"], "--workers: must be in"),
    (["eval", "--rate-limit", "nan"], "--rate-limit: must be a finite number"),
    (["eval", "--fixed-processing-ms", "-1"], "--fixed-processing-ms: must be a finite number"),
    (["eval", "--sweep-rate", "5,fast"], "--sweep-rate: 'fast' is not a number"),
    (["eval", "--out", "binary.toml"], "--out binary.toml: exists and is not a directory"),
    (["eval", "--out", "binary.toml/run"], "--out binary.toml/run: binary.toml is not a dir"),
    # detect: the options and the calibration before any input
    (["detect", "--sample", "--calib", "nope.yaml"], "--calib: calibration file nope.yaml"),
    (["detect", "--sample", "--calib", "malformed.yaml"], "malformed YAML"),
    (["detect", "--sample", "--calib", "deep.json"], "deep.json: nested too deeply"),
    (["detect", "--sample", "--calib", "fifo.toml"], "fifo.toml: is a FIFO"),
    (["detect", "--sample", "--dict", "NOPE"], "--dict: unknown dictionary 'NOPE'"),
    (["detect", "--sample", "--marker-length", "nan"], "--marker-length: must be a finite"),
    (["detect", "--sample", "--id", "-1"], "--id: must be >= 0"),
    (["detect", "--sample", "--id", "100000"], "--id: must be an id in [0, 250)"),
    (["detect", "--sample", "--annotate", "binary.toml"], "--annotate binary.toml: exists"),
    (["detect", "--sample", "--annotate", "binary.toml/out"], "binary.toml is not a directory"),
    (["detect"], "give at least one PATH, or --sample"),
    (["detect", "huge_header.png"], "huge_header.png: cannot decode (its header claims"),
    (["detect", "big_header.png"], "big_header.png: cannot decode (its header claims"),
    (["detect", "not_an_image.png"], "not_an_image.png: not a readable image"),
    (["detect", "fifo.toml"], "fifo.toml: not a regular file"),
    (["detect", "/dev/zero"], "/dev/zero: not a regular file"),
    (["detect", "adir"], "adir: directory has no images or videos"),
    # plot and bench
    (["plot", "nowhere"], "LOGDIR nowhere: no such directory"),
    (["plot", "adir"], "LOGDIR adir: no flight.csv"),
    (["plot", "adir", "--out", "report.xyz"], "--out report.xyz: unknown image type"),
    (["bench", "--only", "gpu"], "--only: unknown section(s) gpu"),
]


@pytest.mark.parametrize(("args", "message"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    bad: Path, args: list[str], message: str
) -> None:
    before = tree(bad)
    proc = cfvision(bad, *args)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"cfvision {args[0]}")
    assert message in lines[0]
    assert proc.stdout == ""
    assert tree(bad) == before  # no evals/, flights/, annotated output, nothing


def test_debug_shows_the_traceback_of_an_input_error(bad: Path) -> None:
    proc = cfvision(bad, "fly", "--scenario", "my.toml", env={"CFVISION_DEBUG": "1"})
    assert proc.returncode == 2
    assert "Traceback" in proc.stderr
    assert proc.stderr.splitlines()[-1] == "cfvision fly: --scenario my.toml: no such file"


def test_detect_reports_the_bad_input_and_processes_the_others(bad: Path) -> None:
    """tiny_10x10.png fails (too small for the detector) in one line; the rendered image
    after it is still processed; the exit status says something failed."""
    from cfvision.sim.camera.render import marker_pose_facing, render_marker_view

    R, t = marker_pose_facing(0.9, yaw_deg=15)
    image, _ = render_marker_view(R, t)
    cv2.imwrite(str(bad / "marker.png"), image)
    proc = cfvision(bad, "detect", "tiny_10x10.png", "marker.png", "--json")
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert line.startswith("cfvision detect: tiny_10x10.png frame 0: ")
    assert "too small" in line
    (rec,) = [json.loads(x) for x in proc.stdout.splitlines()]
    assert rec["path"] == "marker.png"
    (det,) = rec["detections"]
    assert det["id"] == 24 and "pose" not in det  # no calibration given: corners only
    # and with the thesis calibration the frame size must match it
    proc = cfvision(bad, "detect", "tiny_10x10.png", "marker.png", "--json", "--calib", "thesis")
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert "tiny_10x10.png frame 0: 10x10 pixels, but the calibration is for 640x480" in line
    (rec,) = [json.loads(x) for x in proc.stdout.splitlines()]
    assert rec["detections"][0]["pose"]["distance_m"] == pytest.approx(0.9, abs=0.01)


def test_detect_directory_means_its_images_and_videos_sorted(bad: Path) -> None:
    from cfvision.sim.camera.render import marker_pose_facing, render_marker_view

    media = bad / "media"
    media.mkdir()
    distances = {"b.png": 0.7, "a.jpg": 1.1}
    for name, d in distances.items():
        R, t = marker_pose_facing(d)
        image, _ = render_marker_view(R, t)
        cv2.imwrite(str(media / name), image)
    writer = cv2.VideoWriter(str(media / "c.avi"), cv2.VideoWriter.fourcc(*"MJPG"), 10, (640, 480))
    for d in (1.0, 0.8):
        R, t = marker_pose_facing(d)
        image, _ = render_marker_view(R, t)
        writer.write(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    writer.release()
    (media / "notes.txt").write_text("not an image")
    (media / "sub").mkdir()
    proc = cfvision(bad, "detect", "media", "--json", "--calib", "thesis")
    assert proc.returncode == 0, proc.stderr
    recs = [json.loads(x) for x in proc.stdout.splitlines()]
    got = [(Path(r["path"]).name, r["frame"]) for r in recs]
    assert got == [("a.jpg", 0), ("b.png", 0), ("c.avi", 0), ("c.avi", 1)]
    want = [1.1, 0.7, 1.0, 0.8]
    for rec, d in zip(recs, want, strict=True):
        assert rec["detections"][0]["pose"]["distance_m"] == pytest.approx(d, abs=0.02)


def test_detect_sample_needs_no_files_and_annotate_names_what_it_wrote(tmp_path: Path) -> None:
    proc = cfvision(tmp_path, "detect", "--sample", "--annotate", "out")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    lines = proc.stdout.splitlines()
    written = [line.removeprefix("annotated: ") for line in lines if line.startswith("annotated")]
    assert written == [str(Path("out") / "sample_annotated.png"),
                       str(Path("out") / "sample_clip_annotated.avi")]  # fmt: skip
    assert all((tmp_path / w).is_file() and (tmp_path / w).stat().st_size > 0 for w in written)
    assert cv2.imread(str(tmp_path / written[0])) is not None
    # every frame's estimate is close to the distance it was rendered at
    proc = cfvision(tmp_path, "detect", "--sample", "--json")
    recs = [json.loads(x) for x in proc.stdout.splitlines()]
    assert [r["path"] for r in recs].count("sample:image") == 1
    assert len([r for r in recs if r["path"] == "sample:clip"]) >= 5
    for r in recs:
        (det,) = r["detections"]
        assert det["id"] == 24
        assert det["pose"]["distance_m"] == pytest.approx(r["truth"]["distance_m"], abs=0.02)


def test_bench_without_the_bench_extra_skips_the_baseline_and_measures_the_rest(
    tmp_path: Path,
) -> None:
    """As after a plain `pip install .`: filterpy and simple-pid cannot be imported."""
    block = "import sys\nsys.modules['filterpy'] = None\nsys.modules['simple_pid'] = None"
    proc = cfvision(tmp_path, "bench", "--quick", "--only", "core,loop", "--json", prelude=block)
    assert proc.returncode == 0, proc.stderr
    assert "ModuleNotFoundError" not in proc.stderr and "Traceback" not in proc.stderr
    (note,) = proc.stderr.splitlines()
    assert "skipped" in note and "cfvision[bench]" in note
    report = json.loads(proc.stdout)
    loop = report["loop"]
    assert "cfvision[bench]" in loop["thesis_baseline"]["skipped"]
    for backend in ("rust", "python"):
        assert loop[backend]["rate_hz"] > 0.0
        assert report["stages"][backend]["core_frame"] > 0.0
    assert loop["rust_vs_python"] == pytest.approx(
        loop["rust"]["rate_hz"] / loop["python"]["rate_hz"]
    )
    assert loop["targets"]["met"] is None
    assert "filterpy_kalman_step_skipped" in report["baselines"]
    assert report["baselines"]["opencv_solvepnp_ippe_square"] > 0.0
    assert tree(tmp_path) == set()


def test_bench_keeps_what_it_measured_when_a_section_fails(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from cfvision import cli
    from cfvision.commands import bench

    def fake_runner(section: str, real_photos: str | None = None):  # type: ignore[no-untyped-def]
        def run(quick: bool) -> dict[str, object]:
            if section == "vision":
                raise RuntimeError("the renderer broke")
            return {"stages": {"rust": {"core_frame": 1.0}}} if section == "core" else {}

        return run

    monkeypatch.setattr(bench, "_runner", fake_runner)
    assert cli.main(["bench", "--only", "core,vision,loop", "--json"]) == 1
    out = capsys.readouterr()
    report = json.loads(out.out)
    assert report["stages"]["rust"]["core_frame"] == 1.0
    assert report["failed"] == {"vision": "RuntimeError: the renderer broke"}
    (line,) = out.err.splitlines()
    assert line == "cfvision bench: section vision failed: RuntimeError: the renderer broke"


def test_the_readme_import_works() -> None:
    from cfvision.vision import CameraCalibration, MarkerDetector

    camera = CameraCalibration.thesis_default()
    assert CameraCalibration.builtin("thesis") == camera
    MarkerDetector(dictionary="ARUCO_MIP_36h12", marker_length_m=0.2, camera=camera)


def test_calib_names_the_built_ins_in_help(tmp_path: Path) -> None:
    proc = cfvision(tmp_path, "detect", "--help")
    assert proc.returncode == 0
    assert "thesis: the thesis camera, 640x480" in " ".join(proc.stdout.split())


def test_a_reader_that_goes_away_is_not_an_error_report(tmp_path: Path) -> None:
    """`cfvision detect ... | head -1`: no traceback and no 'unexpected error' line."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "cfvision.cli", "detect", "--sample"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    with proc:
        assert proc.stdout is not None and proc.stderr is not None
        first = proc.stdout.readline()
        proc.stdout.close()  # as head does after its line
        err = proc.stderr.read()
        proc.wait(timeout=120)
    assert "marker" in first
    assert "Traceback" not in err and "unexpected error" not in err, err
