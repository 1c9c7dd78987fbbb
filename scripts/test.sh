#!/usr/bin/env bash
# The README's test command: make a virtual environment, install the package with its
# test tools at the exact versions of constraints.txt (the CPU torch wheel, 2.13.0, is
# pinned here and in constraints.txt only; the package accepts any recent torch), run ruff,
# mypy and pytest, then the golden tests once more on torch's portable CPU kernels.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -c constraints.txt "torch==2.13.0"
.venv/bin/pip install -q -c constraints.txt -e ".[dev,tf,viewer]"
# Lint and type checks first: they take seconds and name the line at fault.
.venv/bin/ruff check .
.venv/bin/mypy rapcli preprocess models sim planning synth rapio riskcore viewer
.venv/bin/python -m pytest tests
# The golden values must hold on every CPU, not only this one's best vector path
# (tests/golden/README.md): once more with the portable kernels.
ATEN_CPU_CAPABILITY=default .venv/bin/python -m pytest tests/models/didactic/test_didactic_golden.py
