"""facewash.planning."""
