"""`python -m rapcli ...` (what `torchrun --nproc-per-node N -m rapcli train ...` runs)."""

from rapcli.main import app

app()
