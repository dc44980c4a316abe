"""The scene kinds: the config's kind picks its sampler, and a logged spec (``scene_spec.json``) is read back
as the typed spec of its kind. Above ``scene_spec`` (the table-top kind and the shared spec types) and
``field_spec`` (the field kind), so neither needs the other's module at import time."""

from __future__ import annotations

from .config import Config
from .field_sampling import sample_field
from .field_spec import FieldSpec
from .scene_spec import SceneSpec, TableTopSpec, sample_table_top


def parse_spec(d: dict) -> SceneSpec:
    """A spec from its log (``scene_spec.json``, extra keys such as the settled poses ignored)."""
    kind = d.get("kind", "table_top")
    kinds = _spec_kinds()
    cls = kinds.get(kind)
    if cls is None:
        raise ValueError(f"scene spec kind {kind!r} unknown; allowed: {sorted(kinds)}")
    return cls.model_validate({k: v for k, v in d.items() if k in cls.model_fields})


def _spec_kinds() -> dict[str, type[SceneSpec]]:
    return {"table_top": TableTopSpec, "field": FieldSpec}


def sample_scene(cfg: Config, scene_id: int, attempt: int = 0) -> dict:
    """The scene's spec as its plain JSON log (what ``scene_spec.json`` starts with)."""
    return sample_spec(cfg, scene_id, attempt).log()


def sample_spec(cfg: Config, scene_id: int, attempt: int = 0, cache=None) -> SceneSpec:
    """The scene's typed spec, from the sampler of the config's scene kind (``cache``: the run's
    ModelCache, for kinds that place berries by their meshes)."""
    if scene_kind(cfg) == "field":
        return sample_field(cfg, scene_id, attempt, cache)
    return sample_table_top(cfg, scene_id, attempt)


def scene_kind(cfg: Config) -> str:
    """``field`` when the config has a ``field:`` section, else ``table_top``."""
    return "field" if cfg.field is not None else "table_top"
