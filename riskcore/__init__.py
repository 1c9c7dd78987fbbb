"""The method's cost maths below every other package: models/, sim/ and planning/ use it.

It imports only torch, so that the simulator (``sim``) can compute costs without importing
``models`` (which imports ``sim`` for its data): the arrows point down only.
"""
