"""The generator's run, by concern (this module only keeps the old import names working):

- ``dataset_layout``: the output folder's file names and run bookkeeping (manifest, partial scenes, resume);
- ``model_cache``: the models of a run and the camera intrinsics;
- ``scene_spec`` / ``scene_build``: typed scene specs and one sampler and builder per scene kind;
- ``scene_stages``: prepare a scene -> render a view -> annotate it -> write it, then publish the scene;
- ``runners``: sequential, local worker processes and Dask (``executors``), one child command line;
- ``cli``: the `generate` flags turned into a config and a runner call.
"""

from __future__ import annotations

from bop.errors import UserError  # noqa: F401

from .dataset_layout import MANIFEST, count_done_views, is_complete, prepare_output, scene_dir  # noqa: F401
from .model_cache import Intrinsics, ModelCache  # noqa: F401
from .runners import generate, generate_workers, parse_scene_range, worker_command  # noqa: F401
from .scene_stages import render_scene  # noqa: F401
