"""Generic, model-agnostic training loop: seeded setup -> fit -> validate, checkpoints, resume."""
