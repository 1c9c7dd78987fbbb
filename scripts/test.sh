#!/usr/bin/env bash
# The README's test command: make a virtual environment, install the package with its
# test tools (CPU torch pinned here only; the package accepts any recent torch), run ruff,
# mypy and pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q "torch==2.13.0"
.venv/bin/pip install -q -e ".[dev,tf,viewer]"
# Lint and type checks first: they take seconds and name the line at fault.
.venv/bin/ruff check .
.venv/bin/mypy rapcli preprocess models sim planning synth rapio riskcore viewer
.venv/bin/python -m pytest tests
