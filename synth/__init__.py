"""WOMD-format synthetic traffic: the fixture scenes today, the `rap synth` generator next."""
