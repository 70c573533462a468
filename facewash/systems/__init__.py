"""facewash.systems."""
