"""Command-line commands: one module per `i2pbench` command."""
