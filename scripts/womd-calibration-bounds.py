"""Check a Table 2 (with truth columns) against the calibration bounds, beside a baseline table.

    .venv/bin/python scripts/womd-calibration-bounds.py CANDIDATE/table2.json [BASELINE/table2.json]

Prints, for the candidate (and the baseline when given), each quantity with its bound and
whether it is met:
- unbiased FDE(1) at most 1.25 x the re-simulated futures' own FDE(1);
- energy distance(16) of the unbiased CVAE to the futures at most 0.4 x the baseline's
  (whole trajectories; final positions printed beside);
- minFDE(16) at most 0.4 x constant velocity;
- the 256-sample reference CVaR_0.95 within +-0.05 of the true CVaR on average, per-scene abs
  error at most 0.25;
- at sigma 0.95 RAP's 4-sample abs error vs the truth below the CVAE's 4-sample one, with the
  95% intervals apart;
- |risk error(4)| at most 0.05 at every sigma <= 0.95.
docs/womd.md reads its output.
"""

from __future__ import annotations

import json
import sys
from typing import Any


def _rows(path: str) -> dict[tuple[str, float | None], dict[str, Any]]:
    payload = json.loads(open(path).read())
    return {(r["model"], r["sigma"]): r for r in payload["rows"]}, payload  # type: ignore[return-value]


def _get(rows: dict, model: str, sigma: float | None, key: str) -> float | None:
    row = rows.get((model, sigma))
    return None if row is None else row.get(f"{key}_mean")


def _f(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("met" if ok else "NOT met")


def report(path: str, baseline: str | None) -> None:
    """Print the bounds for one table."""
    rows, payload = _rows(path)
    base_rows = _rows(baseline)[0] if baseline else None
    cv, cvae, truth = "constant velocity", "unbiased CVAE", "re-simulated futures"
    print(f"== {path}")
    fde, fde_sim = _get(rows, cvae, None, "fde"), _get(rows, truth, None, "fde")
    if fde is not None and fde_sim:
        print(f"FDE(1) {fde:.2f} m vs simulator {fde_sim:.2f} m: {fde / fde_sim:.2f}x "
              f"(bound 1.25x) {_verdict(fde / fde_sim <= 1.25)}")
    ed = _get(rows, cvae, None, "energy_distance")
    edf = _get(rows, cvae, None, "energy_distance_final")
    floor = _get(rows, truth, None, "energy_distance")
    floor_f = _get(rows, truth, None, "energy_distance_final")
    line = (f"energy distance(16) {_f(ed)} m (final {_f(edf)}); simulator split-half floor "
            f"{_f(floor)} (final {_f(floor_f)})")
    if base_rows is not None and ed is not None:
        base_ed = _get(base_rows, cvae, None, "energy_distance")
        if base_ed:
            line += (f"; baseline {base_ed:.3f}: ratio {ed / base_ed:.2f} (bound 0.40) "
                     f"{_verdict(ed / base_ed <= 0.40)}")
    print(line)
    mfde, mcv = _get(rows, cvae, None, "min_fde"), _get(rows, cv, None, "min_fde")
    if mfde is not None and mcv:
        print(f"minFDE(16) {mfde:.2f} m vs constant velocity {mcv:.2f} m: {mfde / mcv:.2f}x "
              f"(bound 0.4x) {_verdict(mfde / mcv <= 0.4)}")
    es = _get(rows, cvae, None, "energy_score")
    print(f"energy score(16) unbiased {_f(es)} m (final "
          f"{_f(_get(rows, cvae, None, 'energy_score_final'))}), simulator "
          f"{_f(_get(rows, truth, None, 'energy_score'))}, constant velocity "
          f"{_f(_get(rows, cv, None, 'energy_score'))}")
    ref = _get(rows, "RAP", 0.95, "reference_true_error")
    ref_abs = _get(rows, "RAP", 0.95, "reference_true_abs_error")
    if ref is not None and ref_abs is not None:
        print(f"reference(256) CVaR_0.95 - true: {ref:+.3f} (bound +-0.05) "
              f"{_verdict(abs(ref) <= 0.05)}; per-scene abs {ref_abs:.3f} (bound 0.25) "
              f"{_verdict(ref_abs <= 0.25)}")
    cmp = (payload.get("truth_comparison") or {}).get("0.95")
    if cmp:
        both = cmp["rap_closer"] and cmp["intervals_apart"]
        rap_ci = [round(v, 3) for v in cmp["rap_abs_error_ci95"]]
        cvae_ci = [round(v, 3) for v in cmp["cvae_abs_error_ci95"]]
        print(f"sigma 0.95 abs error vs true, 95% intervals: RAP(4) {rap_ci} vs CVAE(4) "
              f"{cvae_ci}: RAP closer {cmp['rap_closer']}, apart {cmp['intervals_apart']} "
              f"-> {_verdict(both)}")
    worst = None
    for (model, sigma), _row in sorted(rows.items(), key=lambda kv: str(kv[0])):
        if model == "RAP" and sigma is not None and sigma <= 0.95:
            err = _get(rows, model, sigma, "risk_error")
            if err is not None:
                print(f"  risk error(4) at sigma {sigma:g}: {err:+.3f}")
                worst = abs(err) if worst is None else max(worst, abs(err))
    if worst is not None:
        print(f"max |risk error(4)| at sigma <= 0.95: {worst:.3f} (bound 0.05) "
              f"{_verdict(worst <= 0.05)}")


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    report(sys.argv[1], sys.argv[2] if len(sys.argv) == 3 else None)
    if len(sys.argv) == 3:
        report(sys.argv[2], None)
