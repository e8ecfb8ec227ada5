"""Error types shared by the data layers (imports nothing of vibeact's)."""

from __future__ import annotations

from pathlib import Path


class VibeactDataError(ValueError):
    """Bad input: says which file, episode and field, what was expected and what was found."""

    def __init__(
        self,
        message: str,
        *,
        file: str | Path | None = None,
        episode: int | str | None = None,
        field: str | None = None,
        expected: str | None = None,
        found: str | None = None,
    ) -> None:
        self.file = str(file) if file is not None else None
        self.episode = episode
        self.field = field
        self.expected = expected
        self.found = found
        where = []
        if self.file is not None:
            where.append(self.file)
        if episode is not None:
            plural = isinstance(episode, str) and any(c in episode for c in "-,")  # "0-3", "0, 2"
            where.append(f"episode{'s' if plural else ''} {episode}")
        if field is not None:
            where.append(f"field '{field}'")
        text = ": ".join([*where, message]) if where else message
        if expected is not None:
            text += f" (expected {expected}"
            text += f", found {found})" if found is not None else ")"
        super().__init__(text)


class IngestError(VibeactDataError):
    """A raw recording that cannot become a dataset."""


class SchemaMismatchError(VibeactDataError):
    """A dataset or checkpoint written with an incompatible schema or microphone layout."""


class DatasetBusyError(VibeactDataError):
    """A dataset root another job is writing (its lock is held); ``holder`` says who holds it."""

    def __init__(self, message: str, *, file: str | Path, holder: object | None = None) -> None:
        super().__init__(message, file=file)
        self.holder = holder
