#!/usr/bin/env bash
# Regenerate synth-v1 and print every docs/synth.md number and figure that depends on its
# content, as Markdown to paste: the "Measured here" table and totals, the decision-share
# table, the constant-velocity FDE table; copies the stats figure to docs/figures.
#
#   scripts/synth-v1-docs.sh OUT [WORKERS]     (run from the repository root; ~10 min on 2 cores)
#
# OUT receives the benchmark set (OUT/train, OUT/val, OUT/shards, OUT/benchmark.json).
# SCALE=0.01 runs a trial of the same pipeline (the figure is then not copied).
set -euo pipefail
out="${1:?usage: scripts/synth-v1-docs.sh OUT [WORKERS]}"
workers="${2:-2}"
rap="${RAP:-.venv/bin/rap}"
py="${PYTHON:-.venv/bin/python}"
export OMP_NUM_THREADS=1

scale="${SCALE:-1.0}"

"$rap" synth benchmark synth-v1 --out "$out" --workers "$workers" --scale "$scale"
if [ "$scale" = "1.0" ]; then
  cp "$out/train/stats/synth-stats.png" docs/figures/synth-v1-stats.png
  echo "copied $out/train/stats/synth-stats.png -> docs/figures/synth-v1-stats.png"
else
  echo "trial (SCALE=$scale): figure left at $out/train/stats/synth-stats.png"
fi

"$py" - "$out" <<'PY'
import json
import sys
from pathlib import Path

out = Path(sys.argv[1])
b = json.loads((out / "benchmark.json").read_text())
stats = json.loads((out / "train" / "stats" / "synth-stats.json").read_text())["families"]
sp = b["splits"]

print("\n## 'Measured here' table (from", out / "benchmark.json", ")\n")
print("| split | scenes | generate wall / CPU | generation scenes/s/core | preprocess wall / CPU "
      "| preprocessing scenes/s/core | record bytes per scene | shard bytes per sample | samples |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for name, label in (("train", "train"), ("val", "val (K = 64)")):
    s = sp[name]
    print(f"| {label} | {s['config']['scenes']:,} | {s['generate_wall_s']} s / {s['generate_cpu_s']} s "
          f"| {s['generate_scenes_per_s_per_core']} | {s['preprocess_wall_s']} s / {s['preprocess_cpu_s']} s "
          f"| {s['preprocess_scenes_per_s_per_core']} | {s['record_bytes_per_scene']} "
          f"| {s['shard_bytes_per_sample']} | {s['samples']} |".replace(",", " "))
cpu = sum(s["generate_cpu_s"] + s["preprocess_cpu_s"] for s in sp.values())
print(f"\nTotal wall time {b['total_wall_s']} s ({b['total_wall_s'] / 60:.1f} min); total CPU "
      f"{cpu:.0f} s = {cpu / 120:.1f} min on two idle cores; load average "
      f"{b['load_average_start'][0]:.1f} at the start, {b['load_average_end'][0]:.1f} at the end; "
      f"futures.parquet of the validation split: {sp['val']['futures_bytes'] / 1e6:.1f} MB.")
for name, s in sp.items():
    p = s.get("probe")
    if p:
        print(f"Probe {name} ({int(p['scenes'])} scenes, one process): "
              f"{p['scenes_per_s_per_core']} scenes/s/core (simulation {p['simulate_ms_per_scene']} ms, "
              f"encoding {p['encode_ms_per_scene']} ms per scene); with the reference protobuf "
              f"encoder {p.get('reference_scenes_per_s_per_core', 'n/a')} scenes/s/core "
              f"({p.get('reference_encode_ms_per_scene', 'n/a')} ms per scene encoding).")

print("\n## decision shares (from", out / "train/stats/synth-stats.json", ")\n")
print("| family | scenes | outcomes | recorded share | mean stated probability | speed now (m/s, mean) "
      "| travel over 8 s (m, mean) |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for fam, t in sorted(stats.items()):
    print(f"| {fam} | {t['scenes']} | {' / '.join(t['outcomes'])} | "
          f"{' / '.join(f'{x:.3f}' for x in t['recorded_share'])} | "
          f"{' / '.join(f'{x:.3f}' for x in t['stated_mean_prob'])} | "
          f"{t['speed_now_mps']['mean']:.1f} | {t['travel_8s_m']['mean']:.1f} |")
print("\nevery family with both outcomes in 10-90 %:",
      all(t["both_outcomes_10_90"] for t in stats.values()))

print("\n## constant-velocity FDE at 8 s (benchmark.json cv_fde_val)\n")
print("| family | FDE at 8 s (m) | standard error (m) | samples |")
print("| --- | --- | --- | --- |")
for fam, v in b["cv_fde_val"].items():
    print(f"| {fam} | {v['fde_8s_m']:.2f} | {v['stderr_m']:.2f} | {v['samples']} |")
PY

# The stored bytes are the committed code's: regenerate training scenes 0-2 and validation
# scene 20 000 with its 64 futures and compare with the records and futures.parquet.
"$py" - "$out" <<'PY'
import sys
from pathlib import Path

import numpy as np

from preprocess.womd.scenario import SourceFormat
from preprocess.womd.tfrecord import iter_records
from synth.build import encode, generate_scenes
from synth.families import FAMILIES
from synth.futures import read_futures

out = Path(sys.argv[1])
fams = list(FAMILIES)
train = sorted((out / "train").glob("training.tfrecord-*"))[0]
stored = [r.data for _, r in zip(range(3), iter_records(train))]
again = [encode(g.scenario, SourceFormat.SCENARIO) for g in generate_scenes(0, [0, 1, 2], fams)]
assert stored == again, "training scenes 0-2 differ from the committed code"
val = sorted((out / "val").glob("validation.tfrecord-*"))[0]
first = next(iter(iter_records(val))).data
g = generate_scenes(0, [20_000], fams, resamples=64)[0]
assert first == encode(g.scenario, SourceFormat.SCENARIO), "validation scene 20 000 differs"
truth = read_futures(out / "val" / "futures.parquet")[(g.label.scenario_id, g.label.predicted_track_id)]
assert g.futures is not None
np.testing.assert_array_equal(truth.futures_xy_m, g.futures.futures_xy_m)
np.testing.assert_array_equal(truth.decisions, g.futures.decisions)
print("\nregenerated training scenes 0-2, validation scene 20 000 and its 64 futures: same bytes")
PY
