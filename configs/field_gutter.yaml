# Field preset: table-top growing. Plants in gutters (substrate slabs or plastic foil) on legs, 0.7-1.0 m
# above a greenhouse aisle; trusses laid over the gutter's aisle edge, leaves drooping over it in front of
# them. Plant ranges: a table-top everbearer, inside the published morphology (docs/field.md).
#   strawberry-synth generate --config configs/field_gutter.yaml --out gutter_ds --scenes 4
seed: 0
dataset:
  split: train_pbr
  scenes: 40
  views_per_scene: 10
  rgb_format: jpg
  jpg_quality: 95
  depth_scale: 0.1
camera:
  width: 640
  height: 480  # fx, fy scale with the width (572.4 at 640), principal point at the image centre
  min_visible_strawberries: 1
  min_visib_fract: 0.3
strawberries:
  variants: 6
  ripeness_mix: {unripe: 0.3, turning: 0.25, ripe: 0.45}
world:
  weights: {sky: 1.0}
  sun_elevation_deg: [20, 70]
render:
  # the paper config's searched setting (docs/performance.md): 12 spp with random-walk subsurface scattering,
  # within 0.5 dB of 16 spp + Burley at about 0.8x the path-tracing time
  samples: 12
  adaptive_threshold: 0.05
  denoise: true
  denoiser_quality: FAST
  max_bounces: 4
  subsurface_method: RANDOM_WALK
field:
  supports: {gutter: 1.0}
  gutter_surfaces: [substrate, plastic]
  structure: {greenhouse: 3.0, open: 1.0}
  plants_per_row: [4, 6]
  plant_spacing_m: [0.18, 0.26]
  back_row: 0.6
  fruiting_fraction: 0.9
  leaf_density: 1.0  # the occlusion control: x leaves per plant (0.5 a sparse, pruned crop; 1.5 a dense one)
  camera_distance_m: [0.25, 0.6]
  camera_pitch_deg: [-30, 10]
  camera_yaw_deg: [-25, 25]
  pedicel_cut_mm: 15.0
  plant: {leaf_count: [8, 14], petiole_length_mm: [110, 190], leaflet_length_mm: [50, 75],
          leaflet_aspect: [0.65, 0.85], truss_count: [2, 4], berries_per_truss: [2, 5],
          peduncle_length_mm: [90, 160], pedicel_length_mm: [25, 50], truss_droop: [0.4, 0.9],
          truss_fan_deg: [60, 140], petiole_spread_deg: [15, 35], leaf_lift_deg: [-20, 10],
          petiole_droop: [0.8, 1.3]}
