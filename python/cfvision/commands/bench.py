"""`cfvision bench`: every stage, pipeline and loop timed for both backends in one run."""

from __future__ import annotations

import argparse
import json
import platform
import sys
from collections.abc import Callable
from typing import Any

HELP = "time the core stages, the vision pipelines and the whole loop, Rust vs pure Python"

SECTIONS = ("core", "vision", "loop")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--quick", action="store_true", help="few repetitions (a smoke run, not a measurement)"
    )
    parser.add_argument(
        "--only",
        default=",".join(SECTIONS),
        help=f"comma-separated sections to run, of {','.join(SECTIONS)} (default: all)",
    )
    parser.add_argument(
        "--real-photos",
        default=None,
        metavar="DIR",
        help="vision: also recall, false positives and time on real photos in DIR "
        "(manifest.json + images/, as the development set; default: $CFVISION_REAL_PHOTOS)",
    )


def _runner(section: str, real_photos: str | None = None) -> Callable[[bool], dict[str, Any]]:
    # Imported lazily: each section pulls in its own heavy dependencies.
    if section == "core":
        from cfvision.benchmarks.core import run_core_bench

        return run_core_bench
    if section == "vision":
        from cfvision.benchmarks.vision import real_photos_dir, run_vision_bench

        folder = real_photos_dir(real_photos)
        return lambda quick: run_vision_bench(quick, folder)
    from cfvision.benchmarks.loop import run_loop_bench

    return run_loop_bench


def collect(sections: list[str], quick: bool, real_photos: str | None = None) -> dict[str, Any]:
    """Runs the sections and merges their results into one report."""
    report: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "quick": quick,
    }
    for section in sections:
        result = _runner(section, real_photos)(quick)
        for key, value in result.items():
            if key in report and isinstance(report[key], dict) and isinstance(value, dict):
                report[key].update(value)
            else:
                report[key] = value
    return report


def _print_table(report: dict[str, Any]) -> None:
    stages = report.get("stages")
    if stages:
        print("core stages (median, microseconds)")
        names = sorted(set(stages.get("rust", {})) | set(stages.get("python", {})))
        print(f"  {'stage':<22}{'rust':>10}{'python':>12}{'speedup':>10}")
        for name in names:
            rust = stages.get("rust", {}).get(name, float("nan"))
            py = stages.get("python", {}).get(name, float("nan"))
            speedup = report.get("speedup", {}).get(name, float("nan"))
            print(f"  {name:<22}{rust:>10.2f}{py:>12.2f}{speedup:>9.1f}x")
    pipelines = report.get("pipelines")
    if pipelines:
        print("vision pipelines, 640x480 gray -> pose (ms per frame, one thread)")
        base = pipelines.get("thesis_baseline", {}).get("frame_ms", {}).get("p50")
        for name, entry in pipelines.items():
            if not isinstance(entry, dict) or "frame_ms" not in entry:
                continue
            fm = entry["frame_ms"]
            ratio = f"{base / fm['p50']:6.1f}x vs thesis" if base and fm.get("p50") else ""
            print(
                f"  {name:<22}p50 {fm.get('p50', float('nan')):8.3f}   p99 "
                f"{fm.get('p99', float('nan')):8.3f}   {ratio}"
            )
    summary = report.get("vision", {}).get("summary")
    if summary:
        print("vision accuracy (rendered frames, thesis camera), ours vs OpenCV SUBPIX + IPPE")
        for key, value in summary.items():
            if isinstance(value, dict):
                pairs = "   ".join(f"{k} {_fmt(v)}" for k, v in value.items())
                print(f"  {key:<50}{pairs}")
            else:
                print(f"  {key:<50}{_fmt(value)}")
    photos = report.get("vision", {}).get("real_photos")
    if isinstance(photos, str):
        print(f"real photos: {photos}")
    elif photos:
        print(f"real photos ({photos['images']} images; AprilTag 3: {photos['apriltag3']})")
        print(
            f"  {'source':<30}{'detector':<16}{'found':>10}{'recall':>8}{'FP':>5}"
            f"{'ms p50':>9}{'ms p99':>9}"
        )
        rows = [*photos["sources"].items(), ("all", photos["total"])]
        for source, detectors in rows:
            for name, r in detectors.items():
                ms = r["ms_per_image"]
                print(
                    f"  {source:<30}{name:<16}{r['found']:>5}/{r['reference']:<4}"
                    f"{r['recall']:>8.3f}{r['false_positives']:>5}{ms['p50']:>9.1f}{ms['p99']:>9.1f}"
                )
    loop = report.get("loop")
    if loop:
        print("whole loop, frame in -> setpoint out")
        for name, entry in loop.items():
            if not isinstance(entry, dict) or "rate_hz" not in entry:
                continue
            lat = entry.get("latency_ms", {})
            print(
                f"  {name:<22}{entry['rate_hz']:8.1f} Hz   latency p50 "
                f"{lat.get('p50', float('nan')):7.3f} ms"
                f"  p99 {lat.get('p99', float('nan')):7.3f} ms"
            )
        for key in ("rust_vs_baseline", "rust_vs_python"):
            if key in loop:
                print(f"  {key:<22}{loop[key]:8.1f}x")


def _fmt(value: object) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def run(args: argparse.Namespace) -> int:
    sections = [s.strip() for s in str(args.only).split(",") if s.strip()]
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        print(
            f"cfvision bench: --only: unknown section(s) {unknown}; of {SECTIONS}", file=sys.stderr
        )
        return 2
    report = collect(sections, quick=bool(args.quick), real_photos=args.real_photos)
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=False))
    else:
        _print_table(report)
    return 0
