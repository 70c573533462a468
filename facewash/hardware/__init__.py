"""facewash.hardware."""
