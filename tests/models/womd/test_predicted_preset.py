"""womd-small-predicted and the decoder's size options: what they change and what they keep."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from models.womd.config import WomdModelConfig
from models.womd.cvae import WomdCVAE
from models.womd.presets import load_preset


def test_predicted_preset_is_womd_small_with_stored_roles_and_a_proper_selection() -> None:
    small, pred = load_preset("womd-small"), load_preset("womd-small-predicted")
    assert small.data.random_roles and not pred.data.random_roles
    assert (small.cvae.selection, pred.cvae.selection) == ("min_fde", "energy_score")
    assert pred.model == small.model and pred.biaser == small.biaser
    assert pred.cost == small.cost and pred.torch_threads == small.torch_threads
    assert dataclasses.replace(pred.cvae, selection="min_fde") == small.cvae
    assert dataclasses.replace(pred.data, random_roles=True) == small.data


def _tiny(**kw: object) -> WomdModelConfig:
    return WomdModelConfig(width=8, mlp_hidden=8, mlp_layers=1, cg_blocks=1, latent_dim=2,
                           max_agents=4, max_map_chunks=4, **kw)  # type: ignore[arg-type]


def test_decoder_size_defaults_build_the_same_network() -> None:
    torch.manual_seed(0)
    default = WomdCVAE(_tiny()).state_dict()
    torch.manual_seed(0)
    same = WomdCVAE(_tiny(decoder_hidden=8, decoder_layers=1)).state_dict()
    assert default.keys() == same.keys()
    assert all(torch.equal(default[k], same[k]) for k in default)
    assert load_preset("womd-small").model.decoder_hidden is None


def test_decoder_size_options_change_only_the_decoder() -> None:
    base, wide = WomdCVAE(_tiny()).part_sizes(), WomdCVAE(_tiny(decoder_hidden=16,
                                                               decoder_layers=2)).part_sizes()
    in_dim = 3 * 8 + 2
    assert wide["decoder"] == (in_dim * 16 + 16) + (16 * 16 + 16) + (16 * 160 + 160)
    assert {k: v for k, v in wide.items() if k != "decoder"} == {
        k: v for k, v in base.items() if k != "decoder"}


@pytest.mark.parametrize("field", ["decoder_hidden", "decoder_layers"])
@pytest.mark.parametrize("value", [0, -1, 2.5, True])
def test_bad_decoder_sizes_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"model.{field}"):
        _tiny(**{field: value})
