"""`rap train biaser --[no-]condition-on-ego-plan` on the womd family: None keeps the preset."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

import models.womd.train_biaser
from models.registry import TrainBiaserRequest, get_family
from models.womd.presets import load_preset


@pytest.mark.parametrize(("preset_value", "option", "expected"), [
    (False, None, False), (True, None, True), (False, True, True), (True, False, False)])
def test_plan_option_overrides_the_preset_both_ways(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, womd_shards: Path, preset_value: bool,
    option: bool | None, expected: bool,
) -> None:
    seen: list[Any] = []

    class Result:
        best_epoch, best_value = 1, 0.0

    def fake_train(preset: Any, *args: Any, **kwargs: Any) -> Result:
        seen.append(preset)
        return Result()

    monkeypatch.setattr(models.womd.train_biaser, "train_womd_biaser", fake_train)
    base = load_preset("womd-tiny")
    preset = dataclasses.replace(
        base, biaser=dataclasses.replace(base.biaser, condition_on_ego_plan=preset_value))
    request = TrainBiaserRequest(cvae=tmp_path, out=tmp_path / "b", data=womd_shards,
                                 condition_on_ego_plan=option)
    get_family("womd").train_biaser(preset, request)
    assert seen[0].biaser.condition_on_ego_plan is expected
