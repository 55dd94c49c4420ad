"""`cfvision bench --only loop`: the whole loop on rendered frames, both backends and the
thesis-style baseline in one report. Rates are measured, not asserted."""

from __future__ import annotations

import argparse
import itertools
import json

import pytest

from cfvision.benchmarks.loop import _sequence, render_approach
from cfvision.commands import bench as bench_command

ENTRIES = ("rust", "python", "thesis_baseline")


def test_bench_only_loop_json(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    bench_command.add_arguments(parser)
    assert bench_command.run(parser.parse_args(["--only", "loop", "--quick", "--json"])) == 0
    report = json.loads(capsys.readouterr().out)
    loop = report["loop"]
    for name in ENTRIES:
        entry = loop[name]
        assert entry["rate_hz"] > 0.0
        assert 0.0 < entry["latency_ms"]["p50"] <= entry["latency_ms"]["p99"]
        # every frame of the rendered approach shows the marker: each loop must see it
        assert entry["detected"] == entry["frames"] > 0
    assert loop["rust_vs_baseline"] == pytest.approx(
        loop["rust"]["rate_hz"] / loop["thesis_baseline"]["rate_hz"]
    )
    assert set(loop["targets"]) == {"rust_rate_hz_min", "rust_vs_baseline_min", "met"}
    assert loop["targets"]["rust_rate_hz_min"] == 300.0


def test_sequence_is_continuous_and_increasing() -> None:
    frames, _ = render_approach(4)
    seq = _sequence(frames, 3)
    assert [f.image is g.image for f, g in zip(seq[:4], frames, strict=True)] == [True] * 4
    # back and forth: the second pass starts where the first ended
    assert seq[4].image is frames[-1].image and seq[7].image is frames[0].image
    times = [f.t_capture_s for f in seq]
    assert all(b > a for a, b in itertools.pairwise(times))
