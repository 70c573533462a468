"""facewash.regions."""
