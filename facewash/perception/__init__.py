"""facewash.perception."""
