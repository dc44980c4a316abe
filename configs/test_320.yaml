# The held-out test split of the documented training run: configs/train_320.yaml with split "test",
# generated as scenes 40:44 (never seen in training) into another folder:
#   strawberry-synth generate --config configs/test_320.yaml --out data/test320 --scenes 40:44
seed: 0
dataset: {split: test, scenes: 44, views_per_scene: 25, rgb_format: jpg, depth_scale: 0.1}
camera:
  width: 320
  height: 240
  radius_m: [0.2, 0.45]
  elevation_deg: [20, 85]
  inplane_deg: [-30, 30]
  min_visible_strawberries: 2
  min_visib_fract: 0.3
strawberries: {count: [3, 8], variants: 6}
distractors: {count: [2, 6]}
render: {samples: 4, denoise: true, denoiser_quality: FAST, max_bounces: 3}
