# Table-top labels tests (mask_seen, keypoints, object coordinates, part labels, YOLO): tiny.yaml at 192x144 with two scenes (a split by
# scene), the exact depth, instance map and object coordinates written.
seed: 7
dataset:
  scenes: 2
  views_per_scene: 2
  rgb_format: png
camera:
  width: 192
  height: 144
  fx: 220.0
  fy: 224.0
  radius_m:
  - 0.14
  - 0.2
  elevation_deg:
  - 45
  - 80
  min_distance_m: 0.08
  min_visible_strawberries: 2
  min_visib_fract: 0.5
strawberries:
  count:
  - 3
  - 4
  variants: 3
  drop_height_m:
  - 0.03
  - 0.1
  drop_spread_m: 0.05
distractors:
  count:
  - 1
  - 2
physics:
  max_seconds: 2.5
render:
  samples: 2
  denoise: false
  max_bounces: 2
output:
  depth_exr: true
  instance_id: true
  object_coords: true
  parts: true
