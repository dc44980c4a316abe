"""The files this project's datasets carry beyond BOP's, registered with the BOP tools (``bop.extras``).

The generator writes them; ``strawberry-bop`` reads them through the ``bop.dataset_extras`` entry point
(pyproject.toml), so ``bop/`` names none of this project's files. Standard library and
``bop.extras_registry`` only: the BOP command line loads this module while it builds its parser.
"""

from __future__ import annotations

from bop.extras_registry import ClassScheme, DatasetExtras

SCENE_EXTRA = (
    "scene_gt_strawberry.json"  # per scene: one object per berry (ripeness, variant, keypoints, cut)
)
MANIFEST = "strawberry_synth.json"  # at the dataset root: format version, config digest and the config
VARIANTS_FILE = "strawberry_variants.json"  # under models/: {obj_id: {name, params}} (export-models, add-on)

STRAWBERRY = DatasetExtras(
    instance_file=SCENE_EXTRA,
    manifest_file=MANIFEST,
    model_names_file=VARIANTS_FILE,
    class_schemes={
        "strawberry": ClassScheme(("strawberry",)),
        "ripeness": ClassScheme(("unripe", "turning", "ripe"), "ripeness_stage"),
    },
    supercategory="strawberry",
)
