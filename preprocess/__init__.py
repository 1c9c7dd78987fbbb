"""preprocess package of the RAP toolkit."""
