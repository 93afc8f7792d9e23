"""A scene file to a validated ``Scene``: bytes → YAML with positions → ``SceneSpec``."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError

from pbmsim.errors import Position, SceneError
from pbmsim.limits import Limits, capped, current, how_to_raise
from pbmsim.scene.document import LoadedDocument
from pbmsim.scene.source_text import check_scene_size, decode_scene_text, read_scene_bytes
from pbmsim.scene.spec import SceneSpec
from pbmsim.scene.yaml_data import load_text


@dataclass(frozen=True)
class Scene:
    """A validated scene: what the user wrote (``spec``), its exact bytes and where each value is,
    and the limits it was read with (building and running it keep to them)."""

    path: Path
    source: bytes
    document: LoadedDocument
    spec: SceneSpec
    limits: Limits = field(default_factory=current)

    def __repr__(self) -> str:
        spec = self.spec
        return (f"<Scene {spec.name!r} from {self.path.name}: dim {spec.dim}, {len(spec.particles)} particles, "
                f"{len(spec.generators)} generators, {len(spec.forces)} forces, {len(spec.walls)} walls, "
                f"{len(spec.events)} events, {spec.solver.method}>")

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source).hexdigest()

    def position(self, *path) -> Position:
        """Where the value at ``path`` (keys and list indices) stands in the file."""
        return self.document.position(tuple(path))


def parse_scene(source: bytes, file: str, *, path: Path | None = None, limits: Limits | None = None) -> Scene:
    """Validate scene bytes; raise SceneError with every problem found at once. ``limits``:
    ``pbmsim.limits.current()`` when not given."""
    limits = current() if limits is None else limits
    check_scene_size(source, file, limits)
    text = decode_scene_text(source, file)
    document = load_text(text, file, limits=limits)
    if not isinstance(document.data, dict):
        raise SceneError.at(
            Position(file, 1, 1), "a scene must be a mapping of fields (version, name, duration, …)"
        )
    events = document.data.get("events")
    if isinstance(events, list) and len(events) > limits.events:  # before validating them all
        raise SceneError.at(document.position(("events", limits.events)), (
            f"the scene has {len(events):,} events; the limit is {limits.events:,}: "
            f"merge or remove events, or {how_to_raise('events')}"))
    try:
        spec = SceneSpec.model_validate(document.data)
    except ValidationError as exc:
        from pbmsim.scene.messages import problems_from_validation

        raise SceneError(capped(problems_from_validation(exc, document, SceneSpec), limits.problems)) from None
    return Scene(path=path or Path(file), source=source, document=document, spec=spec, limits=limits)


def load_scene(path: str | Path, *, limits: Limits | None = None) -> Scene:
    """Read and validate the scene file at ``path`` (schema checks only; see ``build`` for the rest)."""
    path = Path(path)
    limits = current() if limits is None else limits
    return parse_scene(read_scene_bytes(path, limits=limits), str(path), path=path, limits=limits)
