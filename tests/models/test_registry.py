"""The model-family registry: every shipped preset loads through it; errors name the file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from models import registry
from models.didactic.presets import load_preset as load_didactic_preset


@pytest.fixture
def isolated_registry(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(registry, "_LOADED", dict(registry._LOADED))
    return registry


def test_the_didactic_presets_live_in_their_family_folder() -> None:
    assert {"didactic", "didactic-reference", "didactic-tiny"} <= set(
        registry.preset_names("didactic"))
    folder = registry.presets_dir("didactic")
    assert folder == Path(registry.__file__).parent / "didactic" / "presets"


@pytest.mark.parametrize("name", registry.preset_names())
def test_every_shipped_preset_loads_and_names_its_family(name: str) -> None:
    path = registry.preset_path(name)
    raw = json.loads(path.read_text())
    preset = registry.load_preset(name)
    family = registry.family_of(preset)
    assert raw["family"] == preset.family == family.name
    assert isinstance(preset, family.config_class)
    assert path.parent == registry.presets_dir(family.name)
    assert preset.name == name == path.stem
    assert preset.description
    assert set(raw) <= set(preset.__dataclass_fields__)


def test_reference_preset_has_the_papers_settings() -> None:
    ref = registry.load_preset("didactic-reference")
    assert (ref.cvae.lr, ref.cvae.batch_size, ref.cvae.epochs) == (1e-4, 512, 100)
    assert (ref.cvae.kl_weight, ref.cvae.free_bits) == (0.3, 0.1)
    assert (ref.biaser.lr, ref.biaser.batch_size, ref.biaser.epochs) == (1e-4, 512, 100)
    alg = ref.biaser.algorithm1
    assert (alg.k1, alg.k2, alg.asymmetry) == (512, 256, 200.0)
    assert (alg.schedule.initial_ratio, alg.schedule.growth, alg.schedule.max_ratio) == (
        3.33, 1.5, 1e5)
    assert alg.sigma_sampler == "log-uniform"
    assert ref.data.train_size is None and ref.eval.reference_samples == 4096
    assert ref.model.latent_dim == 2 and ref.model.hidden_dim == 64


@pytest.mark.parametrize(("content", "message"), [
    ({"family": "didactic", "name": "bad", "cvae": {"epochz": 3}}, r"bad.json.*cvae.*epochz"),
    ({"family": "didactic", "name": "bad", "biaser": {"k2": 0}}, r"bad.json.*biaser.k2"),
    ({"name": "bad"}, r"bad.json: missing field 'family'"),
    ({"family": "nope", "name": "bad"}, r"bad.json: family 'nope' is not one of"),
    ([1, 2], r"bad.json: expected a JSON object"),
], ids=["unknown-field", "bad-value", "no-family", "unknown-family", "not-an-object"])
def test_bad_preset_files_are_named(tmp_path: Path, content: object, message: str) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=message):
        registry.load_preset(str(bad))


def test_invalid_json_names_line_and_column(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"family": "didactic",\n "name": }')
    with pytest.raises(ValueError, match=r"bad.json: invalid JSON at line 2 column"):
        registry.load_preset(str(bad))


def test_unknown_preset_lists_the_shipped_ones() -> None:
    with pytest.raises(ValueError, match="didactic-tiny"):
        registry.load_preset("no-such-preset")


def test_a_registered_family_is_imported_on_first_use(tmp_path: Path, isolated_registry,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "toy-one.json").write_text(
        json.dumps({"family": "toy", "name": "toy-one", "width": 3}))
    (tmp_path / "toy_family.py").write_text(
        "from dataclasses import dataclass\n"
        "@dataclass\nclass ToyPreset:\n    family: str\n    name: str\n    width: int\n"
        "class Toy:\n    name = 'toy'\n    config_class = ToyPreset\n"
        "    def load_preset(self, path, data):\n        return ToyPreset(**data)\n"
        "FAMILY = Toy()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "toy_family", raising=False)
    isolated_registry.register_family("toy", "toy_family", tmp_path / "presets")
    assert "toy_family" not in sys.modules
    assert isolated_registry.preset_names("toy") == ["toy-one"]
    assert "toy_family" not in sys.modules  # listing presets imports nothing
    preset = isolated_registry.load_preset("toy-one")
    assert preset.width == 3 and isolated_registry.family_of(preset).name == "toy"
    with pytest.raises(ValueError, match="a 'toy' preset, not a 'didactic' one"):
        load_didactic_preset("toy-one")


def test_a_family_without_its_module_is_a_clear_error(isolated_registry,
                                                      tmp_path: Path) -> None:
    isolated_registry.register_family("ghost", "models.ghost_family_absent", tmp_path)
    with pytest.raises(ValueError, match="'ghost': its module models.ghost_family_absent is not"):
        isolated_registry.get_family("ghost")
    with pytest.raises(ValueError, match="unknown model family 'nope'"):
        isolated_registry.get_family("nope")


def test_importing_the_registry_and_listing_presets_loads_no_torch() -> None:
    code = ("import sys; from models import registry; registry.preset_names(); "
            "registry.preset_path('didactic-tiny'); "
            "print(','.join(m for m in ('torch', 'pyarrow', 'tensorflow') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == ""
