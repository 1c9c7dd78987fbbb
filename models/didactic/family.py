"""The didactic family's entry points for :mod:`models.registry` (``FAMILY``).

``rap train cvae|biaser`` and ``rap eval`` call these with the family-independent requests;
options the didactic data has no use for (``--data``: the simulator's cached splits are the
data) are refused by name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.didactic.config import DidacticPreset
from models.registry import (
    EvalRequest,
    EvalSummary,
    TrainBiaserRequest,
    TrainCVAERequest,
    TrainSummary,
    UnsupportedOption,
    with_options,
)

_NO_DATA = "the didactic family trains on the simulator's cached splits (preset 'data')"


def _refuse(request: Any, options: dict[str, str]) -> None:
    """Raise :class:`UnsupportedOption` for the first set field among ``options``."""
    for name, why in options.items():
        value = getattr(request, name)
        if value not in (None, False, ()):
            raise UnsupportedOption("--" + name.replace("_", "-"), "didactic", why)


class DidacticFamily:
    """The didactic CVAE + biased encoder (paper section 5.1-5.3)."""

    name = "didactic"
    config_class = DidacticPreset

    def load_preset(self, path: Path, data: dict[str, Any]) -> DidacticPreset:
        """Build the preset of a parsed file."""
        from models.didactic.presets import preset_from_file

        return preset_from_file(path, data)

    def train_cvae(self, preset: DidacticPreset, request: TrainCVAERequest) -> TrainSummary:
        """Phase 1 (:func:`models.didactic.train_cvae.train_cvae`)."""
        from models.didactic.train_cvae import train_cvae

        _refuse(request, {"data": _NO_DATA, "val_data": _NO_DATA})
        resolved = with_options(preset, "cvae", {"epochs": (request.epochs, "--epochs")})
        result = train_cvae(resolved, request.out, resume=request.resume,
                            progress=request.progress)
        return TrainSummary(result.best_epoch, "val minFDE", result.best_value,
                            request.out / "best.pt")

    def train_biaser(self, preset: DidacticPreset, request: TrainBiaserRequest) -> TrainSummary:
        """Phase 2 (:func:`models.didactic.train_biaser.train_biaser`)."""
        from models.didactic.train_biaser import train_biaser

        _refuse(request, {"data": _NO_DATA, "val_data": _NO_DATA,
                          "condition_on_ego_plan": "its biased encoder always conditions on "
                                                   "the robot's future"})
        resolved = with_options(preset, "biaser", {"epochs": (request.epochs, "--epochs")})
        result = train_biaser(resolved, request.cvae, request.out, resume=request.resume,
                              progress=request.progress)
        return TrainSummary(result.best_epoch, "val risk |error|", result.best_value,
                            request.out / "best.pt")

    def evaluate(self, preset: DidacticPreset, request: EvalRequest) -> EvalSummary:
        """Table 3 (:func:`models.didactic.table3.run_table3`)."""
        from models.didactic.table3 import cells, header, run_table3

        _refuse(request, {"data": _NO_DATA, "futures": "the simulator has no re-simulated "
                                                       "futures file",
                          "plot": "use `rap plot risk-vs-samples`",
                          "batch_size": "Table 3 batches by the preset's eval section",
                          "seed": "the preset's eval.seed seeds Table 3"})
        resolved = with_options(preset, "eval", {
            "val_size": (request.val_size, "--val-size"),
            "reference_samples": (request.reference_samples, "--reference-samples"),
            "sigmas": (tuple(request.sigmas) or None, "--sigma")})
        rows, paths = run_table3(resolved, request.cvae, request.biaser, request.out,
                                 progress=request.progress)
        return EvalSummary(f"Table 3 ({rows[0].min_fde.n} validation scenes)", header(resolved),
                           [cells(r) for r in rows], paths)


FAMILY = DidacticFamily()
