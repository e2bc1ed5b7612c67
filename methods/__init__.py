"""Method adapters: one module (or package) per method."""
