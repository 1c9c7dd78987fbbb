"""`rap view`: a local web viewer of shards, scenes and risk-biased forecasts.

The callbacks (`viewer.didactic_tab`, `viewer.womd_tab`, `viewer.overview`) are plain
functions that return arrays and text; `viewer.app` only wires them to Gradio widgets, so the
tests call them directly and the browser test checks the wiring. Gradio is an optional
extra (`pip install rap-toolkit[viewer]`) imported only by `viewer.app`.
"""
