# Tiny renders for the scale-out tests: like tiny.yaml with one view per scene.
seed: 7
dataset: {scenes: 1, views_per_scene: 1, rgb_format: png}
camera:
  width: 96
  height: 72
  fx: 110.0
  fy: 112.0  # non-square pixels on purpose: exercises the pixel-aspect path
  radius_m: [0.14, 0.2]
  elevation_deg: [45, 80]
  min_distance_m: 0.08
  min_visible_strawberries: 2
  min_visib_fract: 0.5
strawberries: {count: [3, 4], variants: 3, drop_height_m: [0.03, 0.1], drop_spread_m: 0.05}
distractors: {count: [1, 2]}
physics: {max_seconds: 2.5}
render: {samples: 2, denoise: false, max_bounces: 2}
