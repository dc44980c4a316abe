# pre-commit hook: validate the BOP datasets (only the scenes touched) whose files a commit changes.
# Installs the base package only (numpy, scipy, trimesh, imageio, pillow, matplotlib, pycocotools): no Blender.
- id: bop-validate
  name: validate BOP datasets (strawberry-synth)
  description: strawberry-synth validate on every BOP dataset (nearest folder with camera.json) a changed file is in
  entry: strawberry-synth validate-files
  language: python
  files: (^|/)(camera|scene_gt|scene_gt_info|scene_camera|models_info)\.json$|/(rgb|depth|mask|mask_visib|gray)/[^/]+\.(png|jpg|jpeg|tif)$|/models/[^/]+\.ply$
  require_serial: true
  types: [file]
