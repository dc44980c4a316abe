"""The part classes of ``output.parts`` (``part_label/{im:06d}.png``, legend ``part_label.json``): one uint8 class
per pixel, from Cycles' material-index pass (every material of a scene carries its class as ``pass_index``).

Pure Python: the Blender builders tag their materials with these ids (generator/blender/part_labels.py) and the
run writes the legend; bop/parts.py reads any such class map back, knowing nothing of strawberries.
"""

from __future__ import annotations

import json

# id -> name, in id order; 0 is everything that is not a surface of the scene (sky, HDR, room walls)
PART_CLASSES = (
    "background",
    "fruit_body",  # the skin and achenes of every strawberry, annotated or not (small green fruit)
    "calyx",  # the sepals
    "pedicel",  # pedicels and peduncles, and the stem stub of each berry model
    "leaf",  # leaflets
    "petiole",  # petioles and the plant's crown
    "flower",  # petals and the flower's centre
    "support",  # the gutter or bed, its rims and legs, the table top, the greenhouse's pipes, posts and roof
    "ground",  # the floor or mulch under a field's rows
    "distractor",  # the table-top distractors
)
BACKGROUND, FRUIT_BODY, CALYX, PEDICEL, LEAF, PETIOLE, FLOWER, SUPPORT, GROUND, DISTRACTOR = range(
    len(PART_CLASSES)
)
PART_LABEL_DIR = "part_label"
PART_LEGEND_FILE = "part_label.json"


def part_legend() -> dict[str, str]:
    """The content of ``part_label.json``: {class id as a decimal string: class name}, 0 the background."""
    return {str(i): name for i, name in enumerate(PART_CLASSES)}


def part_legend_bytes() -> bytes:
    """``part_label.json`` as written (indented JSON, a final newline)."""
    return (json.dumps(part_legend(), indent=2) + "\n").encode()
