.PHONY: help dev lint test bench ci
VENV ?= .venv
PY := $(VENV)/bin/python

help:  ## list targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

dev:  ## build the Rust core into the dev venv (editable install)
	$(VENV)/bin/maturin develop --release --quiet

lint:  ## rustfmt, clippy, ruff, mypy, and the stub against the built core (stubtest)
	cargo fmt --all -- --check
	cargo clippy --all-targets --all-features -- -D warnings
	$(VENV)/bin/ruff check python tests benches
	$(VENV)/bin/ruff format --check python tests benches
	$(VENV)/bin/mypy
	$(PY) -m mypy.stubtest cfvision._cfcore

test:  ## cargo test and pytest
	cargo test --quiet
	$(PY) -m pytest -q

bench:  ## the side-by-side benchmark
	$(VENV)/bin/cfvision bench
ci:  ## what CI runs, from nothing
	bash .ci/run
