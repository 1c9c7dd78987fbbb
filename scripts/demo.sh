#!/usr/bin/env bash
# The README's main command: make a virtual environment, install the package (CPU torch
# pinned here only), then run the main job end to end on the tiny embedded fixtures:
#   1. WOMD ingest: preprocess the synthetic fixtures (both formats) into Parquet shards,
#      inspect them and draw one scene;
#   2. the didactic experiment at tiny size: data, CVAE, biaser, Table 3, Table 1 rows.
# Everything goes to runs/demo/ (gitignored). Takes a few minutes, most of it the install.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q "torch==2.13.0"
.venv/bin/pip install -q -e ".[dev]"
export COLUMNS="${COLUMNS:-120}"
rap=.venv/bin/rap
out=runs/demo
mkdir -p "$out"

echo "== 1. rap preprocess: synthetic WOMD fixtures -> Parquet shards"
"$rap" fixtures check --dir fixtures
"$rap" preprocess fixtures --out "$out/shards" --no-progress --overwrite
"$rap" inspect "$out/shards"
"$rap" plot scene "$out/shards/synthetic_interactive_scenario.tfrecord.parquet" --index 0 --out "$out/scene.png"

echo "== 2. didactic experiment, tiny preset (data, CVAE, biaser, Table 3)"
"$rap" didactic --preset didactic-tiny --out "$out/didactic" --no-progress
echo "== 3. planning rows of Table 1, tiny episode count"
"$rap" plan --rows table1 --episodes 20 --cvae-dir "$out/didactic/cvae" \
  --biaser-dir "$out/didactic/biaser" --out "$out/plan"
echo "demo outputs in $out/"
