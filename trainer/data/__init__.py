"""BOP data for training and evaluation, along its seams (each a module of this package):

- ``records``: a split's folders and one record per image (K, ground truths), every number checked;
- ``objects``: the objects' models_info.json, surface points, symmetry flags and axes;
- ``samples``: a record letterboxed and augmented into a sample (image, K, targets), the torch-style dataset;
- ``batches``: each epoch's sample order, collating samples, a batch as the network's input.

The readers (records, objects) import no torch and nothing of the samples or batches (import contracts in
pyproject.toml); the names below are the package's interface, what the rest of the trainer imports.
"""

from bop.rgb import read_rgb

from .batches import EpochSampler, collate, to_input
from .objects import model_points, models_dir, read_models_info, symmetry_axes
from .records import COORD_MAX, MODEL_FOLDERS, dataset_splits, image_record, list_images, pick_split
from .samples import PoseDataset, as_tensors, available_memory, cache_estimate, letterbox

__all__ = [
    "COORD_MAX",
    "MODEL_FOLDERS",
    "EpochSampler",
    "PoseDataset",
    "as_tensors",
    "available_memory",
    "cache_estimate",
    "collate",
    "dataset_splits",
    "image_record",
    "letterbox",
    "list_images",
    "model_points",
    "models_dir",
    "pick_split",
    "read_models_info",
    "read_rgb",
    "symmetry_axes",
    "to_input",
]
