"""Timing sections of `cfvision bench`: core stages (`core`), vision pipelines (`vision`) and
the whole loop (`loop`); each section's `run_*_bench(quick)` returns part of one report."""
