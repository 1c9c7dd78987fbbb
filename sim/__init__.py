"""sim package of the RAP toolkit."""
