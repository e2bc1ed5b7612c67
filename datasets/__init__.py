"""Dataset converters: one module per dataset."""
