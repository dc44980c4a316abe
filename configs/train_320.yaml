# The dataset of the documented training run: 320x240, 25 views per scene, 4 samples + OIDN (the best
# quality per second in benchmarks/generate_bench.py quality). Test split: same config with
# dataset.split: test and other scene ids (--scenes 40:44) into another folder.
seed: 0
dataset: {scenes: 40, views_per_scene: 25, rgb_format: jpg, depth_scale: 0.1}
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
