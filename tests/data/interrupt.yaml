# For the interrupt tests: two views with enough samples that a signal lands inside a Cycles render.
seed: 3
dataset: {scenes: 1, views_per_scene: 2, rgb_format: png}
camera: {width: 96, height: 72, radius_m: [0.14, 0.2], elevation_deg: [45, 80], min_distance_m: 0.08,
         min_visible_strawberries: 1, min_visib_fract: 0.3}
strawberries: {count: [2, 3], variants: 2, drop_height_m: [0.03, 0.1], drop_spread_m: 0.05}
distractors: {count: [1, 1]}
physics: {max_seconds: 2.0}
render: {samples: 100, adaptive_threshold: 0, denoise: false, max_bounces: 2}
