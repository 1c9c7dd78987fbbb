"""models package of the RAP toolkit."""
