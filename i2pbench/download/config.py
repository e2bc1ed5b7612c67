"""The settings of a download (`FetchConfig`), in a module of their own so that the CLI can show their
defaults without importing the transfer machinery."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import ConfigError


@dataclass(frozen=True)
class FetchConfig:
    """timeout: seconds a connection may stay silent; attempts: transfers tried per file (each resumes
    the previous one); chunk_size: bytes read at a time; progress: show a progress bar."""

    timeout: float = 60.0
    attempts: int = 3
    chunk_size: int = 1 << 20
    progress: bool = True

    def __post_init__(self):
        if not self.timeout > 0:
            raise ConfigError(f"download timeout must be > 0 s, got {self.timeout}")
        if self.attempts < 1:
            raise ConfigError(f"download attempts must be >= 1, got {self.attempts}")
        if self.chunk_size < 1:
            raise ConfigError(f"download chunk_size must be >= 1, got {self.chunk_size}")
