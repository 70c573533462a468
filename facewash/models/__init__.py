"""facewash.models."""
