"""WOMD-format synthetic traffic: the `rap synth` generator (docs/synth.md) and the fixtures.

Five interactive scene families with stated decision probabilities (`synth.families`),
written as real WOMD records (`synth.generate`), with re-simulated futures (their file format:
`preprocess.shards.futures`); `synth.fixtures` keeps the 7 hand-planned scenes of `rap fixtures`.
"""
