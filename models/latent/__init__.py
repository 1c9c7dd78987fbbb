"""Latent-space helpers shared by every model family: diagonal Gaussians and small MLPs."""
