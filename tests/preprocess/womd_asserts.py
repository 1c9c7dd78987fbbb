"""Assertions shared by the WOMD decoder tests: two Scenarios hold the same arrays."""

from __future__ import annotations

import dataclasses

import numpy as np

from preprocess.womd.scenario import Scenario


def assert_same_scenario(a: Scenario, b: Scenario, skip: tuple[str, ...] = ()) -> None:
    """Every field equal, arrays with the same dtype, shape and values (NaN == NaN)."""
    _same(a, b, "scenario", skip)


def _same(a: object, b: object, path: str, skip: tuple[str, ...]) -> None:
    if path in skip:
        return
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}", skip)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype, f"{path}: dtype {a.dtype} != {b.dtype}"
        assert a.shape == b.shape, f"{path}: shape {a.shape} != {b.shape}"
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for key in a:
            _same(a[key], b[key], f"{path}[{key}]", skip)
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"
