"""Protocol files (TOML), one per paper table."""
