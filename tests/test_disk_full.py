"""A full disk while saving a checkpoint is one line, and the previous checkpoint is kept."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import models.training.checkpoint as checkpoint
from models.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def test_a_full_disk_keeps_the_previous_checkpoint(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "last.pt"
    save_checkpoint(path, {"epoch": 1, "w": torch.ones(3)})
    before = path.read_bytes()

    def full(obj: object, f: object) -> None:
        Path(str(f)).write_bytes(b"PK partial")
        raise RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 64 vs 40")

    monkeypatch.setattr(checkpoint.torch, "save", full)
    with pytest.raises(CheckpointError) as info:
        save_checkpoint(path, {"epoch": 2, "w": torch.zeros(3)})
    message = str(info.value)
    assert "\n" not in message and "could not write the checkpoint" in message
    assert "MiB free on its disk" in message and "last.pt keeps the previous one" in message
    assert path.read_bytes() == before and load_checkpoint(path)["epoch"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]  # no partial file left
