"""``meta/vibeact.json``: our metadata beside LeRobot's (schema and content versions, history, audio).

LeRobot's own files stay untouched by it, so a stock ``LeRobotDataset`` opens every vibeact dataset.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import dataclass, field
from importlib import metadata as _metadata
from pathlib import Path

from vibeact import schema
from vibeact.audio.storage import AudioEpisode
from vibeact.errors import SchemaMismatchError, VibeactDataError


def code_version() -> str:
    """The installed vibeact version (recorded in every history entry)."""
    try:
        return _metadata.version("vibeact")
    except _metadata.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "0+unknown"


def bump_minor(version: str) -> str:
    """``1.3`` → ``1.4``: each operation on a dataset makes a new content version."""
    major, minor = version.split(".")
    return f"{major}.{int(minor) + 1}"


def atomic_write_json(path: Path, obj: object) -> None:
    """Write JSON to a temporary file and move it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)


@dataclass
class VibeactMeta:
    """Contents of ``meta/vibeact.json``."""

    content_version: str = schema.FIRST_CONTENT_VERSION
    schema_version: str = schema.SCHEMA_VERSION
    audio: dict = field(default_factory=dict)  # stream layout: schema.audio_info() + bit depth
    audio_episodes: list[AudioEpisode] = field(default_factory=list)
    history: list[dict] = field(default_factory=list)
    sessions: list[dict] = field(default_factory=list)  # per source session: id, episodes, calibration

    def record(self, op: str, params: dict, *, bump: bool = True) -> None:
        """Append an operation to the history, making a new content version unless it is the first."""
        if bump and self.history:
            self.content_version = bump_minor(self.content_version)
        self.history.append(
            {
                "op": op,
                "content_version": self.content_version,
                "time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "code_version": code_version(),
                "schema_version": schema.SCHEMA_VERSION,
                "params": params,
            }
        )

    def to_json(self) -> dict:
        return {
            "format": "vibeact",
            "schema_version": self.schema_version,
            "content_version": self.content_version,
            "audio": {schema.AUDIO_KEY: self.audio},
            "audio_episodes": [ep.to_json() for ep in self.audio_episodes],
            "sessions": self.sessions,
            "history": self.history,
        }

    def save(self, root: str | Path) -> None:
        atomic_write_json(Path(root) / schema.VIBEACT_META_PATH, self.to_json())

    @classmethod
    def load(cls, root: str | Path) -> VibeactMeta:
        path = Path(root) / schema.VIBEACT_META_PATH
        if not path.exists():
            from vibeact.data.attach import lerobot_edit_hint

            hint = lerobot_edit_hint(root)
            raise VibeactDataError(
                "not a vibeact dataset (no vibeact metadata)" + (f"; {hint}" if hint else ""), file=path,
                field="meta", expected="a dataset written by vibeact ingest",
            )
        try:
            raw = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise VibeactDataError(f"invalid JSON ({exc})", file=path, field="meta") from exc
        version = str(raw.get("schema_version", ""))
        if version.split(".")[0] != schema.SCHEMA_VERSION.split(".")[0]:
            raise SchemaMismatchError(
                "dataset written with an incompatible schema", file=path, field="schema_version",
                expected=f"{schema.SCHEMA_VERSION.split('.')[0]}.x", found=version or "none",
            )
        audio = raw.get("audio", {}).get(schema.AUDIO_KEY, {})
        if audio and list(audio.get("channel_names", [])) != list(schema.MICROPHONES):
            raise SchemaMismatchError(
                "microphone layout differs from this vibeact's", file=path, field="audio.channel_names",
                expected=str(list(schema.MICROPHONES)), found=str(audio.get("channel_names")),
            )
        return cls(
            content_version=str(raw["content_version"]),
            schema_version=version,
            audio=audio,
            audio_episodes=[AudioEpisode.from_json(r) for r in raw.get("audio_episodes", [])],
            history=list(raw.get("history", [])),
            sessions=list(raw.get("sessions", [])),
        )
