"""Command-line interface of the RAP toolkit (`rap`)."""
