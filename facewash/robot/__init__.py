"""facewash.robot."""
