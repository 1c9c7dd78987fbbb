"""planning package of the RAP toolkit."""
