"""`cfvision bench`: every stage, pipeline and loop timed for both backends in one run."""

from __future__ import annotations

import argparse
import json
import platform
import sys
from collections.abc import Callable
from typing import Any

from cfvision.commands.errors import EXIT_FAILED, EXIT_INTERRUPTED, InputError, one_line

HELP = (
    "time the core stages, the vision pipelines, the whole loop and a simulated landing, "
    "Rust vs pure Python"
)

SECTIONS = ("core", "vision", "loop", "sim")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--quick", action="store_true", help="few repetitions (a smoke run, not a measurement)"
    )
    parser.add_argument(
        "--only",
        default=",".join(SECTIONS),
        help="comma-separated sections to run (all by default; sim flies one lockstep "
        "landing of the thesis scenario per backend, under a minute)",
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
    if section == "sim":
        from cfvision.benchmarks.sim import run_sim_bench

        return run_sim_bench
    from cfvision.benchmarks.loop import run_loop_bench

    return run_loop_bench


def collect(sections: list[str], quick: bool, real_photos: str | None = None) -> dict[str, Any]:
    """Runs the sections and merges their results into one report. A section that fails is
    named in `failed` (with its error) and the others still run; Ctrl-C stops the run and
    leaves what was measured so far in `report`, marked `interrupted`."""
    report: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "quick": quick,
    }
    for section in sections:
        try:
            result = _runner(section, real_photos)(quick)
        except KeyboardInterrupt:
            report["interrupted"] = section
            break
        except Exception as exc:  # one section's fault must not lose the others' numbers
            report.setdefault("failed", {})[section] = f"{type(exc).__name__}: {exc}"
            continue
        for key, value in result.items():
            if key in report and isinstance(report[key], dict) and isinstance(value, dict):
                report[key].update(value)
            else:
                report[key] = value
    return report


def skipped_parts(report: dict[str, Any]) -> dict[str, str]:
    """Baseline parts left out for a missing optional library: name -> why."""
    out: dict[str, str] = {}
    for key, value in report.get("baselines", {}).items():
        if key.endswith("_skipped"):
            out[f"core {key.removesuffix('_skipped')}"] = value
    for name, entry in report.get("loop", {}).items():
        if isinstance(entry, dict) and "skipped" in entry:
            out[f"loop {name}"] = entry["skipped"]
    return out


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
    artefacts = report.get("vision", {}).get("artefacts")
    if artefacts:
        print("vision through the analog FPV link's artefacts (rendered, camera moving), ours")
        for name, row in artefacts.get("rows", {}).items():
            p50, p90 = row["corner_rms_px_p50"], row["corner_rms_px_p90"]
            print(
                f"  {name:<18}recall {row['recall']:5.2f}   corner RMS p50 "
                f"{p50 if p50 is not None else float('nan'):6.3f} px  p90 "
                f"{p90 if p90 is not None else float('nan'):6.3f} px"
                f"   render {row['render_ms_p50']:6.2f} ms"
            )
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
            if isinstance(entry, dict) and "skipped" in entry:
                print(f"  {name:<22}skipped ({entry['skipped']})")
                continue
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
    sim = report.get("sim")
    if sim:
        _print_sim(sim)


def _print_sim(sim: dict[str, Any]) -> None:
    print(
        f"simulated landing, lockstep, scenario {sim['scenario']} seed {sim['seed']} "
        f"(one process, OpenCV on one thread; share of the flight's wall time)"
    )
    stages = ("physics", "render", "detection", "core", "mission")
    head = "".join(f"{s:>10}" for s in stages)
    print(
        f"  {'backend':<9}{'sim s/s':>8}{'sim s/cpu s':>12}{'frames/s':>10}{'set-up s':>10}{head}"
        "   outcome"
    )
    for backend, label in (("rust", "rust"), ("python", "python"), ("rust_twin_render", "rust*")):
        r = sim.get(backend)
        if not isinstance(r, dict):
            continue
        shares = "".join(f"{r['stage_share'][s]:>10.1%}" for s in stages)
        print(
            f"  {label:<9}{r['sim_s_per_wall_s']:>8.2f}{r['sim_s_per_cpu_s']:>12.2f}"
            f"{r['frames_per_s']:>10.1f}"
            f"{r['setup_s']:>10.3f}{shares}   {r['outcome']} ({r['sim_s']:.1f} s simulated)"
        )
    if isinstance(sim.get("rust_twin_render"), dict) and isinstance(sim.get("rust"), dict):
        ratio = sim["rust"]["sim_s_per_cpu_s"] / sim["rust_twin_render"]["sim_s_per_cpu_s"]
        print(
            "  rust*: the Rust core with the renderer's numpy/OpenCV twin; "
            f"the Rust renderer's trial runs {ratio:.2f}x as fast per CPU second"
        )


def _fmt(value: object) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def run(args: argparse.Namespace) -> int:
    sections = [s.strip() for s in str(args.only).split(",") if s.strip()]
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown or not sections:
        raise InputError(
            f"--only: unknown section(s) {', '.join(unknown) or repr(args.only)}; "
            f"of {','.join(SECTIONS)}"
        )
    if "vision" in sections:
        from cfvision.benchmarks.vision import load_manifest, real_photos_dir

        folder = real_photos_dir(args.real_photos)  # the flag, else $CFVISION_REAL_PHOTOS
        try:  # checked before anything is measured
            if folder is not None:
                load_manifest(folder)
        except ValueError as exc:
            raise InputError(f"--real-photos: {exc}") from None
    report = collect(sections, quick=bool(args.quick), real_photos=args.real_photos)
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=False))
    else:
        _print_table(report)
    sys.stdout.flush()
    by_reason: dict[str, list[str]] = {}
    for part, reason in skipped_parts(report).items():
        by_reason.setdefault(reason, []).append(part)
    if by_reason:
        notes = "; ".join(f"{', '.join(parts)} ({why})" for why, parts in by_reason.items())
        print(f"skipped: {notes}", file=sys.stderr)
    failed = report.get("failed", {})
    for section, error in failed.items():
        print(f"cfvision bench: section {section} failed: {one_line(error)}", file=sys.stderr)
    if "interrupted" in report:
        print(f"cfvision bench: interrupted in section {report['interrupted']}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_FAILED if failed else 0
