#!/usr/bin/env bash
# womd-small on synth-v1 (docs/womd.md, "Results on synth-v1"): CVAE, biaser, Table 2 with
# the truth columns, the forecast figure; each stage's wall time logged.
#   SYNTH_V1=/path/to/synth-v1 OUT=runs/synth-v1-small bash scripts/synth-v1-small-run.sh
# Optional: STAGES (default "cvae biaser eval plot"), CVAE_EPOCHS / BIASER_EPOCHS (default:
# the preset's), PRESET (default womd-small), PLAN=1 (train and evaluate the biased encoder
# conditioned on the ego's plan: `rap train biaser --condition-on-ego-plan`), BIASER_DIR /
# EVAL_DIR (default biaser / eval: the folder names under OUT, so that both encoders can be
# trained on one CVAE).
set -euo pipefail
cd "$(dirname "$0")/.."
D=${SYNTH_V1:-/data/synth-v1}; R=${OUT:-runs/synth-v1-small}; rap=.venv/bin/rap
P=${PRESET:-womd-small}; STAGES=${STAGES:-cvae biaser eval plot}
B=$R/${BIASER_DIR:-biaser}; E=$R/${EVAL_DIR:-eval}
export OMP_NUM_THREADS=1 COLUMNS=110
cvae_epochs=(); biaser_epochs=()
[ -n "${CVAE_EPOCHS:-}" ] && cvae_epochs=(--epochs "$CVAE_EPOCHS")
[ -n "${BIASER_EPOCHS:-}" ] && biaser_epochs=(--epochs "$BIASER_EPOCHS")
[ "${PLAN:-0}" = 1 ] && biaser_epochs+=(--condition-on-ego-plan)
t0=$(date +%s)
for stage in $STAGES; do
  ts=$(date +%s)
  case $stage in
    cvae) "$rap" train cvae --preset "$P" --data $D/shards/train --val-data $D/shards/val \
            --out $R/cvae "${cvae_epochs[@]}" --no-progress ;;
    biaser) "$rap" train biaser --preset "$P" --cvae $R/cvae --data $D/shards/train \
              --val-data $D/shards/val --out $B "${biaser_epochs[@]}" --no-progress ;;
    eval) "$rap" eval --cvae $R/cvae --biaser $B --data $D/shards/val \
            --sigma 0 0.3 0.5 0.8 0.95 1 --futures $D/val/futures.parquet --out $E \
            --plot --no-progress ;;
    plot) "$rap" plot forecast --cvae $R/cvae --biaser $B --data $D/shards/val \
            --index 0 --sigma 0.95 --samples 16 --futures $D/val/futures.parquet \
            --out $R/forecast.png ;;
    *) echo "unknown stage $stage" >&2; exit 2 ;;
  esac
  echo "${stage}_wall_s=$(( $(date +%s) - ts ))"
done
echo "total_wall_s=$(( $(date +%s) - t0 ))"
