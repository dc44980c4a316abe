# Field labels tests (mask_seen, keypoints, object coordinates, part labels, YOLO): test_field's tiny field scene at 160x120, with the
# exact depth, instance map and object coordinates written.
seed: 0
dataset:
  scenes: 1
  views_per_scene: 3
  rgb_format: png
camera:
  width: 160
  height: 120
  min_visible_strawberries: 1
  min_visib_fract: 0.3
strawberries:
  variants: 3
world:
  weights:
    sky: 1.0
render:
  samples: 2
  denoise: false
  max_bounces: 2
field:
  supports:
    bed: 1.0
  pedicel_cut_mm: 15.0
  plants_per_row:
  - 3
  - 3
  back_row: 0.0
  camera_distance_m:
  - 0.2
  - 0.35
  camera_pitch_deg:
  - -35
  - -15
  plant:
    truss_count:
    - 2
    - 3
    berries_per_truss:
    - 2
    - 3
    truss_droop:
    - 0.0
    - 0.4
    truss_fan_deg:
    - 60
    - 140
    petiole_spread_deg:
    - 5
    - 30
    leaf_lift_deg:
    - -15
    - 25
output:
  depth_exr: true
  instance_id: true
  object_coords: true
  parts: true
