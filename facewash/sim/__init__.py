"""facewash.sim."""
