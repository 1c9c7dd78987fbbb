"""Both families' biaser sections embed one Algorithm1Config; JSON keeps the flat layout."""

from __future__ import annotations

import dataclasses
import json

import pytest

from models.algorithm1 import FLAT_FIELDS, Algorithm1Config
from models.didactic.config import DIDACTIC_ALGORITHM1, BiaserTrainConfig
from models.didactic.presets import PRESETS_DIR as DIDACTIC_PRESETS
from models.objectives import PenaltySchedule
from models.registry import load_preset
from models.training.config_io import dataclass_from_dict, to_jsonable
from models.womd.config import WOMD_ALGORITHM1, WomdBiaserTrainConfig
from models.womd.presets import PRESETS_DIR as WOMD_PRESETS

# The biaser sections' JSON keys as configs were written before the embedding (the layout
# every preset and saved config.json uses).
ALGORITHM1_KEYS = {"k1", "k2", "asymmetry", "rho_form", "sigma_sampler", "ratio_start",
                   "ratio_growth", "ratio_max", "alpha_plus_beta", "val_sigmas",
                   "latent_sampling", "selection"}
DIDACTIC_KEYS = ALGORITHM1_KEYS | {"epochs", "batch_size", "lr", "val_size", "train_size",
                                   "seed", "residual", "sigma_gate", "lr_schedule",
                                   "lr_min_factor"}
WOMD_KEYS = ALGORITHM1_KEYS | {"epochs", "batch_size", "lr", "weight_decay", "grad_clip_norm",
                               "lr_schedule", "lr_min_factor", "val_max_batches",
                               "condition_on_ego_plan", "seed"}
FAMILIES = [(BiaserTrainConfig, DIDACTIC_ALGORITHM1, DIDACTIC_KEYS),
            (WomdBiaserTrainConfig, WOMD_ALGORITHM1, WOMD_KEYS)]


def test_family_defaults_are_the_reference_settings() -> None:
    assert DIDACTIC_ALGORITHM1 == Algorithm1Config(
        k1=512, k2=256, asymmetry=200.0, schedule=PenaltySchedule(3.33, 1.5, 1e5, 1.0),
        val_sigmas=(0.0, 0.5, 0.8, 0.95, 1.0))
    assert WOMD_ALGORITHM1 == Algorithm1Config(
        k1=32, k2=16, asymmetry=30.0, schedule=PenaltySchedule(1.0, 1.5, 1e3, 1.0),
        val_sigmas=(0.0, 0.5, 0.95))
    assert BiaserTrainConfig().algorithm1 == DIDACTIC_ALGORITHM1
    assert WomdBiaserTrainConfig().algorithm1 == WOMD_ALGORITHM1


@pytest.mark.parametrize(("cls", "default", "keys"), FAMILIES, ids=["didactic", "womd"])
def test_json_layout_is_the_flat_one_and_round_trips(cls, default, keys) -> None:  # type: ignore[no-untyped-def]
    config = dataclass_from_dict(cls, {"k1": 64, "ratio_max": 50.0, "selection":
                                       "max_abs_mean_error", "epochs": 3}, "biaser")
    assert config.epochs == 3
    assert config.algorithm1 == dataclasses.replace(
        default, k1=64, selection="max_abs_mean_error",
        schedule=dataclasses.replace(default.schedule, max_ratio=50.0))  # the rest: defaults
    saved = to_jsonable(config)
    assert set(saved) == keys
    assert (saved["k1"], saved["ratio_max"], saved["selection"]) == (64, 50.0,
                                                                     "max_abs_mean_error")
    assert dataclass_from_dict(cls, json.loads(json.dumps(saved)), "biaser") == config


@pytest.mark.parametrize(("cls", "default", "keys"), FAMILIES, ids=["didactic", "womd"])
def test_nested_algorithm1_object_reads_the_same(cls, default, keys) -> None:  # type: ignore[no-untyped-def]
    flat = dataclass_from_dict(cls, {"k2": 7, "alpha_plus_beta": 2.0}, "biaser")
    nested = dataclass_from_dict(cls, {"algorithm1": {"k2": 7, "alpha_plus_beta": 2.0}},
                                 "biaser")
    assert flat == nested
    assert nested.algorithm1.k1 == default.k1
    with pytest.raises(ValueError, match="either flat or under algorithm1, not both"):
        dataclass_from_dict(cls, {"k1": 8, "algorithm1": {"k2": 7}}, "biaser")
    with pytest.raises(ValueError, match=r"biaser.algorithm1: unknown field\(s\) \['kone'\]"):
        dataclass_from_dict(cls, {"algorithm1": {"kone": 8}}, "biaser")


@pytest.mark.parametrize(("cls", "default", "keys"), FAMILIES, ids=["didactic", "womd"])
def test_a_refused_value_names_its_json_field(cls, default, keys) -> None:  # type: ignore[no-untyped-def]
    for data, named in [({"k2": 0}, "p.json.biaser.k2: "),
                        ({"ratio_start": 10.0, "ratio_max": 1.0}, "p.json.biaser.ratio_max: "),
                        ({"ratio_growth": 0.5}, "p.json.biaser.ratio_growth: "),
                        ({"sigma_sampler": "gaussian"}, "p.json.biaser.sigma_sampler: "),
                        ({"algorithm1": {"val_sigmas": [2.0]}},
                         "p.json.biaser.algorithm1.val_sigmas: ")]:
        with pytest.raises(ValueError) as info:
            dataclass_from_dict(cls, data, "p.json.biaser")
        assert str(info.value).startswith(named), str(info.value)


def test_val_risk_samples_is_written_only_when_set() -> None:
    config = dataclass_from_dict(BiaserTrainConfig, {"val_risk_samples": 8}, "biaser")
    assert config.algorithm1.val_risk_samples == 8
    assert to_jsonable(config)["val_risk_samples"] == 8
    assert "val_risk_samples" not in to_jsonable(BiaserTrainConfig())
    assert set(FLAT_FIELDS) == ALGORITHM1_KEYS | {"val_risk_samples"}


@pytest.mark.parametrize("path", sorted(DIDACTIC_PRESETS.glob("*.json"))
                         + sorted(WOMD_PRESETS.glob("*.json")), ids=lambda p: p.stem)
def test_every_shipped_preset_keeps_its_flat_algorithm1_values(path) -> None:  # type: ignore[no-untyped-def]
    raw = json.loads(path.read_text()).get("biaser", {})
    preset = load_preset(path.stem)
    written = to_jsonable(preset.biaser)
    for key in ALGORITHM1_KEYS & set(raw):
        assert written[key] == raw[key], key  # the value the preset file states
