"""facewash.viz."""
