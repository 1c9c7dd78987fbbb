#!/usr/bin/env bash
# The README's main command: make a virtual environment, install the package at the exact
# versions of constraints.txt (the CPU torch wheel is pinned here and there only), then run the main job end to end on the tiny embedded fixtures:
#   1. WOMD ingest: preprocess the synthetic fixtures (both formats) into Parquet shards,
#      inspect them and draw one scene;
#   2. the WOMD forecaster at tiny size on those shards: CVAE, risk-biased encoder, Table 2,
#      a forecast figure;
#   3. the didactic experiment at tiny size: data, CVAE, biaser, Table 3, Table 1 rows.
# Everything goes to runs/demo/ (gitignored). Takes a few minutes, most of it the install.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -c constraints.txt "torch==2.13.0"
.venv/bin/pip install -q -c constraints.txt -e ".[dev]"
export COLUMNS="${COLUMNS:-120}"
rap=.venv/bin/rap
out=runs/demo
mkdir -p "$out"

echo "== 1. rap preprocess: synthetic WOMD fixtures -> Parquet shards"
"$rap" fixtures check --dir fixtures
"$rap" preprocess fixtures --out "$out/shards" --no-progress --overwrite
"$rap" inspect "$out/shards"
"$rap" plot scene "$out/shards/synthetic_interactive_scenario.tfrecord.parquet" --index 0 --out "$out/scene.png"

echo "== 2. WOMD forecaster, womd-tiny preset (CVAE, biaser, Table 2, forecast figure)"
# The fixtures' interactive pairs give 2 samples; the SDC pairs (every tracks_to_predict agent
# against the SDC) give enough to train a few steps on.
w="$out/womd"
rm -rf "$w"   # a fresh tiny run each time (training refuses to overwrite a finished run)
"$rap" preprocess fixtures --out "$w/shards" --pairs sdc --no-progress --overwrite
"$rap" train cvae --preset womd-tiny --data "$w/shards" --val-data "$w/shards" --out "$w/cvae" \
  --no-progress
"$rap" train biaser --preset womd-tiny --cvae "$w/cvae" --data "$w/shards" --out "$w/biaser" \
  --no-progress
"$rap" eval --cvae "$w/cvae" --biaser "$w/biaser" --data "$w/shards" \
  --sigma 0 0.5 0.95 --out "$w/eval" --plot --no-progress
"$rap" plot forecast --cvae "$w/cvae" --biaser "$w/biaser" --data "$w/shards" --index 0 \
  --sigma 0.95 --samples 16 --out "$w/forecast.png"

echo "== 3. didactic experiment, tiny preset (data, CVAE, biaser, Table 3)"
"$rap" didactic --preset didactic-tiny --out "$out/didactic" --no-progress
echo "== 4. planning rows of Table 1, tiny episode count"
"$rap" plan --rows table1 --episodes 20 --cvae "$out/didactic/cvae" \
  --biaser "$out/didactic/biaser" --out "$out/plan"
echo "demo outputs in $out/"
