#!/usr/bin/env bash
# Time-limited womd-small run on synth-v1 (CVAE 8 epochs, biaser 3 epochs instead of the
# preset's 20 + 10), then Table 2 with the truth columns. Each stage's wall time logged.
set -euo pipefail
cd "$(dirname "$0")/.."
D=${SYNTH_V1:-/data/synth-v1}; R=${OUT:-runs/synth-v1-small}; rap=.venv/bin/rap
export OMP_NUM_THREADS=1 COLUMNS=110
t0=$(date +%s)
"$rap" train cvae --preset womd-small --data $D/shards/train --val-data $D/shards/val --out $R/cvae --epochs 8 --no-progress
t1=$(date +%s); echo "cvae_wall_s=$((t1-t0))"
"$rap" train biaser --preset womd-small --cvae $R/cvae --data $D/shards/train --val-data $D/shards/val --out $R/biaser --epochs 3 --no-progress
t2=$(date +%s); echo "biaser_wall_s=$((t2-t1))"
"$rap" eval --cvae $R/cvae --biaser $R/biaser --data $D/shards/val --sigma 0 0.3 0.5 0.8 0.95 1 --futures $D/val/futures.parquet --out $R/eval --plot --no-progress
t3=$(date +%s); echo "eval_wall_s=$((t3-t2))"
"$rap" plot forecast --cvae $R/cvae --biaser $R/biaser --data $D/shards/val --index 0 --sigma 0.95 --samples 16 --futures $D/val/futures.parquet --out $R/forecast.png
echo "total_wall_s=$(( $(date +%s) - t0 ))"
