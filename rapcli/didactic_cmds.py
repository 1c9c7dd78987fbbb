"""Commands of the `rap` CLI (see rapcli/apps.py for the app objects)."""

from __future__ import annotations

from rapcli.apps import app  # noqa: F401
