"""Every shipped didactic preset loads and validates; bad presets are refused clearly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from models.didactic.presets import PRESETS_DIR, load_preset, preset_names


def test_the_three_presets_are_shipped() -> None:
    assert {"didactic", "didactic-reference", "didactic-tiny"} <= set(preset_names())


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_loads(name: str) -> None:
    preset = load_preset(name)
    assert preset.name == name
    assert preset.description
    assert preset.model.latent_dim == 2 and preset.model.hidden_dim == 64
    raw = json.loads((PRESETS_DIR / f"{name}.json").read_text())
    assert set(raw) <= set(preset.__dataclass_fields__)


def test_reference_preset_has_the_papers_settings() -> None:
    ref = load_preset("didactic-reference")
    assert (ref.cvae.lr, ref.cvae.batch_size, ref.cvae.epochs) == (1e-4, 512, 100)
    assert (ref.cvae.kl_weight, ref.cvae.free_bits) == (0.3, 0.1)
    assert (ref.biaser.lr, ref.biaser.batch_size, ref.biaser.epochs) == (1e-4, 512, 100)
    assert (ref.biaser.k1, ref.biaser.k2, ref.biaser.asymmetry) == (512, 256, 200.0)
    assert (ref.biaser.ratio_start, ref.biaser.ratio_growth, ref.biaser.ratio_max) == (
        3.33, 1.5, 1e5)
    assert ref.biaser.sigma_sampler == "log-uniform"
    assert ref.data.train_size is None and ref.eval.reference_samples == 4096


def test_unknown_field_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "bad", "cvae": {"epochz": 3}}))
    with pytest.raises(ValueError, match=r"bad.json.*cvae.*epochz"):
        load_preset(str(bad))


def test_bad_value_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "bad", "biaser": {"k2": 0}}))
    with pytest.raises(ValueError, match=r"bad.json.*biaser.k2"):
        load_preset(str(bad))


def test_unknown_preset_lists_the_shipped_ones() -> None:
    with pytest.raises(ValueError, match="didactic-tiny"):
        load_preset("no-such-preset")
