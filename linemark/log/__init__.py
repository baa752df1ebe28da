"""Sinks that log pipeline results; the only place of the library that imports the Rerun SDK."""
