"""facewash.io."""
