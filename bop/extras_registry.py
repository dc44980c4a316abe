"""Which extras a dataset carries beyond BOP's files: the :class:`DatasetExtras` a project registers.

The BOP tools know no project. A project whose datasets carry more (a per-instance file beside
``scene_gt.json``, a manifest at the dataset root, model names, class schemes) describes it in one
``DatasetExtras`` and registers it under the Python entry point group ``bop.dataset_extras``::

    [project.entry-points."bop.dataset_extras"]
    myproject = "myproject.extras:EXTRAS"

The entry point names a ``DatasetExtras`` (or a callable without arguments returning one). With none
registered the tools read BOP's files only (:data:`GENERIC`); with several, the first by entry point name.
This module imports only the standard library (``bop.io`` and the command line's parser read it), and
:mod:`bop.extras` re-exports it: that is where a project looks.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cache
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

GROUP = "bop.dataset_extras"


@dataclass(frozen=True)
class ClassScheme:
    """Which class an instance is: ``names`` in class order; ``field`` of its extras that holds the name
    (None: every instance is class 0)."""

    names: tuple[str, ...]
    field: str | None = None


def _one_class() -> dict[str, ClassScheme]:
    return {"object": ClassScheme(("object",))}


@dataclass(frozen=True)
class DatasetExtras:
    """A dataset's files beyond BOP's, each read only when present and checked as hostile input.

    ``instance_file``: per scene folder, one object per ground truth of every image (keypoints, the fields
    the class schemes read, ...); ``manifest_file``: at the dataset root, a JSON object whose ``config`` the
    report shows; ``model_names_file``: under ``models/``, ``{obj_id: {"name": ...}}`` (COCO category
    names); ``class_schemes``: the export's ``--classes`` choices, the first one the default;
    ``supercategory``: COCO's supercategory of every category. None: the dataset has no such file.
    """

    instance_file: str | None = None
    manifest_file: str | None = None
    model_names_file: str | None = None
    class_schemes: Mapping[str, ClassScheme] = field(default_factory=_one_class)
    supercategory: str = "object"

    def instance_path(self, scene_dir: Path) -> Path:
        """The per-instance extras file of the scene folder ``scene_dir`` (what messages name); a scene
        of a project that registers none gets ``scene_dir`` itself."""
        return Path(scene_dir) / self.instance_file if self.instance_file else Path(scene_dir)

    def default_classes(self) -> str:
        """The name of the first class scheme (the exports' default)."""
        return next(iter(self.class_schemes))


GENERIC = DatasetExtras()


def from_entry_points(eps: Iterable[EntryPoint]) -> DatasetExtras:
    """The DatasetExtras of the first of ``eps`` by name, or :data:`GENERIC` when there is none. Raises a
    TypeError naming the entry point when it loads something that is neither a DatasetExtras nor a callable
    returning one."""
    for ep in sorted(eps, key=lambda e: e.name):
        obj = ep.load()
        got = obj() if callable(obj) and not isinstance(obj, DatasetExtras) else obj
        if not isinstance(got, DatasetExtras):
            raise TypeError(f"entry point {ep.name} = {ep.value} ({GROUP}): not a bop.extras.DatasetExtras")
        return got
    return GENERIC


@cache
def registered() -> DatasetExtras:
    """The installed projects' DatasetExtras (entry point group ``bop.dataset_extras``), loaded once."""
    return from_entry_points(entry_points(group=GROUP))
