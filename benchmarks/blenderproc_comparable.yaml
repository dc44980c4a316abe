# BlenderProc-comparable: 640x480, 16 samples, default denoiser, 8 objects
seed: 0
dataset: {views_per_scene: 25}
camera: {width: 640, height: 480, fx: 572.4114, fy: 573.57043, cx: 325.2611, cy: 242.04899, radius_m: [0.25, 0.6], elevation_deg: [20, 85], min_visible_strawberries: 2}
strawberries: {count: [5, 5]}
distractors: {count: [3, 3]}
render: {samples: 16, denoise: true, denoiser_quality: FAST, max_bounces: 4}
