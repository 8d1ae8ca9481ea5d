"""Sensing shared by both backends: the RAB emulator and its 10-byte payload."""
