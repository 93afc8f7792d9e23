"""Load a scene file: bytes → YAML with positions → validated ``SceneSpec``."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from pbmsim.errors import Position, SceneError
from pbmsim.scene.loader import LoadedDocument, decode_scene_text, load_text, read_scene_bytes
from pbmsim.scene.messages import problems_from_validation
from pbmsim.scene.spec import SceneSpec


@dataclass(frozen=True)
class Scene:
    """A validated scene: what the user wrote (``spec``), its exact bytes and where each value is."""

    path: Path
    source: bytes
    document: LoadedDocument
    spec: SceneSpec

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source).hexdigest()

    def position(self, *path) -> Position:
        """Where the value at ``path`` (keys and list indices) stands in the file."""
        return self.document.position(tuple(path))


def parse_scene(source: bytes, file: str, *, path: Path | None = None) -> Scene:
    """Validate scene bytes; raise SceneError with every problem found at once."""
    text = decode_scene_text(source, file)
    document = load_text(text, file)
    if not isinstance(document.data, dict):
        raise SceneError.at(
            Position(file, 1, 1), "a scene must be a mapping of fields (version, name, duration, …)"
        )
    try:
        spec = SceneSpec.model_validate(document.data)
    except ValidationError as exc:
        raise SceneError(problems_from_validation(exc, document, SceneSpec)) from None
    return Scene(path=path or Path(file), source=source, document=document, spec=spec)


def load_scene(path: str | Path) -> Scene:
    """Read and validate the scene file at ``path`` (schema checks only; see ``build`` for the rest)."""
    path = Path(path)
    return parse_scene(read_scene_bytes(path), str(path), path=path)
