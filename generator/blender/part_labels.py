"""Part labels from the render (``output.parts``): every material of a scene carries its part class
(generator/spec/part_classes.py) as its ``pass_index``, and Cycles' material-index pass, written from the same
camera sample as the object-index pass, gives one exact class per pixel beside the instance map.

Where one material covers two classes (a berry's sepals and its stem stub, a plant's petioles and peduncles),
the builders give the second class its own copy of the material (:func:`own_copy`) only with ``output.parts``
on: the default output keeps its meshes and materials as they were.
"""

from __future__ import annotations

import numpy as np

from ..spec.part_classes import CALYX, FRUIT_BODY, PEDICEL

MATERIAL_INDEX_PASS = "ViewLayer.Material Index.X"
STEM_SLOT = (
    3  # a berry mesh's material slot of its stem stub, with output.parts (skin, achene, leaf before it)
)


def tag(material, cls: int):
    """Set ``material``'s pass index to the part class ``cls``; returns the material."""
    material.pass_index = int(cls)
    return material


def own_copy(material, cls: int):
    """A copy of ``material`` (same node tree, so the same shading) tagged with class ``cls``; returns it."""
    return tag(material.copy(), cls)


def berry_materials(mats, parts: bool) -> list:
    """The materials of a berry mesh's slots: ``strawberry_materials``' skin and achene (fruit body) and leaf
    (calyx), tagged, and with ``parts`` a pedicel-class copy of the leaf for the stem stub (:data:`STEM_SLOT`)."""
    skin, ach, leaf = mats
    out = [tag(skin, FRUIT_BODY), tag(ach, FRUIT_BODY), tag(leaf, CALYX)]
    return out + [own_copy(leaf, PEDICEL)] if parts else out


def berry_slot_index(mesh, parts: bool) -> np.ndarray:
    """Per face of a ``StrawberryMesh``: its material slot (its part id; with ``parts`` the stem stub's faces,
    the mesh's last ``stem_faces``, in :data:`STEM_SLOT`)."""
    idx = np.asarray(mesh.part, dtype=np.int32).copy()
    if parts and mesh.stem_faces:
        idx[len(idx) - mesh.stem_faces :] = STEM_SLOT
    return idx


def enable_pass(scene) -> None:
    """Turn on the material-index pass of ``scene``'s view layer; returns None."""
    scene.view_layers[0].use_pass_material_index = True


def part_map(passes: dict) -> np.ndarray:
    """The (H, W) uint8 part-class map of a render's passes (the material-index pass: exact integers)."""
    return np.round(passes[MATERIAL_INDEX_PASS]).astype(np.uint8)
