"""Shared by every package: atomic file writes, the typed error of a refused field."""
