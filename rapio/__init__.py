"""File I/O shared by every package (atomic writes)."""
